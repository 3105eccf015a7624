"""``spinal reconcile``: node sets + landmarks -> the posture and strand forces that films and model both accept."""

from __future__ import annotations

from spinal.commands.options import add_out, check_se_samples


def register(subparsers) -> None:
    """Add the ``reconcile`` subcommand."""
    parser = subparsers.add_parser(
        "reconcile", help="data reconciliation: adjust the final posture within the landmark covariances until the "
                          "deformed equilibrium holds without slack (chi-square test, suspect landmarks)",
        description="Reconcile the final posture of `spinal nodes` output with the deformed-posture equilibrium: "
                    "the poses and strand forces that minimise the Mahalanobis distance to the measured landmarks "
                    "subject to the equilibrium with zero slack (docs/reconcile.md). Writes poses.csv, "
                    "adjustments.csv, groups.csv, the tables of `spinal equilibrium` and summary.json.")
    parser.add_argument("nodes", metavar="NODES_DIR", help="output folder of `spinal nodes` (primary.csv)")
    parser.add_argument("landmarks", metavar="LANDMARKS.csv",
                        help="the reconstructed landmarks `spinal nodes` read (covariances in mm^2)")
    parser.add_argument("--subject", required=True, metavar="SUBJECT_DIR", help="subject folder; required")
    parser.add_argument("--final", required=True, metavar="LABEL",
                        help="posture label of the final (deformed) readings in LANDMARKS.csv; required")
    parser.add_argument("--config", metavar="RUN.toml", default=None,
                        help="run configuration whose [lp], [loads] and [reconcile] sections to use "
                             "(the truth of a self-consistent posture closes only with its own). Default: defaults")
    parser.add_argument("--gross-error-sd", type=float, default=None, metavar="SD",
                        help="normalised adjustment beyond which a landmark is suspect. Default: 4 (or [reconcile])")
    parser.add_argument("--max-iterations", type=int, default=None, metavar="N",
                        help="SQP steps at most. Default: 1000 (or [reconcile])")
    parser.add_argument("--se-samples", type=int, default=None, metavar="N",
                        help="reconciliations of the measured landmarks plus draws from their covariance for the "
                             "group-force SEs; 0: linearised SEs only (about 20 times faster). "
                             "Default: 20 (or [reconcile])")
    add_out(parser, "OUT_DIR", "output folder (required); replaced only when everything succeeded")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Entry point of ``spinal reconcile``."""
    from spinal.reconciliation import reconcile_stage

    check_se_samples(args.se_samples)
    numbers = reconcile_stage(args.nodes, args.landmarks, args.subject, args.final, args.out, config=args.config,
                              gross_error_sd=args.gross_error_sd, max_iterations=args.max_iterations,
                              se_samples=args.se_samples)
    from spinal.reconciliation import summary_lines

    for line in summary_lines(numbers):
        print(line)
    print(f"reconciled posture -> {args.out}/poses.csv, adjustments.csv, groups.csv, summary.json")
    return 0 if numbers["status"] == "converged" else 1

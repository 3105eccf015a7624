"""``spinal equilibrium``: muscle forces and joint reactions of one posture (thesis ch. 6-7, MJJ2/MJJ4, 10.5).

NODES is a node set folder (primary.csv, optional secondary.csv, from spinal nodes), a posture CSV
(``step, body, X_mm .. qz``) or a study file (``.toml``, every case and step of it).
"""

from __future__ import annotations

from pathlib import Path

from spinal.commands.options import add_out
from spinal.equilibrium_lp import (
    DEFAULT_SLACK_WEIGHT,
    active_table,
    lp_options,
    solve_posture,
    solve_study,
    write_outputs,
)
from spinal.errors import InputError
from spinal.output import check_inputs_outside, check_output_folder, staged_folder
from spinal.subject import load_subject


def register(subparsers) -> None:
    """Add the ``equilibrium`` subcommand."""
    p = subparsers.add_parser("equilibrium", help="equilibrium LP: muscle forces and joint reactions (thesis ch. 6-7)",
                              description=__doc__)
    p.add_argument("nodes", metavar="NODES",
                   help="node set folder (primary.csv, secondary.csv; mm), posture CSV or study .toml")
    p.add_argument("--subject", required=True, help="subject folder (docs/subject_schema.md); required")
    p.add_argument("--step", type=int,
                   help="step to solve (integer, 0 = upright); required unless NODES is a study, no default")
    p.add_argument("--criterion", default="linear",
                   help="linear (thesis 7.1), minmax (max F/PCSA) or quadratic (sum (F/PCSA)^2); default linear")
    p.add_argument("--reaction-weight", type=float, default=1.0,
                   help="objective weight of the reaction forces, per N (thesis 7.1.2: 1 or 2.5); default 1")
    p.add_argument("--moment-weight", type=float, default=None,
                   help="weight of the joint moments, per N on the 15 mm arm; default: thesis 7.1.3 schedule")
    p.add_argument("--flexion-fraction", type=float, default=0.0,
                   help="0 upright .. 1 full flexion, for the moment-weight schedule (dimensionless); default 0")
    p.add_argument("--known-reactions",
                   help="reactions.csv with the joint reactions, N and N mm (MJJ4 mode: muscles only); default none")
    p.add_argument("--reaction-change", help="reactions.csv-format changes (structural analysis, ch. 9) added to "
                   "--known-reactions: upright + change, moments moved to the known table's points (N, N mm); "
                   "default none")
    p.add_argument("--slack", action="store_true", help="add a slack per equation (thesis 10.5); default off")
    p.add_argument("--slack-weight", type=float, default=DEFAULT_SLACK_WEIGHT,
                   help="objective weight of the slack, per N (per N on the 15 mm arm for moments); "
                        f"default {DEFAULT_SLACK_WEIGHT:g}")
    p.add_argument("--head-moments-by-muscles", action="store_true",
                   help="thesis KL1-2: the head/T1 joint carries no Mx, Mz; strands to the head balance them; "
                        "default off")
    p.add_argument("--iis", action="store_true",
                   help="on an infeasible model, list HiGHS's irreducible infeasible subset; default off")
    p.add_argument("--dead-load-N", type=float, default=0.0,
                   help="dead load carried by the arms, N (thesis: 550); default 0")
    p.add_argument("--appliances",
                   help="appliance forces CSV (brace pads, halo-pelvic, Harrington rod; N, world frame); default none")
    p.add_argument("--max-stress", type=float, default=None,
                   help="capacity bound: strand force <= PCSA x this stress, N/mm^2; default none")
    p.add_argument("--mps",
                   help="also write the LP to this MPS file (thesis 6.2; names as in residuals.csv); default none")
    p.add_argument("--sto", action="store_true",
                   help="also write strand_forces.sto (OpenSim storage, StaticOptimization force layout: one "
                        "column per strand, one row per step, N); default off")
    add_out(p, "OUT_DIR", "output folder (created; files replaced atomically); required")
    p.add_argument("--record", metavar="FILE.rrd", default=None,
                        help="also write a rerun recording of this stage (entity tree of spinal.record; "
                             "default: none)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Entry point of ``spinal equilibrium``."""
    subject = load_subject(args.subject)
    if str(args.nodes).endswith(".toml"):
        table = solve_study(args.nodes, subject, Path(args.out), sto=args.sto)
        print(table.to_string(index=False))
        return 0 if (table["status"] == "optimal").all() else 1
    if args.step is None:
        raise InputError(None, "missing option", key="--step", expected="a step number (0 = upright)")
    options = lp_options(args.criterion, args.reaction_weight, args.moment_weight, args.flexion_fraction,
                         args.slack_weight if args.slack else None, args.max_stress, args.head_moments_by_muscles)
    if args.mps and not str(args.mps).lower().endswith(".mps"):
        raise InputError(None, "MPS file name", key="--mps", expected="a name ending .mps", found=args.mps)
    check_output_folder(args.out, "equilibrium", "--out")
    check_inputs_outside(args.out, {"POSTURE": args.nodes, "--subject": args.subject,
                                    "--appliances": args.appliances, "--known-reactions": args.known_reactions})
    if args.mps and Path(args.mps).resolve().is_relative_to(Path(args.out).resolve()):
        # written during the solve, it would go with the folder that the outputs replace
        raise InputError(None, "MPS file inside the output folder", key="--mps",
                         expected=f"a path outside --out ({args.out}), which is replaced whole", found=args.mps)
    result, known = solve_posture(subject, args.nodes, args.step, options, dead_load_N=args.dead_load_N,
                                  appliances=args.appliances, known=args.known_reactions,
                                  change=args.reaction_change, iis=args.iis, mps=args.mps)
    with staged_folder(args.out, "equilibrium") as out:
        write_outputs(result, out, {"step": args.step})
        if args.sto and result.optimal:
            from spinal.sto import write_sto

            write_sto(out / "strand_forces.sto", f"{subject.name} strand forces (spinal)", [args.step],
                      [result.tables["muscle_forces"]])
    if args.record and result.optimal:
        from spinal.run_record import log_lp, record_stage
        record_stage(args.record, "equilibrium", lambda rec: (
            log_lp(rec, "known" if known is not None else "free", result, args.step),
            rec.summary(f"# spinal equilibrium, step {args.step}", result.summary())))
    s = result.summary()
    print(f"status {result.status}, objective {result.objective:.6g}, total muscle force "
          f"{s['total_muscle_force_N'] or float('nan'):.1f} N, max |Ax-b| {result.max_residual:.2e}")
    if result.optimal:
        print(active_table(result))
    if result.iis_rows:
        print("irreducible infeasible subset: " + ", ".join(result.iis_rows))
    return 0 if result.optimal else 1

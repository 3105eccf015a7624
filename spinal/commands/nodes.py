"""``spinal nodes``: reconstructed landmarks -> primary and secondary node sets per step (geometry stage)."""

from __future__ import annotations

import sys

from geometry.nodes import MODES
from spinal.commands.options import add_out
from spinal.node_sets import compute_nodes, record_nodes
from spinal.nodes_io import write_node_tables
from spinal.output import check_inputs_outside, check_output_folder, staged_folder
from spinal.tables import check_path, existing_file


def register(subparsers) -> None:
    """Add the ``nodes`` subcommand."""
    parser = subparsers.add_parser(
        "nodes", help="landmarks -> primary/secondary node sets per step, increments, consistency check",
        description="Fit each vertebra's pose to its reconstructed landmarks (weighted rigid fit with 6x6 "
                    "covariance), register every posture on the fixed sacrum and pelvis, split the movement "
                    "into steps (SO(3) interpolation of each level's relative motion), check rigid-body "
                    "consistency between postures, and write primary.csv, secondary.csv, consistency.csv.")
    parser.add_argument("landmarks", metavar="LANDMARKS.csv",
                        help="reconstructed landmarks from `spinal reconstruct` (posture, landmark, X_mm, Y_mm, "
                             "Z_mm, six covariance terms in mm^2, y_parallax_mm)")
    parser.add_argument("--subject", required=True, metavar="SUBJECT_DIR",
                        help="subject folder (docs/subject_schema.md); required")
    parser.add_argument("--steps", type=int, default=None, metavar="N",
                        help="final step n: the movement from upright (step 0) to the final posture is split into n "
                             "increments (thesis: 1, 3, 4; a whole number >= 1). Default: the largest step number "
                             "in the posture labels, or 1")
    parser.add_argument("--upright", metavar="LABEL", default=None,
                        help="posture label of the upright readings (step 0); with --final, only these two postures "
                             "are used. Default: the label 'upright' or one ending in 0 (e.g. flexion.0)")
    parser.add_argument("--final", metavar="LABEL", default=None,
                        help="posture label of the final readings (step n). Default: every posture label ending "
                             "in a number k is step k; one label without a number is step n")
    parser.add_argument("--poses", metavar="POSTURE.csv", default=None,
                        help="prescribed primary nodes per step (step, body, X_mm, Y_mm, Z_mm, qw, qx, qy, qz; "
                             "e.g. SUBJECT_DIR/postures/flexion.csv), for --mode primary or mixed. Default: none")
    parser.add_argument("--mode", choices=MODES, default=None,
                        help="pose source: landmarks (fit every body), primary (prescribed poses only, thesis MJJ3), "
                             "mixed (fit where a body has >= 3 usable landmarks, prescribed otherwise). "
                             "Default: mixed with --poses, landmarks without")
    parser.add_argument("--record", metavar="FILE.rrd", default=None,
                        help="also write a rerun recording of this stage (landmarks in the upright frame with "
                             "3-sigma ellipsoids, each body's pose and nodes per step, the summary). Default: none")
    add_out(parser, "NODES_DIR", "output folder (required): primary.csv, secondary.csv, consistency.csv, "
                                 "registration.csv; each file "
                                 "is replaced only when everything succeeded")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Entry point of ``spinal nodes``."""
    check_output_folder(args.out, "nodes", "--out")       # before the work, not only before the writing
    existing_file(check_path(args.landmarks), "a CSV file")      # a folder given for it is named as such, first
    check_inputs_outside(args.out, {"LANDMARKS.csv": args.landmarks, "--subject": args.subject, "--poses": args.poses})
    result = compute_nodes(args.landmarks, args.subject, steps=args.steps, upright=args.upright, final=args.final,
                           poses=args.poses, mode=args.mode)
    tables = result.tables()
    with staged_folder(args.out, "nodes") as folder:
        write_node_tables(folder, *tables)
    if args.record:
        record_nodes(args.record, result)
    for line in result.summary():
        print(f"spinal nodes: {line}" if line.startswith("warning") else line,
              file=sys.stderr if line.startswith("warning") else sys.stdout)
    print(f"node sets for steps 0..{int(result.nodes.steps[-1])} -> {args.out}/primary.csv, secondary.csv, "
          f"consistency.csv, registration.csv")
    return 0

"""``spinal run CONFIG.toml --out DIR``: the complete model on one subject's film readings."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from spinal.commands.options import add_out
from spinal.config import load_config
from spinal.output import check_output_folder


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="the complete model: readings -> landmarks -> node sets -> LPs and structural analysis",
        description="Run the complete model (thesis Fig. 77) from the film readings named in CONFIG.toml: "
                    "reconstruction (mm), node sets, upright LP, structural analysis, deformed-posture LP with "
                    "known reactions and slack (N, N mm). Writes the stage tables (CSV), summary.json, both LPs "
                    "as MPS, figures (PNG), run.log and recording.rrd into DIR, atomically: a failed run leaves "
                    "an earlier DIR as it was. Exit status 0; 1 when [reconcile] is enabled and the "
                    "reconciliation does not converge (its status in DIR/reconciled/); 2 bad input.")
    parser.add_argument("config", metavar="CONFIG.toml",
                        help="run configuration (units in every key; see sample_data/boy11/run.toml)")
    add_out(parser, "DIR", "output folder, replaced only when the whole run succeeds, and only when it is new, "
            "empty or an earlier spinal run output (its .spinal-output.json); required")
    parser.add_argument("--sto", action="store_true",
                        help="also write strand_forces.sto (OpenSim storage: upright and deformed strand forces, "
                             "time = step; default off)")
    parser.add_argument("--no-record", action="store_true",
                        help="skip recording.rrd (default: write it)")
    parser.set_defaults(func=run)


def run(args) -> int:
    from spinal.run import LOG, run_complete_model

    config = load_config(args.config)
    check_output_folder(args.out, "run")
    console = logging.StreamHandler(sys.stdout)
    console.setFormatter(logging.Formatter("%(message)s"))
    LOG.addHandler(console)
    LOG.setLevel(logging.INFO)
    LOG.propagate = False
    try:
        numbers = run_complete_model(config, Path(args.out), record=not args.no_record, sto=args.sto)
    finally:
        LOG.removeHandler(console)
    out = Path(args.out)
    print(f"done in {numbers['elapsed_s']:.1f} s: tables, figures and summary.json in {out}/")
    if not args.no_record:
        print(f"recording: {out / 'recording.rrd'}  (open it with: spinal view {out / 'recording.rrd'})")
    reconciled = numbers.get("reconcile")
    if reconciled is not None and reconciled["status"] != "converged":      # a result, as `spinal reconcile` says
        print(f"spinal run: the reconciliation did not converge ({reconciled['status']}: {reconciled['message']}); "
              f"status and last iterate in {out / 'reconciled'}/", file=sys.stderr)
        return 1
    return 0

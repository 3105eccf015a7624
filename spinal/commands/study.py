"""``spinal study``: sensitivity of the complete model to geometric accuracy (thesis ch. 10.4, 11).

Measures a known truth posture many times with controlled error (on the film readings, propagated
through the stereo stage, or on the 3-D landmarks), runs the complete model on every measurement
and reports at what accuracy the deformed-posture equilibrium closes. Results stream to Parquet
parts in OUT_DIR, so a killed study started again with the same options resumes; a folder holding
a different study is refused. Writes OUT_DIR/trials.parquet, summary.csv, report.md, figures/*.png,
recording.rrd, summary.json and timings.json (wall-clock figures, kept out of the trial table).
"""

from __future__ import annotations

import sys
import time
import types
from pathlib import Path

from spinal import bounds
from spinal.commands.options import add_out, check_se_samples
from spinal.errors import InputError
from spinal.output import check_output_folder
from spinal.study_exec import read_state


def _one_line_error(parser, message):
    """argparse's error, as one line (exit status 2)."""
    print(f"spinal study: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def register(subparsers) -> None:
    """Add the ``study`` subcommand."""
    from spinal.study import DEFAULT_CHUNK, DEFAULT_TOLERANCE, DEFAULT_TRUTH
    p = subparsers.add_parser("study", help="sensitivity study: feasibility of the complete model against sigma",
                              description=__doc__)
    p.error = types.MethodType(_one_line_error, p)
    p.add_argument("config", metavar="CONFIG.toml",
                   help="run configuration (subject, stereo set-up, loads, LP); required")
    p.add_argument("--sigma-mm", dest="sigma_mm", type=float, action="append", required=True, metavar="MM",
                   help="standard deviation of the measurement error, mm (> 0); repeat for a sweep; required")
    p.add_argument("--trials", type=int, required=True, metavar="N", help="trials per sigma (count, >= 1); required")
    p.add_argument("--noise-on", dest="noise_on", choices=("readings", "landmarks"), default="landmarks",
                   help="where the error is added: film readings (mm on the film, propagated by eq. 5-4..5-6) "
                        "or 3-D landmarks (mm, the thesis's framing); default landmarks")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="root of the per-trial SeedSequence (integer >= 0); default 0")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=1, metavar="K",
                       help="local worker processes (count, >= 1); default 1 (serial)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of an existing Dask scheduler (tcp://host:port); default none")
    p.add_argument("--dask", action="store_true",
                   help="run the --workers on a Dask LocalCluster instead of a process pool; default off")
    p.add_argument("--truth", type=Path, default=None, metavar="POSTURE.csv",
                   help=f"truth posture file (step, body, X_mm .. qz; mm, quaternion); default "
                        f"SUBJECT/{DEFAULT_TRUTH}")
    p.add_argument("--final-step", dest="final_step", type=int, default=None, metavar="K",
                   help="last step of the truth used (steps 0..K; count >= 1); default the file's last step")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE, metavar="REL",
                   help="feasible when the largest slack <= REL x the largest equilibrant force (N) and moment "
                        f"(N mm) (dimensionless, > 0); default {DEFAULT_TOLERANCE:g}")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, metavar="N",
                   help=f"trials per task and per Parquet part (count, >= 1); default {DEFAULT_CHUNK}")
    p.add_argument("--reconcile", action="store_true",
                   help="also reconcile every trial (docs/reconcile.md): its final-posture landmarks adjusted within "
                        "their covariance until the deformed equilibrium holds without slack; adds the reconciled "
                        "group forces (N), their errors against the truth, chi2, dof, p, converged, steps and "
                        "suspects to the trial table and the report. Options from the configuration's [reconcile] "
                        "section (or defaults); seconds a trial; default off")
    p.add_argument("--gross-error-sd", dest="gross_error_sd", type=float, default=None, metavar="SD",
                   help="with --reconcile: normalised adjustment (SD) beyond which a landmark is suspect; "
                        "default [reconcile] gross_error_sd (4)")
    p.add_argument("--max-iterations", dest="max_iterations", type=int, default=None, metavar="N",
                   help="with --reconcile: SQP steps of a reconciliation at most (count); "
                        "default [reconcile] max_iterations (1000)")
    p.add_argument("--se-samples", dest="se_samples", type=int, default=None, metavar="N",
                   help="with --reconcile: perturbed-data reconciliations per trial for the sampled group-force SEs "
                        "(count, 0 or >= 2; N + 1 reconciliations a trial); the report sets the linearised and "
                        "the sampled SEs against the spread of the trials. Default 0: linearised SEs only "
                        "(not the configuration's [reconcile] se_samples)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="no progress bar (trials per second); default: shown")
    add_out(p, "DIR", "study folder; required", type=Path)
    p.set_defaults(func=run)


def check_options(args) -> None:
    """One-line InputError for a malformed option, before anything is written.

    Each number's own range is checked by the CLI (spinal.bounds.OPTION_RANGES); here, what
    depends on several: distinct sigmas, the study's size (sigmas x trials), conflicting options.
    """
    if len(set(args.sigma_mm)) != len(args.sigma_mm):
        raise InputError(None, "repeated value", key="--sigma-mm", expected="distinct sigmas", found=args.sigma_mm)
    if len(args.sigma_mm) > bounds.MAX_SIGMAS:
        raise InputError(None, "too many sigmas", key="--sigma-mm", expected=f"at most {bounds.MAX_SIGMAS}",
                         found=len(args.sigma_mm))
    if len(args.sigma_mm) * args.trials > bounds.MAX_TRIALS_TOTAL:
        raise InputError(None, "study too large", key="--trials", expected=f"sigmas x trials <= "
                         f"{bounds.MAX_TRIALS_TOTAL}", found=f"{len(args.sigma_mm)} x {args.trials}")
    if args.scheduler and args.dask:
        raise InputError(None, "conflicting options", key="--dask", expected="either --dask (local) or --scheduler")
    for dest, option in (("gross_error_sd", "--gross-error-sd"), ("max_iterations", "--max-iterations"),
                         ("se_samples", "--se-samples")):
        if getattr(args, dest) is not None and not args.reconcile:
            raise InputError(None, "option without --reconcile", key=option, expected="also --reconcile",
                             found=getattr(args, dest))
    check_se_samples(args.se_samples)
    if args.out.exists() and not args.out.is_dir():
        raise InputError(args.out, "not a folder", key="--out", expected="a study folder")
    check_output_folder(args.out, "study")
    for name, kind in (("study.json", dict), ("timings.json", list)):    # damaged state: say so before any trial
        if (args.out / name).exists():
            read_state(args.out / name, kind)


def run(args) -> int:
    from spinal.study.session import Execution, Reconcile, run_study
    check_options(args)
    start = time.perf_counter()
    execution = Execution(args.workers, args.scheduler, args.dask, args.chunk, args.progress)
    timing, numbers = run_study(args.config, args.out, args.sigma_mm, args.trials, noise_on=args.noise_on,
                                seed=args.seed, truth=args.truth, final_step=args.final_step, tolerance=args.tolerance,
                                execution=execution,
                                reconcile=Reconcile(args.reconcile, args.gross_error_sd, args.max_iterations,
                                                    args.se_samples or 0))
    print(f"study: {timing['trials_run']} trial(s) run in {timing['elapsed_s']:.1f} s "
          f"({timing['trials_per_s']:.1f} trials/s, {timing['executor']}); total {time.perf_counter() - start:.1f} s")
    print(numbers["headline"])
    if "reconciled_headline" in numbers:
        print(numbers["reconciled_headline"])
    return 0

"""Monte Carlo calibration of the reconciliation on the small self-consistent truth.

Each trial: the truth's final landmarks + isotropic Gaussian noise (SD ``sigma`` mm, seeds from one
SeedSequence), optionally one landmark misread by ``misread`` mm along X; reconciled from the
truth's poses (``--upright noisy``: the upright's landmarks get the same noise and its poses are
fitted, with their covariances in the metric, solve.reconcile_metric; ``noisy-held``: the same
fitted upright, its error left out of the metric, as before that module; ``registered``: both
postures' noisy landmarks through the node sets of ``spinal nodes``, the final films moved by a
random rigid motion and registered back on the sacrum and pelvis, start and upright from the node
sets, the registrations' common errors in the metric as ``spinal run`` puts them; ``registered-per-body``:
the same with each upright pose covariance carrying its own copy of its registration's error and the
final's left out, as before).  Prints the fraction of
converged trials, of p < 0.05 (global test), of trials with a suspect landmark (and whether it is
the misread one), and for every muscle group the mean posterior SE (linearised, and with
``--se-samples`` sampled: solve.reconcile_sampling) and the model SE (root mean square of the
sampled SEs) against the Monte Carlo SD of the reconciled group force (ratios), with the fraction of
trials and of draws in which each group carries force (docs/reconcile.md, "The spread from 1000
trials").

    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.01 --trials 100 --workers 2
    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.1 --trials 20 --misread 2 --workers 2
    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.01 --trials 100 --margin-N 0.1   # a truth inside
    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.1 --trials 100 --se-samples 20 --save mc.json  # sampled SEs
    .venv/bin/python -m benchmarks.mc_reconcile --report mc.json  # again, from the saved trials
    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.1 --trials 1000 --save big.json   # a spread to compare with
    .venv/bin/python -m benchmarks.mc_reconcile --report mc.json --spread-from big.json    # SEs against its SD
    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.001 --trials 100 --se-samples 20 --se-draw-scale 2
    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.1 --trials 100 --upright noisy   # films of both postures
    .venv/bin/python -m benchmarks.mc_reconcile --sigma 0.1 --trials 100 --upright registered --criterion quadratic
"""

import argparse
import json
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.stats import kstest, norm

from geometry.nodes import body_model, build_node_sets, fit_postures, upright_frame_readings
from geometry.rotations import quaternion_to_matrix, rotvec_to_matrix
from solve.chain import ChainSettings, CompleteModel
from solve.consistent import ROTATION_ARM_MM, ConsistencyProblem, apply_step
from solve.reconcile import ReconcileOptions, reconcile
from solve.reconcile_stats import ACTIVE_FORCE_N
from solve.wrench_derivative import missing_jacobian
from spinal.lp_io import read_poses, step_poses
from spinal.reconciliation import final_error, registered_upright
from spinal.study.summary import RARE_FRACTION  # a group fewer trials use has no spread to compare
from spinal.subject import load_subject

ROOT = Path(__file__).resolve().parent.parent

MISREAD_LANDMARK = "L3.SP_tip"
UPRIGHT_MODES = ("exact", "noisy", "noisy-held", "registered", "registered-per-body")
_STATE = {}


def _setup(margin_N: float = 0.0, criterion: str = "linear"):
    subject = load_subject(ROOT / "sample_data/boy11")
    model = CompleteModel.from_subject(subject, ChainSettings(criterion=criterion))
    poses = read_poses(ROOT / "sample_data/boy11/postures/consistent_small.csv")
    out = []
    for step in (0, 1):
        p, q = step_poses(poses, step, subject.bodies)
        out.append((p, quaternion_to_matrix(q)))
    problem = ConsistencyProblem(model, 1, out[0])
    if margin_N > 0:
        out[1] = interior_truth(model, problem, out[1], margin_N)
    _STATE.update(model=model, upright=out[0], final=out[1], model_path=lambda final: problem.path(*final),
                  landmarks=model.geometry(*out[1]).landmark_position, margin_N=margin_N, criterion=criterion,
                  upright_landmarks=model.geometry(*out[0]).landmark_position,
                  bodies=body_model(subject.bodies, subject.landmarks),
                  misread=list(model.lp.layout.landmark_names).index(MISREAD_LANDMARK))


def interior_truth(model, problem, final, margin_N: float):
    """A truth inside the feasible postures: the final posture that the stored truth's LP forces plus
    ``margin_N`` on every strand balance exactly (Newton on the missing wrench; the couplings keep
    holding, with about a tenth of the margin to spare in the bands).  Returns the path's final
    poses (riders moved with their carriers)."""
    forces = model.run(*problem.path(*final), tables=False).deformed.strand_force_N + margin_N
    positions, rotations = final
    for _ in range(30):
        missing, jacobian, _ = missing_jacobian(problem, positions, rotations, forces, ROTATION_ARM_MM)
        if np.abs(missing).max() < 1e-9:
            break
        positions, rotations = apply_step(positions, rotations, problem.free, np.linalg.solve(jacobian, -missing))
    steps_p, steps_r = problem.path(positions, rotations)
    return steps_p[-1], steps_r[-1]


def fitted_upright(rng, sigma: float):
    """The upright's poses fitted to its landmarks + noise (ground bodies held, as in a study) and their
    (B, 6, 6) covariances (zero for the ground)."""
    s = _STATE
    points = s["upright_landmarks"] + rng.normal(0.0, sigma, s["upright_landmarks"].shape)
    cov = np.broadcast_to(np.eye(3) * sigma ** 2, points.shape + (3,))
    fit = fit_postures(s["bodies"], points[None], cov[None])
    positions, rotations, covariance = fit.translation[0].copy(), fit.rotation[0].copy(), fit.covariance[0].copy()
    ground = s["bodies"].ground
    positions[ground], rotations[ground], covariance[ground] = s["upright"][0][ground], s["upright"][1][ground], 0.0
    return (positions, rotations), covariance


def through_node_sets(rng, sigma: float, measured: np.ndarray, cov: np.ndarray, per_body: bool = False):
    """The ``registered`` mode: upright landmarks + noise, the final readings moved by a random rigid motion
    (rotation about 1 degree, shift about 5 mm), both through :func:`geometry.nodes.build_node_sets`;
    returns the upright poses, the start poses, the registered final readings and covariances, and the
    upright's and the registrations' errors (keywords of ``reconcile``)."""
    s = _STATE
    upright_points = s["upright_landmarks"] + rng.normal(0.0, sigma, s["upright_landmarks"].shape)
    turn, shift = rotvec_to_matrix(rng.normal(0.0, np.radians(0.6), 3)), rng.normal(0.0, 3.0, 3)
    moved, moved_cov = measured @ turn.T + shift, turn @ cov @ turn.T
    nodes = build_node_sets(s["bodies"], 1, measured=np.stack([upright_points, moved]),
                            covariance=np.stack([cov, moved_cov]), measured_steps=(0, 1))
    final = upright_frame_readings(s["bodies"], moved, moved_cov)
    errors = registered_upright(nodes.covariance[0], nodes.translation[0],
                                (nodes.registration.rotation[0], nodes.registration.covariance[0]))
    if per_body:                    # each body counting its own copy of the registrations' error (as before)
        errors = {"upright_covariance": nodes.covariance[0]}
    else:
        errors["final_registration"] = final_error(final)
    return ((nodes.translation[0], nodes.rotation[0]), (nodes.translation[-1], nodes.rotation[-1]), final.points,
            final.covariance, errors)


def trial(args):
    seed, sigma, misread, max_iterations, margin_N, se_samples, upright_mode, criterion, se_draw_scale = args
    if (_STATE.get("margin_N"), _STATE.get("criterion")) != (margin_N, criterion):
        _setup(margin_N, criterion)
    s = _STATE
    begun = time.perf_counter()
    rng = np.random.default_rng(seed)
    measured = s["landmarks"] + rng.normal(0.0, sigma, s["landmarks"].shape)
    measured[s["misread"], 0] += misread
    cov = np.broadcast_to(np.eye(3) * sigma ** 2, measured.shape + (3,)).copy()
    upright, errors, start = s["upright"], {}, s["final"]
    if upright_mode.startswith("registered"):
        upright, start, measured, cov, errors = through_node_sets(rng, sigma, measured, cov,
                                                                  upright_mode == "registered-per-body")
    elif upright_mode != "exact":                         # drawn after the final's noise: paired with "exact"
        upright, upright_covariance = fitted_upright(rng, sigma)
        errors = {"upright_covariance": upright_covariance} if upright_mode == "noisy" else {}
    se_seed = int(np.random.SeedSequence([seed, 1]).generate_state(1)[0])   # independent of the trial's noise
    options = ReconcileOptions(max_iterations=max_iterations, se_samples=se_samples, se_seed=se_seed,
                               se_draw_scale=se_draw_scale)
    out = reconcile(s["model"], upright, start, measured, cov, options, **errors)
    st = out.statistics
    seconds = time.perf_counter() - begun
    if st is None:
        return {"converged": False, "steps": len(out.history), "status": out.status, "message": out.message,
                "seconds": seconds}
    names = np.asarray(s["model"].lp.layout.landmark_names)[out.landmarks]
    return {"converged": True, "steps": len(out.history), "p": st.p_value, "chi2": st.chi2, "dof": st.dof,
            "suspects": list(names[st.suspects]), "groups": st.group_force_N, "se": st.group_se_N,
            "se_sampled": st.group_se_sampled_N, "se_converged": st.se_converged, "names": st.group_names,
            "bias_estimate": st.group_bias_estimate_N, "active_sampled": st.group_sampled_active,
            "closing": out.forces_from_closing_lp, "seconds": seconds}


def binomial_interval(k: int, n: int) -> tuple[float, float]:
    """Clopper-Pearson 95 % interval of a fraction k / n."""
    from scipy.stats import beta
    lo = beta.ppf(0.025, k, n - k + 1) if k > 0 else 0.0
    hi = beta.ppf(0.975, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


def group_column(rows, key: str) -> np.ndarray:
    """(trials, G) of a per-group entry of the trials' rows (NaN where a trial has none)."""
    return np.array([np.full(len(r["groups"]), np.nan) if r.get(key) is None else r[key] for r in rows], float)


def resampled_sds(values: np.ndarray, seed: int, resamples: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Bootstrap of the trials: the (resamples, M) indices drawn and the SD of each resample."""
    pick = np.random.default_rng(seed).integers(0, len(values), (resamples, len(values)))
    return pick, values[pick].std(axis=1, ddof=1)


def sd_interval(values: np.ndarray) -> tuple[float, float]:
    """95 % interval of SD(values) with the trials resampled (bootstrap: a group force that is zero in
    most trials is far from normal, and the chi-square interval of a normal SD would be too narrow)."""
    return tuple(float(v) for v in np.percentile(resampled_sds(values, 1)[1], [2.5, 97.5]))


def ratio_interval(values: np.ndarray, se: np.ndarray) -> tuple[tuple, tuple]:
    """95 % intervals of mean(SE) / SD(values) and of the model SE sqrt(mean(SE^2)) / SD(values), the
    trials resampled (bootstrap; no normality assumed, so a spread set by a few trials shows as a wide
    interval). ``se`` belongs to the first len(se) trials of ``values`` (the same run, or a larger run
    with the same seeds): a resampled trial among those brings its SE along, the others none.

    values : (M,) the trials' group forces, N; se : (N,), N <= M, the SEs of the first N of them
    """
    pick, spread = resampled_sds(values, 0)
    spread = np.where(spread > 0, spread, np.nan)
    drawn = np.where(pick < len(se), se[np.minimum(pick, len(se) - 1)], np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)             # a resample without an SE trial
        ratios = (np.nanmean(drawn, axis=1) / spread, np.sqrt(np.nanmean(drawn ** 2, axis=1)) / spread)
        return tuple(tuple(float(v) for v in np.nanpercentile(r, [2.5, 97.5])) for r in ratios)


def active_line(forces: np.ndarray, active_sampled: np.ndarray, draw_scale: float = 1.0) -> str:
    """How often a group carries force: in the trials, and in their perturbed-data reconciliations.

    For a force that is a hinge max(0, a'x - b) of a Gaussian posture, a fraction q of trials above
    zero puts the hinge at b = z(1 - q) SDs; the draws, about the measured landmarks, spread
    sqrt(1 + s^2) times wider about the truth (s = ``draw_scale``), so they are above zero in a
    fraction 1 - Phi(b / sqrt(1 + s^2)): the one-dimensional prediction printed beside the measured
    one. A cone with its apex at the truth instead gives the draws the trials' own fraction.
    """
    above = float(np.mean(forces > ACTIVE_FORCE_N))
    if not np.isfinite(active_sampled).any():          # (runs saved before it was recorded)
        return f"; above zero in {above:.2f} of the trials"
    widening = np.sqrt(1.0 + draw_scale ** 2)
    predicted = norm.sf(norm.isf(above) / widening) if 0.0 < above < 1.0 else above
    return (f"; above zero in {above:.2f} of the trials, in {np.nanmean(active_sampled):.2f} of their draws "
            f"(a hinge: {predicted:.2f})")


def truth_groups(margin_N: float = 0.0, criterion: str = "linear"):
    """Group forces (N) of the chain's own deformed LP on the truth."""
    if (_STATE.get("margin_N"), _STATE.get("criterion")) != (margin_N, criterion):
        _setup(margin_N, criterion)
    s = _STATE
    result = s["model"].run(*s["model_path"](s["final"]), tables=False)
    forces = result.deformed.strand_force_N
    groups = np.asarray(s["model"].lp.layout.strand_groups)
    return {g: float(forces[groups == g].sum()) for g in dict.fromkeys(groups)}


def report(rows, args, elapsed, spread_rows=None):
    ok = [r for r in rows if r["converged"]]
    print(f"sigma {args.sigma} mm, misread {args.misread} mm, truth margin {args.margin_N} N, upright "
          f"{args.upright}, criterion {getattr(args, 'criterion', 'linear')}, {args.trials} trials, "
          f"{elapsed:.0f} s "
          f"({args.trials / elapsed:.2f} trials/s, {args.workers} workers); converged {len(ok)}; "
          f"median steps {np.median([r['steps'] for r in rows]):.0f}")
    failed = [f"{r['status']}: {r['message']}" for r in rows if not r["converged"]]
    for reason in dict.fromkeys(failed):
        print(f"  not converged ({failed.count(reason)}): {reason}")
    if not ok:
        return
    if all("seconds" in r for r in rows):                 # (not in runs saved before they were)
        seconds = np.array([r["seconds"] for r in rows])
        print(f"forces from the closing LP in {sum(r['closing'] for r in ok)}/{len(ok)} converged trials; "
              f"seconds per trial: median {np.median(seconds):.2f}, largest {seconds.max():.2f}")
    p = np.array([r["p"] for r in ok])
    chi2 = np.array([r["chi2"] for r in ok])
    dof = np.array([r["dof"] for r in ok])
    k = int(np.sum(p < 0.05))
    lo, hi = binomial_interval(k, len(ok))
    uniform = kstest(p, "uniform").pvalue
    print(f"global test: p < 0.05 in {k}/{len(ok)} = {k / len(ok):.3f} (95 % interval {lo:.3f}-{hi:.3f}); "
          f"chi2 - dof mean {np.mean(chi2 - dof):+.1f} (SD {np.std(chi2 - dof, ddof=1):.1f}, nominal "
          f"{np.sqrt(2 * np.median(dof)):.1f}); dof {dof.min()}-{dof.max()}; KS test of p ~ uniform: {uniform:.3f}")
    flagged = np.array([bool(r["suspects"]) for r in ok])
    right = np.array([MISREAD_LANDMARK in r["suspects"] for r in ok])
    k_f, k_r = int(flagged.sum()), int(right.sum())
    print(f"measurement test: trials with a suspect {k_f}/{len(ok)} "
          f"(95 % interval {binomial_interval(k_f, len(ok))[0]:.3f}-{binomial_interval(k_f, len(ok))[1]:.3f}); "
          f"with {MISREAD_LANDMARK} among them {k_r}/{len(ok)}")
    for line in group_lines(rows, args, spread_rows):
        print(line)


def spread_values(rows, spread_rows=None) -> tuple[np.ndarray, list[int]]:
    """The group forces (M, G) the Monte Carlo SD is taken from, and the indices into the converged
    ``rows`` of the trials that are its first rows (the same seed in both runs: resampled together).

    spread_rows : the trials of another run with the same settings and seeds (many more trials,
    without the costly sampled SEs); None: the SD of ``rows`` themselves
    """
    position = {i: k for k, i in enumerate(i for i, r in enumerate(rows) if r["converged"])}
    if spread_rows is None:
        return np.array([rows[i]["groups"] for i in position]), list(position.values())
    used = [r for r in spread_rows if r["converged"]]
    if not used or used[0]["names"] != next(r for r in rows if r["converged"])["names"]:
        raise SystemExit(f"the spread run: expected converged trials with the groups of the reported run, found "
                         f"{used[0]['names'] if used else 'no converged trial'}")
    shared = [i for i in range(min(len(rows), len(spread_rows))) if i in position and spread_rows[i]["converged"]]
    if not np.allclose([rows[i]["groups"] for i in shared], [spread_rows[i]["groups"] for i in shared], atol=1e-6):
        raise SystemExit("the spread run: expected the reported run's first trials (the same seeds), found "
                         "other group forces")
    in_shared = set(shared)
    rest = [i for i, r in enumerate(spread_rows) if r["converged"] and i not in in_shared]
    return np.array([spread_rows[i]["groups"] for i in shared + rest]), [position[i] for i in shared]


def group_lines(rows, args, spread_rows=None) -> list[str]:
    """One line per muscle group: the Monte Carlo mean and SD against the mean SEs of the trials, and
    a verdict line (spread_rows: :func:`spread_values`)."""
    ok = [r for r in rows if r["converged"]]
    truth = truth_groups(args.margin_N, getattr(args, "criterion", "linear"))
    groups, se = np.array([r["groups"] for r in ok]), np.array([r["se"] for r in ok])
    spreads, paired = spread_values(rows, spread_rows)
    sampled = group_column(ok, "se_sampled") if args.se_samples else None
    bias_estimate = group_column(ok, "bias_estimate") if args.se_samples else None
    active = group_column(ok, "active_sampled") if args.se_samples else None
    lines = []
    if sampled is not None:
        used = [r["se_converged"] for r in ok]
        lines.append(f"sampled SEs: {args.se_samples} draws per trial, {min(used)}-{max(used)} converged, draws "
                     f"x{args.se_draw_scale:g} the measurements' SD")
    n = len(spreads)
    if spread_rows is not None:
        lines.append(f"MC SD from the {n} converged trials of {args.spread_from}")
    verdict = {"mean": [], "rms": [], "rare": []}
    for j, name in enumerate(ok[0]["names"]):
        if spreads[:, j].max() <= 1e-6 and truth[name] <= 1e-6:          # a group no trial uses
            continue
        if np.mean(spreads[:, j] > ACTIVE_FORCE_N) < RARE_FRACTION and truth[name] <= ACTIVE_FORCE_N:
            verdict["rare"].append(name)
        spread = spreads[:, j].std(ddof=1) if n > 1 else np.nan
        band = sd_interval(spreads[:, j]) if n > 1 else (np.nan, np.nan)
        mean_se = se[:, j].mean()
        line = (f"  {name:<22} truth {truth[name]:7.1f} N, mean {groups[:, j].mean():7.1f} N "
                f"(bias {groups[:, j].mean() - truth[name]:+6.1f}), MC SD {spread:.3g} N "
                f"(95 % {band[0]:.3g}-{band[1]:.3g}), mean linearised SE {mean_se:.3g} N, "
                f"SE / SD {mean_se / spread if spread > 0 else np.nan:.2f}")
        error = np.abs(groups[:, j] - truth[name])
        line += f", truth within 1.96 SE {np.mean(error <= 1.96 * se[:, j]):.2f}"
        if sampled is not None:
            text, mean_ratio, rms_ratio = sampled_part(groups[:, j], spreads[:, j], sampled[:, j], paired,
                                                       bias_estimate[:, j], active[:, j], truth[name], args)
            line += text
            if name not in verdict["rare"]:                  # (a NaN ratio, no SE or no spread, counts as outside)
                verdict["mean"].append(bool(abs(mean_ratio - 1.0) <= 0.25))
                verdict["rms"].append(bool(abs(rms_ratio - 1.0) <= 0.25))
        lines.append(line)
    if sampled is not None:
        lines.append(f"sampled SE within 25 % of the MC SD: mean SE in {sum(verdict['mean'])}/{len(verdict['mean'])} "
                     f"groups, model SE (RMS: Morris et al. 2019) in {sum(verdict['rms'])}/{len(verdict['rms'])}; "
                     f"not compared (above zero in fewer than {RARE_FRACTION:.0%} of the trials): "
                     f"{', '.join(verdict['rare']) or 'none'}")
    return lines


def sampled_part(forces, spreads, sampled, paired, bias_estimate, active, truth, args) -> tuple[str, float, float]:
    """A group line's sampled-SE part, with its mean-SE and model-SE ratios to the MC SD.

    forces : (T,) the trials' group force, N; spreads : (M,) the forces the SD is taken from
    (:func:`spread_values`, ``paired`` the trials among its first rows); sampled, bias_estimate,
    active : (T,) the trials' sampled SE (N), bias estimate (N) and fraction of active draws; truth : N
    """
    spread = spreads.std(ddof=1) if len(spreads) > 1 else np.nan
    error = np.abs(forces - truth)
    mean_sampled, rms_sampled = np.nanmean(sampled), np.sqrt(np.nanmean(sampled ** 2))
    (lo, hi), (rms_lo, rms_hi) = ratio_interval(spreads, sampled[paired])
    mean_ratio, rms_ratio = (v / spread if spread > 0 else np.nan for v in (mean_sampled, rms_sampled))
    text = (f"; mean sampled SE {mean_sampled:.3g} N, SE / SD {mean_ratio:.2f} "
            f"(trials resampled: 95 % {lo:.2f}-{hi:.2f}; "
            f"model SE (RMS) / SD {rms_ratio:.2f}, 95 % {rms_lo:.2f}-{rms_hi:.2f}), "
            f"truth within 1.96 SE {np.mean(error <= 1.96 * sampled):.2f}; "
            f"mean bias estimate {np.nanmean(bias_estimate):+6.1f} N (estimate minus it: SD "
            f"{np.std(forces - bias_estimate, ddof=1):.2f} N, RMS error "
            f"{np.sqrt(np.mean((forces - bias_estimate - truth) ** 2)):.2f} N against "
            f"{np.sqrt(np.mean((forces - truth) ** 2)):.2f} N)")
    return text + active_line(spreads, active, args.se_draw_scale), mean_ratio, rms_ratio


KEPT_OPTIONS = ("report", "save", "spread_from")       # a report's own, not taken from the saved run
SAME_SETTINGS = ("sigma", "upright", "misread", "margin_N", "criterion")


def spread_trials(path: Path, args) -> list[dict]:
    """The trials of the saved run ``path``, checked to have the reported run's settings."""
    saved = json.loads(path.read_text())
    if not isinstance(saved, dict) or "options" not in saved:
        raise SystemExit(f"{path}: expected a run saved with its options, found an older list of trials")
    for key in SAME_SETTINGS + ("max_iterations",):
        theirs, ours = saved["options"].get(key, "linear" if key == "criterion" else None), getattr(args, key)
        if theirs != ours:
            raise SystemExit(f"{path}: options.{key}: expected {ours!r} (the reported run's), found {theirs!r}")
    return saved["trials"]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--sigma", type=float, default=0.01)
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--misread", type=float, default=0.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--max-iterations", dest="max_iterations", type=int, default=ReconcileOptions().max_iterations)
    parser.add_argument("--margin-N", dest="margin_N", type=float, default=0.0,
                        help="truth inside the feasible postures: balanced by the LP forces + this on every strand")
    parser.add_argument("--save", type=Path, default=None, help="write every trial's numbers to this JSON file")
    parser.add_argument("--se-samples", dest="se_samples", type=int, default=0,
                        help="perturbed-data reconciliations per trial for the sampled SEs (0: linearised only)")
    parser.add_argument("--se-draw-scale", dest="se_draw_scale", type=float, default=ReconcileOptions().se_draw_scale,
                        help="the sampled SEs' draws multiplied by this, their SD divided by it")
    parser.add_argument("--upright", choices=UPRIGHT_MODES, default="exact",
                        help="exact: the truth's upright; noisy: fitted to noisy landmarks, its error in the metric; "
                             "noisy-held: the same, its error left out of the metric; registered: both postures "
                             "through the node sets, the final films moved and registered (registered-per-body: the "
                             "registrations' error counted per body, as before)")
    parser.add_argument("--criterion", choices=("linear", "quadratic"), default="linear",
                        help="the chain's criterion for the reported forces (the closing LP or QP)")
    parser.add_argument("--report", type=Path, default=None,
                        help="report the trials of an earlier --save (its options are saved with them) without running")
    parser.add_argument("--spread-from", dest="spread_from", type=Path, default=None,
                        help="with --report: the Monte Carlo SD from the trials of another --save with the same "
                             "sigma, upright, misread, margin and criterion (e.g. 1000 trials without --se-samples)")
    args = parser.parse_args()
    if args.spread_from and not args.report:
        parser.error("--spread-from: expected with --report (the SEs of a saved run against another's spread)")
    if args.report:
        saved = json.loads(args.report.read_text())
        if isinstance(saved, dict):                        # a list: saved before the options were
            vars(args).update({"se_draw_scale": 1.0}              # (saved before the draws were scaled)
                              | {k: v for k, v in saved["options"].items() if k not in KEPT_OPTIONS})
        spread_rows = spread_trials(args.spread_from, args) if args.spread_from else None
        report(saved["trials"] if isinstance(saved, dict) else saved, args, float("nan"), spread_rows)
        return
    seeds = np.random.SeedSequence(20261215).generate_state(args.trials)
    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        jobs = [(int(s), args.sigma, args.misread, args.max_iterations, args.margin_N, args.se_samples, args.upright,
                 args.criterion, args.se_draw_scale) for s in seeds]
        rows = list(pool.map(trial, jobs))
    report(rows, args, time.perf_counter() - start)
    if args.save:
        options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        args.save.write_text(json.dumps({"options": options, "trials": rows}, indent=1,
                                        default=lambda v: np.asarray(v).tolist()) + "\n")
        print(f"trials -> {args.save}")


if __name__ == "__main__":
    main()

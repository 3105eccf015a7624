"""Plausibility bounds: the largest magnitudes an input may hold (docs/reliability.md).

A value beyond its bound is not a human spine, a film or a stand that exists; it is a typing
error (an exponent too many) that would otherwise run through the chain and come out as forces of
1e297 N or an LP that HiGHS rejects. Each bound is one to three orders of magnitude above the
largest value the thesis or the literature gives, so no real input comes near it.
"""

from __future__ import annotations

import os

from solve.reconcile_sampling import DRAW_SCALE_RANGE

WORLD_MM = 2000.0              # any world co-ordinate: a standing adult is < 2 m tall
BODY_FRAME_MM = 500.0          # a point or centre of mass in a body's own frame (vertebra < 100 mm across)
BODY_HEIGHT_MM = 200.0         # height of a body slice (adult L5 body about 30 mm)
SLICE_WEIGHT_N = 2000.0        # weight of one body slice (adult head and neck about 50 N)
BODY_WEIGHT_N = 5000.0         # a subject's weight (500 kg)
SPINE_LENGTH_MM = 1500.0       # T1 to S1 (adult about 500 mm)
AGE_YEARS = 130.0
SIZE_FACTOR = 10.0
BAR_STIFFNESS_N_PER_MM = 1e5   # thesis App. 4: ligament bars 4.9-49 N/mm
DISC_STIFFNESS_N_PER_MM = 1e5  # K1, K3 (thesis App. 4: 600-2000 N/mm)
DISC_STIFFNESS_NMM_PER_RAD = 1e9   # K2, K5, |K6| (thesis App. 4: about 2e4-2e5 N mm/rad)
DISC_K4_N = 1e8                # K4 = K3 L / 2
PCSA_MM2 = 1e5                 # a strand's cross-section (adult erector spinae about 2000 mm^2)
OBJECTIVE_WEIGHT = 1e6         # a dimensionless objective weight (thesis 1 .. 1000)
FORCE_N = 1e5                  # an external or dead load (thesis dead load 550 N)
FILM_MM = 10000.0              # a film or image co-ordinate (largest film 430 mm; published DLT sets up to 1.3 m)
READING_SIGMA_MM = (1e-6, 100.0)   # SD of one reading: above 1 nm (its square stays normal) and below 100 mm
COVARIANCE_MM2 = 1e6           # a landmark covariance term ((1 m)^2)
BASE_SHIFT_MM = 5000.0         # tube shift b (thesis 60 mm)
FILM_FOCUS_MM = 10000.0        # film-focus distance c (thesis 1000 mm)

MAX_TRIALS = 1_000_000         # trials per sigma in one study
MAX_SIGMAS = 100               # sigmas in one study sweep
MAX_STEPS = 1000               # posture increments (nodes --steps, geometry.steps)
MAX_INCREMENTS = 1000          # structural --increments
MAX_CHUNK = 100_000            # trials per chunk
MAX_ITERATIONS = 100_000       # SQP steps of one reconciliation (a converging one takes a few to tens)
MAX_SE_SAMPLES = 10000          # perturbed-data reconciliations for the group-force SEs (about 0.4-1 s each)
MIN_SE_DRAW_SCALE, MAX_SE_DRAW_SCALE = DRAW_SCALE_RANGE   # their draws' multiple of the measurements' SD
MAX_GROSS_ERROR_SD = 1000.0    # gross-error threshold of a normalised adjustment, SD (default 4)
MAX_BAR_ROUNDS = 1000          # rounds of "bars held, then the tension-only rule" (default 20)
MAX_RECONCILE_TOL = 0.1        # largest missing wrench at the end, of the largest load (default 1e-8)
WORKERS_PER_CORE = 4           # --workers at most this multiple of the machine's cores


def max_workers() -> int:
    """The largest --workers accepted on this machine: WORKERS_PER_CORE x the cores this process may use."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    return WORKERS_PER_CORE * max(cores, 1)
MAX_TRIALS_TOTAL = 1_000_000   # trials x sigmas of one study (about 40 kB of results per trial)


# Range of every numeric command-line option: dest -> (lowest, highest, lowest excluded). The CLI
# checks them before a command runs and appends them to the option's help. --workers is bounded
# by max_workers() (a multiple of this machine's cores), filled in at parse time. Ports are checked by
# spinal.ports.check_port (0, or 1024-65535 and free on 127.0.0.1).
OPTION_RANGES = {
    "base_shift_mm": (0.0, BASE_SHIFT_MM, True), "film_focus_mm": (0.0, FILM_FOCUS_MM, True),
    "degree": (1, 10, False), "fiducial_radius_mm": (0.0, 100.0, True), "bead_radius_mm": (0.0, 100.0, True),
    "blur_mm": (0.0, 100.0, False), "gate_mm": (0.0, FILM_MM, True),
    "phantom_start_mm": (-WORLD_MM, WORLD_MM, False),
    "step": (0, MAX_STEPS, False), "reaction_weight": (0.0, OBJECTIVE_WEIGHT, True),
    "moment_weight": (0.0, OBJECTIVE_WEIGHT, True), "flexion_fraction": (0.0, 1.0, False),
    "slack_weight": (0.0, OBJECTIVE_WEIGHT, True), "dead_load_N": (0.0, FORCE_N, False),
    "max_stress": (0.0, 10.0, True),                    # N/mm^2 (muscle: about 0.3-1)
    "steps": (1, MAX_STEPS, False), "increments": (1, MAX_INCREMENTS, False),
    "sigma_mm": (0.0, READING_SIGMA_MM[1], True), "trials": (1, MAX_TRIALS, False), "seed": (0, 2**63 - 1, False),
    "workers": (1, None, False), "final_step": (1, MAX_STEPS, False), "tolerance": (0.0, 1000.0, True),
    "chunk": (1, MAX_CHUNK, False), "body_weight_N": (0.0, BODY_WEIGHT_N, True),
    "gross_error_sd": (0.0, MAX_GROSS_ERROR_SD, True), "max_iterations": (1, MAX_ITERATIONS, False),
    "se_samples": (0, MAX_SE_SAMPLES, False),
}


def option_range(dest: str) -> tuple[float, float, bool] | None:
    """(lowest, highest, lowest excluded) of a numeric option, or None when it has no range."""
    if dest not in OPTION_RANGES:
        return None
    low, high, open_low = OPTION_RANGES[dest]
    return low, (max_workers() if high is None else high), open_low


def range_text(low, high, open_low: bool) -> str:
    return f"{'>' if open_low else '>='} {low:g} and <= {high:g}"

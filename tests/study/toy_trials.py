"""A toy trial function for the study-execution tests: depends only on its seed and sigma."""

import numpy as np


def toy_chunk(spec, sigma_mm, trials, seeds):
    rows = []
    for trial, seq in zip(trials, seeds):
        rng = np.random.default_rng(seq)
        error = sigma_mm * rng.standard_normal(spec["n"])
        rows.append({"sigma_mm": sigma_mm, "trial": trial, "feasible": bool(np.abs(error).max() < spec["tol"]),
                     "largest_error_mm": float(np.abs(error).max())})
    return rows

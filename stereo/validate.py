"""Phantom validation in the style of RSA guidelines (ISO 16087:2013, Valstar et al. 2005).

Accuracy is the mean error (bias) per axis, precision its standard deviation,
and the 3-D RMS error summarises both. The mean squared Mahalanobis distance
of the errors under the predicted covariances checks the uncertainty model:
it is 3 when the covariances are right, larger when they are too optimistic.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from stereo.reconstruct import mahalanobis_squared

AXES = ("X", "Y", "Z")


def validation_report(estimated: np.ndarray, truth: np.ndarray, covariance: np.ndarray | None = None) -> dict:
    """Accuracy and precision of reconstructed points against known positions.

    Parameters
    ----------
    estimated, truth : (N, 3) ndarray, mm, same frame and order
    covariance : (N, 3, 3) ndarray, mm^2, predicted covariance of each estimate, or None

    Returns
    -------
    dict with n_points, bias_{X,Y,Z}_mm, sd_{X,Y,Z}_mm, rms_3d_mm, max_3d_mm and,
    with covariances, mean_mahalanobis_sq (expected 3).
    """
    estimated, truth = np.asarray(estimated, float), np.asarray(truth, float)
    if estimated.shape != truth.shape or estimated.ndim != 2 or estimated.shape[1] != 3:
        raise ValueError(f"expected two (N, 3) arrays of equal shape, found {estimated.shape} and {truth.shape}")
    errors = estimated - truth
    lengths = np.linalg.norm(errors, axis=1)
    report = {"n_points": int(len(errors))}
    for i, axis in enumerate(AXES):
        report[f"bias_{axis}_mm"] = float(errors[:, i].mean())
        report[f"sd_{axis}_mm"] = float(errors[:, i].std(ddof=1)) if len(errors) > 1 else float("nan")
    report["rms_3d_mm"] = float(np.sqrt(np.mean(lengths**2)))
    report["max_3d_mm"] = float(lengths.max())
    if covariance is not None:
        report["mean_mahalanobis_sq"] = float(mahalanobis_squared(errors, covariance).mean())
    return report


def format_report(report: dict, title: str) -> str:
    """A few printable lines of a :func:`validation_report`."""
    lines = [f"{title} ({report['n_points']} points)",
             "  axis   accuracy (mean error) mm   precision (SD) mm"]
    for axis in AXES:
        lines.append(f"  {axis}      {report[f'bias_{axis}_mm']:+10.4f}               {report[f'sd_{axis}_mm']:9.4f}")
    lines.append(f"  3-D RMS error {report['rms_3d_mm']:.4f} mm, max {report['max_3d_mm']:.4f} mm")
    if "mean_mahalanobis_sq" in report:
        lines.append(f"  mean squared Mahalanobis distance {report['mean_mahalanobis_sq']:.3f} (expected 3)")
    return "\n".join(lines)


def report_frame(report: dict) -> pd.DataFrame:
    """The report as a one-row DataFrame."""
    return pd.DataFrame([report])

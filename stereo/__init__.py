"""Stereo stage: film readings -> 3-D landmark co-ordinates with covariance (thesis ch. 5.5, eq. 5-4..5-6).

Modules
-------
reconstruct   eq. 5-4..5-6, exact inverse (projection), Jacobian covariance, Monte Carlo check
setup         StereoSetup: b, c, K1, K2, view, sigma, fiducials, distortion; commented TOML in/out
registration  film registration from index marks (RANSAC similarity/affine)
distortion    Brown-Conrady (OpenCV) and grid-fitted polynomial distortion models
calibrate     least-squares calibration of b, c, K1, K2 from a 3-D phantom, with standard errors
dlt           general projective mode: DLT per film and linear triangulation
checks        the y-parallax check
validate      phantom accuracy / precision / RMS / Mahalanobis report
frames        stereo frame <-> anatomical frame per view
pipeline      distortion -> registration -> reconstruction for one stereo pair
"""

from stereo.reconstruct import IdealGeometry, project, reconstruct
from stereo.setup import StereoSetup

__all__ = ["IdealGeometry", "StereoSetup", "project", "reconstruct"]

"""Stereo stage: film readings -> 3-D landmark co-ordinates with covariance (thesis ch. 5.5, eq. 5-4..5-6)."""

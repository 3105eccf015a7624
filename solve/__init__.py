"""Solve stage: equilibrium LP (MJJ2/MJJ4), structural analysis (MJJ1) and the reversal iteration (ch. 8)."""

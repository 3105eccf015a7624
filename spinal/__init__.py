"""spinal: orchestration of the stereo -> geometry -> solve chain (config, readers, run, record, study, CLI)."""

import os

# One BLAS thread per process, set before numpy loads (a caller's own setting wins).  The chain's
# matrices are small (at most a few hundred rows); OpenBLAS's threads gain little on them and, when
# study workers or other processes share the cores, spin against each other: one reconciliation of
# the small flexion took 30 s with the default threads beside one busy process and 1.9 s with one.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

__version__ = "0.1.0"

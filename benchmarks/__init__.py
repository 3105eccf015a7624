"""Timing scripts that print ratios against a baseline (``make bench``; one: ``python -m benchmarks.bench_lp``).

Importing :mod:`spinal` first gives every benchmark the BLAS threading of the ``spinal`` command (one
thread per process, see spinal/__init__.py), so that the figures are those a user gets.
"""

import spinal  # noqa: F401  (sets the BLAS threads before numpy loads)

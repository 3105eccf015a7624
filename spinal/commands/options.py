"""Options every command shares: ``-o/--out`` for its output, and the checks of paths given to it."""

from __future__ import annotations

import argparse
from pathlib import Path

from spinal.errors import InputError


def add_out(parser, metavar: str, help: str, *, type=str, dest: str = "out", aliases=("--output",)) -> None:
    """The required ``-o/--out`` option; older spellings (``aliases``) are accepted but not listed in the help."""
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("-o", "--out", dest=dest, type=type, metavar=metavar, help=help)
    for alias in aliases:
        group.add_argument(alias, dest=dest, type=type, metavar=metavar, help=argparse.SUPPRESS)


def output_file(path: str | Path, expected: str, option: str = "-o/--out") -> Path:
    """The path of an output file; a folder there, or a missing parent folder, is one-line InputError."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, f"is a folder; expected {expected} for {option}")
    if not path.parent.is_dir():
        raise InputError(path, "output folder does not exist", key=option)
    return path


def check_se_samples(value: int | None) -> None:
    """``--se-samples``: one draw has no spread (the range 0..max is the parser's, spinal.bounds)."""
    if value == 1:
        raise InputError(None, "one draw has no spread", key="--se-samples", expected="0 or a count >= 2", found=value)


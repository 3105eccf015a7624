"""Atomic outputs: a failed run leaves no partial files and never overwrites an earlier good result.

A run writes into a hidden staging folder beside the target and swaps it into
place only when everything succeeded; a single file is written to a temporary
name in the same folder and renamed over the old one (``os.replace``).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from spinal.errors import InputError


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old file or the new one, never half of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_replaceable(target: Path, marker: str | None) -> None:
    """Refuse to replace anything but an earlier output folder (one holding ``marker``) or nothing."""
    if not target.exists():
        return
    if not target.is_dir():
        raise InputError(target, "output folder is a file", expected="a folder for the outputs (or a new name)")
    if marker is not None and any(target.iterdir()) and not (target / marker).is_file():
        raise InputError(target, "output folder holds other files", expected=f"an empty folder or an earlier "
                         f"output (with {marker}); choose another --out")


def _shareable(path: Path) -> None:
    """mkdtemp/mkstemp create 0700/0600; give outputs the usual permissions (umask applied)."""
    umask = os.umask(0)
    os.umask(umask)
    for root, dirs, files in os.walk(path):
        os.chmod(root, 0o777 & ~umask)
        for name in files:
            os.chmod(os.path.join(root, name), 0o666 & ~umask)


@contextmanager
def staged_folder(target: str | Path, marker: str | None = None) -> Iterator[Path]:
    """Yield an empty staging folder; on success it replaces ``target``, on error it is removed.

    The previous ``target`` (if any) is kept until the new folder is in place, so an interruption at
    any point leaves the old or the new result (restored if the swap itself fails). With ``marker``,
    an existing non-empty ``target`` must hold that file (an earlier output of the same kind):
    a mistyped ``--out`` naming a data folder is refused instead of replaced.
    """
    target = Path(target).resolve()
    check_replaceable(target, marker)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    try:
        yield staging
        _shareable(staging)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    old = None
    if target.exists():
        old = target.parent / f".{target.name}.old-{os.getpid()}"
        os.replace(target, old)
    try:
        os.replace(staging, target)
    except BaseException:
        if old is not None:
            os.replace(old, target)
        shutil.rmtree(staging, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)

"""Outputs that never lose data: marked output folders, atomic replacement, files overwritten only when ours.

A command that writes a folder writes a marker file (:data:`MARKER`: kind of output, version, the
command line, and the files it wrote) into it, and replaces an existing folder only when it holds
the marker of the same kind and no file the marker does not list (or is empty); anything else, a
user's notes or an input kept in an earlier output, is refused with one line. A run writes into a hidden staging
folder beside the target and swaps it into place only when everything succeeded; a single file is
written to a temporary name in the same folder and renamed over the old one (``os.replace``). A
file a command writes is remembered (by content hash, in :data:`WRITTEN` of its folder); an existing
file that was not written by spinal, or was changed since, is overwritten only with ``--force``.
Temporaries carry the writing process's id, so the next command finds those of killed ones.
This module is the one home of atomic writing (:func:`write_atomic`); the stage packages write
plain files (a set-up's TOML text, an MPS file) and their callers here make them atomic.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from spinal import __version__
from spinal.errors import InputError

MARKER = ".spinal-output.json"       # in every output folder: {"kind", "version", "command", "files"}
WRITTEN = ".spinal-written.json"     # in a folder holding single output files: {file name: sha256}
_COMMAND: list[str] = []             # the command line being run (set by spinal.cli.main)


def set_command(argv: list[str]) -> None:
    """Remember the command line, for the markers of the folders it writes."""
    _COMMAND[:] = ["spinal", *map(str, argv)]


def command_line(kind: str) -> str:
    return " ".join(_COMMAND) if _COMMAND else f"spinal {kind}"


def _normal_mode(path: Path, is_dir: bool) -> None:
    """mkdtemp/mkstemp create 0700/0600; give an output the usual permissions (umask applied)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, (0o777 if is_dir else 0o666) & ~umask)


def process_alive(pid: int) -> bool:
    """Whether a process of this id exists (a temporary of a dead one is stale)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def temporary_pid(name: str, tag: str) -> int | None:
    """The process id in a temporary's name ``.<target>.<tag>-<pid>-<random>``, or None."""
    rest = name.rpartition(f".{tag}-")[2]
    pid = rest.split("-", 1)[0]
    return int(pid) if pid.isdigit() else None


def remove_stale(folder: Path, pattern: str, tag: str, legacy: str | None = None) -> list[Path]:
    """Remove the temporaries matching ``pattern`` in ``folder`` whose process is gone; returns them.

    Only names carrying a process id are ours to remove, plus folders whose name starts with
    ``legacy`` (the staging folders of versions that named them without the id).
    """
    removed = []
    for path in folder.glob(pattern) if folder.is_dir() else ():
        pid = temporary_pid(path.name, tag)
        ours_legacy = legacy is not None and path.name.startswith(legacy) and path.is_dir()
        if (pid is None and not ours_legacy) or (pid is not None and process_alive(pid)):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Write ``path`` through ``write(temporary)``: readers see the old file or the new one, never half.

    The one atomic writer of the project (:func:`write_all_atomic` for one file). The temporary
    file is in the same folder (so the rename is atomic), carries this process's id (so a later
    command removes those of killed ones), keeps the final suffix (``.mps``: HiGHS, matplotlib and
    rerun choose the format by it), gets the usual permissions, and is removed if ``write`` fails.

    Parameters
    ----------
    path : the final file; its folder is created
    write : called with the temporary path; writes the complete file there

    Returns
    -------
    Path of the written file
    """
    return write_all_atomic({Path(path): write})[0]


def write_all_atomic(writers: dict[Path, Callable[[Path], object]]) -> list[Path]:
    """Write several files: each ``write(temporary)`` first, then all renamed into place, so a
    failure in any of them leaves every earlier file untouched and no temporary behind."""
    staged: dict[Path, Path] = {}
    try:
        for path, write in writers.items():
            staged[path] = _temporary_beside(path)
            write(staged[path])
            _normal_mode(staged[path], is_dir=False)
        for path, tmp in staged.items():
            os.replace(tmp, path)
    except BaseException as exc:
        for tmp in staged.values():
            tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):                  # the user's file named, not the temporary
            failed = next((p for p, t in staged.items() if str(t) == exc.filename), path)
            raise InputError(failed, f"cannot write the file ({exc.strerror or exc})") from None
        raise
    return list(writers)


def _temporary_beside(path: Path) -> Path:
    """An empty temporary file in ``path``'s folder (created), named for this process (stale ones removed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path.parent, f".{path.name}.tmp-*", "tmp")
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.tmp-{os.getpid()}-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    return Path(name)


def _write_text(path: Path, text: str) -> None:
    with open(path, "w", encoding="utf-8", newline="") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` with :func:`write_atomic`."""
    return write_atomic(path, lambda tmp: _write_text(tmp, text))


def write_texts_atomic(folder: str | Path, texts: dict[str, str]) -> list[Path]:
    """Write the files ``name -> text`` into ``folder`` together (:func:`write_all_atomic`)."""
    folder = Path(folder)
    return write_all_atomic({folder / name: (lambda tmp, text=text: _write_text(tmp, text))
                             for name, text in texts.items()})


# --------------------------------------------------------------------------- names from user input
def plain_name(name: str) -> bool:
    """A name usable as one folder or file name inside an output folder (no separator, '..', NUL or lead dot)."""
    return (isinstance(name, str) and 0 < len(name) <= 200 and name not in (".", "..")
            and not name.startswith(".") and not any(c in name for c in "/\\\0:"))


def inside(folder: Path, name: str, source: str | Path | None, key: str) -> Path:
    """``folder / name`` for a name taken from user input, refused when it would not stay inside ``folder``."""
    target = Path(folder) / str(name)
    if not plain_name(name) or not target.resolve().is_relative_to(Path(folder).resolve()):
        raise InputError(source, "name would leave the output folder", key=key,
                         expected="a plain name (letters, digits, '.', '-', '_'; no path separators)", found=name)
    return target


# --------------------------------------------------------------------------- output folders
def read_marker(folder: Path) -> dict:
    """A folder's marker ({} without one, or not one of ours)."""
    try:
        marker = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return marker if isinstance(marker, dict) else {}


def folder_kind(folder: Path) -> str | None:
    """The kind of output a folder's marker names, or None (no marker, or not one of ours)."""
    kind = read_marker(folder).get("kind")
    return kind if isinstance(kind, str) else None


def write_marker(folder: Path, kind: str, files: list[str] | None = None) -> None:
    """The marker of an output folder: what wrote it (kind, spinal version, command line) and, for a
    folder written whole (:func:`staged_folder`), the files it holds (relative POSIX paths)."""
    marker = {"kind": kind, "version": __version__, "command": command_line(kind)}
    if files is not None:
        marker["files"] = files
    (folder / MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")


LITTER = (".DS_Store", "Thumbs.db", "desktop.ini")    # what file browsers leave in any folder (and "._*")


def folder_files(folder: Path) -> list[str]:
    """Every file (and symlink) below ``folder`` but the marker, the written-files table and file
    browsers' litter: sorted relative POSIX paths."""
    found = []
    for root, dirs, files in os.walk(folder):
        names = files + [d for d in dirs if (Path(root) / d).is_symlink()]
        found += [(Path(root) / name).relative_to(folder).as_posix() for name in names
                  if name not in (MARKER, WRITTEN) + LITTER and not name.startswith("._")]
    return sorted(found)


def foreign_files(folder: Path) -> list[str]:
    """The files of an earlier output folder that spinal did not write: neither listed by its marker
    nor a single output file written into it since, unchanged (``--record`` inside ``--out``: the
    :data:`WRITTEN` table beside it). None for a marker without a list (an output written before the
    list, or a study written in place)."""
    listed = read_marker(folder).get("files")
    if not isinstance(listed, list):
        return []
    unlisted = sorted(set(folder_files(folder)) - set(listed))
    return [name for name in unlisted if not _written_unchanged(folder / name)]


def _written_unchanged(path: Path) -> bool:
    """Whether spinal wrote this single output file (its folder's WRITTEN table) and it is unchanged."""
    return path.is_file() and not path.is_symlink() and _written(path.parent).get(path.name) == _digest(path)


def check_replaceable(target: Path, kind: str, option: str = "--out") -> None:
    """Refuse to replace anything but nothing, an empty folder or an earlier output of the same ``kind``
    that holds only the files it wrote (:func:`foreign_files`)."""
    if not target.exists() and not target.is_symlink():
        return
    if not target.is_dir():
        raise InputError(target, "output folder is a file", key=option,
                         expected="a folder for the outputs (or a new name)")
    if not any(target.iterdir()):
        return
    found = folder_kind(target)
    if found == kind:
        foreign = foreign_files(target)
        if foreign:
            more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
            raise InputError(target, f"output folder holds files spinal {kind} did not write", key=option,
                             expected="only an earlier output (move those files, or give a new name); "
                                      "nothing was written", found=", ".join(foreign[:3]) + more)
        return
    what = f"the output of spinal {found}" if found else f"other files (no {MARKER} of spinal {kind})"
    raise InputError(target, f"output folder holds {what}", key=option,
                     expected=f"an empty folder, a new name or an earlier output of spinal {kind}; nothing was written")


def check_output_folder(target: str | Path, kind: str, option: str = "--out") -> Path:
    """At a command's start: remove the temporaries killed commands left beside ``target``, then check it."""
    target = Path(target).resolve()
    for tag in ("partial", "old"):
        remove_stale(target.parent, f".*.{tag}-*", tag, legacy=f".{target.name}.{tag}-")
    check_replaceable(target, kind, option)
    return target


def check_not_inside(target: str | Path, inputs: dict) -> None:
    """Refuse an output folder that is one of the inputs (option -> path), lies inside an input folder
    or holds an input (replacing it would delete that input)."""
    target = Path(os.path.realpath(target))         # realpath: a symlink loop is the reader's to report
    for option, source in inputs.items():
        source = Path(os.path.realpath(source))
        if target == source or target.is_relative_to(source):
            raise InputError(target, "output folder inside an input", key="--out",
                             expected=f"a folder outside {source} ({option}); nothing was written")
    check_inputs_outside(target, inputs)


def check_inputs_outside(out, inputs: dict) -> None:
    """Refuse an output folder that is or holds one of the inputs given (option -> path or None):
    replacing the folder would delete it. An output folder inside an input folder (``-o out/eq``
    with ``--subject .``) is not refused: replacing it deletes nothing of the input."""
    target = Path(os.path.realpath(out))          # realpath: a symlink loop is the reader's to report
    for option, source in inputs.items():
        if source is None:
            continue
        source = Path(os.path.realpath(source))
        if source == target or source.is_relative_to(target):
            raise InputError(target, "output folder holds an input, which replacing it would delete", key="--out",
                             expected=f"a folder that does not hold the {option} input; nothing was written",
                             found=str(source))


def claim_folder(target: str | Path, kind: str) -> Path:
    """An output folder written in place (a resumable study): checked, created and marked; returns it."""
    target = check_output_folder(target, kind)
    target.mkdir(parents=True, exist_ok=True)
    if folder_kind(target) != kind:
        write_marker(target, kind)
    return target


def _missing_parents(target: Path) -> list[Path]:
    """The ancestors of ``target`` that do not exist yet, deepest first (removed again on failure)."""
    missing = []
    for parent in target.parents:
        if parent.exists():
            break
        missing.append(parent)
    return missing


def _remove_empty(folders: list[Path]) -> None:
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return


@contextmanager
def staged_folder(target: str | Path, kind: str) -> Iterator[Path]:
    """Yield an empty staging folder; on success it replaces ``target``, on error it is removed.

    The previous ``target`` (if any) is kept until the new folder is in place, so an interruption at
    any point leaves the old or the new result (restored if the swap itself fails). An existing
    non-empty ``target`` must be an earlier output of the same ``kind`` (:func:`check_replaceable`):
    a mistyped ``--out`` naming a data folder is refused instead of replaced. Staging folders of
    killed commands beside the target are removed first; parent folders created for the target are
    removed again when the command fails.
    """
    target = check_output_folder(target, kind)
    created = _missing_parents(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-{os.getpid()}-", dir=target.parent))
    except OSError as exc:           # the user's folder named, not the staging folder
        _remove_empty(created)
        raise InputError(target, f"cannot create the output folder ({exc.strerror or exc})", key="--out") from None
    try:
        write_marker(staging, kind)
        yield staging
        write_marker(staging, kind, folder_files(staging))
        for root, _, files in os.walk(staging):
            _normal_mode(Path(root), is_dir=True)
            for name in files:
                _normal_mode(Path(root) / name, is_dir=False)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_empty(created)
        raise
    old = None
    if target.exists():
        old = target.parent / f".{target.name}.old-{os.getpid()}-swap"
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


# --------------------------------------------------------------------------- single output files
def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _written(folder: Path) -> dict:
    try:
        table = json.loads((folder / WRITTEN).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return table if isinstance(table, dict) else {}


def check_overwrite(path: str | Path, option: str, force: bool = False) -> None:
    """Refuse to overwrite an existing file that spinal did not write (or that was changed since), unless forced."""
    path = Path(path)
    if force or not path.is_file():
        return
    if _written(path.parent).get(path.name) == _digest(path):
        return
    raise InputError(path, "file exists and was not written by spinal (or was changed since)", key=option,
                     expected="a new file name, or --force to replace it; nothing was written")


def remember_written(paths) -> None:
    """Record the content hashes of output files this command wrote, so the next run may replace them."""
    by_folder: dict[Path, list[Path]] = {}
    for path in map(Path, paths):
        if path.is_file():
            by_folder.setdefault(path.parent, []).append(path)
    for folder, files in by_folder.items():
        table = _written(folder) | {p.name: _digest(p) for p in files}
        write_text_atomic(folder / WRITTEN, json.dumps(table, indent=2, sort_keys=True) + "\n")


def json_ready(value):
    """JSON-ready copy: numpy numbers to Python, NaN and infinities to None (strict JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value

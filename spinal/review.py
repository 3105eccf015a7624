"""Read a spinal recording back: what is in it, and its key numbers (``spinal review``)."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

from spinal.errors import InputError
from spinal.record import TIMELINE
from spinal.tables import existing_file


@dataclass(frozen=True)
class RecordingContents:
    """Entities with the steps they were logged at, and the key numbers of ``/summary/numbers``."""

    path: Path
    steps: dict[str, list[int]]      # entity path -> sorted steps ([] for static entities)
    numbers: dict


def _column(batch, name):
    return batch.column(batch.schema.names.index(name)).to_pylist()


def read_recording(path: str | Path) -> RecordingContents:
    """Read a closed .rrd file with ``rerun.chunk.RrdReader``."""
    from rerun.chunk import RrdReader

    path = existing_file(path, "a recording (.rrd file)")
    try:
        with warnings.catch_warnings():          # a truncated file: the error below says it, in one line
            warnings.simplefilter("ignore")
            chunks = RrdReader(str(path)).store().stream().to_chunks()
    except Exception as exc:  # the reader raises its own types for a file that is not a recording
        raise InputError(path, f"not a rerun recording ({type(exc).__name__}: {exc})") from None
    steps: dict[str, set[int]] = {}
    numbers: dict = {}
    for chunk in chunks:
        entity = chunk.entity_path
        if entity.startswith("/__"):
            continue
        batch = chunk.to_record_batch()
        found = steps.setdefault(entity, set())
        if TIMELINE in batch.schema.names:
            found.update(int(s) for s in _column(batch, TIMELINE) if s is not None)
        if entity == "/summary/numbers":
            text = _column(batch, "TextDocument:text")[-1]
            numbers = json.loads(text[0] if isinstance(text, list) else text)
    return RecordingContents(path=path, steps={e: sorted(s) for e, s in sorted(steps.items())}, numbers=numbers)


def flatten(numbers: dict, prefix: str = "") -> dict[str, object]:
    """{'lp': {'objective': 1}} -> {'lp.objective': 1}."""
    out = {}
    for key, value in numbers.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


UNIT_SUFFIXES = (("_Nmm", "N mm"), ("_mm2", "mm^2"), ("_mm", "mm"), ("_N", "N"), ("_deg", "deg"), ("_rad", "rad"),
                 ("_pct", "%"), ("_s", "s"))


def unit_of(key: str, numbers: dict) -> str:
    """The unit of a flattened key: from the suffix of its last, else of an enclosing, name (``force_N``,
    ``deformed_top_strands_N.x``), else from a ``unit`` entry beside it; '' when none is known."""
    parts = key.split(".")
    if parts[-1].startswith("percent"):
        return "%"
    for part in reversed(parts):
        for suffix, unit in UNIT_SUFFIXES:
            if part.endswith(suffix):
                return unit
    sibling = numbers
    for part in parts[:-1]:
        sibling = sibling.get(part, {}) if isinstance(sibling, dict) else {}
    return str(sibling.get("unit", "")) if isinstance(sibling, dict) and len(parts) > 1 else ""


def format_number(value, unit: str = "") -> str:
    """A key number as printed: floats to 4 significant digits, with the unit."""
    if isinstance(value, float):
        text = f"{value:.4g}"
    elif isinstance(value, (list, tuple)):
        return "; ".join(format_number(v) for v in value) if value else "-"
    elif value is None:
        return "-"
    else:
        text = str(value)
    return f"{text} {unit}".rstrip() if unit and not isinstance(value, (bool, str)) else text


def describe(contents: RecordingContents) -> list[str]:
    """Printable lines: entities with their steps, then the key numbers (4 significant digits, units)."""
    lines = [f"recording {contents.path}: {len(contents.steps)} entities"]
    for entity, steps in contents.steps.items():
        when = "static" if not steps else f"steps {steps[0]}..{steps[-1]} ({len(steps)})"
        lines.append(f"  {entity:45s} {when}")
    lines.append("key numbers (4 significant digits; spinal review --json for the exact values):")
    for key, value in flatten(contents.numbers).items():
        lines.append(f"  {key:45s} {format_number(value, unit_of(key, contents.numbers))}")
    return lines


def compare(a: RecordingContents, b: RecordingContents) -> list[str]:
    """Printable differences of the key numbers of two recordings (B - A for numbers)."""
    for side in (a, b):
        if not side.numbers:
            raise InputError(side.path, "no key numbers to compare (/summary/numbers is missing: a stage "
                             "recording?)", expected="recordings written by spinal run")
    fa, fb = flatten(a.numbers), flatten(b.numbers)
    lines = [f"A = {a.path}", f"B = {b.path}", f"  {'key':45s} {'A':>16s} {'B':>16s} {'B - A':>14s} unit"]
    for key in sorted(set(fa) | set(fb)):
        va, vb = fa.get(key), fb.get(key)
        if va == vb:
            continue
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool):
            lines.append(f"  {key:45s} {va:16.4g} {vb:16.4g} {vb - va:+14.4g} {unit_of(key, a.numbers)}".rstrip())
        else:
            lines.append(f"  {key:45s} {str(va):>16s} {str(vb):>16s}")
    if len(lines) == 3:
        lines.append("  no differences in the key numbers")
    return lines

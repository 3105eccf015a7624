"""``spinal subject PATH``: validate a subject folder and print its summary."""

from __future__ import annotations

from spinal.subject import Subject, load_subject, weight_above


def register(subparsers) -> None:
    parser = subparsers.add_parser("subject", help="validate a subject folder and print a summary",
                                   description="Validate a subject model folder (docs/subject_schema.md) and "
                                               "print bodies, landmarks, strands per group and side, elements per "
                                               "level and the weights (N). Exit 0 if valid, 2 if not.")
    parser.add_argument("path", metavar="PATH", help="subject folder holding subject.toml (e.g. sample_data/boy11)")
    parser.set_defaults(func=run)


def summary_lines(subject: Subject) -> list[str]:
    """The printed summary, one string per line."""
    bodies, muscles = subject.bodies, subject.muscles
    movable = bodies[~bodies["kind"].isin(["sacrum", "pelvis"])]
    total = float(bodies["weight_N"].sum())
    above = weight_above(subject)
    lines = [f"subject {subject.name}: body weight {subject.body_weight_N:g} N, "
             f"T1-S1 length {subject.spine_length_mm:g} mm ({subject.path})",
             f"bodies: {len(bodies)} ({len(movable)} movable: {', '.join(movable['body'])}; fixed: sacrum, pelvis)",
             f"landmarks: {len(subject.landmarks)}",
             f"strands: {len(muscles)} (L {int((muscles['side'] == 'L').sum())}, "
             f"R {int((muscles['side'] == 'R').sum())}); couplings: {len(subject.couplings)}"]
    counts = muscles.groupby(["group", "side"], sort=False).size().unstack(fill_value=0)
    lines.append(f"  {'group':24s} {'L':>3s} {'R':>3s}")
    lines += [f"  {group:24s} {row.get('L', 0):3d} {row.get('R', 0):3d}" for group, row in counts.iterrows()]
    per_level = subject.elements.groupby("level", sort=False).size()
    uniform = per_level.nunique() == 1
    lines.append(f"levels: {len(subject.discs)} ({subject.levels[0]} .. {subject.levels[-1]}), "
                 + (f"{per_level.iloc[0]} bars + 1 disc beam each" if uniform else
                    "bars per level: " + ", ".join(f"{k} {v}" for k, v in per_level.items())))
    lines.append(f"weight of the body slices: {total:.1f} N ({100 * total / subject.body_weight_N:.1f} % of body "
                 f"weight); above L5/S1: {above:.1f} N ({100 * above / subject.body_weight_N:.1f} %)")
    return lines


def run(args) -> int:
    subject = load_subject(args.path)
    print("\n".join(summary_lines(subject)))
    return 0

"""``spinal structural``: forces that hold a measured deformed spine (thesis ch. 9, program MJJ1).

NODES_DIR holds primary.csv (``step, body, X_mm .. qz``, step 0 = upright) and
optionally secondary.csv (``step, landmark, body, X_mm, Y_mm, Z_mm``) from the
geometry stage. Each step after 0 is one increment (``--increments`` splits
each into more). Bar and disc ends are fixed in their bodies at the
body-frame points of landmarks.csv (the model the poses were fitted with);
``--arms secondary`` takes them from the step-0 secondary nodes instead, as
the thesis did with its initial secondary nodes (measured points: their noise
then enters the element geometry). Disc constants are re-derived at the
actual endplate distance of each increment; summary.json reports how far the
step-0 distances are from L = 2 K4/K3 of discs.csv.

Writes to OUT_DIR (atomically; nothing on error): applied_forces.csv,
applied_forces_total.csv, element_forces.csv, joint_reactions.csv,
joint_reactions_total.csv (reactions.csv format, for ``spinal equilibrium
--reaction-change``) and summary.json. World axes, N, N mm. Applied moments are
about each body's primary node; joint reactions are the change of the force
and moment on the superior body, about the joint point = the inferior
endplate centre of the superior body (columns X_mm, Y_mm, Z_mm).
"""

from __future__ import annotations

from spinal.commands.options import add_out
from spinal.lp_io import read_node_source
from spinal.output import check_inputs_outside, check_output_folder
from spinal.structural_analysis import analyse_node_set, write_outputs
from spinal.subject import load_subject


def register(subparsers) -> None:
    """Add the ``structural`` subcommand."""
    p = subparsers.add_parser("structural", help="structural analysis: forces holding a deformed spine (thesis ch. 9)",
                              description=__doc__)
    p.add_argument("nodes", metavar="NODES_DIR",
                   help="node set folder with primary.csv (+ secondary.csv); positions mm, quaternions")
    p.add_argument("--subject", required=True, metavar="SUBJECT_DIR",
                   help="subject folder (elements.csv N/mm, discs.csv K1..K6, landmarks.csv mm); required")
    add_out(p, "OUT_DIR", "output folder, replaced atomically (forces N, moments N mm); required")
    p.add_argument("--arms", choices=("subject", "secondary"), default="subject",
                   help="body-frame element ends from landmarks.csv or from the step-0 secondary nodes "
                        "(mm); default subject")
    p.add_argument("--increments", type=int, default=1,
                   help="increments per step, motion split along each level's screw (count); default 1")
    p.add_argument("--record", metavar="FILE.rrd", default=None,
                   help="also write a rerun recording of this stage (entity tree of spinal.record; "
                        "default: none)")
    p.set_defaults(func=run)


def print_summary(info: dict, out) -> None:
    """The printed summary of one analysis."""
    l5 = info["lowest_joint_reaction_total"]
    print(f"structural: {info['levels']} levels, {info['increments']} increments -> {out}")
    print(f"  bar force: max {info['max_bar_force_total_N']:.1f} N summed over increments "
          f"({info['max_bar_force_increment_N']:.1f} N in one increment); min AF force {info['min_af_force_N']:.1f} N, "
          f"{info['slack_bars_last_increment']} slack bars in the last increment")
    print(f"  max applied force {info['max_applied_force_N']:.1f} N, moment {info['max_applied_moment_Nmm']:.0f} N mm")
    print(f"  {info['lowest_joint']} reaction change: F = ({l5['Fx_N']:.1f}, {l5['Fy_N']:.1f}, {l5['Fz_N']:.1f}) N, "
          f"M = ({l5['Mx_Nmm']:.0f}, {l5['My_Nmm']:.0f}, {l5['Mz_Nmm']:.0f}) N mm")
    print(f"  global equilibrium residual {info['equilibrium_residual_relative']:.1e} (relative); step-0 disc "
          f"lengths within {100 * info['disc_length_vs_table_max_relative']:.1f} % of discs.csv")


def run(args) -> int:
    """Run the analysis and write the outputs; returns the exit status."""
    check_output_folder(args.out, "structural")       # before the work, not only before the writing
    check_inputs_outside(args.out, {"NODES": args.nodes, "--subject": args.subject})
    subject = load_subject(args.subject)
    poses, secondary = read_node_source(args.nodes)
    tables, info, result, model, positions, rotations = analyse_node_set(subject, poses, secondary,
                                                                          args.increments, args.arms)
    write_outputs(args.out, tables, info)
    if args.record:
        from spinal.run_record import log_structure, record_stage
        record_stage(args.record, "structural", lambda rec: (
            log_structure(rec, model, positions, rotations, result),
            rec.summary("# spinal structural", info)))
    print_summary(info, args.out)
    return 0

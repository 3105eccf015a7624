"""One subject's equilibrium model: assemble and solve postures with a warm basis (MJJ2 + APEX).

>>> model = EquilibriumModel(bodies, landmarks, muscles, couplings)
>>> result = model.solve(geometry, Options(reaction_weight=2.5), dead_load_N=550)

The layout (names, sparsity) is fixed once per subject; each posture only recomputes values and
reuses the HiGHS object and the last optimal basis (:class:`solve.lp.highs.HighsSolver`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from solve.lp.assemble import Geometry, Layout, assemble_matrix, build_layout, load_rhs, strand_geometry
from solve.lp.criteria import Options, build_program
from solve.lp.criterion_qp import solve_criterion_qp
from solve.lp.highs import HighsSolver, LinearProgram, Solution
from solve.lp.loads import DEAD_LOAD_BODIES, Loads, appliance_loads, body_mass_arrays, dead_load_loads, weight_loads
from solve.lp.result import (
    EquilibriumResult,
    load_table,
    muscle_table,
    path_table,
    reaction_table,
    residual_table,
    unpack_reactions,
    world_to_local,
)


class EquilibriumModel:
    """Equilibrium LP of one subject (thesis ch. 6-7; MJJ4 and 10.5 modes).

    Parameters
    ----------
    bodies, landmarks, muscles, couplings : subject tables (docs/subject_schema.md)
    warm_start : reuse the previous optimal basis between solves
    """

    def __init__(self, bodies: pd.DataFrame, landmarks: pd.DataFrame, muscles: pd.DataFrame,
                 couplings: pd.DataFrame | None = None, warm_start: bool = True):
        self.bodies = bodies
        self.landmarks = landmarks
        self.layout: Layout = build_layout(bodies, landmarks, muscles, couplings)
        self.weight_N, self.com_mm = body_mass_arrays(bodies)
        self.solver = HighsSolver(warm_start=warm_start)

    @classmethod
    def from_subject(cls, subject, warm_start: bool = True) -> EquilibriumModel:
        """From any object with ``bodies, landmarks, muscles, couplings`` DataFrames (spinal's Subject)."""
        return cls(subject.bodies, subject.landmarks, subject.muscles, subject.couplings, warm_start)

    def loads(self, geometry: Geometry, dead_load_N: float = 0.0, appliances: pd.DataFrame | None = None,
              dead_load_bodies: tuple[str, ...] = DEAD_LOAD_BODIES) -> Loads:
        """Weights, dead load and appliance forces of a posture (:mod:`solve.lp.loads`)."""
        return Loads.concat([weight_loads(self.layout, self.weight_N, self.com_mm, geometry),
                             dead_load_loads(self.layout, self.com_mm, geometry, dead_load_N, dead_load_bodies),
                             appliance_loads(self.layout, geometry, appliances)])

    def program(self, geometry: Geometry, options: Options, loads: Loads,
                known_reactions: np.ndarray | None = None, names: bool = False):
        """The LP of a posture, with the strand and joint geometry used."""
        matrix, points, joints = assemble_matrix(self.layout, geometry)
        rhs = load_rhs(self.layout, geometry, loads.body, loads.point, loads.force, loads.moment)
        if known_reactions is not None:  # world -> the inferior bodies' axes of the columns
            known_reactions = world_to_local(geometry.body_rotation[self.layout.joint_inferior], known_reactions)
        lp = build_program(self.layout, matrix, rhs, options, known_reactions, names)
        return lp, points, joints

    def solve(self, geometry: Geometry, options: Options | None = None, *, dead_load_N: float = 0.0,
              appliances: pd.DataFrame | None = None, known_reactions: np.ndarray | None = None,
              iis: bool = False, tables: bool = True) -> EquilibriumResult:
        """Assemble and solve one posture.

        Parameters
        ----------
        geometry : world geometry of the posture
        options : criterion and mode (:class:`solve.lp.criteria.Options`)
        dead_load_N : load carried by the arms, N (thesis 7.2.1(b): 550)
        appliances : appliance table (:func:`solve.lp.loads.appliance_loads`)
        known_reactions : (J, 6) reactions on the superior bodies at the joint centres
            (:func:`solve.lp.assemble.joint_points`), world frame, N and N mm (MJJ4 mode)
        iis : on an infeasible model, compute HiGHS's irreducible infeasible subset
        tables : build the output DataFrames (off in benchmarks)
        """
        options = options or Options()
        loads = self.loads(geometry, dead_load_N, appliances)
        lp, points, joints = self.program(geometry, options, loads, known_reactions)
        slack_columns = 0 if options.slack_weight is None else 2 * self.layout.n_equilibrium_rows
        solution = solve_criterion_qp(self.solver, lp, slack_columns)
        iis_rows: tuple[str, ...] = ()
        if iis and solution.status in ("infeasible", "infeasible_or_unbounded"):
            rows, _ = self.solver.iis(lp)
            names = self.layout.row_names() + [f"row{k}" for k in range(len(self.layout.row_names()), lp.shape[0])]
            iis_rows = tuple(names[r] for r in rows)
        return self._result(lp, solution, geometry, loads, points, joints, options, iis_rows, tables)

    def _result(self, lp: LinearProgram, solution: Solution, geometry: Geometry, loads: Loads, points,
                joints, options: Options, iis_rows, tables: bool) -> EquilibriumResult:
        layout = self.layout
        S, m_eq = layout.n_strands, layout.n_equilibrium_rows
        x = solution.x
        force = x[:S]
        inferior_rotation = geometry.body_rotation[layout.joint_inferior]
        reaction_force, reaction_moment = unpack_reactions(layout, x, inferior_rotation)
        if options.slack_weight is not None and solution.optimal:
            width = lp.shape[1]
            slack = x[width - 2 * m_eq:width - m_eq] - x[width - m_eq:]
        else:
            slack = np.zeros(m_eq) if solution.optimal else np.full(m_eq, np.nan)
        activity = lp.matrix @ x if solution.optimal else np.full(lp.shape[0], np.nan)
        violation = np.maximum(np.maximum(lp.row_lower - activity, activity - lp.row_upper), 0.0)
        max_residual = float(violation.max()) if solution.optimal and len(violation) else float("nan")
        if options.slack_weight is not None and solution.optimal:
            loads = Loads.concat([loads, self._slack_loads(geometry, slack)])
        out: dict[str, pd.DataFrame] = {}
        if tables:
            _, pulls = strand_geometry(layout, geometry)
            names = layout.row_names()
            k = len(names)
            gross = abs(lp.matrix[:k]) @ np.abs(x) if solution.optimal else np.full(k, np.nan)
            out = {"muscle_forces": muscle_table(layout, points, pulls, force),
                   "muscle_paths": path_table(layout, points, pulls),
                   "reactions": reaction_table(layout, joints, reaction_force, reaction_moment, inferior_rotation),
                   "loads": load_table(layout, loads),
                   "residuals": residual_table(names, m_eq, activity[:k], lp.row_lower[:k], lp.row_upper[:k],
                                               slack, solution.row_dual[:k], gross)}
        return EquilibriumResult(solution.status, solution.objective, options.criterion, force, reaction_force,
                                 reaction_moment, max_residual, slack, out, iis_rows, solution.iterations)

    def _slack_loads(self, geometry: Geometry, slack: np.ndarray) -> Loads:
        """The 10.5 slack as a residual load at each body's primary node (kind 'slack'), so that
        the output tables still balance: A x + z = b means z acts like one more external load."""
        bodies = self.layout.movable
        z = slack.reshape(-1, 6)
        keep = np.abs(z).max(axis=1) > 0
        return Loads(bodies[keep], ("slack",) * int(keep.sum()), geometry.body_position[bodies[keep]],
                     z[keep, :3].copy(), z[keep, 3:].copy())

    def write_mps(self, geometry: Geometry, options: Options, path, *, dead_load_N: float = 0.0,
                  appliances: pd.DataFrame | None = None, known_reactions: np.ndarray | None = None):
        """Write the posture's LP with row and column names to an MPS file (thesis 6.2)."""
        loads = self.loads(geometry, dead_load_N, appliances)
        lp, _, _ = self.program(geometry, options, loads, known_reactions, names=True)
        return self.solver.write_mps(lp, path)

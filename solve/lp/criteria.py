"""Objectives and modes of the equilibrium LP (thesis 7.1, 10.5; design.md section 6).

* ``linear`` - the thesis's weighted sum (7.1): strand weight factors of 7.1.1 (muscles.csv
  ``weight``), the reaction weight 1 or 2.5 of 7.1.2 on every reaction force part, and the moment
  weight of 7.1.3 on every moment part (a force on the 15 mm arm), 12 upright falling linearly to
  1 at full flexion for reaction weight 1, 16 to 2 for reaction weight 2.5.
* ``minmax`` - minimise the largest muscle intensity F/PCSA (AnyBody's criterion): one auxiliary
  column t with rows ``F_s - PCSA_s t <= 0``.
* ``quadratic`` - minimise sum (F/PCSA)^2, a convex QP (HiGHS, Hessian passed with the model).

Beyond the thesis: for ``minmax`` and ``quadratic`` the reaction forces are free (an ideal joint
transmits any force; giving them a cost would make the criterion mix N with N/mm^2), and each
reaction moment is a *reserve actuator* with an equivalent area ``moment_area_mm2`` on the
15 mm arm: its intensity is |M| / (15 mm * area), counted like a strand's.  A small tie-break
``tie_break * sum(intensity)`` makes the min-max optimum unique.

Modes: known reactions (MJJ4: reaction columns fixed at given values, muscles unknown) and the
slack of 10.5 (eq. 10-2..10-4): per equilibrium row a pair ``z+ , z- >= 0`` with
``A x + z+ - z- = b`` and cost ``slack_weight`` per N (force rows) or per N on the 15 mm arm
(moment rows: ``slack_weight / 15`` per N mm).  The thesis wrote one z with two inequalities;
the pair is the same |error| in equation form.  Capacity bounds: ``F_s <= PCSA_s * max_stress``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solve.lp.assemble import MOMENT_ARM_MM, Layout
from solve.lp.highs import INF, LinearProgram

CRITERIA = ("linear", "minmax", "quadratic")

# thesis 7.1.3: (moment weight upright, moment weight at full flexion) per reaction weight
MOMENT_WEIGHT_SCHEDULE = {1.0: (12.0, 1.0), 2.5: (16.0, 2.0)}


def moment_weight(reaction_weight: float, flexion_fraction: float) -> float:
    """Moment weight of thesis 7.1.3, linear from upright (0) to full flexion (1).

    Raises ValueError for a reaction weight other than 1 or 2.5 (the thesis gives no schedule);
    pass an explicit moment weight then.
    """
    if not 0.0 <= flexion_fraction <= 1.0:
        raise ValueError(f"flexion fraction: expected a value in [0, 1], found {flexion_fraction!r}")
    key = float(reaction_weight)
    if key not in MOMENT_WEIGHT_SCHEDULE:
        raise ValueError(f"reaction weight: the thesis schedule (7.1.3) needs 1 or 2.5, found {reaction_weight!r}; "
                         "give the moment weight explicitly")
    upright, flexed = MOMENT_WEIGHT_SCHEDULE[key]
    return upright + (flexed - upright) * flexion_fraction


@dataclass(frozen=True)
class Options:
    """Criterion and mode of one solve.

    criterion : 'linear', 'minmax' or 'quadratic'
    reaction_weight : weight of every reaction force part (thesis 7.1.2: 1 or 2.5)
    moment_weight_value : weight of every moment part; None -> :func:`moment_weight` schedule
    flexion_fraction : 0 upright .. 1 full flexion, for the schedule
    max_stress_N_per_mm2 : capacity bound PCSA x stress on every strand; None -> no bound
    moment_area_mm2 : reserve-actuator area of a joint moment (minmax, quadratic)
    tie_break : weight of the summed intensities in minmax
    slack_weight : None -> no slack columns; else the 10.5 slack with this weight per N
    head_moments_by_muscles : thesis KL1-2 (MJJ2 lines 98-108, 595-598): the head's moments about
        T1 (local X and Z) are balanced by the strands that reach it, i.e. the head/T1 joint
        carries no Mx, Mz (its My stays free: the thesis wrote no equation about the local Y axis)
    """

    criterion: str = "linear"
    reaction_weight: float = 1.0
    moment_weight_value: float | None = None
    flexion_fraction: float = 0.0
    max_stress_N_per_mm2: float | None = None
    moment_area_mm2: float = 100.0
    tie_break: float = 1e-3
    slack_weight: float | None = None
    head_moments_by_muscles: bool = False

    def __post_init__(self):
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion: expected one of {', '.join(CRITERIA)}, found {self.criterion!r}")
        for name in ("reaction_weight", "moment_area_mm2", "tie_break"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name}: expected a finite value >= 0, found {value!r}")
        for name in ("moment_weight_value", "max_stress_N_per_mm2", "slack_weight"):
            value = getattr(self, name)
            if value is not None and (not np.isfinite(value) or value <= 0):
                raise ValueError(f"{name}: expected a finite value > 0, found {value!r}")

    def moment_weight(self) -> float:
        """The moment weight used (explicit or from the thesis schedule)."""
        if self.moment_weight_value is not None:
            return float(self.moment_weight_value)
        return moment_weight(self.reaction_weight, self.flexion_fraction)


def split_reactions(values: np.ndarray) -> np.ndarray:
    """Known reactions (J, 6) in N and N mm -> column values (12 J,) of the + and - parts.

    Moments become forces on the 15 mm arm (MJJ2 line 727).
    """
    values = np.asarray(values, float).copy()
    values[:, 3:] /= MOMENT_ARM_MM
    plus, minus = np.maximum(values, 0), np.maximum(-values, 0)
    return np.stack([plus, minus], axis=2).reshape(-1)


def _costs(layout: Layout, options: Options) -> np.ndarray:
    S, J = layout.n_strands, layout.n_joints
    cost = np.zeros(layout.n_columns)
    reaction = np.zeros((J, 6, 2))
    if options.criterion == "linear":
        cost[:S] = layout.strand_weight  # thesis 7.1.1
        reaction[:, :3] = options.reaction_weight  # 7.1.2
        reaction[:, 3:] = options.moment_weight()  # 7.1.3
    elif options.criterion == "minmax":
        cost[:S] = options.tie_break / layout.strand_pcsa_mm2
        reaction[:, 3:] = options.tie_break / options.moment_area_mm2
    cost[S:] = reaction.reshape(-1)
    return cost


def _minmax_rows(layout: Layout, n_cols: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """Rows ``F_s - PCSA_s t <= 0`` and ``m+ + m- - area t <= 0`` (t is the last column)."""
    S, J = layout.n_strands, layout.n_joints
    t = n_cols - 1
    rows = [np.arange(S), np.arange(S)]
    cols = [np.arange(S), np.full(S, t)]
    vals = [np.ones(S), -layout.strand_pcsa_mm2]
    moment_rows = S + np.arange(3 * J)
    plus = np.array([layout.reaction_column(j, c, +1) for j in range(J) for c in range(3, 6)], dtype=int)
    rows += [moment_rows, moment_rows, moment_rows]
    cols += [plus, plus + 1, np.full(3 * J, t)]
    return (sp.csr_matrix((np.concatenate(vals + [np.ones(3 * J), np.ones(3 * J), np.full(3 * J, -1.0)]),
                           (np.concatenate(rows), np.concatenate(cols))), shape=(S + 3 * J, n_cols)),
            np.zeros(S + 3 * J))


def _hessian(layout: Layout, options: Options, n_cols: int) -> sp.csc_matrix:
    """Diagonal Hessian of sum (F/PCSA)^2 + sum (m/area)^2 (HiGHS minimises 0.5 x'Qx)."""
    diag = np.zeros(n_cols)
    diag[:layout.n_strands] = 2.0 / layout.strand_pcsa_mm2 ** 2
    for j in range(layout.n_joints):
        for c in range(3, 6):
            k = layout.reaction_column(j, c, +1)
            diag[k] = diag[k + 1] = 2.0 / options.moment_area_mm2 ** 2
    return sp.diags(diag, format="csc")


def build_program(layout: Layout, matrix: sp.csc_matrix, rhs: np.ndarray, options: Options,
                  known_reactions: np.ndarray | None = None, names: bool = False) -> LinearProgram:
    """The LP/QP of one posture.

    Parameters
    ----------
    layout, matrix : from :func:`solve.lp.assemble.build_layout` / ``assemble_matrix``
    rhs : (6 M,) equilibrium right-hand side (loads moved over, eq. 10-1)
    options : :class:`Options`
    known_reactions : (J, 6) reaction force (N) and moment (N mm) on each superior body, along
        the inferior body's axes (the columns' frame): fixes the reaction columns (MJJ4 mode); None -> reactions are
        unknowns; a NaN entry leaves that component unknown
    names : attach row and column names (for MPS files)

    Returns
    -------
    LinearProgram with columns [strands, reactions, (t), (slack z+, z- per equilibrium row)]
    """
    n, S = layout.n_columns, layout.n_strands
    cost = _costs(layout, options)
    col_lower = np.zeros(n)
    col_upper = np.full(n, INF)
    if options.max_stress_N_per_mm2 is not None:
        col_upper[:S] = layout.strand_pcsa_mm2 * options.max_stress_N_per_mm2
    if options.head_moments_by_muscles:
        for j in np.flatnonzero(layout.joint_is_head):
            for c in (3, 5):  # KL1-2: Mx and Mz of the head/T1 joint held at zero
                k = layout.reaction_column(int(j), c, +1)
                col_upper[k] = col_upper[k + 1] = 0.0
    if known_reactions is not None:
        known = np.asarray(known_reactions, float)
        if known.shape != (layout.n_joints, 6) or np.isinf(known).any():
            raise ValueError(f"known reactions: expected ({layout.n_joints}, 6) finite or NaN (= unknown), "
                             f"found shape {known.shape}")
        # NaN = a component left unknown (e.g. head/T1, where the structural model has no elements)
        fixed = np.repeat(np.isfinite(known).reshape(-1), 2)
        values = split_reactions(np.nan_to_num(known))
        col_lower[S:][fixed] = col_upper[S:][fixed] = values[fixed]
        cost[S:][fixed] = 0.0
    row_lower = np.concatenate([rhs, layout.coupling_lower])
    row_upper = np.concatenate([rhs, layout.coupling_upper])
    row_names = layout.row_names() if names else []
    col_names = layout.column_names() if names else []
    blocks = [matrix]
    if options.criterion == "minmax":
        n += 1
        cost = np.append(cost, 1.0)
        col_lower, col_upper = np.append(col_lower, 0.0), np.append(col_upper, INF)
        blocks = [sp.hstack([matrix, sp.csc_matrix((matrix.shape[0], 1))], format="csc")]
        extra, upper = _minmax_rows(layout, n)
        blocks.append(extra)
        row_lower = np.concatenate([row_lower, np.full(len(upper), -INF)])
        row_upper = np.concatenate([row_upper, upper])
        if names:
            col_names.append("max_intensity")
            row_names += [f"intensity.{s}" for s in layout.strand_names]
            row_names += [f"intensity.{j}.{c}" for j in layout.joint_names for c in ("Mx", "My", "Mz")]
    a = sp.vstack(blocks, format="csc") if len(blocks) > 1 else blocks[0]
    if options.slack_weight is not None:
        a, cost, col_lower, col_upper, col_names = _with_slack(layout, a, cost, col_lower, col_upper,
                                                               col_names, options.slack_weight, names)
    hessian = _hessian(layout, options, a.shape[1]) if options.criterion == "quadratic" else None
    return LinearProgram(a, row_lower, row_upper, col_lower, col_upper, cost, hessian,
                         tuple(row_names), tuple(col_names))


def _with_slack(layout, a, cost, col_lower, col_upper, col_names, weight, names):
    """Append z+ and z- for every equilibrium row (thesis 10.5, eq. 10-3/10-4)."""
    m_eq, (rows, cols) = layout.n_equilibrium_rows, a.shape
    a = sp.csc_matrix(a)
    # [A, I, -I] over the first m_eq rows, from the CSC arrays (sp.hstack of sp.eye took 0.6 ms a trial)
    unit = np.arange(m_eq, dtype=a.indices.dtype)
    indptr = np.concatenate([a.indptr, a.indptr[-1] + 1 + np.arange(2 * m_eq, dtype=a.indptr.dtype)])
    a = sp.csc_matrix((np.concatenate([a.data, np.ones(m_eq), -np.ones(m_eq)]),
                       np.concatenate([a.indices, unit, unit]), indptr), shape=(rows, cols + 2 * m_eq))
    per_row = np.tile(np.array([1, 1, 1, 1 / MOMENT_ARM_MM, 1 / MOMENT_ARM_MM, 1 / MOMENT_ARM_MM]), m_eq // 6)
    cost = np.concatenate([cost, weight * per_row, weight * per_row])
    col_lower = np.concatenate([col_lower, np.zeros(2 * m_eq)])
    col_upper = np.concatenate([col_upper, np.full(2 * m_eq, INF)])
    if names:
        eq = layout.row_names()[:m_eq]
        col_names = col_names + [f"slack.{r}+" for r in eq] + [f"slack.{r}-" for r in eq]
    return a, cost, col_lower, col_upper, col_names

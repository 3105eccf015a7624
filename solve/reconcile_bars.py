"""Tension-only bars at their kink during a reconciliation.

The structure's ligament and facet bars carry tension only (thesis 9.2, MJJ1 lines 273-302): a bar's
force is ``k max(e . d, 0)``.  :mod:`solve.reconcile` holds each bar on or off while it converges and
then applies the rule again.  When the best posture puts a bar exactly at zero elongation the rule
has no consistent state: with the bar on, the optimum compresses it slightly (the rule turns it
off); with it off, the optimum stretches it (the rule turns it on), and the rounds alternate.  The
exact solution sits on the kink, where the bar's force is zero whichever state it is given.  Such
bars are *pinned*: held on, with the extra equation ``k e . d(x) = 0`` (its force zero) in every
step, so the result satisfies the rule for them in both states (complementarity, the way contact
problems treat a gap that closes exactly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solve.consistent import apply_step

PIN_STEP_MM = 1e-6      # central-difference step of a pinned bar's force (mm; rotations on 20 mm)


@dataclass(frozen=True)
class PinnedBars:
    """Bars held on with their force constrained to zero.

    mask : (S - 1, L, B) bool over the structure's bars of every increment
    columns : (K,) unknowns of the reconciliation that move them
    """

    mask: np.ndarray
    columns: np.ndarray

    @property
    def count(self) -> int:
        """Number of pinned bars P."""
        return int(self.mask.sum())

    def forces(self, eq) -> np.ndarray:
        """(P,) N, the pinned bars' forces in the posture equations ``eq``."""
        return eq.structural.bar_force[self.mask]


def alternating_bars(states: list, state: np.ndarray) -> np.ndarray | None:
    """The bars that change within the cycle when ``state`` repeats one of ``states``, else None."""
    for k, earlier in enumerate(states):
        if np.array_equal(earlier, state):
            cycle = np.stack(states[k:] + [state])
            return cycle.any(axis=0) & ~cycle.all(axis=0)
    return None


def nearest_kink(problem, positions, rotations, alternating: np.ndarray) -> np.ndarray:
    """The one bar of ``alternating`` closest to its kink, as a mask: the smallest |k e . d| (the force
    it would carry held on; the elongation is the poses' own, whatever the other bars do).  Pinning all
    alternating bars at once held up to 7 at 1 mm noise, some of them only alternating because their
    neighbours did, and the iteration could no longer reach zero force on all of them."""
    if not alternating.any():
        return alternating
    eq = problem.equations(positions, rotations, np.ones_like(alternating))
    force = np.where(alternating, np.abs(eq.structural.bar_force), np.inf)
    nearest = np.zeros_like(alternating)
    nearest[np.unravel_index(int(np.argmin(force)), force.shape)] = True
    return nearest


def pin(problem, mask: np.ndarray) -> PinnedBars:
    """:class:`PinnedBars` for ``mask``; the columns are the unknowns of the bodies of the bars' levels
    (all unknowns when intermediate steps exist: the column interpolation couples a body to those below)."""
    if problem.n_steps > 1:
        return PinnedBars(mask, np.arange(problem.n_unknowns))
    structure = problem.model.structure
    levels = np.flatnonzero(mask.any(axis=(0, 2)))
    bodies = problem.model.chain_index[np.concatenate([structure.superior[levels], structure.inferior[levels]])]
    slots = np.flatnonzero(np.isin(problem.free, bodies))
    return PinnedBars(mask, (6 * slots[:, None] + np.arange(6)).ravel())


def pinned_rows(problem, pins: PinnedBars, positions, rotations, bars) -> tuple[np.ndarray, np.ndarray]:
    """(P,) pinned bars' forces (N) and their derivative (P, E) by the unknowns (central differences
    over ``pins.columns``, bars held as ``bars``; the structural analysis alone, not the LP's rows)."""
    values = _bar_forces(problem, pins, positions, rotations, bars)
    jacobian = np.zeros((pins.count, problem.n_unknowns))
    for column in pins.columns:
        unit = np.zeros(problem.n_unknowns)
        unit[column] = PIN_STEP_MM
        ahead = _bar_forces(problem, pins, *apply_step(positions, rotations, problem.free, unit), bars)
        behind = _bar_forces(problem, pins, *apply_step(positions, rotations, problem.free, -unit), bars)
        jacobian[:, column] = (ahead - behind) / (2 * PIN_STEP_MM)
    return values, jacobian


def _bar_forces(problem, pins: PinnedBars, positions, rotations, bars) -> np.ndarray:
    """(P,) N, the pinned bars' forces at these final poses (what :meth:`PinnedBars.forces` reads from
    the posture equations, from the structural analysis of the path only)."""
    return problem.model.structural(*problem.path(positions, rotations), bars).bar_force[pins.mask]

"""The reversal (Kavanagh) iteration of thesis ch. 8: material constants from displacement and load data.

Plane frames of pin-jointed bars (eq. 8-10) and beams (eq. 8-12, with an
axial part), the displacement method throughout. Given the loads F and the
measured nodal displacements D_exp, each unknown modulus is updated by

    E^(n+1) = E^(n) * strain_analytical(E^(n)) / strain_experimental     (eq. 8-9)

where the analytical strain comes from solving K(E^(n)) D = F (eq. 8-5, 8-6).
The strain of a bar is its axial strain; of a beam, the curvature at one end
(eq. 8-11..8-15: M/I = E curvature is the analogue of stress = E strain),
taken at the end where the measured curvature is larger. Stops when every
modulus changes by less than ``tol`` (App. 2a line 188: 0.001 %) or after
``max_iter`` updates (App. 2a line 186: 10).

A member can be *replaced by equal and opposite forces* (App. 2a, element 8
removed; the thesis's way to represent a muscle): it is left out of the
stiffness, and at every iteration its tension is estimated from the residual
``K(E^(n)) D_exp - F`` at its two end nodes (average of the two ends,
App. 2a lines 84-91) and applied as a pair of loads.

The thesis's findings, reproduced by the tests: a statically determinate
beam converges in one iteration from any sensible guess; on a redundant bar
frame the strains converge while the moduli depend on the initial guess, the
strain energy being the same; a symmetric pair of bars gives only their sum.
Departure: strains are the linear ones (B D) instead of the exact length
change of App. 2a lines 24-33, so that data made with the true moduli is an
exact fixed point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlaneFrame:
    """A plane frame: nodes, bar and beam elements, supports.

    Attributes
    ----------
    nodes : (n, 2) mm
    elements : (m, 2) int, end nodes
    is_beam : (m,) bool; False = pin-jointed bar (axial only)
    area_mm2 : (m,) A
    inertia_mm4 : (m,) I (beams; ignored for bars)
    fixed : (n, 3) bool, restrained DOFs (u, v, rotation); rotations of nodes
        that no beam reaches are restrained automatically
    """

    nodes: np.ndarray
    elements: np.ndarray
    is_beam: np.ndarray
    area_mm2: np.ndarray
    inertia_mm4: np.ndarray
    fixed: np.ndarray

    def __post_init__(self):
        m, n = len(self.elements), len(self.nodes)
        for name, shape in (("nodes", (n, 2)), ("elements", (m, 2)), ("is_beam", (m,)), ("area_mm2", (m,)),
                            ("inertia_mm4", (m,)), ("fixed", (n, 3))):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"PlaneFrame.{name}: expected shape {shape}, found {np.shape(getattr(self, name))}")

    def free_dofs(self) -> np.ndarray:
        """(3n,) bool mask of the unrestrained DOFs."""
        fixed = np.array(self.fixed, bool)
        on_beam = np.zeros(len(self.nodes), bool)
        on_beam[np.asarray(self.elements)[np.asarray(self.is_beam, bool)].ravel()] = True
        fixed[~on_beam, 2] = True
        return ~fixed.reshape(-1)


def _geometry(frame: PlaneFrame):
    ends = frame.nodes[frame.elements]
    delta = ends[:, 1] - ends[:, 0]
    length = np.linalg.norm(delta, axis=1)
    return length, delta[:, 0] / length, delta[:, 1] / length


def _transform(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(m, 6, 6) global -> local (axial, transverse, rotation) per node."""
    t = np.zeros((len(c), 6, 6))
    for k in (0, 3):
        t[:, k, k], t[:, k, k + 1] = c, s
        t[:, k + 1, k], t[:, k + 1, k + 1] = -s, c
        t[:, k + 2, k + 2] = 1.0
    return t


def unit_element_stiffness(frame: PlaneFrame) -> np.ndarray:
    """(m, 6, 6) global element stiffness for E = 1 (eq. 8-10 bars, eq. 8-12 plus axial for beams)."""
    length, c, s = _geometry(frame)
    a, i = np.asarray(frame.area_mm2, float), np.asarray(frame.inertia_mm4, float) * frame.is_beam
    k = np.zeros((len(length), 6, 6))
    axial = a / length
    k[:, 0, 0] = k[:, 3, 3] = axial
    k[:, 0, 3] = k[:, 3, 0] = -axial
    # eq. 8-12 on the local DOFs (v1, theta1, v2, theta2)
    coeff = np.array([[12, 6, -12, 6], [6, 4, -6, 2], [-12, -6, 12, -6], [6, 2, -6, 4]], float)
    powers = np.array([[3, 2, 3, 2], [2, 1, 2, 1], [3, 2, 3, 2], [2, 1, 2, 1]])
    idx = np.array([1, 2, 4, 5])
    k[:, idx[:, None], idx[None, :]] = i[:, None, None] * coeff / length[:, None, None] ** powers
    t = _transform(c, s)
    return np.swapaxes(t, 1, 2) @ k @ t


def frame_stiffness(frame: PlaneFrame, moduli: np.ndarray, skip: int | None = None) -> np.ndarray:
    """Assembled (3n, 3n) stiffness for moduli E (N/mm^2); element ``skip`` left out."""
    unit = unit_element_stiffness(frame) * np.asarray(moduli, float)[:, None, None]
    if skip is not None:
        unit[skip] = 0.0
    dof = (3 * np.asarray(frame.elements)[:, :, None] + np.arange(3)).reshape(len(unit), 6)
    n = 3 * len(frame.nodes)
    k = np.zeros((n, n))
    np.add.at(k, (dof[:, :, None], dof[:, None, :]), unit)
    return k


def solve_frame(frame: PlaneFrame, moduli: np.ndarray, loads: np.ndarray, skip: int | None = None) -> np.ndarray:
    """Nodal displacements (n, 3) under loads (n, 3) (N, N mm), eq. 8-5."""
    free = frame.free_dofs()
    k = frame_stiffness(frame, moduli, skip)
    d = np.zeros(3 * len(frame.nodes))
    d[free] = np.linalg.solve(k[np.ix_(free, free)], np.asarray(loads, float).reshape(-1)[free])
    return d.reshape(-1, 3)


def element_strains(frame: PlaneFrame, displacements: np.ndarray, beam_end: np.ndarray | None = None):
    """Strain measure per element (eq. 8-6): bar axial strain; beam curvature (1/mm) at one end.

    Parameters
    ----------
    displacements : (n, 3) mm, rad
    beam_end : (m,) int 0 or 1, the end of each beam where curvature is taken
        (default: the end with the larger |curvature|)

    Returns
    -------
    strains : (m,) ndarray; beam_end : (m,) int
    """
    length, c, s = _geometry(frame)
    local = (_transform(c, s) @ np.asarray(displacements)[frame.elements].reshape(-1, 6)[..., None])[..., 0]
    axial = (local[:, 3] - local[:, 0]) / length
    v1, t1, v2, t2 = local[:, 1], local[:, 2], local[:, 4], local[:, 5]
    kappa = np.stack([6 * (v2 - v1) / length**2 - (4 * t1 + 2 * t2) / length,
                      -6 * (v2 - v1) / length**2 + (2 * t1 + 4 * t2) / length], axis=1)
    if beam_end is None:
        beam_end = np.argmax(np.abs(kappa), axis=1)
    curvature = kappa[np.arange(len(length)), beam_end]
    return np.where(frame.is_beam, curvature, axial), beam_end


@dataclass(frozen=True)
class ReversalResult:
    """Outcome of :func:`reversal_iteration` (k = updates made, m = elements).

    Attributes
    ----------
    moduli : (m,) final E
    history : (k + 1, m) E per iteration, row 0 the initial guess
    strain_history : (k, m) analytical strains of each iteration
    member_force_history : (k, 2) tension of the replaced member estimated at its two ends, N
        (empty without one); their mean is what is applied
    strain_energy : (k,) 0.5 F.D of each iteration's analytical solution, N mm
    converged : bool; iterations : int
    """

    moduli: np.ndarray
    history: np.ndarray
    strain_history: np.ndarray
    member_force_history: np.ndarray
    strain_energy: np.ndarray
    converged: bool
    iterations: int


def _replaced_member_tension(frame, moduli, loads, measured, member):
    """Tension of a member left out of the structure, from the residual at its ends (App. 2a lines 84-91)."""
    residual = (frame_stiffness(frame, moduli, member) @ measured.reshape(-1)).reshape(-1, 3) - loads
    length, c, s = _geometry(frame)
    e = np.array([c[member], s[member]])
    i, j = frame.elements[member]
    return np.array([residual[i, :2] @ e, -(residual[j, :2] @ e)]), e


def reversal_iteration(frame: PlaneFrame, loads: np.ndarray, measured: np.ndarray, initial_moduli: np.ndarray,
                       unknown: np.ndarray | None = None, replaced_member: int | None = None,
                       tol: float = 1e-5, max_iter: int = 10) -> ReversalResult:
    """Moduli that reproduce measured displacements under known loads (thesis eq. 8-1..8-9, App. 2a).

    Parameters
    ----------
    frame : PlaneFrame
    loads : (n, 3) N, N mm, known loads
    measured : (n, 3) mm, rad, experimental displacements D_exp
    initial_moduli : (m,) N/mm^2, the guess (and the values of the known ones)
    unknown : (m,) bool, the moduli sought (default all but the replaced member)
    replaced_member : element replaced by equal and opposite forces, optional
    tol : relative change of every modulus at which to stop
    max_iter : most updates

    Returns
    -------
    ReversalResult
    """
    moduli = np.array(initial_moduli, dtype=float)
    m = len(moduli)
    unknown = np.ones(m, bool) if unknown is None else np.array(unknown, bool)
    if replaced_member is not None:
        unknown[replaced_member] = False
    measured = np.asarray(measured, float)
    loads = np.asarray(loads, float)
    strain_exp, beam_end = element_strains(frame, measured)           # eq. 8-2: A = diag(1/strain_exp)
    if np.any(np.abs(strain_exp[unknown]) < 1e-300):
        raise ValueError("an unknown element has zero measured strain: its modulus cannot be found "
                         f"(elements {np.nonzero(unknown & (np.abs(strain_exp) < 1e-300))[0].tolist()})")
    history, strains, tensions, energies = [moduli.copy()], [], [], []
    converged = False
    for _ in range(max_iter):
        applied = loads.copy()
        if replaced_member is not None:
            end_tensions, e = _replaced_member_tension(frame, moduli, loads, measured, replaced_member)
            tension = end_tensions.mean()                                # App. 2a lines 90-91
            i, j = frame.elements[replaced_member]
            applied[i, :2] += tension * e
            applied[j, :2] -= tension * e
            tensions.append(end_tensions)
        d = solve_frame(frame, moduli, applied, replaced_member)        # eq. 8-5
        strain, _ = element_strains(frame, d, beam_end)                 # eq. 8-6
        new = moduli.copy()
        new[unknown] = np.abs(moduli[unknown] * strain[unknown] / strain_exp[unknown])   # eq. 8-9, line 192
        strains.append(strain)
        energies.append(0.5 * float(np.sum(applied * d)))
        change = np.max(np.abs(new - moduli)[unknown] / moduli[unknown]) if unknown.any() else 0.0
        moduli = new
        history.append(moduli.copy())
        if change <= tol:
            converged = True
            break
    return ReversalResult(moduli, np.array(history), np.array(strains), np.array(tensions), np.array(energies),
                          converged, len(history) - 1)

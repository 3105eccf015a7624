"""Element stiffness: bars and the thick (Timoshenko) disc beam (thesis 9.3, App. 4, Przemieniecki).

Bars (MJJ1 lines 291-302): axial stiffness ``k`` along the unit vector ``e``;
the 6x6 matrix between its two end nodes is ``k [e e^T, -e e^T; -e e^T, e e^T]``.
SP, TP and RT bars are tension-only, AF bars also take compression
(MJJ1 lines 273-281); that choice is made by the analysis, not here.

Disc (MJJ1 lines 369-381, App. 4): the 3-D thick beam with

    K1 = EA/L,  K2 = GJ/L,  K3 = 12EI/((1+phi)L^3),  K4 = 6EI/((1+phi)L^2),
    K5 = (4+phi)EI/((1+phi)L),  K6 = (2-phi)EI/((1+phi)L),  phi = 12EI/(G As L^2),

the same I about both bending axes (so its roll about the beam axis does not
matter, as the thesis assumes at MJJ1 line 349). Local DOFs per node:
(ux, uy, uz, rx, ry, rz), node 1 first, local x from node 1 to node 2.
The constants are linked: L = 2 K4/K3 and K5 + K6 = K4 L.
"""

from __future__ import annotations

import numpy as np

#: number of beam constants K1..K6
N_BEAM_CONSTANTS = 6


def bar_stiffness(unit_vectors: np.ndarray, stiffness_N_per_mm: np.ndarray) -> np.ndarray:
    """Bar stiffness in global axes (MJJ1 lines 291-302).

    Parameters
    ----------
    unit_vectors : (..., 3) ndarray, unit bar directions
    stiffness_N_per_mm : (...) ndarray, axial stiffness k

    Returns
    -------
    (..., 6, 6) ndarray, N/mm, DOFs (end 1 xyz, end 2 xyz)
    """
    e = np.asarray(unit_vectors, dtype=float)
    block = np.asarray(stiffness_N_per_mm, float)[..., None, None] * (e[..., :, None] * e[..., None, :])
    top = np.concatenate([block, -block], axis=-1)
    return np.concatenate([top, -top], axis=-2)


def thick_beam_local(constants: np.ndarray) -> np.ndarray:
    """12x12 thick-beam stiffness in the local frame from K1..K6 (MJJ1 lines 369-381).

    Parameters
    ----------
    constants : (..., 6) ndarray
        K1 N/mm, K2 N mm/rad, K3 N/mm, K4 N, K5 N mm/rad, K6 N mm/rad.

    Returns
    -------
    (..., 12, 12) ndarray, symmetric
    """
    k = np.asarray(constants, dtype=float)
    if k.shape[-1] != N_BEAM_CONSTANTS:
        raise ValueError(f"beam constants need a last axis of 6 (K1..K6), found shape {k.shape}")
    k1, k2, k3, k4, k5, k6 = (k[..., i] for i in range(6))
    out = np.zeros(k.shape[:-1] + (12, 12))
    entries = [  # (row, col, value), upper triangle, 0-based local DOFs
        (0, 0, k1), (0, 6, -k1), (6, 6, k1),                      # axial
        (3, 3, k2), (3, 9, -k2), (9, 9, k2),                      # torsion
        (1, 1, k3), (1, 5, k4), (1, 7, -k3), (1, 11, k4),         # bending in the local x-y plane
        (5, 5, k5), (5, 7, -k4), (5, 11, k6), (7, 7, k3), (7, 11, -k4), (11, 11, k5),
        (2, 2, k3), (2, 4, -k4), (2, 8, -k3), (2, 10, -k4),       # bending in the local x-z plane
        (4, 4, k5), (4, 8, k4), (4, 10, k6), (8, 8, k3), (8, 10, k4), (10, 10, k5),
    ]
    for i, j, value in entries:
        out[..., i, j] = value
        out[..., j, i] = value
    return out


def thick_beam_constants(E, G, area_mm2, inertia_mm4, torsion_mm4, length_mm, shear_area_mm2=None):
    """K1..K6 of App. 4 from material and section properties.

    Parameters
    ----------
    E, G : array_like, N/mm^2
    area_mm2 : array_like, A (axial)
    inertia_mm4 : array_like, I (both bending axes)
    torsion_mm4 : array_like, J
    length_mm : array_like, L
    shear_area_mm2 : array_like, optional, effective shear area (default A)

    Returns
    -------
    constants : (..., 6) ndarray, K1..K6
    phi : (...) ndarray, shear parameter 12EI/(G As L^2); 0 is the slender beam
    """
    E, G, A, I, J, L = np.broadcast_arrays(*(np.asarray(v, float) for v in
                                             (E, G, area_mm2, inertia_mm4, torsion_mm4, length_mm)))
    As = A if shear_area_mm2 is None else np.asarray(shear_area_mm2, float)
    phi = 12.0 * E * I / (G * As * L**2)
    ei = E * I
    k = np.stack([E * A / L, G * J / L, 12 * ei / ((1 + phi) * L**3), 6 * ei / ((1 + phi) * L**2),
                  (4 + phi) * ei / ((1 + phi) * L), (2 - phi) * ei / ((1 + phi) * L)], axis=-1)
    return k, phi


def beam_properties(constants: np.ndarray) -> dict[str, np.ndarray]:
    """Length, EI and phi implied by K1..K6 (inverse of :func:`thick_beam_constants`).

    Returns
    -------
    dict with ``length_mm`` (2 K4/K3), ``EI_Nmm2`` (L (K5-K6)/2), ``phi``
    (3 (K5-K6)/(K5+K6) - 1) and ``closure`` = (K5 + K6 - K4 L)/(K5 - K6), zero
    for a consistent set.
    """
    k = np.asarray(constants, dtype=float)
    k3, k4, k5, k6 = k[..., 2], k[..., 3], k[..., 4], k[..., 5]
    with np.errstate(divide="ignore", invalid="ignore"):
        length = 2.0 * k4 / k3
        phi = 3.0 * (k5 - k6) / (k5 + k6) - 1.0
        closure = (k5 + k6 - k4 * length) / (k5 - k6)
    return {"length_mm": length, "EI_Nmm2": length * (k5 - k6) / 2.0, "phi": phi, "closure": closure}


def beam_constant_problems(constants: np.ndarray, lengths_mm: np.ndarray | None = None,
                           rtol: float = 1e-2, length_rtol: float | None = None) -> list[tuple[int, str, str, float]]:
    """Check K1..K6 sets for consistency (design note 7: they derive from E, G, A, I, L).

    Parameters
    ----------
    constants : (n, 6) ndarray
    lengths_mm : (n,) ndarray, optional: the endplate-to-endplate distances L must equal
    rtol : relative tolerance of the closure K5 + K6 = K4 L and of phi >= 0
    length_rtol : relative tolerance of L against ``lengths_mm`` (default ``rtol``)

    Returns
    -------
    list of (index, column, expected, found) for every failed check, first
    failure per row only; empty when all rows are consistent.
    """
    k = np.atleast_2d(np.asarray(constants, dtype=float))
    props = beam_properties(k)
    length_rtol = rtol if length_rtol is None else length_rtol
    names = ("K1_N_per_mm", "K2_Nmm_per_rad", "K3_N_per_mm", "K4_N", "K5_Nmm_per_rad", "K6_Nmm_per_rad")
    problems = []
    for i in range(k.shape[0]):
        bad = np.nonzero(~(k[i, :5] > 0))[0]
        if bad.size:
            problems.append((i, names[bad[0]], "a value > 0", float(k[i, bad[0]])))
        elif not k[i, 5] < k[i, 4]:
            problems.append((i, names[5], f"K6 < K5 = {k[i, 4]:g} (EI > 0)", float(k[i, 5])))
        elif abs(props["closure"][i]) > rtol:
            want = k[i, 3] * props["length_mm"][i] - k[i, 5]
            problems.append((i, names[4], f"K5 = K4*L - K6 = {want:.6g} with L = 2*K4/K3 "
                             f"= {props['length_mm'][i]:.6g} mm", float(k[i, 4])))
        elif props["phi"][i] < -rtol:
            problems.append((i, names[5], f"K6 <= K5/2 = {k[i, 4] / 2:g} (phi >= 0)", float(k[i, 5])))
        elif lengths_mm is not None and abs(props["length_mm"][i] / lengths_mm[i] - 1.0) > length_rtol:
            problems.append((i, names[3], f"L = 2*K4/K3 equal to the endplate distance "
                             f"{lengths_mm[i]:.6g} mm", float(props["length_mm"][i])))
    return problems


def beam_frames(axes: np.ndarray) -> np.ndarray:
    """Local frames of beams: rows are the local x, y, z axes in world axes.

    x is along the beam; z is world Z (anterior) made perpendicular to x
    (world X when the beam is nearly along Z); y = z cross x. The section is
    isotropic, so this choice of roll changes only how the end forces are
    reported, not the stiffness (MJJ1 line 349 sets the roll to zero).

    Parameters
    ----------
    axes : (..., 3) ndarray, beam direction (need not be unit)

    Returns
    -------
    (..., 3, 3) ndarray, orthonormal, ``local = C @ world``
    """
    x = np.asarray(axes, float)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    helper = np.where((np.abs(x[..., 2]) > 0.9)[..., None], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    z = helper - np.sum(helper * x, axis=-1, keepdims=True) * x
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    y = np.stack([z[..., 1] * x[..., 2] - z[..., 2] * x[..., 1], z[..., 2] * x[..., 0] - z[..., 0] * x[..., 2],
                  z[..., 0] * x[..., 1] - z[..., 1] * x[..., 0]], axis=-1)          # z cross x
    return np.stack([x, y, z], axis=-2)


def beam_stiffness_world(constants: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Thick-beam stiffness in world axes, ``T^T k_local T`` (MJJ1 lines 386-397).

    Parameters
    ----------
    constants : (..., 6) ndarray, K1..K6
    frames : (..., 3, 3) ndarray from :func:`beam_frames`

    Returns
    -------
    (..., 12, 12) ndarray
    """
    local = thick_beam_local(constants)
    t = np.zeros(frames.shape[:-2] + (12, 12))
    for b in range(4):
        t[..., 3 * b:3 * b + 3, 3 * b:3 * b + 3] = frames
    return np.swapaxes(t, -1, -2) @ local @ t


def constants_at_length(constants: np.ndarray, lengths_mm: np.ndarray) -> np.ndarray:
    """K1..K6 of the same disc material (EA, GJ, EI, G As) at another length.

    The table gives K1..K6 at the intrinsic length L0 = 2 K4/K3. To keep the
    beam's rigid-body modes exact when the endplate distance is not L0 (a
    table rounded off, or a disc compressed in an earlier increment), the
    constants are re-derived at the actual length: phi = phi0 (L0/L)^2.
    At L = L0 this returns the table unchanged.

    Parameters
    ----------
    constants : (..., 6) ndarray, K1..K6 at L0
    lengths_mm : (...) ndarray, actual lengths

    Returns
    -------
    (..., 6) ndarray
    """
    k = np.asarray(constants, dtype=float)
    props = beam_properties(k)
    l0, ei, phi0 = props["length_mm"], props["EI_Nmm2"], np.maximum(props["phi"], 0.0)
    length = np.asarray(lengths_mm, dtype=float)
    ratio = l0 / length
    phi = phi0 * ratio**2
    return np.stack([k[..., 0] * ratio, k[..., 1] * ratio, 12 * ei / ((1 + phi) * length**3),
                     6 * ei / ((1 + phi) * length**2), (4 + phi) * ei / ((1 + phi) * length),
                     (2 - phi) * ei / ((1 + phi) * length)], axis=-1)

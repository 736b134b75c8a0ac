"""Regular cubic specimens (docs/method.md §4.1).

``n x n x n`` equal spheres of radius ``r`` on a cubic lattice of spacing
``2 r``, bonded to their lattice neighbours along the three lattice axes, which
are the material axes ``i, j, k``. Positions are centred on the origin.

Off-axis specimens: a larger lattice is rotated by ``alpha`` about ``Z`` (the
``Z`` layers stay aligned with the box) and every sphere outside the cube
``[-size/2, size/2]^3`` is removed, by its centre (``cut="centre"``, default)
or by its whole extent (``cut="inside"``); bonds follow their spheres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Lattice:
    """A bonded lattice.

    position: (N, 3) [m]; radius: (N,) [m]; bond_pairs: (B, 2) int, i < j;
    bond_axis: (B,) int in {0, 1, 2}, the lattice axis (i, j, k) of each bond;
    frame: (3, 3) rotation whose columns are the material axes in world axes.
    """

    position: np.ndarray
    radius: np.ndarray
    bond_pairs: np.ndarray
    bond_axis: np.ndarray
    frame: np.ndarray


def rotation_z(alpha_deg: float) -> np.ndarray:
    """(3, 3) rotation by ``alpha_deg`` degrees about Z."""
    return plane_rotation(0, 1, alpha_deg)


PLANES = {"ij": (0, 1), "ik": (0, 2), "jk": (1, 2)}
"""Material planes of the off-axis and shear tests and their axes (a, b)."""


def lattice_shear_modulus(e_a: float, e_b: float, ratio_a: float = 1.0, ratio_b: float = 1.0) -> float:
    """G_ab [Pa] of the infinite simple cubic lattice of Euler-Bernoulli beams in the plane of its
    axes a, b at small strain: ``(3 pi / 16) k_a k_b / (k_a + k_b)`` with ``k = E_b ratio^4``.

    e_a, e_b: the moduli [Pa] of the bonds along a and b; ratio_a, ratio_b: their beam radius over
    the element radius (section ``I = pi (ratio r)^4 / 4``, length ``L = 2 r``). Derived in
    tests/test_shear_modulus.py for ratio 1 (the bending of each axis' beams in series, every sphere
    turning alike); a ratio enters only through the bending stiffness ``E I``."""
    k_a, k_b = e_a * ratio_a**4, e_b * ratio_b**4
    return 3.0 * np.pi / 16.0 * k_a * k_b / (k_a + k_b)


def plane_rotation(a: int, b: int, alpha_deg: float) -> np.ndarray:
    """(3, 3) rotation by ``alpha_deg`` degrees in the plane of axes ``a`` and ``b``, turning ``e_a``
    towards ``e_b``: ``R e_a = cos e_a + sin e_b``, ``R e_b = -sin e_a + cos e_b`` (about Z for (0, 1))."""
    t = np.deg2rad(alpha_deg)
    r = np.eye(3)
    r[a, a], r[b, a], r[a, b], r[b, b] = np.cos(t), np.sin(t), -np.sin(t), np.cos(t)
    return r


def _lattice_bonds(index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bonds between kept neighbours of an integer grid.

    index: (nx, ny, nz) int, element number or -1 where removed.
    Returns pairs (B, 2) and axis (B,).
    """
    pairs, axes = [], []
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        a, b = index[tuple(lo)].ravel(), index[tuple(hi)].ravel()
        keep = (a >= 0) & (b >= 0)
        pairs.append(np.stack([a[keep], b[keep]], axis=1))
        axes.append(np.full(keep.sum(), axis))
    pairs = np.concatenate(pairs).astype(np.int64)
    pairs.sort(axis=1)
    return pairs, np.concatenate(axes).astype(np.int64)


def cubic_lattice(n: int, radius: float) -> Lattice:
    """``n^3`` spheres of ``radius`` [m] at spacing ``2 radius``, centred on the origin."""
    if n < 2:
        raise ValueError("a lattice needs at least 2 spheres per side")
    g = (np.arange(n) - (n - 1) / 2.0) * 2.0 * radius
    x, y, z = np.meshgrid(g, g, g, indexing="ij")
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    index = np.arange(n**3).reshape(n, n, n)
    pairs, axis = _lattice_bonds(index)
    return Lattice(pos, np.full(n**3, radius), pairs, axis, np.eye(3))


def rotated_cut_lattice(size: float, radius: float, alpha_deg: float, cut: str = "centre",
                        layers: int | None = None, plane: tuple[int, int] = (0, 1)) -> Lattice:
    """Lattice rotated by ``alpha_deg`` in ``plane`` (a, b) (``plane_rotation``: about Z for the
    default (0, 1)) and cut to the cube of side ``size`` [m].

    For ``alpha_deg`` = 0 or 90 with ``size = 2 n radius`` this is the n^3 lattice.
    ``layers``: number of layers along the third axis (default ``n``, the cube). The
    cut does not depend on that axis and, with no diagonal bonds, its beams stay
    undeformed in a test loaded in the plane, so a slab of one layer is the cube's
    response per layer at ``n^2`` instead of ``n^3`` elements (used for size studies).
    """
    a, b = plane
    perm = [a, b, 3 - a - b]  # canonical axes (rotation about the third) -> world and material axes
    lat = _rotated_cut_about_z(size, radius, alpha_deg, cut, layers)
    pos = np.empty_like(lat.position)
    pos[:, perm] = lat.position
    return Lattice(pos, lat.radius, lat.bond_pairs, np.asarray(perm)[lat.bond_axis], plane_rotation(a, b, alpha_deg))


def _rotated_cut_about_z(size: float, radius: float, alpha_deg: float, cut: str, layers: int | None) -> Lattice:
    """``rotated_cut_lattice`` in the plane (0, 1)."""
    if cut not in ("centre", "inside"):
        raise ValueError("cut must be 'centre' or 'inside'")
    spacing = 2.0 * radius
    half = size / 2.0
    rot = rotation_z(alpha_deg)
    n = int(round(size / spacing))
    # in-plane layers enough to cover the rotated box; same parity as n so that
    # the grid contains the origin-centred n x n lattice at alpha = 0
    m = n + 2 * (int(np.ceil((np.sqrt(2.0) - 1.0) * size / (2.0 * spacing))) + 1)
    gxy = (np.arange(m) - (m - 1) / 2.0) * spacing
    nz = n if layers is None else int(layers)
    if nz < 1:
        raise ValueError("layers must be at least 1")
    gz = (np.arange(nz) - (nz - 1) / 2.0) * spacing
    x, y, z = np.meshgrid(gxy, gxy, gz, indexing="ij")
    local = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    pos = local @ rot.T
    margin = 0.0 if cut == "centre" else radius
    eps = 1e-9 * size
    keep = np.all(np.abs(pos[:, :2]) <= half - margin + eps, axis=1)
    index = np.full(keep.size, -1, dtype=np.int64)
    index[keep] = np.arange(keep.sum())
    pairs, axis = _lattice_bonds(index.reshape(m, m, nz))
    return Lattice(pos[keep], np.full(int(keep.sum()), radius), pairs, axis, rot)

"""Orientation laws: bond Young's modulus from bond direction (docs/method.md §5).

A bond's direction, expressed in the material frame ``(i, j, k)``, is folded
into the first octant: direction cosines ``u = (u_i, u_j, u_k) >= 0``,
``theta = acos(u_i)`` from the ``i`` axis, ``phi = atan2(u_k, u_j)`` in the
``(j, k)`` plane from ``j``, both in [0, 90] degrees (``phi = 0`` along ``i``,
where it is undefined).

The paper's laws interpolate three per-axis values (the bond moduli, or the
bond radius ratios of direction-dependent sections). A user-defined law is a
table on the grid of folded angles, interpolated bilinearly in
``(theta_deg, phi_deg)`` and clamped to the grid's ends (``table_value``):
bilinear because it is exact for any law of the form ``a + b theta + c phi + d
theta phi`` (the paper's linear law among them), continuous, and keeps every
interpolated value between the nodes' values (so positive tables stay
positive); it reproduces any other law at the nodes, and non-monotonic laws
are simply non-monotonic tables.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from orthodem.paper import LAWS


def direction_cosines(branch: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Folded direction cosines (B, 3) of branch vectors ``branch`` (B, 3) [m].

    frame: (3, 3) rotation whose columns are the material axes i, j, k in world axes.
    """
    u = np.abs(branch @ frame)
    u /= np.sqrt(np.einsum("ij,ij->i", u, u))[:, None]  # faster than linalg.norm (docs/internals/kernels.md)
    return np.clip(u, 0.0, 1.0, out=u)


def folded_angles(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Folded angles ``theta`` (from ``i``) and ``phi`` (in the (j, k) plane from ``j``),
    each (B,) [rad] in [0, pi/2], of folded direction cosines ``u`` (B, 3)."""
    return np.arccos(u[:, 0]), np.arctan2(u[:, 2], u[:, 1])


class FoldedCosines:
    """Folded direction cosines ``u`` (B, 3) and what the laws read of them, each computed on first
    use and kept: the folded angles (B,) [rad] and Hankinson's squared sines and cosines (B,). Many
    studies of a set share a packing's bonds in a frame but not their moduli: they share one of
    these (``specimens.plan_packed``), and each law reads the same numbers as from ``u`` alone."""

    def __init__(self, u: np.ndarray):
        self.u = u

    @cached_property
    def angles(self) -> tuple[np.ndarray, np.ndarray]:
        """``folded_angles(u)``: theta, phi (B,) [rad]."""
        return folded_angles(self.u)

    @cached_property
    def hankinson_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """sin^2 phi, cos^2 phi, sin^2 theta, cos^2 theta (B,) [1], from the cosines without an angle:
        ``cos^2 theta = u_i^2``, ``sin^2 theta = u_j^2 + u_k^2 = t``, ``cos^2 phi = u_j^2 / t`` and
        ``sin^2 phi = u_k^2 / t`` (along ``i``, ``t = 0``: ``phi = 0`` as ``folded_angles`` reads it).
        The same numbers to round-off as the sines and cosines of ``angles`` (``tests/test_laws.py``),
        without ``arccos``'s loss of digits near the ``i`` axis, and measured faster than forming them
        from the angles (docs/internals/kernels.md#orientation-law-terms)."""
        u2 = self.u * self.u
        t = u2[:, 1] + u2[:, 2]
        across = t > 0.0
        inv_t = np.divide(1.0, t, out=np.zeros_like(t), where=across)
        return u2[:, 2] * inv_t, np.where(across, u2[:, 1] * inv_t, 1.0), t, u2[:, 0]


def law_modulus(u: np.ndarray | FoldedCosines, e_b: tuple[float, float, float], law: str) -> np.ndarray:
    """Bond Young's modulus [Pa] (B,) for folded direction cosines ``u`` (B, 3) (or a
    ``FoldedCosines`` of them, whose angles are then computed once for every call).

    e_b: bond moduli (E_bi, E_bj, E_bk) [Pa]; law: one of ``LAWS``. Any other
    per-axis value interpolates the same way (e.g. radius ratios [1]).
    """
    folded = u if isinstance(u, FoldedCosines) else FoldedCosines(u)
    u = folded.u
    ei, ej, ek = (float(v) for v in e_b)
    if law == "on_off":  # eq. (3): the closest material axis wins
        return np.asarray([ei, ej, ek])[np.argmax(u, axis=1)]
    if law == "hankinson":  # eqs. (4)-(5)
        sin2_phi, cos2_phi, sin2_theta, cos2_theta = folded.hankinson_terms
        ep = ej * ek / (ej * sin2_phi + ek * cos2_phi)
        return ei * ep / (ei * sin2_theta + ep * cos2_theta)
    if law == "linear":  # eq. (6)
        theta, phi = folded.angles
        h = np.pi / 2.0
        return ei + (ej - ei) * theta / h + (ek - ej) * theta * phi / h**2
    if law == "spherical":  # eq. (7) in direction cosines
        return u @ np.asarray([ei, ej, ek])
    raise ValueError(f"law must be one of {LAWS}, not {law!r}")


def _segment(grid: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower node index (B,) and weight (B,) in [0, 1] of ``x`` (B,) on the increasing
    ``grid`` (G,), clamped to its ends; a grid of one node gives index 0, weight 0."""
    if len(grid) == 1:
        return np.zeros(len(x), dtype=np.int64), np.zeros(len(x))
    k = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, len(grid) - 2)
    t = np.clip((x - grid[k]) / (grid[k + 1] - grid[k]), 0.0, 1.0)
    return k, t


def table_value(u: np.ndarray, theta_deg: np.ndarray, phi_deg: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A tabulated law (B,) at folded direction cosines ``u`` (B, 3): bilinear in the
    folded angles [deg], clamped to the grid (module docstring).

    theta_deg: (T,) and phi_deg: (P,), strictly increasing, in [0, 90];
    values: (T, P), e.g. bond moduli [Pa] or radius ratios [1].
    """
    theta_deg, phi_deg = np.asarray(theta_deg, float), np.asarray(phi_deg, float)
    values = np.asarray(values, float)
    if values.shape != (len(theta_deg), len(phi_deg)):
        raise ValueError(f"table values have shape {values.shape}, not ({len(theta_deg)}, {len(phi_deg)})")
    theta, phi = (np.degrees(a) for a in folded_angles(u))
    a, t = _segment(theta_deg, theta)
    b, s = _segment(phi_deg, phi)
    a1, b1 = np.minimum(a + 1, len(theta_deg) - 1), np.minimum(b + 1, len(phi_deg) - 1)
    return ((1 - t) * ((1 - s) * values[a, b] + s * values[a, b1])
            + t * ((1 - s) * values[a1, b] + s * values[a1, b1]))


def in_axis_bond_moduli(target: tuple[float, float, float],
                        radius_ratio: float | tuple[float, float, float] = 1.0) -> tuple[float, float, float]:
    """Eq. (2) for the regular lattice: bond moduli giving target in-axis moduli [Pa].

    Each lattice chain along ``i`` carries the load of a cell of section
    ``(2 r)^2`` through a beam of section ``pi (radius_ratio_i r)^2``, so
    ``E_i = E_bi * pi radius_ratio_i^2 / 4``; radius_ratio: one ratio or one
    per axis (i, j, k).
    """
    ratio = np.broadcast_to(np.asarray(radius_ratio, dtype=float), (3,))
    return tuple(float(e) / (np.pi * float(r) ** 2 / 4.0) for e, r in zip(target, ratio))

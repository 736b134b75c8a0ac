"""Orientation laws: bond Young's modulus from bond direction (method.md §5).

A bond's direction, expressed in the material frame ``(i, j, k)``, is folded
into the first octant: direction cosines ``u = (u_i, u_j, u_k) >= 0``,
``theta = acos(u_i)`` from the ``i`` axis, ``phi = atan2(u_k, u_j)`` in the
``(j, k)`` plane from ``j``.
"""

from __future__ import annotations

import numpy as np

from orthodem.paper import LAWS


def direction_cosines(branch: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Folded direction cosines (B, 3) of branch vectors ``branch`` (B, 3) [m].

    frame: (3, 3) rotation whose columns are the material axes i, j, k in world axes.
    """
    u = branch @ frame
    u = np.abs(u) / np.linalg.norm(u, axis=1, keepdims=True)
    return np.clip(u, 0.0, 1.0)


def law_modulus(u: np.ndarray, e_b: tuple[float, float, float], law: str) -> np.ndarray:
    """Bond Young's modulus [Pa] (B,) for folded direction cosines ``u`` (B, 3).

    e_b: bond moduli (E_bi, E_bj, E_bk) [Pa]; law: one of ``LAWS``.
    """
    ei, ej, ek = (float(v) for v in e_b)
    if law == "on_off":  # eq. (3): the closest material axis wins
        return np.asarray([ei, ej, ek])[np.argmax(u, axis=1)]
    theta = np.arccos(u[:, 0])
    phi = np.arctan2(u[:, 2], u[:, 1])
    if law == "hankinson":  # eqs. (4)-(5)
        ep = ej * ek / (ej * np.sin(phi) ** 2 + ek * np.cos(phi) ** 2)
        return ei * ep / (ei * np.sin(theta) ** 2 + ep * np.cos(theta) ** 2)
    if law == "linear":  # eq. (6)
        h = np.pi / 2.0
        return ei + (ej - ei) * theta / h + (ek - ej) * theta * phi / h**2
    if law == "spherical":  # eq. (7) in direction cosines
        return u @ np.asarray([ei, ej, ek])
    raise ValueError(f"law must be one of {LAWS}, not {law!r}")


def in_axis_bond_moduli(target: tuple[float, float, float], radius_ratio: float = 1.0) -> tuple[float, float, float]:
    """Eq. (2) for the regular lattice: bond moduli giving target in-axis moduli [Pa].

    Each lattice chain along ``i`` carries the load of a cell of section
    ``(2 r)^2`` through a beam of section ``pi (radius_ratio r)^2``, so
    ``E_i = E_bi * pi radius_ratio^2 / 4``.
    """
    factor = np.pi * radius_ratio**2 / 4.0
    return tuple(float(e) / factor for e in target)

"""Small builders shared by the tests (closed-form set-ups, no code under test logic)."""

import numpy as np

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import cubic_lattice
from orthodem.kernels.types import SolverOptions, World
from orthodem.paper import PAPER_BOND_MODULI, PAPER_RADIUS

R = PAPER_RADIUS                    # the paper's element radius [m]
E_PAPER = np.array(PAPER_BOND_MODULI)  # the paper's bond moduli [Pa]


def rotation(axis, angle) -> np.ndarray:
    """(3, 3) rotation matrix by ``angle`` [rad] about ``axis``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def quat_of(axis, angle) -> np.ndarray:
    """Quaternion (x, y, z, w) of the rotation by ``angle`` about ``axis``."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([a * np.sin(angle / 2), [np.cos(angle / 2)]])


def quat_mul(p, q) -> np.ndarray:
    """Hamilton product of quaternions (x, y, z, w), rows broadcast."""
    p, q = np.atleast_2d(p), np.atleast_2d(q)
    pv, pw, qv, qw = p[:, :3], p[:, 3:], q[:, :3], q[:, 3:]
    return np.concatenate([pw * qv + qw * pv + np.cross(pv, qv), pw * qw - np.sum(pv * qv, 1, keepdims=True)], 1)


def free_world(position, radius, pairs, young, damping=0.0, **kw) -> World:
    """A specimen without plates."""
    bonds = build_bonds(position, radius, pairs, young, damping=damping, **kw)
    return World(position, radius, bonds, plates=False, damping=damping)


def lattice_world(n, e_b=E_PAPER, axis=0, strain=0.05, damping=0.2, radius=R) -> World:
    lat = cubic_lattice(n, radius)
    bonds = build_bonds(lat.position, lat.radius, lat.bond_pairs, np.asarray(e_b)[lat.bond_axis], damping=damping)
    return World(lat.position, lat.radius, bonds, axis=axis, strain=strain, damping=damping, frame=lat.frame)


def f64(device, **kw) -> dict:
    """Batch arguments of float64 worlds without the solver's relaxation damping (bond forces alone)."""
    return dict(options=SolverOptions(**{"precision": "float64", "local_damping": 0.0, **kw}), device=device)


__all__ = ["Batch", "SolverOptions", "World", "R", "E_PAPER", "rotation", "quat_of", "quat_mul",
           "free_world", "lattice_world", "f64"]

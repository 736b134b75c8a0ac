"""Fabric of a bond network: how its bond directions are spread.

Two descriptors, both in the material frame ``(i, j, k)``:

- the fabric tensor ``F = <n (x) n>``, the mean over the bonds of the outer
  product of each unit bond direction with itself: symmetric, trace 1,
  ``diag(1/3, 1/3, 1/3)`` for an isotropic network (and exactly so for the
  regular cubic lattice, whose bonds are a third along each axis);
- the axis shares: the fraction of bonds within ``AXIS_CONE_DEG`` = 10 degrees of
  each material axis (``|n . e_a| >= cos 10 deg``). An isotropic network has
  ``1 - cos 10 deg = 1.52 %`` of its bonds in each cone; the lattice 1/3.
"""

from __future__ import annotations

import numpy as np

AXIS_CONE_DEG = 10.0
"""Half-angle [deg] of the cone about each material axis counted by the axis shares."""


def fabric(position: np.ndarray, pairs: np.ndarray, frame: np.ndarray | None = None) -> dict:
    """Fabric of bonds ``pairs`` (B, 2) between elements at ``position`` (N, 3) [m].

    frame: (3, 3) rotation whose columns are the material axes in world axes
    (default identity). Returns ``{"tensor": 3x3 list, "axis_share": [i, j, k]}``
    (module docstring), zeros for a network without bonds.
    """
    frame = np.eye(3) if frame is None else np.asarray(frame, dtype=float)
    branch = position[pairs[:, 1]] - position[pairs[:, 0]]
    if len(branch) == 0:
        return {"tensor": np.zeros((3, 3)).tolist(), "axis_share": [0.0, 0.0, 0.0]}
    n = branch @ frame
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    tensor = np.einsum("ba,bc->ac", n, n) / len(n)
    share = np.count_nonzero(np.abs(n) >= np.cos(np.radians(AXIS_CONE_DEG)), axis=0) / len(n)
    return {"tensor": tensor.tolist(), "axis_share": [float(s) for s in share]}

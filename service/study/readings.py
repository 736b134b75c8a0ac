"""Is a run's reading a modulus? The checks the study applies to a converged run before it
reports its E (method.md §6, eqs. 8-10).

The kernels read ``E = F / (S eps)`` with ``eps`` the regression strain over the
elements out of plate contact. With fewer than two of them, or all in one layer
normal to the load, the regression has no slope: the kernels then read
``eps = 0`` and ``E = 0``, or a slope of rounding noise (a 3-per-side lattice
read E = 0, its 90 deg cut a strain of 1.72). Such a run is not converged to a
modulus, whatever its energies say.
"""

from __future__ import annotations

import math

import numpy as np

from orthodem.kernels.types import World, WorldResult


def strain_set(world: World, res: WorldResult) -> np.ndarray:
    """Mask (N,) of the elements out of plate contact when the run was read (as the kernels decide it)."""
    e = np.zeros(3)
    e[world.axis] = 1.0
    s0 = world.position @ e
    lo, hi0 = float(np.min(s0 - world.radius)), float(np.max(s0 + world.radius))
    hi = hi0 - float(res.history[-1, 1])           # plate_displacement of the last check
    s = res.position @ e
    return (s - world.radius >= lo) & (s + world.radius <= hi)


def reading_problem(world: World, res: WorldResult) -> str | None:
    """Why a converged run's E is not a modulus, or None when it is one."""
    if world.plates and len(res.history) > 0:
        free = strain_set(world, res)
        if free.sum() < 2 or float(np.ptp(world.position[free, world.axis])) < float(world.radius.min()):
            return (f"no modulus: the strain regression had {int(free.sum())} element(s) out of plate contact "
                    f"in fewer than two layers along the load (use a larger specimen)")
    if not math.isfinite(res.E) or res.E <= 0.0:
        return f"no modulus: the run read E = {res.E:.3g} Pa"
    return None

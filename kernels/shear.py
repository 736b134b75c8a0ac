"""The direct shear test: G_ab of a specimen without a fit to an off-axis curve.

Choice (docs/method.md is silent on shear): kinematic uniform boundary conditions
in the plane (a, b). The outer layer of elements on the four faces normal to
``a`` and ``b`` is driven along the pure-shear field
``u = (gamma / 2) (x_b e_a + x_a e_b)`` (``x`` from the specimen's centre,
ramped as the compression plates are, then held); their rotations are free.
The faces normal to the third axis ``c`` are free: in an orthotropic solid
loaded in its (a, b) plane, pure shear leaves ``sigma_cc = 0``, so a free
face is consistent with the uniform state. Why not platens on two faces only
(simple shear with free sides): the free sides carry no shear, and for a cube
of an anisotropic solid the state is far from uniform; why not a periodic
cell: it is not the specimen the compression tests measure.

Reading, from the specimen's interior as the compression test reads its
strain (eqs. 9-10): the elements neither driven nor within one mean radius of
a free face (a one-layer slab keeps its free-face elements) are the interior.

- Strain: ``gamma = cov(x_b, u_a) / var(x_b) + cov(x_a, u_b) / var(x_a)`` over
  the interior (the engineering shear strain of the least-squares affine fit;
  the interior is centred, so ``x_a`` and ``x_b`` are uncorrelated there).
- Stress: the interior virial ``tau = -(1 / V_int) sum_b w_b (d_a f_b + d_b
  f_a) / 2`` over the bonds, ``d`` the chord, ``f`` the force on the bond's j
  end, ``w_b`` = 1 for a bond between interior elements, 1/2 for a bond with
  one interior end, 0 otherwise; ``V_int`` = interior elements x the
  specimen's volume per element (sphere bounds / N). For a lattice each cell
  then counts its two bonds exactly once: the virial is the bulk stress.
- ``G = tau / gamma``; the kernels report it as ``E`` with ``force = tau S``,
  ``S`` the face normal to ``b`` (extent_a x extent_c), so that the
  certificate's residual is the interior's out-of-balance force over the
  shear force a face carries.

On the regular lattice the interior state is the affine shear plus one
rotation per sphere (tests/test_shear_modulus.py): ``G`` is the closed form
``(3 pi / 16) E_bi E_bj / (E_bi + E_bj)`` up to the boundary layer the
driven elements' missing neighbours leave.
"""

from __future__ import annotations

import numpy as np

from .types import ROLE_DRIVEN, ROLE_INTERIOR, ROLE_SURFACE


def shear_roles(position: np.ndarray, radius: np.ndarray, a: int, b: int, lo: np.ndarray,
                hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roles (N,) and the driven elements' displacement per unit shear strain (N, 3) [m]
    of a shear test in the plane of world axes ``a`` and ``b``; ``lo``, ``hi`` (3,) [m]: the
    corners of the spheres' bounding box (``build.bounds``)."""
    center = 0.5 * (lo + hi)
    layer = radius.mean()
    near_lo, near_hi = position - radius[:, None] - lo, hi - position - radius[:, None]
    near = np.minimum(near_lo, near_hi) < 0.5 * layer           # the outer layer of a face
    c = 3 - a - b
    role = np.full(len(radius), ROLE_INTERIOR)
    if hi[c] - lo[c] > 4.0 * layer:                              # not a one-layer slab
        role[near[:, c]] = ROLE_SURFACE
    driven = near[:, a] | near[:, b]
    role[driven] = ROLE_DRIVEN
    x = position - center
    drive = np.zeros_like(position)
    drive[driven, a] = 0.5 * x[driven, b]
    drive[driven, b] = 0.5 * x[driven, a]
    return role, drive

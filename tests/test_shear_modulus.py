"""The shear modulus G_ij fitted to a regular lattice's off-axis curve (issue 7)
against a closed form.

Closed form (infinite simple cubic lattice, small strain). Under a shear strain
``gamma`` of the (i, j) plane every sphere follows the affine field
``u = gamma/2 (x_j, x_i)`` and all spheres turn by the same ``theta`` (the
lattice is a Bravais lattice: every sphere sees the same neighbourhood, so this
is exact). An i-bond's chord turns by ``+gamma/2``, a j-bond's by ``-gamma/2``;
both of its ends turn by ``theta`` relative to the world, hence by
``theta -/+ gamma/2`` relative to the chord. A beam with equal end rotations
``t`` stores ``U = (2 E I / L)(t^2 + t t + t^2) = 6 E I t^2 / L``, so per cell of
volume ``L^3``

    U = 6 I / L [E_bi (theta - gamma/2)^2 + E_bj (theta + gamma/2)^2]

minimised at ``theta = gamma/2 (E_bi - E_bj) / (E_bi + E_bj)``:
``U = 6 I gamma^2 E_bi E_bj / (L (E_bi + E_bj))``. With ``U / L^3 = G gamma^2 / 2``,
``I = pi r^4 / 4`` and ``L = 2 r`` (beam radius = element radius):

    G_ij = 12 I / L^4 * E_bi E_bj / (E_bi + E_bj) = (3 pi / 16) E_bi E_bj / (E_bi + E_bj).

A finite specimen is softer off-axis: the jagged faces cut by the box leave
elements with one or two bonds and the section from the sphere bounds includes
them, a layer of a few spacings. Measured G_fit / G_ij for E_b = (10, 5, 1) MPa
at the paper's 5 % strain and angles, rigid plates, rotation suppressed (the
default): 0.879 (n = 21), 0.949 (n = 41), 0.981 (n = 61) spheres per side
(with the penalty plates of the paper's code 0.835 and 0.918 for n = 21, 41).
So CI checks that the fit approaches the closed form from below as the cut
grows, n = 41 within 6 %, and the slow suite that n = 61 is within 2 %
(issue 7; the direct shear test of issue 15 measures G without a fit). The
off-axis curves are of one-layer slabs: the cut does not depend on Z and,
without diagonal bonds, the Z beams of a test loaded in the X-Y plane stay
undeformed, so a slab is the cube per layer (tested below).

At the paper's bond moduli (E_bi / E_bj = 20) the 5 % plate strain is not small
off-axis: the shear strain turns the material axes by degrees during the test
(E(10 deg) of a 21-sphere slab is 0.68 of the small-strain law at 5 % strain,
0.92 at 0.5 %), so the ratio 2 used here keeps the test in the linear regime.
"""

import numpy as np
import pytest

from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import rotated_cut_lattice
from orthodem.paper import PAPER_ANGLES
from orthodem.service.study.analysis import orthotropic_fit
from tests.helpers import Batch, R, SolverOptions, World

E_B = np.array([1.0e7, 5.0e6, 1.0e6])   # [Pa]; E_bi / E_bj = 2
G_RTOL = 0.02                            # issue 7: within 2 % of the closed form (n = 61, slow)
G_CI_RTOL = 0.06                         # n = 41 (measured 5.1 % below)
SLAB_RTOL = 2e-3                         # slab against cube: same response per layer


def closed_form_shear_modulus(e_bi: float, e_bj: float) -> float:
    """G_ij [Pa] of the infinite lattice (module docstring)."""
    return 3.0 * np.pi / 16.0 * e_bi * e_bj / (e_bi + e_bj)


def _off_axis_world(n: int, alpha: float, layers: int | None = 1) -> World:
    lat = rotated_cut_lattice(n * 2 * R, R, alpha, layers=layers)
    bonds = build_bonds(lat.position, lat.radius, lat.bond_pairs, E_B[lat.bond_axis])
    return World(lat.position, lat.radius, bonds, axis=0, frame=lat.frame)


def _fitted_shear_modulus(n: int, device: str) -> float:
    res = Batch([_off_axis_world(n, a) for a in PAPER_ANGLES], SolverOptions(), device=device).run()
    assert all(r.converged for r in res)
    e = np.array([r.E for r in res])
    # the ends are the in-axis moduli of eq. 2 (E_b pi / 4): the slab cuts are exact there
    np.testing.assert_allclose(e[[0, -1]], E_B[:2] * np.pi / 4, rtol=2e-3)
    return orthotropic_fit(PAPER_ANGLES, e, nu_ij=0.0)["G"]


def test_slab_is_the_cube_per_layer(device):
    worlds = [_off_axis_world(11, 30.0, layers=None), _off_axis_world(11, 30.0, layers=1)]
    cube, slab = Batch(worlds, SolverOptions(), device=device).run()
    assert cube.converged and slab.converged
    assert len(worlds[0].radius) == 11 * len(worlds[1].radius)
    assert slab.E == pytest.approx(cube.E, rel=SLAB_RTOL)


def test_fitted_shear_modulus_approaches_the_closed_form(device):
    g_closed = closed_form_shear_modulus(E_B[0], E_B[1])
    g21, g41 = _fitted_shear_modulus(21, device), _fitted_shear_modulus(41, device)
    print(f"G_fit/G_closed: n=21 {g21 / g_closed:.4f}, n=41 {g41 / g_closed:.4f}")
    assert g21 < g41 < g_closed   # the finite specimens are softer, less so the larger
    assert g41 == pytest.approx(g_closed, rel=G_CI_RTOL)


@pytest.mark.slow
def test_fitted_shear_modulus_of_a_large_cut_is_the_closed_form(device):
    g61 = _fitted_shear_modulus(61, device)
    assert g61 == pytest.approx(closed_form_shear_modulus(E_B[0], E_B[1]), rel=G_RTOL)

"""Orientation laws (method.md §5) at axes, diagonals and symmetric directions.

Expected values are computed by hand from eqs. (3)-(7) with E_b = (100, 5, 1) MPa.
"""

import numpy as np
import pytest

from orthodem.kernels.lattice import rotation_z
from orthodem.kernels.laws import FoldedCosines, direction_cosines, law_modulus

EB = (100e6, 5e6, 1e6)
LAWS = ["on_off", "hankinson", "linear", "spherical"]
DIAG_IJ = np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2)
DIAG_IJK = np.array([[1.0, 1.0, 1.0]]) / np.sqrt(3)
# hand values [MPa]: at (1,1,0)/sqrt2 and (1,1,1)/sqrt3
EXPECTED = {
    "hankinson": (2 * 100 * 5 / 105, 2.4793388),        # 9.5238; Ep = 5/3, theta = 54.7356 deg
    "linear": (52.5, 41.0071755),                        # 100 - 95/2; 100 - 95 t + (-4) t p, t = 0.60817, p = 0.5
    "spherical": (105 / np.sqrt(2), 106 / np.sqrt(3)),   # 74.2462; 61.1991
}


@pytest.mark.parametrize("law", LAWS)
def test_material_axes_give_the_bond_moduli(law):
    u = direction_cosines(np.eye(3), np.eye(3))
    np.testing.assert_allclose(law_modulus(u, EB, law), EB, rtol=1e-12)


@pytest.mark.parametrize("law", ["hankinson", "linear", "spherical"])
def test_diagonals(law):
    e_ij = law_modulus(direction_cosines(DIAG_IJ, np.eye(3)), EB, law)[0]
    e_ijk = law_modulus(direction_cosines(DIAG_IJK, np.eye(3)), EB, law)[0]
    assert e_ij / 1e6 == pytest.approx(EXPECTED[law][0], rel=1e-7)
    assert e_ijk / 1e6 == pytest.approx(EXPECTED[law][1], rel=1e-7)


def test_on_off_picks_the_closest_axis():
    branch = np.array([[0.9, 0.3, 0.1], [0.2, -0.8, 0.3], [0.1, 0.2, -0.95], [-0.6, 0.5, 0.4]])
    np.testing.assert_array_equal(law_modulus(direction_cosines(branch, np.eye(3)), EB, "on_off"),
                                  [100e6, 5e6, 1e6, 100e6])


@pytest.mark.parametrize("law", LAWS)
def test_folding_into_the_first_octant(law, rng):
    d = rng.normal(size=(50, 3))
    signs = rng.choice([-1.0, 1.0], size=(50, 3))
    a = law_modulus(direction_cosines(d, np.eye(3)), EB, law)
    b = law_modulus(direction_cosines(d * signs, np.eye(3)), EB, law)
    np.testing.assert_allclose(a, b, rtol=1e-12)
    np.testing.assert_allclose(law_modulus(direction_cosines(-d, np.eye(3)), EB, law), a, rtol=1e-12)


def test_rotated_frame_moves_the_stiff_axis():
    """With the frame rotated by 30 deg about Z, a bond along (cos 30, sin 30, 0) is along i."""
    frame = rotation_z(30.0)
    branch = np.array([[np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0], [1.0, 0.0, 0.0]])
    u = direction_cosines(branch, frame)
    np.testing.assert_allclose(u[0], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(u[1], [np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0], atol=1e-12)
    assert law_modulus(u, EB, "spherical")[1] == pytest.approx(100e6 * np.cos(np.pi / 6) + 5e6 * 0.5)


def test_unknown_law_is_refused():
    with pytest.raises(ValueError, match="law"):
        law_modulus(np.eye(3), EB, "cubic")


def test_folded_cosines_shared_by_the_laws_read_as_alone(rng):
    """One ``FoldedCosines`` read by every law in turn (as the studies of a set share a packing's
    bonds, ``specimens.memo``) gives each law the same numbers, bit for bit, as the cosines alone,
    and computes the folded angles once."""
    u = direction_cosines(rng.normal(size=(500, 3)), np.eye(3))
    shared = FoldedCosines(u)
    e_b = (12e9, 0.9e9, 0.5e9)
    for law in ("hankinson", "linear", "on_off", "spherical", "hankinson"):
        np.testing.assert_array_equal(law_modulus(shared, e_b, law), law_modulus(u.copy(), e_b, law))
    theta = shared.angles[0]
    law_modulus(shared, (1.0, 2.0, 3.0), "linear")
    assert shared.angles[0] is theta


def test_hankinson_terms_are_the_sines_and_cosines_of_the_folded_angles(rng):
    """The squared sines and cosines formed from the cosines alone equal those of the angles read by
    ``arccos`` and ``arctan2`` (an independent route), at random directions and along each axis."""
    u = direction_cosines(np.vstack([rng.normal(size=(2000, 3)), np.eye(3)]), np.eye(3))
    theta, phi = np.arccos(u[:, 0]), np.arctan2(u[:, 2], u[:, 1])
    trig = (np.sin(phi) ** 2, np.cos(phi) ** 2, np.sin(theta) ** 2, np.cos(theta) ** 2)
    for got, want in zip(FoldedCosines(u).hankinson_terms, trig):
        np.testing.assert_allclose(got, want, rtol=0, atol=4e-15)

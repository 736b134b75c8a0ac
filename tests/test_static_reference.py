"""Explicit DEM against the independent linear static solution (tests/reference_static.py)."""

import numpy as np
import pytest

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import rotation_z
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import SolverOptions, World
from orthodem.paper import PAPER_RADIUS
from tests.helpers import E_PAPER, lattice_world
from tests.reference_static import static_modulus

REFERENCE_RTOL = 1e-2      # issue: within 1 %
POISSON_ATOL = 0.02
R = PAPER_RADIUS


def test_static_reference_reproduces_the_lattice_closed_form():
    for axis in range(3):
        assert static_modulus(lattice_world(5, axis=axis))["E"] == pytest.approx(E_PAPER[axis] * np.pi / 4, rel=1e-6)


def test_regular_lattice_dem_matches_static(device):
    worlds = [lattice_world(5, e_b=[4e7, 1e7, 2e6], axis=a, strain=0.002) for a in range(3)]
    res = Batch(worlds, SolverOptions(tolerance=1e-6), device=device).run()
    for w, r in zip(worlds, res):
        assert r.E == pytest.approx(static_modulus(w)["E"], rel=REFERENCE_RTOL)


@pytest.mark.parametrize("law", ["on_off", "hankinson"])
def test_packed_dem_matches_static(device, law):
    """Small strain (0.2 %) and a tight energy tolerance keep the explicit run in the
    linear regime the reference solves; in-axis X, Y, Z and off-axis 30 and 60 deg."""
    pk = pack_specimen(0.003, R, 0.05, 0.654, 4.53, seed=11)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    worlds = []
    for axis, angle in [(0, 0.0), (1, 0.0), (2, 0.0), (0, 30.0), (0, 60.0)]:
        frame = rotation_z(angle)
        young = law_modulus(direction_cosines(branch, frame), E_PAPER, law)
        bonds = build_bonds(pk.position, pk.radius, pk.bond_pairs, young)
        worlds.append(World(pk.position, pk.radius, bonds, axis=axis, strain=0.002, frame=frame))
    res = Batch(worlds, SolverOptions(tolerance=1e-5, mass_damping=0.5), device=device).run()
    for w, r in zip(worlds, res):
        assert r.converged
        ref = static_modulus(w)
        assert r.E == pytest.approx(ref["E"], rel=REFERENCE_RTOL)
        lateral = [(w.axis + 1) % 3, (w.axis + 2) % 3]
        print(law, w.axis, "nu dem", r.poisson, "static", [ref["poisson"][a] for a in lateral])
        for k, a in enumerate(lateral):
            assert r.poisson[k] == pytest.approx(ref["poisson"][a], abs=POISSON_ATOL)

"""Explicit DEM against the independent linear static solution (tests/reference_static.py).

The default solver (rigid unilateral plates, the specimen's rigid rotation
suppressed, a certified converged reading) against the static solution of the
same bond network with rigid unilateral plates (active set) and the same
rotation constraint, at small strain (0.1 %), where the linear reference
holds: small packings in-axis X, Y, Z and off-axis 30 and 60 deg (issue 13:
within 0.5 %), and regular cuts of 11 to 21 spheres at 10 to 80 deg, whose
jagged faces touch the plates at a few asperities (issue 19: within 2 %).
"""

import numpy as np
import pytest

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import rotated_cut_lattice, rotation_z
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import PAPER_OPTIONS, SolverOptions, World
from tests.helpers import E_PAPER, R, lattice_world
from tests.reference_static import static_modulus

PACKED_RTOL = 5e-3      # issue 13: within 0.5 %
CUT_RTOL = 2e-2         # issue 19: regular cuts within 2 %
POISSON_ATOL = 0.02
SMALL_STRAIN = 1e-3


def test_static_reference_reproduces_the_lattice_closed_form():
    """eq. (2) exactly: lattice chains carry the load alone, and their interior strain does not see the
    plates' compliance (rigid or penalty)."""
    for axis in range(3):
        world = lattice_world(5, axis=axis, strain=SMALL_STRAIN)
        for kwargs in ({}, {"contact": "penalty", "rotation": "free"}):
            assert static_modulus(world, **kwargs)["E"] == pytest.approx(E_PAPER[axis] * np.pi / 4, rel=1e-6)


def _packed_worlds(law: str) -> list[World]:
    pk = pack_specimen(0.003, R, 0.05, 0.654, 4.53, seed=11)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    worlds = []
    for axis, angle in [(0, 0.0), (1, 0.0), (2, 0.0), (0, 30.0), (0, 60.0)]:
        frame = rotation_z(angle)
        young = law_modulus(direction_cosines(branch, frame), E_PAPER, law)
        bonds = build_bonds(pk.position, pk.radius, pk.bond_pairs, young)
        worlds.append(World(pk.position, pk.radius, bonds, axis=axis, strain=SMALL_STRAIN, frame=frame))
    return worlds


@pytest.mark.parametrize("law", ["on_off", "hankinson"])
def test_packed_dem_matches_static_rigid_plates(device, law):
    worlds = _packed_worlds(law)
    res = Batch(worlds, SolverOptions(), device=device).run()
    for w, r in zip(worlds, res):
        assert r.converged
        ref = static_modulus(w)
        print(f"{law} axis {w.axis}: E dem/static - 1 = {r.E / ref['E'] - 1:+.5f}, {r.steps} steps")
        assert r.E == pytest.approx(ref["E"], rel=PACKED_RTOL)
        lateral = [(w.axis + 1) % 3, (w.axis + 2) % 3]
        for k, a in enumerate(lateral):
            assert r.poisson[k] == pytest.approx(ref["poisson"][a], abs=POISSON_ATOL)


def test_regular_cuts_match_static_rigid_plates(device):
    """One-layer slabs of rotated cuts (a slab is the cube per layer, tests/test_shear_modulus.py)."""
    worlds = []
    for n, angles in [(11, (10, 50)), (15, (20, 40, 60)), (21, (30, 70, 80))]:
        for a in angles:
            cut = rotated_cut_lattice(n * 2 * R, R, a, layers=1)
            bonds = build_bonds(cut.position, cut.radius, cut.bond_pairs, E_PAPER[cut.bond_axis])
            worlds.append(World(cut.position, cut.radius, bonds, axis=0, strain=SMALL_STRAIN, frame=cut.frame))
    res = Batch(worlds, SolverOptions(), device=device).run()
    for w, r in zip(worlds, res):
        assert r.converged and r.rotation_deg < 1e-6
        ref = static_modulus(w)
        print(f"cut of {len(w.radius)} elements: E dem/static - 1 = {r.E / ref['E'] - 1:+.5f}, "
              f"{ref['touching']} held, {r.steps} steps")
        assert r.E == pytest.approx(ref["E"], rel=CUT_RTOL)


def test_paper_preset_matches_static_penalty_plates(device):
    """The paper's literal method (penalty plates, free specimen) against the static solution with the
    same penalty springs, on a packing in-axis, read tightly converged."""
    worlds = _packed_worlds("on_off")[:3]
    res = Batch(worlds, SolverOptions.preset("paper", tolerance=1e-6, mass_damping=0.5), device=device).run()
    for w, r in zip(worlds, res):
        assert r.converged
        ref = static_modulus(w, contact="penalty", rotation="free", k_contact_factor=PAPER_OPTIONS.contact_stiffness)
        assert r.E == pytest.approx(ref["E"], rel=1e-2)

"""The optional mass-proportional damping gives the default's moduli (method.md §2:
a faster relaxation is welcome if the modulus stays within 0.5 % of the default).
Both read converged (kinetic energy below 1e-6 of the elastic): at 1e-4 either
reading still carries the creep of the soft modes (tests/test_fast_relaxation.py)."""

import numpy as np
import pytest

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import SolverOptions, World
from tests.helpers import E_PAPER, R, lattice_world

OPTION_RTOL = 5e-3


def test_mass_damping_matches_bond_damping(device):
    pk = pack_specimen(0.003, R, 0.05, 0.654, 4.53, seed=5)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    young = law_modulus(direction_cosines(branch, np.eye(3)), E_PAPER, "linear")
    packed = World(pk.position, pk.radius, build_bonds(pk.position, pk.radius, pk.bond_pairs, young), axis=0, strain=0.01)
    worlds = [lattice_world(5, axis=a) for a in range(3)] + [packed]
    default = Batch(worlds, SolverOptions(tolerance=1e-6), device=device).run()
    fast = Batch(worlds, SolverOptions(tolerance=1e-6, mass_damping=0.5), device=device).run()
    for d, f in zip(default, fast):
        assert d.converged and f.converged
        assert f.E == pytest.approx(d.E, rel=OPTION_RTOL)
    print("steps default", [d.steps for d in default], "mass damping", [f.steps for f in fast])

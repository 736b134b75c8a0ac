"""The fast relaxation (``time_step="power"`` with local damping 0.5) gives the default's moduli
(method.md §2: within 0.5 %) on every case of the regular and packed suites,
with far fewer steps.

Both run to a tight kinetic-energy tolerance (1e-6): at the method's 1e-4 the
soft modes of a small packing still creep when the energy criterion is met,
which leaves up to about 1 % in the regression strain of *either* time step
(measured: the plate forces agree to 0.03 %, the touched sets are the same, the
strain differs); converged, the two agree to 0.07 % (3 mm packings)."""

import pytest

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import rotated_cut_lattice, rotation_z
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import SolverOptions, World
from tests.helpers import E_PAPER, R, lattice_world

OPTION_RTOL = 5e-3   # method.md §2
CONVERGED = 1e-6
FAST = SolverOptions(tolerance=CONVERGED, time_step="power", local_damping=0.5)


def suite() -> tuple[list[str], list[World]]:
    names, worlds = [], []
    for a in range(3):
        names.append(f"regular {'xyz'[a]}")
        worlds.append(lattice_world(5, axis=a, strain=0.002))
    # a small rotated cut needs the full 5 % to seat its jagged faces (at 0.2 % it tips out of the plates)
    cut = rotated_cut_lattice(12 * R, R, 45.0, "centre")
    names.append("regular 45 deg")
    worlds.append(World(cut.position, cut.radius, build_bonds(cut.position, cut.radius, cut.bond_pairs,
                                                              E_PAPER[cut.bond_axis]), axis=0, strain=0.05, frame=cut.frame))
    pk = pack_specimen(0.002, R, 0.05, 0.654, 4.53, seed=5)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    for law in ("on_off", "hankinson", "linear", "spherical"):
        for axis, angle in ((0, 0.0), (1, 0.0), (2, 0.0), (0, 45.0)):
            frame = rotation_z(angle)
            young = law_modulus(direction_cosines(branch, frame), E_PAPER, law)
            names.append(f"packed {law} {'xyz'[axis]} {angle:g} deg")
            worlds.append(World(pk.position, pk.radius, build_bonds(pk.position, pk.radius, pk.bond_pairs, young),
                                axis=axis, strain=0.002, frame=frame))
    return names, worlds


def test_power_time_step_matches_the_default(device):
    names, worlds = suite()
    default = Batch(worlds, SolverOptions(tolerance=CONVERGED), device=device).run()
    fast = Batch(worlds, FAST, device=device).run()
    for name, d, f in zip(names, default, fast):
        print(f"{name:28s} default {d.E:.5g} Pa {d.steps:7d} steps st {d.status} | fast {100 * (f.E / d.E - 1):+.3f} % {f.steps:6d} steps")
        assert f.converged, name
        assert f.E == pytest.approx(d.E, rel=OPTION_RTOL), name
    assert sum(f.steps for f in fast) * 10 < sum(d.steps for d in default)

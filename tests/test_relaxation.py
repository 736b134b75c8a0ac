"""The default solver reads the converged modulus, whatever its numerical devices (issue 13: to 0.2 %).

On the CI suite (regular lattice in-axis X, Y, Z; a 45 deg regular cut; a 2 mm
packing x 4 laws x X, Y, Z, 45 deg), each against the default solver run to a
tight reference (kinetic/elastic energy below 1e-9, out-of-balance force below
1e-6 of the plate force, E still within 1e-7 over a first-mode period):

- the default certificate itself (KE/E < 1e-6, residual < 1e-3, e_change < 1e-4);
- half the time step (``safety`` 0.45);
- the paper's relaxation (the Gershgorin step, bond damping alone) and
  Cundall's local damping instead of the default mass-proportional one, both
  read at the default certificate;
- the plate ramped from rest instead of the default's affine start;
- the mass drag held at its set-up value instead of lowered for a creeping mode (``adapted_drag``);
- the plate penalty: the paper's penalty contact tends to the rigid plates as
  its stiffness grows (the rigid plates are its limit, without a stiffness).
"""

import math

import numpy as np
import pytest

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds, element_mass
from orthodem.kernels.build import world_setup
from orthodem.kernels.lattice import rotated_cut_lattice, rotation_z
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import SolverOptions, World
from orthodem.paper import LAWS
from tests.helpers import E_PAPER, R, lattice_world

DEVICE_RTOL = 2e-3       # issue 13: independent of numerical devices to 0.2 %
TIGHT = SolverOptions(tolerance=1e-9, residual_tol=1e-6, e_change_tol=1e-7)


def suite() -> tuple[list[str], list[World]]:
    names, worlds = [], []
    for a in range(3):
        names.append(f"regular {'xyz'[a]}")
        worlds.append(lattice_world(5, axis=a, strain=0.002))
    cut = rotated_cut_lattice(12 * R, R, 45.0, "centre")
    names.append("regular 45 deg")
    worlds.append(World(cut.position, cut.radius, build_bonds(cut.position, cut.radius, cut.bond_pairs,
                                                              E_PAPER[cut.bond_axis]), axis=0, strain=0.05, frame=cut.frame))
    pk = pack_specimen(0.002, R, 0.05, 0.654, 4.53, seed=5)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    for law in LAWS:
        for axis, angle in ((0, 0.0), (1, 0.0), (2, 0.0), (0, 45.0)):
            frame = rotation_z(angle)
            young = law_modulus(direction_cosines(branch, frame), E_PAPER, law)
            names.append(f"packed {law} {'xyz'[axis]} {angle:g} deg")
            worlds.append(World(pk.position, pk.radius, build_bonds(pk.position, pk.radius, pk.bond_pairs, young),
                                axis=axis, strain=0.002, frame=frame))
    return names, worlds


@pytest.fixture(scope="module")
def reference(device):
    names, worlds = suite()
    tight = Batch(worlds, TIGHT, device=device).run()
    assert all(r.converged for r in tight)
    return names, worlds, tight


@pytest.mark.parametrize("label, options", [
    ("default", SolverOptions()),
    ("fixed drag", SolverOptions(mass_damping_adaptive=False)),
    ("half step", SolverOptions(safety=0.45)),
    ("paper relaxation", SolverOptions(time_step="bound", local_damping=0.0, max_steps=400_000)),
    ("local damping", SolverOptions(local_damping=0.5, mass_damping=0.0)),
    ("ramp start", SolverOptions(start="ramp")),
])
def test_reading_does_not_depend_on_numerical_devices(device, reference, label, options):
    names, worlds, tight = reference
    res = Batch(worlds, options, device=device).run()
    worst = max(abs(r.E / t.E - 1) for r, t in zip(res, tight))
    print(f"{label}: max |E/E_tight - 1| = {worst:.2e}, steps {sum(r.steps for r in res)} "
          f"(tight {sum(t.steps for t in tight)})")
    for name, r, t in zip(names, res, tight):
        assert r.converged, name
        assert r.E == pytest.approx(t.E, rel=DEVICE_RTOL), name


def test_penalty_plates_tend_to_the_rigid_plates(device):
    """The paper's penalty (k_c = the stiffest bond's E S / L0) reads this 2 mm packing 13 % soft along X
    (measured; 7 % on an earlier packing); a stiffer penalty comes closer to the rigid plates as 1/k
    (13.3, 5.1, 1.7, 0.59 % at x1, x3, x10, x30), and its limit, E(10) and E(30) extrapolated as
    E_inf - c/k, is the rigid plates' reading."""
    worlds = suite()[1][4:8]  # the on-off packing X, Y, Z, 45 deg
    rigid = Batch(worlds, SolverOptions(), device=device).run()
    gaps, moduli = [], []
    for k in (1.0, 3.0, 10.0, 30.0):
        soft = Batch(worlds, SolverOptions(contact="penalty", contact_stiffness=k), device=device).run()
        assert all(s.converged for s in soft)
        gaps.append(max(abs(s.E / r.E - 1) for s, r in zip(soft, rigid)))
        moduli.append([s.E for s in soft])
    print("penalty x1, x3, x10, x30 against rigid:", [f"{g:.2e}" for g in gaps])
    assert all(a > 2.0 * b for a, b in zip(gaps, gaps[1:])) and gaps[0] > 0.02
    for e10, e30, r in zip(moduli[2], moduli[3], rigid):
        # within the devices' tolerance: each read is certified to about 0.02 %, the extrapolation
        # weighs them 1.5 and 0.5, and the 1/k^2 term left is about 0.05 % at x10 (measured 0.11 %)
        assert (30.0 * e30 - 10.0 * e10) / 20.0 == pytest.approx(r.E, rel=DEVICE_RTOL)


def test_the_mass_damping_is_tuned_to_the_slowest_axial_mode():
    """The default drag ``c = 2 zeta omega_1`` takes omega_1 of the specimen's slowest axial mode
    whatever the load axis: for a 5^3 lattice (E_b 100 / 5 / 1 MPa) the period along Z,
    ``2 L / sqrt(E_z / rho)`` with the affine estimate E_z = E_bk pi / 4 x 4 / 5 (eq. 2 with the
    n - 1 = 4 bonds of a chain over its n = 5 diameters) and rho the spheres' mass over the cube,
    for loads along X and along Z alike."""
    opt = SolverOptions()
    worlds = [lattice_world(5, axis=0), lattice_world(5, axis=2)]
    drag = world_setup(worlds, opt, bound_step=False).drag
    side = 5 * 2 * R
    rho = element_mass(worlds[0].radius, worlds[0].density)[0].sum() / side**3
    period = 2.0 * side / math.sqrt(E_PAPER[2] * math.pi / 4 * 4 / 5 / rho)
    np.testing.assert_allclose(drag, 2.0 * opt.mass_damping * 2.0 * math.pi / period, rtol=1e-9)

"""The power-iteration time step (``time_step="power"``, kernels/spectrum.py):
omega_max against the largest eigenvalue of the independently assembled
stiffness (tests/reference_static.py, scipy eigsh), and the Verlet stability
limit omega dt = 2 it implies."""

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds, element_mass
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import SolverOptions, World
from orthodem.paper import PAPER_RADIUS
from tests.helpers import lattice_world
from tests.reference_static import stiffness_matrix

OMEGA_RTOL = 5e-3   # the Rayleigh quotient after 100 iterations approaches lambda_max from below
R = PAPER_RADIUS


def reference_omega(world: World, penalty: bool) -> float:
    """sqrt(lambda_max(M^-1/2 K M^-1/2)) of the bonds, plus the penalty plates' bound k_c / m_min
    (rigid plates are a constraint: they add no stiffness)."""
    mass, inertia = element_mass(world.radius, world.density)
    scale = 1.0 / np.sqrt(np.stack([mass] * 3 + [inertia] * 3, 1).ravel())
    a = sp.diags(scale) @ stiffness_matrix(world) @ sp.diags(scale)
    lam = spla.eigsh(a, k=1, which="LA", return_eigenvectors=False, tol=1e-10)[0]
    kc = world.bonds.stiff[:, 0].max() if world.plates and penalty else 0.0
    return float(np.sqrt(lam + kc / mass.min()))


def packed_world(size=0.002, seed=3, plates=True) -> World:
    pk = pack_specimen(size, R, 0.05, 0.654, 4.53, seed=seed)
    young = np.where(np.arange(len(pk.bond_pairs)) % 3 == 0, 1e8, 5e6)  # two bond stiffnesses, mixed
    bonds = build_bonds(pk.position, pk.radius, pk.bond_pairs, young)
    return World(pk.position, pk.radius, bonds, axis=1, plates=plates)


@pytest.mark.parametrize("contact", ["rigid", "penalty"])
def test_power_omega_matches_eigsh(device, contact):
    worlds = [lattice_world(5), lattice_world(4, e_b=[2e7, 3e7, 1e6], axis=2), packed_world()]
    undamped = dict(local_damping=0.0, contact=contact)
    batch = Batch(worlds, SolverOptions(time_step="power", **undamped), device=device)
    for w, omega in zip(worlds, batch.model.omega_max):
        ref = reference_omega(w, contact == "penalty")
        assert ref * (1 - OMEGA_RTOL) <= omega <= ref * (1 + 1e-6)
    # damping ratio of the top mode: eta-like, far below the bound's max(beta) omega / 2
    assert np.all((batch.model.zeta_max > 0.05) & (batch.model.zeta_max < 0.5))
    bound = Batch(worlds, SolverOptions(time_step="bound", **undamped), device=device)
    assert np.all(batch.dt > 10 * bound.dt)


def test_power_step_is_the_verlet_stability_limit(device):
    """Undamped free specimen from random velocities: bounded energy at 0.95 of
    2 / omega_max, blow-up at 1.05 of it."""
    w = packed_world(plates=False)
    w.bonds = build_bonds(w.position, w.radius, w.bonds.pairs, w.bonds.young, damping=0.0)
    probe = Batch([w], SolverOptions(time_step="power", safety=1.0, local_damping=0.0), device=device)
    limit = 2.0 / probe.model.omega_max[0]
    assert probe.dt[0] == pytest.approx(limit, rel=1e-9)  # zeta = 0 without damping
    rng = np.random.default_rng(7)
    n = len(w.radius)
    v0, w0 = 1e-4 * rng.standard_normal((n, 3)), 1e-1 * rng.standard_normal((n, 3))
    growth = {}
    for factor in (0.95, 1.05):
        b = Batch([w], SolverOptions(local_damping=0.0), device=device, dt=factor * limit)
        b.set_state(velocity=v0, angular_velocity=w0)
        e0 = sum(x[0] for x in b.energies())
        b.steps(3000)
        growth[factor] = sum(x[0] for x in b.energies()) / e0
    assert growth[0.95] < 2.0
    assert not growth[1.05] < 1e3  # NaN counts as blown up


def test_power_step_does_not_depend_on_the_batch(device):
    a, b = lattice_world(4), packed_world()
    alone = Batch([b], SolverOptions(time_step="power"), device=device).dt[0]
    together = Batch([a, b], SolverOptions(time_step="power"), device=device).dt[1]
    assert together == pytest.approx(alone, rel=1e-9)  # CUDA sums by atomics: round-off only


def test_worlds_with_the_same_bonds_share_one_estimate(device):
    """Loads along X and Y of one specimen (the same bonds) are estimated once, the other world held off
    the launches: every world still gets its own step, as alone (the penalty plates' k_c / m_min too),
    and a specimen with other bonds is estimated for itself."""
    from orthodem.kernels.spectrum import spectrum_representatives

    b = packed_world()
    x, y, lattice = replace(b, axis=0), replace(b, axis=1), lattice_world(4)
    assert spectrum_representatives([x, lattice, y]).tolist() == [0, 1, 0]
    for options in (SolverOptions(time_step="power"), SolverOptions(time_step="power", contact="penalty")):
        together = Batch([x, lattice, y], options, device=device)
        alone = [Batch([w], options, device=device) for w in (x, lattice, y)]
        np.testing.assert_allclose(together.dt, [a.dt[0] for a in alone], rtol=1e-9)
        np.testing.assert_allclose(together.model.omega_max, [a.model.omega_max[0] for a in alone], rtol=1e-9)
        np.testing.assert_allclose(together.model.omega_max[[0, 2]], reference_omega(b, options.contact == "penalty"),
                                   rtol=OMEGA_RTOL)

"""Total energy is conserved by the undamped integrator (method.md §2-3)."""

import numpy as np

from orthodem.kernels.bonds import stable_time_step
from orthodem.kernels.lattice import cubic_lattice
from tests.helpers import Batch, R, f64, free_world

ENERGY_RTOL = 1e-6


def test_energy_conserved_without_damping(device, rng):
    lat = cubic_lattice(3, R)
    e_b = np.array([1e8, 5e6, 1e6])[lat.bond_axis]
    world = free_world(lat.position, lat.radius, lat.bond_pairs, e_b, damping=0.0)
    # a small step: velocity Verlet's energy error is O((omega dt)^2)
    dt = stable_time_step(lat.radius, 1000.0, world.bonds, 0.0, safety=0.002)
    batch = Batch([world], dt=dt, **f64(device))
    n = len(lat.radius)
    v = rng.normal(scale=1e-4, size=(n, 3))
    w = rng.normal(scale=1e-4 / R, size=(n, 3))
    v -= v.mean(0)
    batch.set_state(velocity=v, angular_velocity=w)
    batch.evaluate_forces()
    ke0, pe0 = batch.energies()
    total0 = ke0[0] + pe0[0]
    worst = 0.0
    exchanged = 0.0
    for _ in range(10):
        batch.steps(100)
        ke, pe = batch.energies()
        worst = max(worst, abs(ke[0] + pe[0] - total0) / total0)
        exchanged = max(exchanged, pe[0] / total0)
    assert exchanged > 0.05, "the test must move energy between kinetic and elastic"
    print(f"worst relative energy error {worst:.2e}, elastic share {exchanged:.2f}")
    assert worst < ENERGY_RTOL

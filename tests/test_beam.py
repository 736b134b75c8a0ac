"""One beam bond against the closed-form beam (method.md §2), in float64.

Element i stays at its initial pose (clamped); element j is put at the
closed-form equilibrium pose of a load and the bond's force and torque on j
must balance that load. Amplitudes are tiny (1e-7 of L0) so that second-order
terms of the co-rotational beam stay below the 1e-6 tolerance.
"""

import dataclasses

import numpy as np
import pytest

from orthodem.kernels.bonds import build_bonds
from tests.helpers import Batch, R, f64, free_world, quat_mul, quat_of, rotation

CLOSED_FORM_RTOL = 1e-6
SWAP_RTOL = 1e-9
E, NU = 1.0e8, 0.3
N0 = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)   # a general bond direction
T0 = np.cross(N0, [1.0, 0.0, 0.0])
T0 /= np.linalg.norm(T0)                         # a unit vector across the bond
L0 = 2 * R
RB = R
I_B = np.pi * RB**4 / 4
S_B = np.pi * RB**2
G = E / (2 * (1 + NU))
J = 2 * I_B


def one_bond(device, order=(0, 1)):
    pos = np.array([[0.0, 0.0, 0.0], L0 * N0]) + 1e-3
    world = free_world(pos, np.array([R, R]), np.array([order]), E, poisson=NU)
    return Batch([world], **f64(device)), pos


def load_on_j(batch, pos, dx=np.zeros(3), rot_axis=None, angle=0.0):
    """Bond force and torque on element j with j displaced by dx and rotated."""
    p = pos.copy()
    p[1] += dx
    q = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    if rot_axis is not None:
        q[1] = quat_of(rot_axis, angle)
    batch.set_state(position=p, quaternion=q)
    f, t = batch.evaluate_forces()
    return f[1], t[1], f[0], t[0]


def test_cantilever_tip_deflection_and_rotation(device):
    batch, pos = one_bond(device)
    delta = 1e-7 * L0
    P = 3 * E * I_B * delta / L0**3                   # delta = P L^3 / (3 E I)
    theta = P * L0**2 / (2 * E * I_B)                 # theta = P L^2 / (2 E I)
    f_j, t_j, _, _ = load_on_j(batch, pos, dx=delta * T0, rot_axis=np.cross(N0, T0), angle=theta)
    np.testing.assert_allclose(f_j, -P * T0, rtol=0, atol=CLOSED_FORM_RTOL * P)
    assert np.linalg.norm(t_j) < CLOSED_FORM_RTOL * P * L0


def test_cantilever_under_end_moment(device):
    batch, pos = one_bond(device)
    M = 1e-7 * E * I_B / L0
    theta, delta = M * L0 / (E * I_B), M * L0**2 / (2 * E * I_B)
    axis = np.cross(N0, T0)
    f_j, t_j, _, _ = load_on_j(batch, pos, dx=delta * T0, rot_axis=axis, angle=theta)
    assert np.linalg.norm(f_j) < CLOSED_FORM_RTOL * M / L0
    np.testing.assert_allclose(t_j, -M * axis, rtol=0, atol=CLOSED_FORM_RTOL * M)


def test_axial_spring(device):
    batch, pos = one_bond(device)
    P = 1e-7 * E * S_B
    f_j, t_j, f_i, _ = load_on_j(batch, pos, dx=(P * L0 / (E * S_B)) * N0)
    np.testing.assert_allclose(f_j, -P * N0, rtol=0, atol=CLOSED_FORM_RTOL * P)
    np.testing.assert_allclose(f_i, P * N0, rtol=0, atol=CLOSED_FORM_RTOL * P)
    assert np.linalg.norm(t_j) < CLOSED_FORM_RTOL * P * L0


def test_torsion_spring(device):
    batch, pos = one_bond(device)
    T = 1e-7 * G * J / L0
    f_j, t_j, _, t_i = load_on_j(batch, pos, rot_axis=N0, angle=T * L0 / (G * J))
    np.testing.assert_allclose(t_j, -T * N0, rtol=0, atol=CLOSED_FORM_RTOL * T)
    np.testing.assert_allclose(t_i, T * N0, rtol=0, atol=CLOSED_FORM_RTOL * T)
    assert np.linalg.norm(f_j) < CLOSED_FORM_RTOL * T / L0


def test_moment_balance_is_exact(device, rng):
    """(x_j - x_i) x F_j = -(T_i + T_j) at a finite deformation, for angular momentum."""
    batch, pos = one_bond(device)
    p = pos + rng.normal(scale=0.02 * L0, size=pos.shape)
    q = np.stack([quat_of(rng.normal(size=3), 0.03), quat_of(rng.normal(size=3), 0.05)])
    batch.set_state(position=p, quaternion=q)
    f, t = batch.evaluate_forces()
    moment = np.cross(p[1] - p[0], f[1]) + t[0] + t[1]
    scale = np.linalg.norm(f[1]) * L0 + np.linalg.norm(t[0])
    assert np.linalg.norm(moment) < 1e-10 * scale
    np.testing.assert_allclose(f[0], -f[1], rtol=0, atol=1e-12 * np.linalg.norm(f[1]))


def test_swapping_i_and_j_gives_the_same_loads(device, rng):
    """The kernel itself is symmetric: a bond stored as (j, i) loads both elements alike."""
    pos = np.array([[0.0, 0.0, 0.0], L0 * N0]) + 1e-3
    bonds = build_bonds(pos, np.array([R, R]), np.array([[0, 1]]), E, damping=0.2)
    swapped = dataclasses.replace(bonds, pairs=bonds.pairs[:, ::-1].copy(), direction=-bonds.direction)
    p = pos + rng.normal(scale=0.01 * L0, size=pos.shape)
    q = np.stack([quat_of(rng.normal(size=3), 0.02), quat_of(rng.normal(size=3), 0.04)])
    v = rng.normal(scale=0.1, size=(2, 3))
    w = rng.normal(scale=100.0, size=(2, 3))
    loads = []
    for b in (bonds, swapped):
        from orthodem.kernels.batch import World
        batch = Batch([World(pos, np.array([R, R]), b, plates=False)], **f64(device))
        batch.set_state(position=p, quaternion=q, velocity=v, angular_velocity=w)
        loads.append(batch.evaluate_forces())
    for a, b in zip(*loads):
        np.testing.assert_allclose(a, b, rtol=0, atol=SWAP_RTOL * np.abs(a).max())


def test_public_builder_orders_pairs():
    """build_bonds stores every bond with i < j, so input order cannot matter."""
    pos = np.array([[0.0, 0.0, 0.0], L0 * N0, 2 * L0 * N0])
    a = build_bonds(pos, np.full(3, R), np.array([[1, 0], [1, 2]]), E)
    b = build_bonds(pos, np.full(3, R), np.array([[0, 1], [2, 1]]), E)
    assert a.pairs.tolist() == b.pairs.tolist() == [[0, 1], [1, 2]]
    np.testing.assert_array_equal(a.direction, b.direction)


@pytest.mark.parametrize("deformed", [False, True])
def test_rigid_motion_gives_no_force_and_rotates_loads(device, rng, deformed):
    """A rigid rotation + translation of a specimen: no force if unstrained,
    otherwise the same loads rotated (objectivity); rigid velocities are not damped."""
    from orthodem.kernels.lattice import cubic_lattice
    lat = cubic_lattice(3, R)
    world = free_world(lat.position, lat.radius, lat.bond_pairs, E, damping=0.2)
    batch = Batch([world], **f64(device))
    n = len(lat.radius)
    p0 = lat.position.copy()
    q0 = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    if deformed:
        p0 = p0 + rng.normal(scale=1e-3 * L0, size=p0.shape)
        q0 = np.concatenate([quat_of(ax, 1e-3) for ax in rng.normal(size=(n, 3))]).reshape(n, 4)
    batch.set_state(position=p0, quaternion=q0)
    f0, t0 = batch.evaluate_forces()

    axis, angle, shift = np.array([0.3, -0.5, 0.8]), 0.7, np.array([2e-3, -1e-3, 5e-4])
    rot = rotation(axis, angle)
    omega, v0 = np.array([30.0, -50.0, 20.0]), np.array([0.1, 0.2, -0.3])
    p1 = p0 @ rot.T + shift
    batch.set_state(position=p1, quaternion=quat_mul(quat_of(axis, angle), q0),
                    velocity=v0 + np.cross(omega, p1), angular_velocity=np.tile(omega, (n, 1)))
    f1, t1 = batch.evaluate_forces()
    scale_f = E * S_B * 1e-3 if deformed else E * S_B
    scale_t = scale_f * L0
    np.testing.assert_allclose(f1, f0 @ rot.T, rtol=0, atol=1e-9 * scale_f)
    np.testing.assert_allclose(t1, t0 @ rot.T, rtol=0, atol=1e-9 * scale_t)
    if not deformed:
        assert np.abs(f1).max() < 1e-9 * scale_f


def timoshenko_bond(device, kappa):
    from orthodem.kernels.batch import World
    pos = np.array([[0.0, 0.0, 0.0], L0 * N0]) + 1e-3
    bonds = build_bonds(pos, np.array([R, R]), np.array([[0, 1]]), E, poisson=NU, model="timoshenko",
                        shear_coefficient=kappa)
    return Batch([World(pos, np.array([R, R]), bonds, plates=False)], **f64(device)), pos


def test_timoshenko_cantilever_adds_shear_deflection(device):
    kappa = 6 * (1 + NU) / (7 + 6 * NU)
    batch, pos = timoshenko_bond(device, kappa)
    P = 1e-7 * E * I_B / L0**2
    delta = P * L0**3 / (3 * E * I_B) + P * L0 / (kappa * G * S_B)   # closed form with shear
    theta = P * L0**2 / (2 * E * I_B)                                  # cross-section rotation
    f_j, t_j, _, _ = load_on_j(batch, pos, dx=delta * T0, rot_axis=np.cross(N0, T0), angle=theta)
    np.testing.assert_allclose(f_j, -P * T0, rtol=0, atol=CLOSED_FORM_RTOL * P)
    assert np.linalg.norm(t_j) < CLOSED_FORM_RTOL * P * L0
    assert P * L0 / (kappa * G * S_B) > 0.5 * P * L0**3 / (3 * E * I_B)   # the shear term matters here


def test_timoshenko_tends_to_euler_bernoulli(device, rng):
    stiff, _ = timoshenko_bond(device, 1e12)
    eb, pos = one_bond(device)
    dx = rng.normal(scale=1e-4 * L0, size=3)
    axis = rng.normal(size=3)
    a = load_on_j(stiff, pos, dx=dx, rot_axis=axis, angle=1e-4)
    b = load_on_j(eb, pos, dx=dx, rot_axis=axis, angle=1e-4)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9 * np.abs(y).max())


LINEAR_RTOL = 1e-6  # the loads' second-order terms at deformations of 1e-7 of a bond's length and rotations of 1e-7 rad


def two_packings():
    """Two small packed specimens without plates (elements of 1 to 12 bonds, each bond's ends sorted)."""
    from orthodem.kernels.packing import pack_specimen

    worlds = []
    for seed in (3, 4):
        pk = pack_specimen(0.002, R, 0.05, 0.654, 4.53, seed=seed)
        young = np.where(np.arange(len(pk.bond_pairs)) % 3 == 0, 1e8, 5e6)
        worlds.append(free_world(pk.position, pk.radius, pk.bond_pairs, young, poisson=NU))
    return worlds


def deformed(batch, worlds, rng):
    """A small random displacement (1e-7 of a radius) and rotation (1e-7 rad) of every element; returns them."""
    u = [1e-7 * R * rng.standard_normal((len(w.radius), 3)) for w in worlds]
    theta = [1e-7 * rng.standard_normal((len(w.radius), 3)) for w in worlds]
    quat = [np.stack([quat_of(t, np.linalg.norm(t)) for t in th]) for th in theta]
    batch.set_state(position=np.concatenate([w.position + d for w, d in zip(worlds, u)]),
                    quaternion=np.concatenate(quat))
    return u, theta


@pytest.mark.parametrize("exchange", ["atomics", "gather"])
def test_element_loads_are_the_stiffness_matrix_times_the_deformation(device, rng, monkeypatch, exchange):
    """Every element's loads, its bonds' added at both their ends (by atomics, or written in bond order
    and gathered through the CSR list: ``tuning.BOND_EXCHANGE``), against ``-K d`` of the independently
    assembled stiffness (tests/reference_static.py) for a small random displacement and rotation of
    every element of two packed specimens in one batch (each element the i end of some bonds and the j
    end of others; the second specimen's numbers shifted by the first's). Fails with one end's share
    left out or added with the wrong sign (checked, atomics)."""
    from orthodem.kernels import tuning
    from tests.reference_static import stiffness_matrix

    monkeypatch.setitem(tuning.BOND_EXCHANGE, "cuda" if device.startswith("cuda") else "cpu", exchange)
    worlds = two_packings()
    counts = np.bincount(worlds[0].bonds.pairs.ravel())
    assert counts.min() >= 1 and counts.max() >= 6
    batch = Batch(worlds, **f64(device))
    assert batch.model.bond_exchange == exchange
    u, theta = deformed(batch, worlds, rng)
    f, t = batch.evaluate_forces()
    first = 0
    for w, d, th in zip(worlds, u, theta):
        n = len(w.radius)
        want = -(stiffness_matrix(w) @ np.concatenate([d, th], 1).ravel()).reshape(n, 6)
        scale = np.abs(want).max(0)
        np.testing.assert_allclose(f[first:first + n] / scale[:3], want[:, :3] / scale[:3], rtol=0, atol=LINEAR_RTOL)
        np.testing.assert_allclose(t[first:first + n] / scale[3:], want[:, 3:] / scale[3:], rtol=0, atol=LINEAR_RTOL)
        first += n


def test_the_two_exchanges_add_alike_on_a_cpu(monkeypatch):
    """On a CPU the atomics add in bond order, which for bonds sorted by their i end is each element's
    CSR row order: the two exchanges give the same loads bit for bit (``beam.py``)."""
    from orthodem.kernels import tuning

    worlds = two_packings()
    loads = {}
    for exchange in ("atomics", "gather"):
        monkeypatch.setitem(tuning.BOND_EXCHANGE, "cpu", exchange)
        batch = Batch(worlds, **f64("cpu"))
        deformed(batch, worlds, np.random.default_rng(7))
        loads[exchange] = batch.evaluate_forces()
    for a, b in zip(loads["atomics"], loads["gather"]):
        np.testing.assert_array_equal(a, b)
        assert np.abs(a).max() > 0.0

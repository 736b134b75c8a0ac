"""Power-iteration estimate of each world's highest natural frequency (``time_step="power"``).

The Gershgorin bound of ``stable_time_step`` (docs/method.md §3) is safe but loose:
it over-estimates ``omega_max`` and, worse, assigns the highest mode the
damping ratio of the *softest* bond (``zeta = max(beta) omega_max / 2``), so
the step it gives is far below the stable one
(docs/internals/kernels.md#power-iteration-time-step). This module measures
instead, for every world of a batch at once:

- ``lambda_max`` of ``A = M^-1/2 K M^-1/2`` (translations and rotations of all
  elements, plates off) by power iteration, ``u <- A u / |A u|``, with
  ``A u`` from the bond-force kernel at the state ``x0 + eps M^-1/2 u`` (the
  bonds are at rest in ``x0``, so the forces are ``-K`` times the
  perturbation to first order); ``lambda`` is the Rayleigh quotient
  ``u . A u``;
- the damping ratio of the same mode, ``zeta = u . (M^-1/2 C M^-1/2) u /
  (2 omega)``, from the bond damping forces at the velocities ``eps M^-1/2 u``.

The plates add at most ``k_contact / m_min`` to ``lambda_max`` (Weyl's
inequality: their stiffness is diagonal), which the host adds before the
step ``safety * 2 / omega * (sqrt(1 + zeta^2) - zeta)`` is formed.

The Rayleigh quotient approaches ``lambda_max`` from below; after the 100
iterations used it is close to the dense eigenvalue (tests/test_spectrum.py
checks it; docs/internals/kernels.md#power-iteration-time-step), and the
``safety`` factor covers the gap.
"""

import functools
import math
from typing import NamedTuple

import numpy as np
import warp as wp

from . import stages
from .blocks import block_item, launch_blocked
from .precision import Precision
from .types import BatchData, BatchModel, World

# world_power columns: u.Au, |Au|^2, u.Cu
POWER_UAU, POWER_AU2, POWER_UCU = wp.constant(0), wp.constant(1), wp.constant(2)
N_POWER = wp.constant(3)


class SpectrumKernels(NamedTuple):
    """``power_start`` writes the start vectors, ``power_state`` sets the perturbed state,
    ``power_apply`` forms ``A u`` and its sums, ``power_normalize`` the next iterate."""

    power_start: wp.Kernel
    power_state: wp.Kernel
    power_apply: wp.Kernel
    power_normalize: wp.Kernel


@functools.cache
def spectrum_kernels(p: Precision) -> SpectrumKernels:
    """Kernels of the power iteration for precision ``p``."""
    return SpectrumKernels(_power_start(p), _power_state(p), _power_apply(p), _power_normalize(p))


@functools.cache
def _power_start(p: Precision):
    vec3 = p.vec3

    @wp.kernel(module="unique")
    def power_start(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        world_first_elem: wp.array(dtype=wp.int32),
        start_source: wp.array(dtype=wp.int32),
        start_t_in: wp.array(dtype=wp.vec3d),
        start_r_in: wp.array(dtype=wp.vec3d),
        # Data out:
        u_t_out: wp.array(dtype=vec3),
        u_r_out: wp.array(dtype=vec3),
    ):
        """Element ``i``'s rows of its world's start vector (one per element count), in the state's precision."""
        i = wp.tid()
        w = elem_world[i]
        k = start_source[w] + i - world_first_elem[w]
        u_t_out[i] = vec3(start_t_in[k])
        u_r_out[i] = vec3(start_r_in[k])

    return power_start


@functools.cache
def _power_state(p: Precision):
    S, vec3, quat = p.scalar, p.vec3, p.quat

    @wp.kernel(module="unique")
    def power_state(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        world_eps: wp.array(dtype=S),
        velocity_mode: wp.int32,
        # Data in:
        u_t_in: wp.array(dtype=vec3),
        u_r_in: wp.array(dtype=vec3),
        # Data out:
        elem_disp_out: wp.array(dtype=vec3),
        elem_quat_out: wp.array(dtype=quat),
        elem_vel_out: wp.array(dtype=vec3),
        elem_angvel_out: wp.array(dtype=vec3),
    ):
        """Displacements (velocity_mode 0) or velocities (1) ``eps M^-1/2 u``."""
        i = wp.tid()
        eps = world_eps[elem_world[i]]
        d_t = u_t_in[i] * (eps * wp.sqrt(elem_inv_mass[i]))
        d_r = u_r_in[i] * (eps * wp.sqrt(elem_inv_inertia[i]))
        zero = vec3(S(0.0), S(0.0), S(0.0))
        if velocity_mode == 0:
            elem_disp_out[i] = d_t
            half = d_r * S(0.5)
            elem_quat_out[i] = wp.normalize(quat(half[0], half[1], half[2], S(1.0)))
            elem_vel_out[i] = zero
            elem_angvel_out[i] = zero
        else:
            elem_disp_out[i] = zero
            elem_quat_out[i] = quat(S(0.0), S(0.0), S(0.0), S(1.0))
            elem_vel_out[i] = d_t
            elem_angvel_out[i] = d_r

    return power_state


@functools.cache
def _power_apply(p: Precision):
    S, vec3 = p.scalar, p.vec3
    Row = wp.types.vector(length=N_POWER, dtype=wp.float64)

    @wp.kernel(module="unique")
    def power_apply(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        world_eps: wp.array(dtype=S),
        column: wp.int32,
        n_elem: int,
        block: int,
        block_sums: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        u_t_in: wp.array(dtype=vec3),
        u_r_in: wp.array(dtype=vec3),
        elem_force_in: wp.array(dtype=vec3),
        elem_torque_in: wp.array(dtype=vec3),
        # Data out:
        au_t_out: wp.array(dtype=vec3),
        au_r_out: wp.array(dtype=vec3),
        world_power_out: wp.array2d(dtype=wp.float64),
    ):
        """``A u = -M^-1/2 f / eps`` of the running worlds; adds ``u . A u`` to ``column`` and, for
        column 0, ``|A u|^2`` to 1. Launched as (blocks, ``block``) threads (``blocks.py``): a block of
        one world's elements adds its sums once, another adds per element."""
        blk, lane = wp.tid()
        i, w, live, first, one_world = block_item(elem_world, world_active_in, blk, lane, block, 0, n_elem, block_sums)
        row = Row()
        if live:
            scale = S(-1.0) / world_eps[w]
            a_t = elem_force_in[i] * (wp.sqrt(elem_inv_mass[i]) * scale)
            a_r = elem_torque_in[i] * (wp.sqrt(elem_inv_inertia[i]) * scale)
            au_t_out[i] = a_t
            au_r_out[i] = a_r
            row[column] = wp.float64(wp.dot(u_t_in[i], a_t) + wp.dot(u_r_in[i], a_r))
            if column == POWER_UAU:
                row[POWER_AU2] = wp.float64(wp.dot(a_t, a_t) + wp.dot(a_r, a_r))
        if one_world:  # every thread of the block takes this branch or none does
            if world_active_in[first] != 0:
                block_row = wp.tile_sum(wp.tile(row), axis=1)
                wp.tile_atomic_add(world_power_out, wp.tile_reshape(block_row, shape=(1, N_POWER)), offset=(first, 0))
        elif live:
            for c in range(N_POWER):
                if row[c] != wp.float64(0.0):
                    wp.atomic_add(world_power_out, w, c, row[c])

    return power_apply


@functools.cache
def _power_normalize(p: Precision):
    S, vec3 = p.scalar, p.vec3

    @wp.kernel(module="unique")
    def power_normalize(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        # Data in:
        world_power_in: wp.array2d(dtype=wp.float64),
        au_t_in: wp.array(dtype=vec3),
        au_r_in: wp.array(dtype=vec3),
        # Data out:
        u_t_out: wp.array(dtype=vec3),
        u_r_out: wp.array(dtype=vec3),
    ):
        """``u = A u / |A u|`` per world (left unchanged where ``A u = 0``)."""
        i = wp.tid()
        norm2 = world_power_in[elem_world[i], POWER_AU2]
        if norm2 > wp.float64(0.0):
            inv = S(wp.float64(1.0) / wp.sqrt(norm2))
            u_t_out[i] = au_t_in[i] * inv
            u_r_out[i] = au_r_in[i] * inv

    return power_normalize


def _start_vectors(worlds: list[World], masses: list[np.ndarray], rel: float, seed: int):
    """The distinct unit start vectors (S, 6) float64 and each world's first row in them (W,), the
    perturbation sizes eps (W,) and the lightest element mass (W,) [kg] of every world; masses: each
    world's element masses (N_w,) [kg].

    One seeded start per element count, so a world gets the same start in any batch."""
    eps, m_min = np.zeros(len(worlds)), np.zeros(len(worlds))
    first: dict[int, int] = {}
    starts, source, rows = [], np.zeros(len(worlds), dtype=np.int32), 0
    for w, (world, mass) in enumerate(zip(worlds, masses)):
        n = len(world.radius)
        if n not in first:
            start = np.random.default_rng([seed, n]).standard_normal((n, 6))
            starts.append(start / np.linalg.norm(start))
            first[n], rows = rows, rows + n
        source[w] = first[n]
        m_min[w] = mass.min()
        eps[w] = rel * world.radius.mean() * math.sqrt(mass.mean() * 6 * n)
    return np.concatenate(starts), source, eps, m_min


def spectrum_representatives(worlds: list[World]) -> np.ndarray:
    """For every world (W,), the first world of the list with the same bonds, spheres and density: the
    same ``A`` and the same seeded start (one per element count), hence the same estimate, computed
    once (the in-axis X, Y and Z runs of a specimen, and their small-strain reads, share their bonds)."""
    first: dict = {}
    return np.array([first.setdefault((id(w.bonds), id(w.radius), float(w.density)), k)
                     for k, w in enumerate(worlds)], dtype=np.int64)


def power_time_step(m: BatchModel, d: BatchData, worlds: list[World], masses: list[np.ndarray],
                    iterations: int = 100, seed: int = 0) -> np.ndarray:
    """Stable step [s] per world (W,) from a power-iteration estimate of ``omega_max``;
    masses: each world's element masses (N_w,) [kg]. Sets ``m.omega_max`` and ``m.zeta_max``.

    Bonds only (plates and mass drag off), all worlds at once, from a seeded
    random start, once per set of worlds with the same bonds (``spectrum_representatives``: the others
    are held off the launches); the state ``d`` is reset to rest afterwards.
    """
    p, dev = m.p, m.device
    if any(len(w.bonds.len0) == 0 for w in worlds):
        raise ValueError("time_step='power' needs bonds in every world")
    kern = spectrum_kernels(p)
    rel = 1e-3 if p.np_dtype == np.float32 else 1e-5  # perturbation / radius: linear, above round-off
    u0, source, eps, m_min = _start_vectors(worlds, masses, rel, seed)
    u_t = wp.empty(m.n_elem, dtype=p.vec3, device=dev)
    u_r = wp.empty(m.n_elem, dtype=p.vec3, device=dev)
    wp.launch(kern.power_start, m.n_elem, device=dev, inputs=[
        m.elem_world, wp.array(m.elem_offset[:-1].astype(np.int32), dtype=wp.int32, device=dev),
        wp.array(source, dtype=wp.int32, device=dev), wp.array(u0[:, :3], dtype=wp.vec3d, device=dev),
        wp.array(u0[:, 3:], dtype=wp.vec3d, device=dev)], outputs=[u_t, u_r])
    au_t, au_r = wp.zeros_like(u_t), wp.zeros_like(u_r)
    world_eps = wp.array(eps.astype(p.np_dtype), dtype=p.scalar, device=dev)
    sums = wp.zeros((m.n_world, N_POWER), dtype=wp.float64, device=dev)
    state = [m.elem_world, m.elem_inv_mass, m.elem_inv_inertia, world_eps]
    data_out = [d.elem_disp, d.elem_quat, d.elem_vel, d.elem_angvel]
    applied = [m.elem_world, m.elem_inv_mass, m.elem_inv_inertia, world_eps]

    def apply(velocity_mode: int) -> None:
        wp.launch(kern.power_state, m.n_elem, device=dev, inputs=state + [velocity_mode, u_t, u_r], outputs=data_out)
        stages.bond_forces(m, d)
        stages.elem_correct(m, d, 0.0, loads=False)
        launch_blocked(kern.power_apply, m.n_elem, m.sums_block, dev, inputs=applied + [
            2 * velocity_mode, m.n_elem, m.sums_block, int(m.block_sums), d.world_active, u_t, u_r, d.elem_force,
            d.elem_torque], outputs=[au_t, au_r, sums])

    rep = spectrum_representatives(worlds)
    active = d.world_active.numpy().copy()
    d.world_active.assign((rep == np.arange(m.n_world)).astype(np.int32))  # the others are copies
    for _ in range(iterations):
        sums.zero_()
        apply(0)
        wp.launch(kern.power_normalize, m.n_elem, device=dev, inputs=[m.elem_world, sums, au_t, au_r],
                  outputs=[u_t, u_r])
    sums.zero_()
    apply(0)  # Rayleigh quotient of the last iterate
    lam_bonds = np.maximum(sums.numpy()[:, POWER_UAU], 0.0)
    # its damping, at velocities eps omega M^-1/2 u: damping forces of the size of the elastic ones
    world_eps.assign((eps * np.sqrt(lam_bonds)).astype(p.np_dtype))
    apply(1)
    s = sums.numpy()
    d.world_active.assign(active)
    lam_bonds = lam_bonds[rep]
    omega = np.sqrt(lam_bonds + m.k_contact / m_min)
    zeta = s[rep, POWER_UCU] / (2.0 * omega)
    stages.reset_to_rest(m, d)
    m.omega_max, m.zeta_max = omega, zeta
    return m.options.safety * 2.0 / omega * (np.sqrt(1.0 + zeta**2) - zeta)


"""Time integration, plate contact and per-world bookkeeping kernels.

One step of velocity Verlet (method.md §3) for every world at once:

1. ``world_begin``   (W threads): advance the world's step counter and move its
   upper plate along the loading profile; clear the plate reactions.
2. ``elem_predict``  (N threads): half kick ``v += f/m dt/2``, drift
   ``x += v dt``; same for rotation, the quaternion advanced by the exact
   rotation ``exp(w dt)`` (world-frame angular velocity) and renormalised.
3. ``bond_forces``   (B threads, ``beam.py``): forces of every bond.
4. ``elem_correct``  (N threads): gather the element's bond forces from the CSR
   list (no atomics, no races), add plate contact, second half kick.

After step 4 positions and velocities are synchronous, so energies and the
strain regression measured then belong to one instant.

Loading profile (method.md §6 says "slowly enough to be quasi-static"): the
moving plate follows the cycloidal ramp ``u(tau) = U (tau - sin(2 pi tau) / (2 pi))``,
``tau = step / load_steps`` in [0, 1], whose velocity and acceleration both
start and end at zero, then holds. It leaves a residual vibration of order
``(P / T)^3`` of a mode of period ``P`` after a ramp of duration ``T``.

Optional mass-proportional damping (``SolverOptions.mass_damping``): a drag
``-c m v`` and ``-c I w`` on every element, ``c`` [1/s] per world. It damps the
slow modes and the rigid rocking of a specimen on frictionless plates that
bond damping barely reaches, and vanishes at rest, so the static answer is
unchanged; the plate reaction is read once the specimen is at rest.

Optional local non-viscous damping (``SolverOptions.local_damping`` = alpha,
Cundall's "local damping" of PFC, default there 0.7): every force and torque
component gets ``-alpha |f_k| sign(v_k)``. It removes the same fraction of
energy per cycle from every mode, the slow ones included, vanishes with the
out-of-balance force (so the static answer is unchanged) and, being bounded
by the force itself, never makes a mode creep overdamped; rigid motions,
which carry no force, are left alone.

Plate contact: unilateral penalty on sphere–plate overlap ``delta`` with
stiffness ``k_c`` [N/m] per world and viscous normal damping ``2 eta
sqrt(k_c m)``; the normal force is clamped at zero (no tension, no glue,
frictionless). The strain regression (eqs. 9–10) is taken, at each check,
over the elements not in contact with a plate at that instant (method.md:
"the elements that do not interact with either plate"). Choice: the contact
of the moment, not "ever touched": an element that brushes a plate during
the ramp and leaves it again depends on the dynamic path, and in a small
specimen one such element changed the strain by 2 % between two time steps
converging to the same state (measured on a 2 mm packing).

The measurement at each check (energies, plate force, regression strain,
the decision to stop) is in ``measure.py``; status codes and the columns of
the per-world arrays are the named constants of ``types.py``.
"""


import functools
from typing import NamedTuple

import warp as wp

from .precision import Precision


class StepKernels(NamedTuple):
    """The kernels of one step: ``world_begin``, ``elem_predict``, ``elem_correct`` (see the module docstring)."""

    world_begin: wp.Kernel
    elem_predict: wp.Kernel
    elem_correct: wp.Kernel


@functools.cache
def step_kernels(p: Precision) -> StepKernels:
    """The integration kernels for precision ``p``."""
    return StepKernels(_world_begin(p), _elem_predict(p), _elem_correct(p))


@functools.cache
def _world_begin(p: Precision):
    S = p.scalar
    two_pi = 6.283185307179586

    @wp.kernel(module="unique")
    def world_begin(
        # Model:
        world_dt: wp.array(dtype=S),
        world_load_steps: wp.array(dtype=wp.int32),
        world_plate_hi0: wp.array(dtype=S),
        world_travel: wp.array(dtype=S),
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        # Data out:
        world_step_out: wp.array(dtype=wp.int32),
        world_plate_hi_out: wp.array(dtype=S),
        world_plate_vel_out: wp.array(dtype=S),
        world_reaction_out: wp.array2d(dtype=wp.float64),
    ):
        w = wp.tid()
        if world_active_in[w] == 0:
            return
        step = world_step_out[w] + 1
        world_step_out[w] = step
        n_load = world_load_steps[w]
        tau = wp.min(float(step) / float(n_load), 1.0)
        ramp = tau - wp.sin(two_pi * tau) / two_pi
        rate = (1.0 - wp.cos(two_pi * tau)) / float(n_load)  # d ramp / d step
        if tau >= 1.0:
            rate = 0.0
        u = world_travel[w]
        world_plate_hi_out[w] = world_plate_hi0[w] - u * S(ramp)
        world_plate_vel_out[w] = -u * S(rate) / world_dt[w]
        world_reaction_out[w, 0] = wp.float64(0.0)
        world_reaction_out[w, 1] = wp.float64(0.0)

    return world_begin


@functools.cache
def _elem_predict(p: Precision):
    S, vec3, quat = p.scalar, p.vec3, p.quat

    @wp.kernel(module="unique")
    def elem_predict(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        world_dt: wp.array(dtype=S),
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        elem_force_in: wp.array(dtype=vec3),
        elem_torque_in: wp.array(dtype=vec3),
        # Data out:
        elem_pos_out: wp.array(dtype=vec3),
        elem_quat_out: wp.array(dtype=quat),
        elem_vel_out: wp.array(dtype=vec3),
        elem_angvel_out: wp.array(dtype=vec3),
    ):
        i = wp.tid()
        w = elem_world[i]
        if world_active_in[w] == 0:
            return
        dt = world_dt[w]
        half = S(0.5) * dt
        v = elem_vel_out[i] + elem_force_in[i] * (elem_inv_mass[i] * half)
        om = elem_angvel_out[i] + elem_torque_in[i] * (elem_inv_inertia[i] * half)
        elem_vel_out[i] = v
        elem_angvel_out[i] = om
        elem_pos_out[i] = elem_pos_out[i] + v * dt
        speed = wp.length(om)
        if speed > S(0.0):
            dq = wp.quat_from_axis_angle(om / speed, speed * dt)
            elem_quat_out[i] = wp.normalize(dq * elem_quat_out[i])

    return elem_predict


@functools.cache
def _elem_funcs(p: Precision):
    S, vec3 = p.scalar, p.vec3

    @wp.func
    def gather_bonds(i: int, elem_bond_start: wp.array(dtype=wp.int32), elem_bond_list: wp.array(dtype=wp.int32),
                     bond_force_j: wp.array(dtype=vec3), bond_torque_i: wp.array(dtype=vec3),
                     bond_torque_j: wp.array(dtype=vec3)):
        """Force and torque of element ``i``'s bonds, from its CSR row (no atomics, no races)."""
        f = vec3(S(0.0), S(0.0), S(0.0))
        t = vec3(S(0.0), S(0.0), S(0.0))
        for k in range(elem_bond_start[i], elem_bond_start[i + 1]):
            entry = elem_bond_list[k]
            if entry >= 0:  # this element is the bond's j end
                f = f + bond_force_j[entry]
                t = t + bond_torque_j[entry]
            else:  # the i end: entry = -(b + 1)
                b = -entry - 1
                f = f - bond_force_j[b]
                t = t + bond_torque_i[b]
        return f, t

    @wp.func
    def damped(f: vec3, t: vec3, v: vec3, om: vec3, drag_t: S, drag_r: S, local_damping: S):
        """Mass-proportional drag (``drag_t = c m``, ``drag_r = c I``), then local non-viscous
        damping ``-alpha |f_k| sign(v_k)`` per component."""
        f = f - v * drag_t
        t = t - om * drag_r
        if local_damping > S(0.0):
            for k in range(3):
                f[k] = f[k] - local_damping * wp.abs(f[k]) * wp.sign(v[k])
                t[k] = t[k] - local_damping * wp.abs(t[k]) * wp.sign(om[k])
        return f, t

    return gather_bonds, damped


@functools.cache
def _elem_correct(p: Precision):
    S, vec3 = p.scalar, p.vec3
    gather_bonds, damped = _elem_funcs(p)

    @wp.kernel(module="unique")
    def elem_correct(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_radius: wp.array(dtype=S),
        elem_mass: wp.array(dtype=S),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        elem_bond_start: wp.array(dtype=wp.int32),
        elem_bond_list: wp.array(dtype=wp.int32),
        world_dt: wp.array(dtype=S),
        world_dir: wp.array(dtype=vec3),
        world_plate_lo: wp.array(dtype=S),
        world_k_contact: wp.array(dtype=S),
        world_eta: wp.array(dtype=S),
        world_drag: wp.array(dtype=S),
        local_damping: S,
        kick: S,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        world_plate_hi_in: wp.array(dtype=S),
        world_plate_vel_in: wp.array(dtype=S),
        elem_pos_in: wp.array(dtype=vec3),
        bond_force_j_in: wp.array(dtype=vec3),
        bond_torque_i_in: wp.array(dtype=vec3),
        bond_torque_j_in: wp.array(dtype=vec3),
        # Data out:
        elem_vel_out: wp.array(dtype=vec3),
        elem_angvel_out: wp.array(dtype=vec3),
        elem_force_out: wp.array(dtype=vec3),
        elem_torque_out: wp.array(dtype=vec3),
        world_reaction_out: wp.array2d(dtype=wp.float64),
    ):
        i = wp.tid()
        w = elem_world[i]
        if world_active_in[w] == 0:
            return
        f, t = gather_bonds(i, elem_bond_start, elem_bond_list, bond_force_j_in, bond_torque_i_in, bond_torque_j_in)

        # frictionless unilateral plates normal to the loading direction
        e = world_dir[w]
        s = wp.dot(elem_pos_in[i], e)
        r = elem_radius[i]
        vn = wp.dot(elem_vel_out[i], e)
        kc = world_k_contact[w]
        cc = S(2.0) * world_eta[w] * wp.sqrt(kc * elem_mass[i])
        over_lo = world_plate_lo[w] - (s - r)
        if over_lo > S(0.0):
            fn = wp.max(kc * over_lo - cc * vn, S(0.0))
            f = f + e * fn
            wp.atomic_add(world_reaction_out, w, 0, wp.float64(fn))
        over_hi = (s + r) - world_plate_hi_in[w]
        if over_hi > S(0.0):
            fn = wp.max(kc * over_hi + cc * (vn - world_plate_vel_in[w]), S(0.0))
            f = f - e * fn
            wp.atomic_add(world_reaction_out, w, 1, wp.float64(fn))

        v = elem_vel_out[i]
        om = elem_angvel_out[i]
        f, t = damped(f, t, v, om, world_drag[w] * elem_mass[i], world_drag[w] / elem_inv_inertia[i], local_damping)

        elem_force_out[i] = f
        elem_torque_out[i] = t
        h = kick * world_dt[w]
        elem_vel_out[i] = elem_vel_out[i] + f * (elem_inv_mass[i] * h)
        elem_angvel_out[i] = elem_angvel_out[i] + t * (elem_inv_inertia[i] * h)

    return elem_correct

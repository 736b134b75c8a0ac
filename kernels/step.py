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

World status codes: 0 running, 1 converged, 2 step budget exhausted,
3 diverged (non-finite energy or force).
"""


import functools

import warp as wp

from .precision import Precision

RUNNING, CONVERGED, BUDGET_EXHAUSTED, DIVERGED = 0, 1, 2, 3

# columns of world_sums (float64, per world), filled at each check and cleared by
# world_check: 0 kinetic energy, 1 bond energy, 2 plate contact energy, 3 count of
# elements not in contact with a plate, 4-7 their sums of x0, u, x0 u, x0^2 along the
# load, then for each lateral axis (axis + 1) % 3 and (axis + 2) % 3: y0, u_y, y0 u_y, y0^2
N_SUMS = 16

# columns of world_history rows and world_result
HISTORY_FIELDS = ("step", "plate_displacement", "force", "strain", "kinetic_energy",
                  "elastic_energy", "force_fixed_plate", "force_moving_plate")
RESULT_FIELDS = ("step", "force", "strain", "E", "kinetic_to_elastic", "poisson_1", "poisson_2")


@functools.cache
def step_kernels(p: Precision):
    """Integration, contact and measurement kernels for precision ``p``."""
    S, vec3, quat = p.scalar, p.vec3, p.quat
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
        f = vec3(S(0.0), S(0.0), S(0.0))
        t = vec3(S(0.0), S(0.0), S(0.0))
        for k in range(elem_bond_start[i], elem_bond_start[i + 1]):
            entry = elem_bond_list[k]
            if entry >= 0:  # this element is the bond's j end
                f = f + bond_force_j_in[entry]
                t = t + bond_torque_j_in[entry]
            else:  # the i end: entry = -(b + 1)
                b = -entry - 1
                f = f - bond_force_j_in[b]
                t = t + bond_torque_i_in[b]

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

        # optional mass-proportional (global) damping, rate world_drag [1/s]
        v = elem_vel_out[i]
        om = elem_angvel_out[i]
        f = f - v * (world_drag[w] * elem_mass[i])
        t = t - om * (world_drag[w] / elem_inv_inertia[i])
        # optional local non-viscous damping: -alpha |f_k| sign(v_k) per component
        if local_damping > S(0.0):
            for k in range(3):
                f[k] = f[k] - local_damping * wp.abs(f[k]) * wp.sign(v[k])
                t[k] = t[k] - local_damping * wp.abs(t[k]) * wp.sign(om[k])

        elem_force_out[i] = f
        elem_torque_out[i] = t
        h = kick * world_dt[w]
        elem_vel_out[i] = elem_vel_out[i] + f * (elem_inv_mass[i] * h)
        elem_angvel_out[i] = elem_angvel_out[i] + t * (elem_inv_inertia[i] * h)

    @wp.kernel(module="unique")
    def elem_sums(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_radius: wp.array(dtype=S),
        elem_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        elem_pos0: wp.array(dtype=vec3),
        world_center: wp.array(dtype=vec3),
        world_dir: wp.array(dtype=vec3),
        world_axis: wp.array(dtype=wp.int32),
        world_plate_lo: wp.array(dtype=S),
        world_k_contact: wp.array(dtype=S),
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        world_plate_hi_in: wp.array(dtype=S),
        elem_pos_in: wp.array(dtype=vec3),
        elem_vel_in: wp.array(dtype=vec3),
        elem_angvel_in: wp.array(dtype=vec3),
        # Data out:
        world_sums_out: wp.array2d(dtype=wp.float64),
    ):
        i = wp.tid()
        w = elem_world[i]
        if world_active_in[w] == 0:
            return
        m = elem_mass[i]
        v = elem_vel_in[i]
        om = elem_angvel_in[i]
        ke = S(0.5) * m * wp.dot(v, v) + S(0.5) * wp.dot(om, om) / elem_inv_inertia[i]
        wp.atomic_add(world_sums_out, w, 0, wp.float64(ke))
        e = world_dir[w]
        s = wp.dot(elem_pos_in[i], e)
        r = elem_radius[i]
        kc = world_k_contact[w]
        over_lo = wp.max(world_plate_lo[w] - (s - r), S(0.0))
        over_hi = wp.max((s + r) - world_plate_hi_in[w], S(0.0))
        uc = S(0.5) * kc * (over_lo * over_lo + over_hi * over_hi)
        if uc > S(0.0):
            wp.atomic_add(world_sums_out, w, 2, wp.float64(uc))
        if over_lo <= S(0.0) and over_hi <= S(0.0):  # not in contact with a plate now
            x0 = wp.float64(wp.dot(elem_pos0[i] - world_center[w], e))
            u = wp.float64(wp.dot(elem_pos_in[i] - elem_pos0[i], e))
            wp.atomic_add(world_sums_out, w, 3, wp.float64(1.0))
            wp.atomic_add(world_sums_out, w, 4, x0)
            wp.atomic_add(world_sums_out, w, 5, u)
            wp.atomic_add(world_sums_out, w, 6, x0 * u)
            wp.atomic_add(world_sums_out, w, 7, x0 * x0)
            rel0 = elem_pos0[i] - world_center[w]
            disp = elem_pos_in[i] - elem_pos0[i]
            for k in range(2):
                a = (world_axis[w] + 1 + k) % 3
                y0 = wp.float64(rel0[a])
                uy = wp.float64(disp[a])
                wp.atomic_add(world_sums_out, w, 8 + 4 * k, y0)
                wp.atomic_add(world_sums_out, w, 9 + 4 * k, uy)
                wp.atomic_add(world_sums_out, w, 10 + 4 * k, y0 * uy)
                wp.atomic_add(world_sums_out, w, 11 + 4 * k, y0 * y0)

    @wp.kernel(module="unique")
    def world_check(
        # Model:
        world_load_steps: wp.array(dtype=wp.int32),
        world_max_steps: wp.array(dtype=wp.int32),
        world_area: wp.array(dtype=wp.float64),
        world_plate_hi0: wp.array(dtype=S),
        tolerance: wp.float64,
        # Data in:
        world_plate_hi_in: wp.array(dtype=S),
        world_reaction_in: wp.array2d(dtype=wp.float64),
        world_step_in: wp.array(dtype=wp.int32),
        # Data out:
        world_sums_out: wp.array2d(dtype=wp.float64),
        world_active_out: wp.array(dtype=wp.int32),
        world_status_out: wp.array(dtype=wp.int32),
        world_nrec_out: wp.array(dtype=wp.int32),
        world_history_out: wp.array3d(dtype=wp.float64),
        world_result_out: wp.array2d(dtype=wp.float64),
    ):
        w = wp.tid()
        if world_active_out[w] == 0:
            return
        step = world_step_in[w]
        ke = world_sums_out[w, 0]
        eel = world_sums_out[w, 1] + world_sums_out[w, 2]
        n = world_sums_out[w, 3]
        strain = wp.float64(0.0)
        if n > wp.float64(1.0):
            mx = world_sums_out[w, 4] / n
            mu = world_sums_out[w, 5] / n
            cov = world_sums_out[w, 6] / n - mx * mu
            var = world_sums_out[w, 7] / n - mx * mx
            if var > wp.float64(0.0):
                strain = -cov / var
        # lateral strains (expansion positive) -> Poisson ratios nu = eps_lateral / eps_load
        nu_1 = wp.float64(0.0)
        nu_2 = wp.float64(0.0)
        if n > wp.float64(1.0) and strain != wp.float64(0.0):
            for k in range(2):
                my = world_sums_out[w, 8 + 4 * k] / n
                muy = world_sums_out[w, 9 + 4 * k] / n
                cov_y = world_sums_out[w, 10 + 4 * k] / n - my * muy
                var_y = world_sums_out[w, 11 + 4 * k] / n - my * my
                nu = wp.float64(0.0)
                if var_y > wp.float64(0.0):
                    nu = cov_y / var_y / strain
                if k == 0:
                    nu_1 = nu
                else:
                    nu_2 = nu
        f_lo = world_reaction_in[w, 0]
        f_hi = world_reaction_in[w, 1]
        force = wp.float64(0.5) * (f_lo + f_hi)
        modulus = wp.float64(0.0)
        if strain != wp.float64(0.0):
            modulus = force / (world_area[w] * strain)

        rec = world_nrec_out[w]
        if rec < world_history_out.shape[1]:
            world_history_out[w, rec, 0] = wp.float64(step)
            world_history_out[w, rec, 1] = wp.float64(world_plate_hi0[w] - world_plate_hi_in[w])
            world_history_out[w, rec, 2] = force
            world_history_out[w, rec, 3] = strain
            world_history_out[w, rec, 4] = ke
            world_history_out[w, rec, 5] = eel
            world_history_out[w, rec, 6] = f_lo
            world_history_out[w, rec, 7] = f_hi
            world_nrec_out[w] = rec + 1

        status = 0
        if not (wp.isfinite(ke) and wp.isfinite(eel) and wp.isfinite(force)):
            status = 3
        elif step >= world_load_steps[w] and ke <= tolerance * eel:
            status = 1
        elif step >= world_max_steps[w]:
            status = 2
        if status != 0:
            world_status_out[w] = status
            world_active_out[w] = 0
            world_result_out[w, 0] = wp.float64(step)
            world_result_out[w, 1] = force
            world_result_out[w, 2] = strain
            world_result_out[w, 3] = modulus
            world_result_out[w, 4] = ke / eel
            world_result_out[w, 5] = nu_1
            world_result_out[w, 6] = nu_2
        for c in range(16):
            world_sums_out[w, c] = wp.float64(0.0)

    return world_begin, elem_predict, elem_correct, elem_sums, world_check

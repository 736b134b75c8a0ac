"""Power-iteration estimate of each world's highest natural frequency (``time_step="power"``).

The Gershgorin bound of ``stable_time_step`` (method.md §3) is safe but loose:
it over-estimates ``omega_max`` and, worse, assigns the highest mode the
damping ratio of the *softest* bond (``zeta = max(beta) omega_max / 2``), so
on the paper's specimens the step it gives is 20-40 times below the stable
one. This module measures instead, for every world of a batch at once:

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
iterations used it is within 0.2 % of the dense eigenvalue on the lattices
and packings measured (tests/test_spectrum.py), which the ``safety`` factor
covers.
"""

import functools

import warp as wp

from .precision import Precision

# world_power columns: 0 u.Au, 1 |Au|^2, 2 u.Cu
N_POWER = 3


@functools.cache
def spectrum_kernels(p: Precision):
    """Kernels of the power iteration for precision ``p``."""
    S, vec3, quat = p.scalar, p.vec3, p.quat

    @wp.kernel(module="unique")
    def power_state(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        elem_pos0: wp.array(dtype=vec3),
        world_eps: wp.array(dtype=S),
        velocity_mode: wp.int32,
        # Data in:
        u_t_in: wp.array(dtype=vec3),
        u_r_in: wp.array(dtype=vec3),
        # Data out:
        elem_pos_out: wp.array(dtype=vec3),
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
            elem_pos_out[i] = elem_pos0[i] + d_t
            half = d_r * S(0.5)
            elem_quat_out[i] = wp.normalize(quat(half[0], half[1], half[2], S(1.0)))
            elem_vel_out[i] = zero
            elem_angvel_out[i] = zero
        else:
            elem_pos_out[i] = elem_pos0[i]
            elem_quat_out[i] = quat(S(0.0), S(0.0), S(0.0), S(1.0))
            elem_vel_out[i] = d_t
            elem_angvel_out[i] = d_r

    @wp.kernel(module="unique")
    def power_apply(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        world_eps: wp.array(dtype=S),
        column: wp.int32,
        # Data in:
        u_t_in: wp.array(dtype=vec3),
        u_r_in: wp.array(dtype=vec3),
        elem_force_in: wp.array(dtype=vec3),
        elem_torque_in: wp.array(dtype=vec3),
        # Data out:
        au_t_out: wp.array(dtype=vec3),
        au_r_out: wp.array(dtype=vec3),
        world_power_out: wp.array2d(dtype=wp.float64),
    ):
        """``A u = -M^-1/2 f / eps``; adds ``u . A u`` to ``column`` and, for column 0, ``|A u|^2`` to 1."""
        i = wp.tid()
        w = elem_world[i]
        scale = S(-1.0) / world_eps[w]
        a_t = elem_force_in[i] * (wp.sqrt(elem_inv_mass[i]) * scale)
        a_r = elem_torque_in[i] * (wp.sqrt(elem_inv_inertia[i]) * scale)
        au_t_out[i] = a_t
        au_r_out[i] = a_r
        wp.atomic_add(world_power_out, w, column, wp.float64(wp.dot(u_t_in[i], a_t) + wp.dot(u_r_in[i], a_r)))
        if column == 0:
            wp.atomic_add(world_power_out, w, 1, wp.float64(wp.dot(a_t, a_t) + wp.dot(a_r, a_r)))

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
        norm2 = world_power_in[elem_world[i], 1]
        if norm2 > wp.float64(0.0):
            inv = S(wp.float64(1.0) / wp.sqrt(norm2))
            u_t_out[i] = au_t_in[i] * inv
            u_r_out[i] = au_r_in[i] * inv

    return power_state, power_apply, power_normalize

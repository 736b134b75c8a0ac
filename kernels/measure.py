"""Measurement kernels of a check (method.md §6, eqs. 8-10), every ``check_every`` steps.

``elem_sums`` adds, per world, the kinetic energy, the plate contacts' energy
and the sums of the strain regression over the elements not in contact with
a plate (``SUM_*`` columns); the bond energy comes from ``beam.py``.
``world_check`` turns the sums into strain, Poisson ratios and modulus
``E = F / (S eps)``, records a history row and stops a world that converged
(kinetic energy below ``tolerance`` times the elastic energy after the ramp),
ran out of steps or diverged, storing what was read in ``world_result``.
"""

import functools
from typing import NamedTuple

import warp as wp

from .precision import Precision
from .types import (
    N_SUMS,
    RESULT_E,
    RESULT_FORCE,
    RESULT_KE_RATIO,
    RESULT_POISSON_1,
    RESULT_POISSON_2,
    RESULT_STEP,
    RESULT_STRAIN,
    STATUS_CONVERGED,
    STATUS_DIVERGED,
    STATUS_RUNNING,
    STATUS_STEP_BUDGET,
    SUM_BOND_ENERGY,
    SUM_CONTACT_ENERGY,
    SUM_COUNT,
    SUM_KINETIC,
    SUM_LATERAL,
    SUM_U,
    SUM_X0,
    SUM_X0U,
    SUM_X0X0,
)


class MeasureKernels(NamedTuple):
    """``elem_sums``: per-world sums of a check; ``world_check``: what they read and whether to stop."""

    elem_sums: wp.Kernel
    world_check: wp.Kernel


@functools.cache
def measure_kernels(p: Precision) -> MeasureKernels:
    """The measurement kernels for precision ``p``."""
    return MeasureKernels(_elem_sums(p), _world_check(p))


@wp.func
def regression_slope(sums: wp.array2d(dtype=wp.float64), w: int, c: int, n: wp.float64) -> wp.float64:
    """Least-squares slope ``cov(y0, u) / var(y0)`` from the sums of y0, u, y0 u, y0^2 in columns c..c+3."""
    my = sums[w, c] / n
    mu = sums[w, c + 1] / n
    cov = sums[w, c + 2] / n - my * mu
    var = sums[w, c + 3] / n - my * my
    slope = wp.float64(0.0)
    if var > wp.float64(0.0):
        slope = cov / var
    return slope


@functools.cache
def _elem_sums(p: Precision):
    S, vec3 = p.scalar, p.vec3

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
        wp.atomic_add(world_sums_out, w, SUM_KINETIC, wp.float64(ke))
        e = world_dir[w]
        s = wp.dot(elem_pos_in[i], e)
        r = elem_radius[i]
        kc = world_k_contact[w]
        over_lo = wp.max(world_plate_lo[w] - (s - r), S(0.0))
        over_hi = wp.max((s + r) - world_plate_hi_in[w], S(0.0))
        uc = S(0.5) * kc * (over_lo * over_lo + over_hi * over_hi)
        if uc > S(0.0):
            wp.atomic_add(world_sums_out, w, SUM_CONTACT_ENERGY, wp.float64(uc))
        if over_lo <= S(0.0) and over_hi <= S(0.0):  # not in contact with a plate now
            x0 = wp.float64(wp.dot(elem_pos0[i] - world_center[w], e))
            u = wp.float64(wp.dot(elem_pos_in[i] - elem_pos0[i], e))
            wp.atomic_add(world_sums_out, w, SUM_COUNT, wp.float64(1.0))
            wp.atomic_add(world_sums_out, w, SUM_X0, x0)
            wp.atomic_add(world_sums_out, w, SUM_U, u)
            wp.atomic_add(world_sums_out, w, SUM_X0U, x0 * u)
            wp.atomic_add(world_sums_out, w, SUM_X0X0, x0 * x0)
            rel0 = elem_pos0[i] - world_center[w]
            disp = elem_pos_in[i] - elem_pos0[i]
            for k in range(2):
                a = (world_axis[w] + 1 + k) % 3
                y0 = wp.float64(rel0[a])
                uy = wp.float64(disp[a])
                wp.atomic_add(world_sums_out, w, SUM_LATERAL + 4 * k, y0)
                wp.atomic_add(world_sums_out, w, SUM_LATERAL + 1 + 4 * k, uy)
                wp.atomic_add(world_sums_out, w, SUM_LATERAL + 2 + 4 * k, y0 * uy)
                wp.atomic_add(world_sums_out, w, SUM_LATERAL + 3 + 4 * k, y0 * y0)

    return elem_sums


@functools.cache
def _world_check(p: Precision):
    S = p.scalar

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
        ke = world_sums_out[w, SUM_KINETIC]
        eel = world_sums_out[w, SUM_BOND_ENERGY] + world_sums_out[w, SUM_CONTACT_ENERGY]
        n = world_sums_out[w, SUM_COUNT]
        strain = wp.float64(0.0)  # compression positive (eqs. 9-10)
        if n > wp.float64(1.0):
            strain = -regression_slope(world_sums_out, w, SUM_X0, n)
        # lateral strains (expansion positive) -> Poisson ratios nu = eps_lateral / eps_load
        nu_1 = wp.float64(0.0)
        nu_2 = wp.float64(0.0)
        if n > wp.float64(1.0) and strain != wp.float64(0.0):
            nu_1 = regression_slope(world_sums_out, w, SUM_LATERAL, n) / strain
            nu_2 = regression_slope(world_sums_out, w, SUM_LATERAL + 4, n) / strain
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

        status = STATUS_RUNNING
        if not (wp.isfinite(ke) and wp.isfinite(eel) and wp.isfinite(force)):
            status = STATUS_DIVERGED
        elif step >= world_load_steps[w] and ke <= tolerance * eel:
            status = STATUS_CONVERGED
        elif step >= world_max_steps[w]:
            status = STATUS_STEP_BUDGET
        if status != STATUS_RUNNING:
            world_status_out[w] = status
            world_active_out[w] = 0
            world_result_out[w, RESULT_STEP] = wp.float64(step)
            world_result_out[w, RESULT_FORCE] = force
            world_result_out[w, RESULT_STRAIN] = strain
            world_result_out[w, RESULT_E] = modulus
            world_result_out[w, RESULT_KE_RATIO] = ke / eel
            world_result_out[w, RESULT_POISSON_1] = nu_1
            world_result_out[w, RESULT_POISSON_2] = nu_2
        for c in range(N_SUMS):
            world_sums_out[w, c] = wp.float64(0.0)

    return world_check

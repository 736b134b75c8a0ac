"""Measurement kernels of a check (docs/method.md §6, eqs. 8-10), every ``check_every`` steps.

``elem_sums`` adds, per world (``SUM_*`` columns): the kinetic energy, the
penalty contacts' energy, the sums of the strain regression over the
elements not in contact with a plate, the out-of-balance force, the
specimen's rigid rotation, the moment of the plates' forces and the
rotation constraint's reaction couple. The bond energy
comes from ``beam.py``. Like ``step.elem_correct`` it runs in blocks on a GPU
(``tuning.CUDA_SUMS_BLOCK``): a block of one world's elements sums its row in
the block and adds it once, instead of 24 same-address adds per element.

``world_check`` turns the sums into strain, Poisson ratios and modulus
``E = F / (S eps)``, records a history row, and stops a world once its
reading is certified, or when it ran out of steps or diverged, storing what
was read in ``world_result``. The certificate (``runs[].certificate``,
docs/reference/result.md) holds three figures, all checked after the loading ramp:

- ``kinetic_to_elastic``: kinetic over elastic energy, below ``tolerance``;
- ``residual``: the out-of-balance force of the elements, ``sum_i |f_i| +
  |t_i| / r_i`` (bond forces and torques, the plates' forces and the
  rotation constraint's; the normal force of an element held by a rigid
  plate is its reaction, not an imbalance) over the plate force ``F``,
  below ``residual_tol``: the whole specimen's imbalance as a share of the
  load it carries;
- ``e_change``: how far E may still be from where it settles, read from
  its history over windows of a first-mode period, two with bond damping
  alone (``world_window`` checks, ``build.E_CHANGE_PERIODS``): the largest
  change over the last window, or the change still to come of a creep
  extrapolated from the last two, or undefined while a creep turns
  (``e_change``), below ``e_change_tol``: a specimen that still creeps shows
  it here even when its kinetic energy is small.

A reading also needs a strain: interior elements at two or more positions
along the load, a positive strain and a positive plate force; a world that
meets the certificate without one stops as ``NO_STRAIN`` (never E = 0 as an
answer).

Rigid rotation (detection, both settings of ``rotation``): ``theta = J^-1
sum_i (m_i r_i x u_i + I_i theta_i)``, the M-weighted least-squares rigid
rotation of the displacement field about the centre of mass (``theta_i`` the
element's rotation vector). The work of the moving plate and the part of the
work of the external forces done on that rotation, ``int M . d theta``, are
integrated check by check (trapezoid rule).
"""

import functools
from typing import NamedTuple

import warp as wp

from .blocks import block_item
from .contacts import FREE, contact_funcs
from .precision import Precision
from .step import element_funcs
from .types import (
    CONTACT_PENALTY,
    FLAG_ADAPT_DRAG,
    FLAG_AFFINE,
    FLAG_CONSTRAIN,
    FLAG_PLATES,
    FLAG_SHEAR,
    HIST_E,
    HIST_ELASTIC,
    HIST_FORCE,
    HIST_FORCE_HI,
    HIST_FORCE_LO,
    HIST_KINETIC,
    HIST_PLATE,
    HIST_RESIDUAL,
    HIST_STEP,
    HIST_STRAIN,
    N_SUMS,
    PATH_FORCE,
    PATH_MOMENT,
    PATH_PLATE,
    PATH_PLATE_WORK,
    PATH_RIGID_WORK,
    PATH_ROTATION,
    RESULT_COUPLE,
    RESULT_E,
    RESULT_E_CHANGE,
    RESULT_FORCE,
    RESULT_KE_RATIO,
    RESULT_PLATE_WORK,
    RESULT_POISSON_1,
    RESULT_POISSON_2,
    RESULT_RESIDUAL,
    RESULT_RIGID_WORK,
    RESULT_ROTATION,
    RESULT_STEP,
    RESULT_STRAIN,
    ROLE_DRIVEN,
    ROLE_INTERIOR,
    STATUS_CONVERGED,
    STATUS_DIVERGED,
    STATUS_NO_STRAIN,
    STATUS_RUNNING,
    STATUS_STEP_BUDGET,
    SUM_BOND_ENERGY,
    SUM_CONTACT_ENERGY,
    SUM_COUNT,
    SUM_COUPLE,
    SUM_KINETIC,
    SUM_LATERAL,
    SUM_MOMENT,
    SUM_RESIDUAL,
    SUM_ROTATION,
    SUM_VIRIAL,
    SUM_X0,
)

INFINITE = 1.0e300
"""Stands for an undefined certificate figure (no plate force yet, no elastic energy)."""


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
    """Least-squares slope ``cov(y0, u) / var(y0)`` from the sums of y0, u, y0 u, y0^2 in columns c..c+3
    (0 when ``y0`` does not vary)."""
    my = sums[w, c] / n
    mu = sums[w, c + 1] / n
    cov = sums[w, c + 2] / n - my * mu
    var = sums[w, c + 3] / n - my * my
    slope = wp.float64(0.0)
    if var > wp.float64(1.0e-12) * (sums[w, c + 3] / n):  # above the round-off of the sums
        slope = cov / var
    return slope


@functools.cache
def _to64(p: Precision):
    vec3 = p.vec3

    @wp.func
    def to64(x: vec3) -> wp.vec3d:
        return wp.vec3d(wp.float64(x[0]), wp.float64(x[1]), wp.float64(x[2]))

    return to64


Row = wp.types.vector(length=int(N_SUMS), dtype=wp.float64)
"""One element's share of its world's ``world_sums`` row."""


@functools.cache
def _elem_sums(p: Precision):
    S, vec2, vec3, quat = p.scalar, p.vec2, p.vec3, p.quat
    ef = element_funcs(p)
    constraint_load, rigid_turn = ef.constraint_load, ef.rigid_turn
    penalty_forces = contact_funcs(p).penalty_forces
    to64 = _to64(p)

    @wp.func
    def put_vec(row: Row, c: int, x: wp.vec3d):
        for k in range(3):
            row[c + k] = x[k]
        return row

    @wp.kernel(module="unique")
    def elem_sums(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_radius: wp.array(dtype=S),
        elem_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        elem_pos0: wp.array(dtype=vec3),
        elem_gap0: wp.array(dtype=vec2),
        world_center: wp.array(dtype=vec3),
        world_com: wp.array(dtype=vec3),
        world_axis: wp.array(dtype=wp.int32),
        world_flags: wp.array(dtype=wp.int32),
        world_k_contact: wp.array(dtype=S),
        elem_role: wp.array(dtype=wp.int32),
        world_axis_b: wp.array(dtype=wp.int32),
        contact_model: int,
        elem_lo: int,
        elem_hi: int,
        block: int,
        block_sums: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        world_plate_in: wp.array(dtype=S),
        world_alpha_in: wp.array(dtype=vec3),
        elem_disp_in: wp.array(dtype=vec3),
        elem_quat_in: wp.array(dtype=quat),
        elem_vel_in: wp.array(dtype=vec3),
        elem_angvel_in: wp.array(dtype=vec3),
        elem_contact_in: wp.array(dtype=wp.int32),
        elem_bond_force_in: wp.array(dtype=vec3),
        elem_bond_torque_in: wp.array(dtype=vec3),
        # Data out:
        world_sums_out: wp.array2d(dtype=wp.float64),
    ):
        """Launched as (blocks, ``block``) threads (``blocks.py``): a block of one world's
        elements adds its row once (``block_sums`` = 1), another adds per element."""
        blk, lane = wp.tid()
        i, w, live, first, one_world = block_item(elem_world, world_active_in, blk, lane, block, elem_lo, elem_hi, block_sums)
        row = Row()
        if live:
            m = elem_mass[i]
            v = elem_vel_in[i]
            om = elem_angvel_in[i]
            row[SUM_KINETIC] = wp.float64(S(0.5) * m * wp.dot(v, v) + S(0.5) * wp.dot(om, om) / elem_inv_inertia[i])
            a = world_axis[w]
            u = elem_disp_in[i]
            f = elem_bond_force_in[i]
            t = elem_bond_torque_in[i]
            r = elem_pos0[i] - world_com[w]
            fc = vec3(S(0.0), S(0.0), S(0.0))  # the rotation constraint's force and torque
            tc = vec3(S(0.0), S(0.0), S(0.0))
            if world_flags[w] & FLAG_CONSTRAIN != 0:
                fc, tc = constraint_load(world_alpha_in[w], r, m, elem_inv_inertia[i])
            plate = vec3(S(0.0), S(0.0), S(0.0))  # the plates' force
            touching = False
            if world_flags[w] & FLAG_PLATES != 0:
                if contact_model == CONTACT_PENALTY:
                    gap0 = elem_gap0[i]
                    kc = world_k_contact[w]
                    f_lo, f_hi = penalty_forces(gap0[0] + u[a], gap0[1] - u[a] - world_plate_in[w], S(0.0),
                                                S(0.0), kc, S(0.0))
                    plate[a] = f_lo - f_hi
                    touching = f_lo > S(0.0) or f_hi > S(0.0)
                    if touching:
                        row[SUM_CONTACT_ENERGY] = wp.float64(S(0.5) * (f_lo * f_lo + f_hi * f_hi) / kc)
                elif elem_contact_in[i] != FREE:  # held: the plate takes the normal force, the constraint's too
                    plate[a] = -(f[a] + fc[a])
                    touching = True
            net = f + plate + fc
            if world_flags[w] & FLAG_SHEAR != 0 and elem_role[i] == ROLE_DRIVEN:
                net = vec3(S(0.0), S(0.0), S(0.0))  # the drive balances it
            row[SUM_RESIDUAL] = wp.float64(wp.length(net) + wp.length(t + tc) / elem_radius[i])
            row = put_vec(row, SUM_MOMENT, to64(wp.cross(r, plate)))
            if touching and contact_model != CONTACT_PENALTY:
                fc[a] = S(0.0)  # taken by the plate, not by the specimen
            row = put_vec(row, SUM_COUPLE, to64(wp.cross(r, fc) + tc))
            rel0 = elem_pos0[i] - world_center[w]
            shear = world_flags[w] & FLAG_SHEAR != 0
            if shear and elem_role[i] != ROLE_INTERIOR:
                touching = True  # driven, or in a free-face layer: not the shear test's interior
            if not touching:  # the strain regression's elements (eqs. 9-10)
                row[SUM_COUNT] = wp.float64(1.0)
                for k in range(3):
                    c = a + k
                    if c > 2:
                        c = c - 3
                    col = SUM_X0 + 4 * k  # k = 0: along the load; 1, 2: lateral (axis + 1, axis + 2)
                    y0 = wp.float64(rel0[c])
                    uy = wp.float64(u[c])
                    if shear:  # k = 0: u_a against x_b; k = 1: u_b against x_a (shear.py)
                        ab = wp.vec2i(a, world_axis_b[w])
                        if k < 2:
                            y0 = wp.float64(rel0[ab[1 - k]])
                            uy = wp.float64(u[ab[k]])
                    row[col] = y0
                    row[col + 1] = uy
                    row[col + 2] = y0 * uy
                    row[col + 3] = y0 * y0
            row = put_vec(row, SUM_ROTATION, to64(rigid_turn(r, u, elem_quat_in[i], m, elem_inv_inertia[i])))
        if one_world:  # every thread of the block takes this branch or none does
            if world_active_in[first] != 0:
                block_row = wp.tile_sum(wp.tile(row), axis=1)
                wp.tile_atomic_add(world_sums_out, wp.tile_reshape(block_row, shape=(1, N_SUMS)),
                                   offset=(first, 0))
        elif live:
            for c in range(N_SUMS):
                if row[c] != wp.float64(0.0):
                    wp.atomic_add(world_sums_out, w, c, row[c])

    return elem_sums


MAX_CREEP_WINDOWS = 100.0
"""Most windows of creep ``e_change`` counts still to come: the geometric sum ``r / (1 - r)`` of a
creep whose change per window falls by ``r``, capped here for a creep that does not slow down
(r >= 1, or r so close to 1 that two windows cannot tell it from one that does not)."""
TURN_FLOOR = 0.1
"""A change of E between two checks below this share of ``e_change_tol`` over the checks of a window
(relative to E) has no direction for ``e_change``: too small to matter were it kept up for a
whole window, like the noise of a settled reading."""
TURN_SPAN = 4
"""Windows of history ``e_change`` reads for the one-way runs of E before a turn: a turn anywhere in
the last two windows with the run before it counted up to more than a window."""


@wp.func
def hist_e(history: wp.array3d(dtype=wp.float64), w: int, k: int, rec: int, modulus: wp.float64):
    """E at check k [Pa]: the history's row, or this check's ``modulus`` for k = rec."""
    if k == rec:
        return modulus
    return history[w, k, HIST_E]


@wp.func
def e_change(history: wp.array3d(dtype=wp.float64), w: int, rec: int, window: int, modulus: wp.float64,
             tol: wp.float64):
    """How far E [-, relative] may still be from where it settles, read from the history of E.

    Windows of ``window`` checks (one first-mode period each, ``build.E_CHANGE_PERIODS``) end at
    this check, ``rec``; a change of E between two checks below ``TURN_FLOOR`` x ``tol`` /
    ``window`` has no direction (noise). The figure is at least the largest change of E between
    this check and the last ``window`` ones (the amplitude of what still oscillates), and:

    - where E moved one way over the last two windows (no turn), by d1 then d2, the change still
      to come of a geometric creep with ratio ``r = d2 / d1`` per window, ``|d2| r / (1 - r)``
      (capped at ``MAX_CREEP_WINDOWS`` windows of ``|d2|``): a specimen creeping along a slow
      overdamped mode by little per period but for many periods moves E by far more than one
      window shows;
    - where E turned within the last two windows after going one way for more than a window
      (the last ``TURN_SPAN`` windows read): ``INFINITE``, a creep reversing (two modes of opposite
      signs; at the turn E stands still for a window), not readable until the extrapolation sees it
      go one way for two windows;
    - where E turned within the last two windows and has gone one way since for more than half a
      window: ``INFINITE`` too, a creep that has just turned (a fast transient and a slow creep of
      opposite signs, the transient over within a window), read once it has gone that way for two
      windows (the extrapolation then sees it);
    - where it turned after shorter runs both ways, an oscillation: its largest change alone.

    On the largest change alone, each of the first three cases was read early (figures in
    docs/internals/kernels.md#creep-extrapolation).

    ``INFINITE`` until the history holds a window, or without a modulus; with less than two windows
    the largest change alone (a specimen so small that its ramp is shorter than two windows, the
    window raised to ``build.MIN_WINDOW`` checks: read at once, a 5^3 lattice with E_i / E_j = 1e6
    at 5 % comes to rest within a window and buckles in the next).
    """
    if rec < window or modulus == wp.float64(0.0):
        return wp.float64(INFINITE)
    change = wp.float64(0.0)
    for k in range(rec - window, rec):
        change = wp.max(change, wp.abs(modulus - history[w, k, HIST_E]))
    if rec < 2 * window:
        return change / wp.abs(modulus)
    floor = wp.float64(TURN_FLOOR) * tol * wp.abs(modulus) / wp.float64(window)
    turned = bool(False)  # within the last two windows
    run = int(0)
    direction = wp.float64(0.0)
    for k in range(wp.max(1, rec - TURN_SPAN * window), rec + 1):
        step = hist_e(history, w, k, rec, modulus) - history[w, k - 1, HIST_E]
        if wp.abs(step) > floor:
            if step * direction < wp.float64(0.0):
                if k > rec - 2 * window:
                    turned = True
                    if run > window:
                        return wp.float64(INFINITE)
                run = 0
            direction = step
            run += 1
    if turned and 2 * run > window:
        return wp.float64(INFINITE)
    d2 = modulus - history[w, rec - window, HIST_E]
    d1 = history[w, rec - window, HIST_E] - history[w, rec - 2 * window, HIST_E]
    if not turned and d1 * d2 > wp.float64(0.0):
        r = d2 / d1
        ahead = wp.float64(MAX_CREEP_WINDOWS)
        if r < wp.float64(MAX_CREEP_WINDOWS / (1.0 + MAX_CREEP_WINDOWS)):
            ahead = r / (wp.float64(1.0) - r)
        change = wp.max(change, wp.abs(d2) * ahead)
    return change / wp.abs(modulus)


DRAG_STEADY = 0.05
"""Most relative fall of the kinetic energy's decay rate (over the last check interval against over
the last window) for ``adapted_drag`` to read it as one mode's: a faster mode still dying out
makes the rate fall."""
DRAG_RISE = 0.01
"""Most relative rise of that rate (last interval against the window) ``adapted_drag`` reads as
steady: after a cut the mode's rate rises towards ``c / 2``, and read there it would be cut again,
below critical; a steady creep's rate drifts by far less per window
(docs/internals/kernels.md#adaptive-drag)."""
DRAG_OVERDAMPED = 0.25
"""A decay rate below this share of the drag reads as an overdamped mode (``adapted_drag``): a
mode near critical decays at about half the drag, an overdamped one at ``omega^2 / c``."""
DRAG_FLOOR = 0.05
"""Least drag ``adapted_drag`` sets, as a share of the set-up's."""


@wp.func
def decay_rate(ke_from: wp.float64, ke_to: wp.float64, time: wp.float64):
    """The rate [1/s] at which velocities decay when the kinetic energy falls from ``ke_from`` to
    ``ke_to`` [J] in ``time`` [s]: ``ln(ke_from / ke_to) / (2 time)``."""
    return wp.log(ke_from / ke_to) / (wp.float64(2.0) * time)


@wp.func
def adapted_drag(history: wp.array3d(dtype=wp.float64), w: int, rec: int, window: int, step: int, ke: wp.float64,
                 dt: wp.float64, drag: wp.float64, ceiling: wp.float64):
    """The mass drag [1/s] to go on with: ``drag``, or lower where the slowest mode creeps overdamped.

    A mass drag ``c`` damps a mode of angular frequency ``omega`` with ratio ``c / (2 omega)``, so a
    drag set at the slowest *axial* mode (``build.slowest_period``) overdamps a slower one: a
    packing loaded along its stiff axis has soft lateral modes under the load, and creeps along
    them at the overdamped rate ``lam ~ omega^2 / c``, far below ``omega``. Late in a relaxation the
    kinetic energy is that mode's alone and decays as ``exp(-2 lam t)``: the same rate ``lam`` over
    the last check interval and over the last ``window`` checks (a first-mode period, at least two
    intervals; ``DRAG_STEADY``, ``DRAG_RISE``), well below the drag (``lam < DRAG_OVERDAMPED c``),
    reads it. The mode's frequency is then exact, ``omega^2 = lam (c - lam)`` (``lam`` the slow root
    of ``lam^2 - c lam + omega^2 = 0``), and ``c = 2 omega`` damps it critically: it relaxes at
    ``omega``, the fastest a mass drag can, and every faster mode at least as fast. ``lam < c / 4``
    gives at most ``0.87 c``: the drag is only ever lowered, never below ``DRAG_FLOOR`` of the
    set-up's drag ``ceiling``. A faster mode's rate still mixed into ``lam`` overestimates
    ``omega``: the drag then stays a little above critical, the safe side.

    After a cut the mode's rate rises towards ``c / 2``; read there, it would cut the drag again,
    below critical for the mode, and the certificate's extrapolation (``e_change``), which assumes
    a creep that slows one way, reads its overshoot: hence ``DRAG_RISE``. A slower mode found later
    is cut for in turn.

    The equilibrium does not depend on the drag: this only changes how fast it is reached
    (figures in docs/internals/kernels.md#adaptive-drag)."""
    span = wp.max(window, 2)
    if rec < span or ke <= wp.float64(0.0):
        return drag
    ke_last = history[w, rec - 1, HIST_KINETIC]
    ke_span = history[w, rec - span, HIST_KINETIC]
    if not (ke_span > ke_last and ke_last > ke):
        return drag
    lam = decay_rate(ke_last, ke, (wp.float64(step) - history[w, rec - 1, HIST_STEP]) * dt)
    lam_span = decay_rate(ke_span, ke, (wp.float64(step) - history[w, rec - span, HIST_STEP]) * dt)
    falling = lam_span - lam > wp.float64(DRAG_STEADY) * lam_span  # faster modes still dying out
    rising = lam - lam_span > wp.float64(DRAG_RISE) * lam_span  # the transient after a cut
    if falling or rising or lam >= wp.float64(DRAG_OVERDAMPED) * drag:
        return drag
    return wp.max(wp.float64(2.0) * wp.sqrt(lam * (drag - lam)), wp.float64(DRAG_FLOOR) * ceiling)


@functools.cache
def _world_check(p: Precision):
    S = p.scalar

    @wp.func
    def path_works(path: wp.array2d(dtype=wp.float64), w: int, plate: wp.float64, force: wp.float64,
                   rotation: wp.vec3d, moment: wp.vec3d):
        """Add this check's increments (trapezoid) to the plate work and the rigid-rotation work [J]."""
        d_theta = rotation - wp.vec3d(path[w, PATH_ROTATION], path[w, PATH_ROTATION + 1], path[w, PATH_ROTATION + 2])
        m_mean = (moment + wp.vec3d(path[w, PATH_MOMENT], path[w, PATH_MOMENT + 1], path[w, PATH_MOMENT + 2])) * wp.float64(0.5)
        path[w, PATH_PLATE_WORK] += wp.float64(0.5) * (force + path[w, PATH_FORCE]) * (plate - path[w, PATH_PLATE])
        path[w, PATH_RIGID_WORK] += wp.dot(m_mean, d_theta)
        path[w, PATH_PLATE] = plate
        path[w, PATH_FORCE] = force
        for k in range(3):
            path[w, PATH_ROTATION + k] = rotation[k]
            path[w, PATH_MOMENT + k] = moment[k]

    @wp.kernel(module="unique")
    def world_check(
        # Model:
        world_load_steps: wp.array(dtype=wp.int32),
        world_max_steps: wp.array(dtype=wp.int32),
        world_area: wp.array(dtype=wp.float64),
        world_inv_j: wp.array(dtype=wp.mat33d),
        world_window: wp.array(dtype=wp.int32),
        world_flags: wp.array(dtype=wp.int32),
        world_cell_volume: wp.array(dtype=wp.float64),
        world_dt: wp.array(dtype=S),
        world_drag: wp.array(dtype=S),
        tolerance: wp.vec3d,
        # Data in:
        world_plate_in: wp.array(dtype=S),
        world_reaction_in: wp.array2d(dtype=wp.float64),
        world_step_in: wp.array(dtype=wp.int32),
        # Data out:
        world_sums_out: wp.array2d(dtype=wp.float64),
        world_active_out: wp.array(dtype=wp.int32),
        world_status_out: wp.array(dtype=wp.int32),
        world_nrec_out: wp.array(dtype=wp.int32),
        world_history_out: wp.array3d(dtype=wp.float64),
        world_path_out: wp.array2d(dtype=wp.float64),
        world_result_out: wp.array2d(dtype=wp.float64),
        world_drag_now_out: wp.array(dtype=S),
    ):
        """``tolerance``: (kinetic/elastic energy, residual, e_change) limits of the certificate; where
        ``FLAG_ADAPT_DRAG``, the mass drag to go on with (``adapted_drag``)."""
        w = wp.tid()
        if world_active_out[w] == 0:
            return
        sums = world_sums_out
        step = world_step_in[w]
        ke = sums[w, SUM_KINETIC]
        eel = sums[w, SUM_BOND_ENERGY] + sums[w, SUM_CONTACT_ENERGY]
        n = sums[w, SUM_COUNT]
        strain = wp.float64(0.0)  # compression positive (eqs. 9-10)
        nu_1 = wp.float64(0.0)
        nu_2 = wp.float64(0.0)
        f_lo = world_reaction_in[w, 0]
        f_hi = world_reaction_in[w, 1]
        force = wp.float64(0.5) * (f_lo + f_hi)
        if world_flags[w] & FLAG_SHEAR != 0:  # shear.py: gamma and tau S from the interior
            if n > wp.float64(1.0):
                strain = regression_slope(sums, w, SUM_X0, n) + regression_slope(sums, w, SUM_LATERAL, n)
                force = -sums[w, SUM_VIRIAL] / (n * world_cell_volume[w]) * world_area[w]
        else:
            if n > wp.float64(1.0):
                strain = -regression_slope(sums, w, SUM_X0, n)
            if strain != wp.float64(0.0):  # lateral expansion over axial compression
                nu_1 = regression_slope(sums, w, SUM_LATERAL, n) / strain
                nu_2 = regression_slope(sums, w, SUM_LATERAL + 4, n) / strain
        modulus = wp.float64(0.0)
        residual = wp.float64(INFINITE)
        if strain != wp.float64(0.0):
            modulus = force / (world_area[w] * strain)
        if force > wp.float64(0.0):
            residual = sums[w, SUM_RESIDUAL] / force
        ke_ratio = wp.float64(INFINITE)
        if eel > wp.float64(0.0):
            ke_ratio = ke / eel
        rec = world_nrec_out[w]
        change = e_change(world_history_out, w, rec, world_window[w], modulus, tolerance[2])
        plate = wp.float64(world_plate_in[w])
        rotation = world_inv_j[w] * wp.vec3d(sums[w, SUM_ROTATION], sums[w, SUM_ROTATION + 1], sums[w, SUM_ROTATION + 2])
        moment = wp.vec3d(sums[w, SUM_MOMENT], sums[w, SUM_MOMENT + 1], sums[w, SUM_MOMENT + 2])
        couple = wp.vec3d(sums[w, SUM_COUPLE], sums[w, SUM_COUPLE + 1], sums[w, SUM_COUPLE + 2])
        path_works(world_path_out, w, plate, f_hi, rotation, moment)
        if rec < world_history_out.shape[1]:
            flags = world_flags[w]
            loaded = flags & FLAG_AFFINE != 0 or step >= world_load_steps[w]  # no adapting during a ramp
            if flags & FLAG_ADAPT_DRAG != 0 and loaded:
                drag = adapted_drag(world_history_out, w, rec, world_window[w], step, ke, wp.float64(world_dt[w]),
                                    wp.float64(world_drag_now_out[w]), wp.float64(world_drag[w]))
                world_drag_now_out[w] = S(drag)
            h = world_history_out
            h[w, rec, HIST_STEP] = wp.float64(step)
            h[w, rec, HIST_PLATE] = plate
            h[w, rec, HIST_FORCE] = force
            h[w, rec, HIST_STRAIN] = strain
            h[w, rec, HIST_KINETIC] = ke
            h[w, rec, HIST_ELASTIC] = eel
            h[w, rec, HIST_FORCE_LO] = f_lo
            h[w, rec, HIST_FORCE_HI] = f_hi
            h[w, rec, HIST_E] = modulus
            h[w, rec, HIST_RESIDUAL] = residual
            world_nrec_out[w] = rec + 1

        status = STATUS_RUNNING
        at_rest = step >= world_load_steps[w] and ke_ratio <= tolerance[0] and residual <= tolerance[1]
        readable = n > wp.float64(1.0) and strain > wp.float64(0.0) and modulus > wp.float64(0.0)
        if not (wp.isfinite(ke) and wp.isfinite(eel) and wp.isfinite(force)):
            status = STATUS_DIVERGED
        elif at_rest and not readable:
            status = STATUS_NO_STRAIN
        elif at_rest and change <= tolerance[2]:
            status = STATUS_CONVERGED
        elif step >= world_max_steps[w]:
            status = STATUS_STEP_BUDGET
        if status != STATUS_RUNNING:
            world_status_out[w] = status
            world_active_out[w] = 0
            r = world_result_out
            r[w, RESULT_STEP] = wp.float64(step)
            r[w, RESULT_FORCE] = force
            r[w, RESULT_STRAIN] = strain
            r[w, RESULT_E] = modulus
            r[w, RESULT_KE_RATIO] = ke_ratio
            r[w, RESULT_POISSON_1] = nu_1
            r[w, RESULT_POISSON_2] = nu_2
            r[w, RESULT_RESIDUAL] = residual
            r[w, RESULT_E_CHANGE] = change
            for k in range(3):
                r[w, RESULT_ROTATION + k] = rotation[k]
                r[w, RESULT_COUPLE + k] = couple[k]
            r[w, RESULT_PLATE_WORK] = world_path_out[w, PATH_PLATE_WORK]
            r[w, RESULT_RIGID_WORK] = world_path_out[w, PATH_RIGID_WORK]
        for c in range(N_SUMS):
            sums[w, c] = wp.float64(0.0)

    return world_check

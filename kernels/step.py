"""Time integration of every world at once (docs/method.md §3): one velocity-Verlet step.

1. ``world_begin``   (W threads): advance the world's step counter and the
   moving plate along the loading profile; clear the plate reactions; turn
   the last step's angular momentum and moment into the rigid angular
   velocity and acceleration to remove (``rotation="suppressed"``).
2. ``elem_predict``  (N threads): half kick ``v += f/m dt/2`` and drift
   ``u += v dt`` of the displacement; same for rotation, the quaternion
   advanced by the exact rotation ``exp(w dt)`` (world-frame angular
   velocity) and renormalised; elements that reach a rigid plate are held by
   it (``contacts.py``).
3. ``bond_forces``   (B threads, ``beam.py``): forces of every bond, added to
   the sums of its two elements (``elem_bond_force``, ``elem_bond_torque``) by
   atomics, or through a gather per element (``tuning.BOND_EXCHANGE``).
4. ``elem_correct``  (N threads): the element's bond sums, plate contact,
   damping, second half kick.

A shear test's driven elements (``shear.py``) follow their prescribed
displacement along the moving plate's ramp (``world_plate`` is then the
ramp's fraction); their rotations are free. After step 4 displacements and
velocities are synchronous, so what ``measure.py`` reads then belongs to one
instant.

Loading (``SolverOptions.start``; docs/method.md §6 asks for a quasi-static travel):

- ``"ramp"`` (the paper preset): from rest, the moving plate travels ``U (tau -
  sin(2 pi tau) / (2 pi))``, ``tau = step / load_steps`` in [0, 1] (velocity and
  acceleration zero at both ends), then holds; it leaves a residual vibration
  of order ``(P / T)^3`` of a mode of period ``P`` after a ramp of duration ``T``.
- ``"affine"`` (the default): the plate is at its travel ``U`` from the first
  step and the specimen starts at rest from the affine compression between
  the plates (``affine_start``): ``u_a = -U s``, ``s = gap_lo / (gap_lo +
  gap_hi)`` (0 on the fixed plate, 1 on the moving one: no element passes a
  plate). The relaxation then only finds the non-affine part (lateral
  expansion, local fluctuations, an off-axis cut's shear). The world is held
  ``load_steps`` (the ramp's length) before it may be read: a slow mode
  starting from rest leaves E standing still for a while, which the
  certificate would otherwise take for rest (docs/internals/kernels.md#affine-start).
  The equilibrium of a linear elastic specimen with unilateral plates is
  unique (a convex energy), so the start does not choose it; past the
  microbuckling stress it can (``service/study/stability.py``), and the study warns.

Rigid rotation suppressed (``rotation="suppressed"``, the default; docs/method.md
§6): a specimen with jagged faces touches frictionless plates at a few
asperities whose couple the plates cannot resist, so it turns bodily, a
mechanism of the set-up and not of the material
(docs/internals/kernels.md#plates-and-the-rigid-rotation). The constraint
``C = sum_i m_i r_i x u_i + I_i theta_i = 0`` (``r_i`` the rest position from
the centre of mass) holds the mass-weighted mean rotation, the elements' own
included, at zero; linear in the displacements, it removes only the rigid
rotation and adds no stiffness to any deformation mode. It is enforced
exactly, as an M-orthogonal projection each step:

- the constraint force ``-m alpha x r`` (and ``-I alpha`` on the spin) is part
  of the element's force, so damping sees the net out-of-balance force, which
  vanishes at equilibrium;
- ``elem_correct`` sums ``L = sum m r x v + I w``, the moment ``M = sum r x f +
  t`` of the elastic forces (constraint force included, damping not: local
  damping does not conserve momentum, and feeding its moment back through the
  constraint diverges with mass damping; the next step's ``omega`` removes the
  rigid acceleration it gives) and ``C``; on a held element the
  plate takes the normal part (its multiplier of the constrained problem), so
  the element is released when bonds and constraint together pull it away;
- ``world_begin`` forms ``omega = J^-1 L``, ``d alpha = J^-1 M`` (added to
  ``alpha``) and ``J^-1 C``, ``J = sum m (|r|^2 1 - r r^T) + I 1``; the next
  predict removes ``omega x r`` (and ``omega`` from the spins) from the
  velocities, ``d alpha x r`` from its half kick's accelerations, and the rigid
  rotation ``J^-1 C`` from the displacements and orientations (plates catching
  elements move them, and rotations do not add), so the drift never sees a
  rigid rotation;
- the normal coordinate of an element held by a rigid plate is the plate's:
  it is left out of the projection, whose metric is then ``J' = J - sum_held m
  g g^T``, ``g_k = (e_k x r) . e_a`` (summed with L and M), so that plate and
  constraint hold together.

The reaction couple is ``-M`` (read at the check, ``WorldResult.couple``).
All three axes are constrained: the plates exert no moment about the load
axis and cannot hold the other two against the asperities' couple.
``"free"`` is the paper's literal set-up.

The per-world sums and plate reactions would otherwise be every element's
atomic add on one address (11,500 same-address float64 adds per quantity and
step for a paper-size packing), which a GPU serialises. On a GPU
``elem_correct`` runs in blocks of ``tuning.CUDA_ELEMENT_BLOCK`` threads: a block
of one world's elements sums them in the block (a tile reduction) and adds
each sum once, a block that straddles two worlds adds per element; the sums
are spread over ``momentum_slots`` rows per world (a block adds to row ``w
slots + blk mod slots``, an element to ``w slots + i mod slots``;
``world_begin`` adds the rows up and zeroes them). A CPU thread adds in turn
anyway: one-lane blocks and one row there (``tuning.element_block``,
``tuning.momentum_slots``), its sums in element order.

Mass-proportional damping (``SolverOptions.mass_damping``, the default): a drag
``-c m v`` and ``-c I w`` on every element, ``c`` [1/s] per world (``build.world_setup``:
at the specimen's slowest axial mode), vanishing at rest; with
``SolverOptions.mass_damping_adaptive`` (the default) a check may lower a world's ``c`` to
critical for a slower mode it overdamps (``measure.adapted_drag``, ``BatchData.world_drag_now``).
It replaces the local damping: with the rotation constraint the two together grow a rigid mode
without bound. Optional local non-viscous damping (``SolverOptions.local_damping`` = alpha,
Cundall's "local damping" of PFC): every force and torque component gets ``-alpha |f_k|
sign(v_k)``; it removes the same fraction of energy per cycle from every mode, vanishes with the
out-of-balance force (the static answer is unchanged) and, bounded by the force itself, never
makes a mode creep overdamped. A held element's components along the load are left to the plate.
"""


import functools
from typing import NamedTuple

import warp as wp

from .blocks import block_item
from .contacts import FREE, HELD_HI, HELD_LO, contact_funcs
from .precision import Precision
from .tuning import kernel_options
from .types import CONTACT_RIGID, FLAG_AFFINE, FLAG_CONSTRAIN, FLAG_PLATES, FLAG_SHEAR, ROLE_DRIVEN


SUM_COLUMNS = 12
"""Columns of ``world_momentum``: angular momentum (0..2), moment (3..5), the held elements' share of the
projection's metric (6..8) and the constraint's value (9..11). A held element's ``g = r x e_a`` has no
component along the load axis ``a``, so its share ``m g g^T`` lives in the two transverse axes ``lo < hi``:
``m g_lo^2, m g_lo g_hi, m g_hi^2`` (``transverse_axes``), three columns instead of the upper triangle's six,
whose other three were zeros (the same sums bit for bit)."""

Sums = wp.types.vector(length=SUM_COLUMNS, dtype=wp.float64)
"""One element's share of a world's constraint sums (the columns of ``world_momentum``)."""


@wp.func
def transverse_axes(a: int):
    """The two axes across the load axis ``a``, in increasing order."""
    lo = 0
    hi = 2
    if a == 0:
        lo = 1
    if a == 2:
        hi = 1
    return lo, hi


class StepKernels(NamedTuple):
    """The kernels of one step: ``world_begin``, ``elem_predict``, ``elem_correct`` (see the module docstring)."""

    world_begin: wp.Kernel
    elem_predict: wp.Kernel
    elem_correct: wp.Kernel
    affine_start: wp.Kernel


@functools.cache
def step_kernels(p: Precision) -> StepKernels:
    """The integration kernels for precision ``p``."""
    return StepKernels(_world_begin(p), _elem_predict(p), _elem_correct(p), _affine_start(p))


@functools.cache
def _affine_start(p: Precision):
    S, vec2, vec3 = p.scalar, p.vec2, p.vec3

    @wp.kernel(module="unique")
    def affine_start(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_gap0: wp.array(dtype=vec2),
        world_axis: wp.array(dtype=wp.int32),
        world_travel: wp.array(dtype=S),
        world_flags: wp.array(dtype=wp.int32),
        # Data in:
        world_step_in: wp.array(dtype=wp.int32),
        # Data out:
        elem_disp_out: wp.array(dtype=vec3),
    ):
        """The affine compression between the plates (module docstring) of every element of a world that
        starts affine and has not stepped yet; its velocity and rotation stay at rest."""
        i = wp.tid()
        w = elem_world[i]
        if world_step_in[w] != 0 or world_flags[w] & FLAG_AFFINE == 0:
            return
        gap = elem_gap0[i]
        span = gap[0] + gap[1]
        share = S(0.0)
        if span > S(0.0):
            share = gap[0] / span
        u = vec3(S(0.0), S(0.0), S(0.0))
        u[world_axis[w]] = -world_travel[w] * share
        elem_disp_out[i] = u

    return affine_start


@functools.cache
def _world_begin(p: Precision):
    S, vec3 = p.scalar, p.vec3
    two_pi = 6.283185307179586

    @wp.kernel(module="unique")
    def world_begin(
        # Model:
        world_dt: wp.array(dtype=S),
        world_load_steps: wp.array(dtype=wp.int32),
        world_travel: wp.array(dtype=S),
        world_flags: wp.array(dtype=wp.int32),
        world_axis: wp.array(dtype=wp.int32),
        world_inv_j: wp.array(dtype=wp.mat33d),
        momentum_slots: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        # Data out:
        world_step_out: wp.array(dtype=wp.int32),
        world_plate_out: wp.array(dtype=S),
        world_plate_vel_out: wp.array(dtype=S),
        world_reaction_out: wp.array2d(dtype=wp.float64),
        world_momentum_out: wp.array2d(dtype=wp.float64),
        world_omega_out: wp.array(dtype=vec3),
        world_alpha_out: wp.array(dtype=vec3),
        world_alpha_step_out: wp.array(dtype=vec3),
        world_theta_out: wp.array(dtype=vec3),
    ):
        w = wp.tid()
        if world_active_in[w] == 0:
            return
        step = world_step_out[w] + 1
        world_step_out[w] = step
        n_load = world_load_steps[w]
        tau = wp.min(float(step) / float(n_load), 1.0)
        if world_flags[w] & FLAG_AFFINE != 0:
            tau = 1.0  # the plate at its travel from the first step
        ramp = tau - wp.sin(two_pi * tau) / two_pi
        rate = (1.0 - wp.cos(two_pi * tau)) / float(n_load)  # d ramp / d step
        if tau >= 1.0:
            rate = 0.0
        u = world_travel[w]
        world_plate_out[w] = u * S(ramp)
        world_plate_vel_out[w] = u * S(rate) / world_dt[w]
        world_reaction_out[w, 0] = wp.float64(0.0)
        world_reaction_out[w, 1] = wp.float64(0.0)
        if world_flags[w] & FLAG_CONSTRAIN != 0:
            mom = Sums()
            for slot in range(w * momentum_slots, (w + 1) * momentum_slots):
                for c in range(SUM_COLUMNS):
                    mom[c] = mom[c] + world_momentum_out[slot, c]
                    world_momentum_out[slot, c] = wp.float64(0.0)
            lo, hi = transverse_axes(world_axis[w])
            held = wp.mat33d()
            held[lo, lo] = mom[6]
            held[lo, hi] = mom[7]
            held[hi, lo] = mom[7]
            held[hi, hi] = mom[8]
            inv_j = wp.inverse(wp.inverse(world_inv_j[w]) - held)
            omega = inv_j * wp.vec3d(mom[0], mom[1], mom[2])
            d_alpha = inv_j * wp.vec3d(mom[3], mom[4], mom[5])
            world_omega_out[w] = vec3(S(omega[0]), S(omega[1]), S(omega[2]))
            step_alpha = vec3(S(d_alpha[0]), S(d_alpha[1]), S(d_alpha[2]))
            world_alpha_step_out[w] = step_alpha
            world_alpha_out[w] = world_alpha_out[w] + step_alpha
            theta = inv_j * wp.vec3d(mom[9], mom[10], mom[11])
            world_theta_out[w] = vec3(S(theta[0]), S(theta[1]), S(theta[2]))

    return world_begin


@functools.cache
def _elem_predict(p: Precision):
    S, vec2, vec3, quat = p.scalar, p.vec2, p.vec3, p.quat
    hold = contact_funcs(p).hold

    @wp.kernel(module="unique", **kernel_options("elem_predict", p.name))
    def elem_predict(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        elem_pos0: wp.array(dtype=vec3),
        elem_gap0: wp.array(dtype=vec2),
        elem_role: wp.array(dtype=wp.int32),
        elem_drive: wp.array(dtype=vec3),
        world_dt: wp.array(dtype=S),
        world_axis: wp.array(dtype=wp.int32),
        world_flags: wp.array(dtype=wp.int32),
        world_com: wp.array(dtype=vec3),
        contact_model: int,
        elem_lo: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        world_plate_in: wp.array(dtype=S),
        world_plate_vel_in: wp.array(dtype=S),
        world_omega_in: wp.array(dtype=vec3),
        world_alpha_step_in: wp.array(dtype=vec3),
        world_theta_in: wp.array(dtype=vec3),
        elem_force_in: wp.array(dtype=vec3),
        elem_torque_in: wp.array(dtype=vec3),
        # Data out:
        elem_disp_out: wp.array(dtype=vec3),
        elem_quat_out: wp.array(dtype=quat),
        elem_vel_out: wp.array(dtype=vec3),
        elem_angvel_out: wp.array(dtype=vec3),
        elem_contact_out: wp.array(dtype=wp.int32),
    ):
        """Element ``i = elem_lo + tid`` (a launch per segment of ``LaunchSize.segments``)."""
        i = elem_lo + wp.tid()
        w = elem_world[i]
        if world_active_in[w] == 0:
            return
        dt = world_dt[w]
        half = S(0.5) * dt
        v = elem_vel_out[i]
        om = elem_angvel_out[i]
        flags = world_flags[w]
        a = world_axis[w]
        u = elem_disp_out[i]
        q = elem_quat_out[i]
        if flags & FLAG_CONSTRAIN != 0:  # remove the rigid rotation (module docstring)
            r = elem_pos0[i] - world_com[w]
            omega = world_omega_in[w]
            alpha = world_alpha_step_in[w]
            theta = world_theta_in[w]
            dv = wp.cross(omega, r) + wp.cross(alpha, r) * half
            du = wp.cross(theta, r)
            if elem_contact_out[i] != FREE:
                dv[a] = S(0.0)  # the plate holds it
                du[a] = S(0.0)
            v = v - dv
            om = om - omega - alpha * half
            u = u - du
            q = wp.normalize(quat(-S(0.5) * theta[0], -S(0.5) * theta[1], -S(0.5) * theta[2], S(1.0)) * q)
        v = v + elem_force_in[i] * (elem_inv_mass[i] * half)
        om = om + elem_torque_in[i] * (elem_inv_inertia[i] * half)
        u = u + v * dt
        if flags & FLAG_PLATES != 0 and contact_model == CONTACT_RIGID:
            gap0 = elem_gap0[i]
            plate = world_plate_in[w]
            c = hold(elem_contact_out[i], gap0[0] + u[a], gap0[1] - u[a] - plate)
            if c == HELD_LO:
                u[a] = -gap0[0]
                v[a] = S(0.0)
            elif c == HELD_HI:
                u[a] = gap0[1] - plate
                v[a] = -world_plate_vel_in[w]
            elem_contact_out[i] = c
        if flags & FLAG_SHEAR != 0 and elem_role[i] == ROLE_DRIVEN:  # the shear test's boundary layer
            u = elem_drive[i] * world_plate_in[w]
            v = elem_drive[i] * world_plate_vel_in[w]
        elem_vel_out[i] = v
        elem_angvel_out[i] = om
        elem_disp_out[i] = u
        speed = wp.length(om)
        if speed > S(0.0):
            q = wp.normalize(wp.quat_from_axis_angle(om / speed, speed * dt) * q)
        elem_quat_out[i] = q

    return elem_predict


class ElementFuncs(NamedTuple):
    damped: wp.Function
    rotation_vector: wp.Function
    constraint_load: wp.Function
    rigid_turn: wp.Function


@functools.cache
def element_funcs(p: Precision) -> ElementFuncs:
    """``damped`` (drag and local damping),
    ``rotation_vector`` (of an orientation), and the rotation constraint's ``constraint_load`` on an
    element and ``rigid_turn`` (an element's share of the rotation it holds at zero)."""
    S, vec3, quat = p.scalar, p.vec3, p.quat

    @wp.func
    def sign(x: S) -> S:
        """-1, 0 or 1 (``wp.sign`` gives 1 at 0, which would damp a component at rest)."""
        if x > S(0.0):
            return S(1.0)
        if x < S(0.0):
            return S(-1.0)
        return S(0.0)

    @wp.func
    def damped(f: vec3, t: vec3, v: vec3, om: vec3, drag_t: S, drag_r: S, local_damping: S):
        """Mass-proportional drag (``drag_t = c m``, ``drag_r = c I``), then local non-viscous
        damping ``-alpha |f_k| sign(v_k)`` per component (none on a component at rest)."""
        f = f - v * drag_t
        t = t - om * drag_r
        if local_damping > S(0.0):
            for k in range(3):
                f[k] = f[k] - local_damping * wp.abs(f[k]) * sign(v[k])
                t[k] = t[k] - local_damping * wp.abs(t[k]) * sign(om[k])
        return f, t

    @wp.func
    def rotation_vector(q: quat) -> vec3:
        """Rotation vector [rad] of a unit quaternion (x, y, z, w)."""
        v = vec3(q[0], q[1], q[2])
        if q[3] < S(0.0):  # q and -q are the same rotation
            v = -v
        s = wp.length(v)
        if s < S(1.0e-30):
            return v * S(2.0)
        return v * (S(2.0) * wp.atan2(s, wp.abs(q[3])) / s)

    @wp.func
    def constraint_load(alpha: vec3, r: vec3, m: S, inv_inertia: S):
        """Force and torque of the rotation constraint (module docstring) on an element at ``r`` from
        the centre of mass: ``-(alpha x r) m`` and ``-alpha I``."""
        return -wp.cross(alpha, r) * m, -alpha / inv_inertia

    @wp.func
    def rigid_turn(r: vec3, u: vec3, q: quat, m: S, inv_inertia: S):
        """An element's share of the rigid rotation the constraint holds at zero: ``m r x u + I theta``."""
        return wp.cross(r, u) * m + rotation_vector(q) / inv_inertia

    return ElementFuncs(damped, rotation_vector, constraint_load, rigid_turn)


@functools.cache
def _elem_correct(p: Precision):
    S, vec2, vec3, quat = p.scalar, p.vec2, p.vec3, p.quat
    ef = element_funcs(p)
    damped, constraint_load, rigid_turn = ef.damped, ef.constraint_load, ef.rigid_turn
    cf = contact_funcs(p)
    rigid_reaction, penalty_forces = cf.rigid_reaction, cf.penalty_forces

    @wp.kernel(module="unique", **kernel_options("elem_correct", p.name))
    def elem_correct(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_mass: wp.array(dtype=S),
        elem_inv_mass: wp.array(dtype=S),
        elem_inv_inertia: wp.array(dtype=S),
        elem_pos0: wp.array(dtype=vec3),
        elem_gap0: wp.array(dtype=vec2),
        elem_role: wp.array(dtype=wp.int32),
        world_dt: wp.array(dtype=S),
        world_axis: wp.array(dtype=wp.int32),
        world_flags: wp.array(dtype=wp.int32),
        world_com: wp.array(dtype=vec3),
        world_k_contact: wp.array(dtype=S),
        world_eta: wp.array(dtype=S),
        contact_model: int,
        local_damping: S,
        kick: S,
        loads: int,
        momentum_slots: int,
        elem_lo: int,
        elem_hi: int,
        block: int,
        block_sums: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        world_plate_in: wp.array(dtype=S),
        world_plate_vel_in: wp.array(dtype=S),
        world_alpha_in: wp.array(dtype=vec3),
        world_drag_in: wp.array(dtype=S),
        elem_disp_in: wp.array(dtype=vec3),
        elem_quat_in: wp.array(dtype=quat),
        elem_bond_force_in: wp.array(dtype=vec3),
        elem_bond_torque_in: wp.array(dtype=vec3),
        # Data out:
        elem_vel_out: wp.array(dtype=vec3),
        elem_angvel_out: wp.array(dtype=vec3),
        elem_force_out: wp.array(dtype=vec3),
        elem_torque_out: wp.array(dtype=vec3),
        elem_contact_out: wp.array(dtype=wp.int32),
        world_reaction_out: wp.array2d(dtype=wp.float64),
        world_momentum_out: wp.array2d(dtype=wp.float64),
    ):
        """Launched as (blocks, ``block``) threads with ``block_dim = block``: element
        ``i = elem_lo + blk block + lane`` of the segment ``[elem_lo, elem_hi)``. ``loads`` = 0 leaves out
        plates, damping and the constraint (bond forces alone: the power iteration). A block whose elements all belong to one world (and
        ``block_sums`` = 1) sums their plate reactions and constraint sums in the block and adds each sum
        once (module docstring); another adds per element."""
        blk, lane = wp.tid()
        i, w, live, first, one_world = block_item(elem_world, world_active_in, blk, lane, block, elem_lo, elem_hi, block_sums)
        sums = Sums()  # this element's share of the constraint's sums (columns of world_momentum)
        react = wp.vec2d(wp.float64(0.0), wp.float64(0.0))  # and of the plate reactions
        flags = world_flags[w] * loads
        if live:
            f = elem_bond_force_in[i]
            t = elem_bond_torque_in[i]
            v = elem_vel_out[i]
            om = elem_angvel_out[i]
            a = world_axis[w]
            held = FREE
            r = elem_pos0[i] - world_com[w]
            if flags & FLAG_CONSTRAIN != 0:  # the rotation constraint's force (module docstring)
                fc, tc = constraint_load(world_alpha_in[w], r, elem_mass[i], elem_inv_inertia[i])
                f = f + fc
                t = t + tc
            if flags & FLAG_PLATES != 0:
                if contact_model == CONTACT_RIGID:
                    held = elem_contact_out[i]
                    reaction = rigid_reaction(held, f[a])
                    if reaction >= S(0.0):
                        f[a] = S(0.0)
                        react[held - 1] = wp.float64(reaction)
                    else:
                        held = FREE
                    elem_contact_out[i] = held
                else:
                    gap0 = elem_gap0[i]
                    u_a = elem_disp_in[i][a]
                    kc = world_k_contact[w]
                    f_lo, f_hi = penalty_forces(gap0[0] + u_a, gap0[1] - u_a - world_plate_in[w], v[a],
                                                world_plate_vel_in[w], kc,
                                                S(2.0) * world_eta[w] * wp.sqrt(kc * elem_mass[i]))
                    f[a] = f[a] + f_lo - f_hi
                    react = wp.vec2d(wp.float64(wp.max(f_lo, S(0.0))), wp.float64(wp.max(f_hi, S(0.0))))
            mom = wp.cross(r, f) + t  # of the net elastic force: the constraint's correction (not the damping's)
            if loads != 0:
                drag = world_drag_in[w]
                f, t = damped(f, t, v, om, drag * elem_mass[i], drag / elem_inv_inertia[i], local_damping)
            if held != FREE:
                f[a] = S(0.0)  # a held element follows its plate
            if flags & FLAG_SHEAR != 0 and elem_role[i] == ROLE_DRIVEN:
                f = vec3(S(0.0), S(0.0), S(0.0))  # its translation is prescribed
            elem_force_out[i] = f
            elem_torque_out[i] = t
            h = kick * world_dt[w]
            v = v + f * (elem_inv_mass[i] * h)
            om = om + t * (elem_inv_inertia[i] * h)
            elem_vel_out[i] = v
            elem_angvel_out[i] = om
            if flags & FLAG_CONSTRAIN != 0:
                m_i = elem_mass[i]
                ang = wp.cross(r, v) * m_i + om / elem_inv_inertia[i]
                rot = rigid_turn(r, elem_disp_in[i], elem_quat_in[i], m_i, elem_inv_inertia[i])
                for k in range(3):
                    sums[k] = wp.float64(ang[k])
                    sums[3 + k] = wp.float64(mom[k])
                    sums[9 + k] = wp.float64(rot[k])
                if held != FREE:  # its normal coordinate is the plate's: out of the projection's metric
                    e = vec3(S(0.0), S(0.0), S(0.0))
                    e[a] = S(1.0)
                    g = wp.cross(r, e)  # g_k = (e_k x r) . e_a, zero along a (SUM_COLUMNS)
                    lo, hi = transverse_axes(a)
                    sums[6] = wp.float64(m_i * g[lo] * g[lo])
                    sums[7] = wp.float64(m_i * g[lo] * g[hi])
                    sums[8] = wp.float64(m_i * g[hi] * g[hi])
        if one_world:  # every thread of the block takes this branch or none does
            if world_active_in[first] != 0 and flags & FLAG_PLATES != 0:
                block_react = wp.tile_sum(wp.tile(react), axis=1)
                wp.tile_atomic_add(world_reaction_out, wp.tile_reshape(block_react, shape=(1, 2)), offset=(first, 0))
            if world_active_in[first] != 0 and flags & FLAG_CONSTRAIN != 0:
                block_constraint = wp.tile_sum(wp.tile(sums), axis=1)
                block_row = first * momentum_slots + blk % momentum_slots
                wp.tile_atomic_add(world_momentum_out, wp.tile_reshape(block_constraint, shape=(1, SUM_COLUMNS)),
                                   offset=(block_row, 0))
        elif live:
            for k in range(2):
                if react[k] > wp.float64(0.0):
                    wp.atomic_add(world_reaction_out, w, k, react[k])
            if flags & FLAG_CONSTRAIN != 0:
                row = w * momentum_slots + i % momentum_slots  # spread over the world's rows (module docstring)
                for c in range(SUM_COLUMNS):
                    if sums[c] != wp.float64(0.0):
                        wp.atomic_add(world_momentum_out, row, c, sums[c])

    return elem_correct

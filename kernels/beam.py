"""The cohesive Euler–Bernoulli beam bond (docs/method.md §2) as Warp kernels.

Co-rotational small-strain beam clamped in both elements. For a bond ``i -> j``
with chord ``d = x_j - x_i``, ``L = |d|``, ``n = d / L``:

- ``theta_i``: rotation vector taking ``n`` to ``R(q_i) a_i`` (axis
  ``n x R(q_i) a_i``, angle ``asin |n x R(q_i) a_i|``), same for ``theta_j``;
- ``phi``: twist of ``j`` relative to ``i`` about ``n``, from the two body-frame
  torsion references projected on the plane normal to ``n``;
- axial ``F_j = -(E S / L0)(L - L0) n``; bending
  ``T_i = -(2 E I / L0)(2 theta_i + theta_j)``,
  ``T_j = -(2 E I / L0)(theta_i + 2 theta_j)``; torsion
  ``T_i += (G J / L0) phi n``, ``T_j -= (G J / L0) phi n``;
- shear ``F_j += -(6 E I / (L0 L)) n x (theta_i + theta_j)``, ``F_i = -F_j``.

Optional Timoshenko bonds (shear deflection): with the shear parameter
``Phi = 12 E I / (k G S L0^2)`` (``k`` the shear coefficient) the bending
terms become ``T_i = -(2 E I / L0) ((2 + Phi/2) theta_i + (1 - Phi/2) theta_j) / (1 + Phi)``
(and symmetrically for ``j``), the shear ``6 E I / (L0 L (1 + Phi))``: the
classical Timoshenko beam matrix in the chord frame. ``Phi = 0`` is
Euler–Bernoulli; a cantilever deflects ``P L^3 / (3 E I) + P L / (k G S)``.

Choice (docs/method.md is silent): the shear lever arm uses the current chord ``L``
(``6 E I / (L0 L)`` instead of ``6 E I / L0^2``, equal to first order) so that
``(x_j - x_i) x F_j = -(T_i + T_j)`` holds exactly and a bonded body conserves
angular momentum to round-off.

Damping (docs/method.md §2 default): bond-level viscous damping acting on the rates
of the same deformation measures, so that rigid motions are never damped:
``eps_dot = (v_j - v_i).n``, ``theta_dot_e = perp_n(w_e - n x (v_j - v_i) / L)``,
``phi_dot = (w_j - w_i).n``. Axial and torsion get ``eta`` of their critical
damping, ``c = 2 eta sqrt(k m_red)`` with the reduced mass (inertia) of the
pair; bending/shear get stiffness-proportional damping ``C = beta K`` with
``beta = 2 eta / omega_b``, ``omega_b^2 = 6 E I / (L0 I_red)`` the pair's
bending-rotation frequency, i.e. ``eta`` of critical damping of that mode.

Displacement form (for float32): the state holds each
element's displacement ``u`` from its rest position, so the chord is
``d = L0 n0 + (u_j - u_i)`` and every deformation is computed from small
differences, never as the difference of two nearly equal numbers:
``L - L0 = (2 L0 n0.du + du.du) / (L + L0)``, ``n - n0 = (du - (L - L0) n0) / L``,
``R(q) a - a = 2 w (v x a) + 2 v x (v x a)`` (``q = (v, w)``), and the end
rotation ``n x R(q) a = a x (R a - a) + (n - a) x a + (n - a) x (R a - a)``
with ``a = n0``. Float32 then keeps the relative precision of the
deformations themselves.

Every bond is stored with ``i < j``; the formulas are also symmetric under the
swap ``i <-> j`` (checked by the tests), so results do not depend on the order.

The loads reach the elements' sums (``elem_bond_force``, ``elem_bond_torque``) in
one of two ways (``tuning.bond_exchange``): by atomic adds (``bond_forces``: ``f_j``
added to the ``j`` end's sum and subtracted from the ``i`` end's, each end's torque
added; ``stages.bond_forces`` zeroes the sums first), or written in bond order
(``bond_forces`` with ``ordered``) and gathered by each element through its row of a CSR
list (``gather_bond_loads``, no atomics). A CPU's one thread adds in bond order,
which is each element's CSR row order for bonds sorted by their ``i`` end, so the
two give the same sums bit for bit there; on a GPU the order of the atomics, and
so a sum's last bits, would vary from run to run.

Bond constants per bond (``Model``):
  ``bond_elem (B,) vec2i``; ``bond_len0 (B,) [m]``; ``bond_dir (B,) vec3`` the
  chord direction and ``bond_ref (B,) vec3`` the torsion reference, both in the
  body frames of the two ends (elements are created with identity orientation,
  so ``a_i = a_j = n0``: one array serves both ends); ``bond_stiff (B,) vec4 = (E S / L0 [N/m], E I / L0 [N m],
  G J / L0 [N m], Phi)``; ``bond_damp (B,) vec3 = (c_ax [N s/m], beta_b [s],
  c_tor [N m s])``.
"""


import functools
from typing import Callable, NamedTuple

import warp as wp

from .blocks import block_item
from .precision import Precision
from .tuning import kernel_options
from .types import FLAG_SHEAR, ROLE_INTERIOR, SUM_BOND_ENERGY, SUM_VIRIAL


class BeamFuncs(NamedTuple):
    """Warp functions of the beam model (see the module docstring)."""

    end_rotation: Callable
    twist: Callable
    perp: Callable
    beam_deformation: Callable
    beam_load: Callable
    beam_energy: Callable
    bond_load: Callable


class BeamKernels(NamedTuple):
    """Every bond's loads added to its elements' sums: by atomics (``bond_forces``), or written in bond order
    (``bond_forces`` with ``ordered``) and gathered per element (``gather_bond_loads``); ``bond_energy``: their
    elastic energy per world."""

    bond_forces: wp.Kernel
    gather_bond_loads: wp.Kernel
    bond_energy: wp.Kernel


@functools.cache
def beam_funcs(p: Precision):
    """Warp functions of the beam model for precision ``p``."""
    S, vec3, vec4, quat = p.scalar, p.vec3, p.vec4, p.quat

    @wp.func
    def rotated_change(q: quat, a: vec3) -> vec3:
        """``R(q) a - a`` [same unit as a], accurate for small rotations."""
        v = vec3(q[0], q[1], q[2])
        c = wp.cross(v, a)
        return S(2.0) * (q[3] * c + wp.cross(v, c))

    @wp.func
    def end_rotation(dn: vec3, a: vec3, da: vec3) -> vec3:
        """Rotation vector taking unit ``n = a + dn`` to unit ``b = a + da`` (angle asin|n x b|)."""
        c = wp.cross(a, da) + wp.cross(dn, a) + wp.cross(dn, da)
        s = wp.length(c)
        if s < S(1.0e-12):
            return c
        return c * (wp.asin(wp.min(s, S(1.0))) / s)

    @wp.func
    def perp(n: vec3, a: vec3) -> vec3:
        return a - n * wp.dot(n, a)

    @wp.func
    def twist(n: vec3, ref: vec3, dt_i: vec3, dt_j: vec3) -> S:
        """Signed angle [rad] about ``n`` from ``ref + dt_i`` to ``ref + dt_j``, both projected normal to ``n``."""
        pi = perp(n, ref + dt_i)
        dp = perp(n, dt_j - dt_i)
        return wp.atan2(wp.dot(n, wp.cross(pi, dp)), wp.dot(pi, pi + dp))

    @wp.func
    def beam_deformation(
        u_i: vec3, u_j: vec3, q_i: quat, q_j: quat,
        len0: S, dir0: vec3, ref0: vec3,
    ):
        """Chord unit vector, length [m], extension L - L0 [m], end rotations and twist [rad] of one bond
        from the displacements ``u`` [m] and orientations ``q`` of its ends (module docstring)."""
        du = u_j - u_i
        d = dir0 * len0 + du
        length = wp.length(d)
        ext = (S(2.0) * len0 * wp.dot(dir0, du) + wp.dot(du, du)) / (length + len0)
        n = d / length
        dn = (du - dir0 * ext) / length
        theta_i = end_rotation(dn, dir0, rotated_change(q_i, dir0))
        theta_j = end_rotation(dn, dir0, rotated_change(q_j, dir0))
        phi = twist(n, ref0, rotated_change(q_i, ref0), rotated_change(q_j, ref0))
        return n, length, ext, theta_i, theta_j, phi

    @wp.func
    def beam_load(
        n: vec3, length: S, ext: S, th_i: vec3, th_j: vec3, tw: S,
        k_ax: S, k_b: S, k_tor: S, phi: S,
    ):
        """Force on ``j`` and torques on ``i`` and ``j`` of the beam matrix applied to
        generalised deformations (``ext`` axial, ``th_*`` end rotations, ``tw`` twist);
        ``phi`` the Timoshenko shear parameter (0: Euler–Bernoulli)."""
        g = S(1.0) / (S(1.0) + phi)
        near = (S(2.0) + S(0.5) * phi) * g   # 2 for Euler-Bernoulli
        far = (S(1.0) - S(0.5) * phi) * g    # 1 for Euler-Bernoulli
        f_j = -k_ax * ext * n - (S(6.0) * k_b * g / length) * wp.cross(n, th_i + th_j)
        t_i = -S(2.0) * k_b * (near * th_i + far * th_j) + (k_tor * tw) * n
        t_j = -S(2.0) * k_b * (far * th_i + near * th_j) - (k_tor * tw) * n
        return f_j, t_i, t_j

    @wp.func
    def beam_energy(ext: S, th_i: vec3, th_j: vec3, tw: S, k_ax: S, k_b: S, k_tor: S, phi: S) -> S:
        """Elastic energy [J] of one bond."""
        g = S(1.0) / (S(1.0) + phi)
        near = (S(2.0) + S(0.5) * phi) * g
        far = (S(1.0) - S(0.5) * phi) * g
        return (
            S(0.5) * k_ax * ext * ext
            + k_b * (near * (wp.dot(th_i, th_i) + wp.dot(th_j, th_j)) + S(2.0) * far * wp.dot(th_i, th_j))
            + S(0.5) * k_tor * tw * tw
        )

    @wp.func
    def bond_load(b: int, bond_elem: wp.array(dtype=wp.vec2i), bond_len0: wp.array(dtype=S),
                  bond_dir: wp.array(dtype=vec3), bond_ref: wp.array(dtype=vec3), bond_stiff: wp.array(dtype=vec4),
                  bond_damp: wp.array(dtype=vec3), elem_disp: wp.array(dtype=vec3), elem_quat: wp.array(dtype=quat),
                  elem_vel: wp.array(dtype=vec3), elem_angvel: wp.array(dtype=vec3)):
        """Bond ``b``'s ends ``i, j``, its force on ``j`` (``-`` that on ``i``) and its torques on ``i`` and ``j``:
        the beam's elastic load and its viscous damping."""
        e = bond_elem[b]
        i = e[0]
        j = e[1]
        n, length, ext, th_i, th_j, tw = beam_deformation(
            elem_disp[i], elem_disp[j], elem_quat[i], elem_quat[j], bond_len0[b], bond_dir[b], bond_ref[b],
        )
        k = bond_stiff[b]
        f_j, t_i, t_j = beam_load(n, length, ext, th_i, th_j, tw, k[0], k[1], k[2], k[3])

        # viscous damping on the rates of the same measures (zero for rigid motion)
        c = bond_damp[b]
        dv = elem_vel[j] - elem_vel[i]
        chord_rate = wp.cross(n, dv) / length
        w_i = elem_angvel[i]
        w_j = elem_angvel[j]
        dth_i = perp(n, w_i - chord_rate)
        dth_j = perp(n, w_j - chord_rate)
        dtw = wp.dot(w_j - w_i, n)
        df_j, dt_i, dt_j = beam_load(n, length, S(0.0), dth_i, dth_j, S(0.0), S(0.0), c[1] * k[1], S(0.0), k[3])
        f_j = f_j + df_j - (c[0] * wp.dot(dv, n)) * n
        t_i = t_i + dt_i + (c[2] * dtw) * n
        t_j = t_j + dt_j - (c[2] * dtw) * n
        return i, j, f_j, t_i, t_j

    return BeamFuncs(end_rotation, twist, perp, beam_deformation, beam_load, beam_energy, bond_load)


@functools.cache
def beam_kernels(p: Precision) -> BeamKernels:
    """Bond force and bond energy kernels for precision ``p``."""
    return BeamKernels(_bond_forces(p), _gather_bond_loads(p), _bond_energy(p))


@functools.cache
def _bond_forces(p: Precision):
    S, vec3, vec4, quat = p.scalar, p.vec3, p.vec4, p.quat
    bond_load = beam_funcs(p).bond_load

    @wp.kernel(module="unique", **kernel_options("bond_forces", p.name))
    def bond_forces(
        # Model:
        bond_elem: wp.array(dtype=wp.vec2i),
        bond_world: wp.array(dtype=wp.int32),
        bond_len0: wp.array(dtype=S),
        bond_dir: wp.array(dtype=vec3),
        bond_ref: wp.array(dtype=vec3),
        bond_stiff: wp.array(dtype=vec4),
        bond_damp: wp.array(dtype=vec3),
        bond_lo: int,
        ordered: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        elem_disp_in: wp.array(dtype=vec3),
        elem_quat_in: wp.array(dtype=quat),
        elem_vel_in: wp.array(dtype=vec3),
        elem_angvel_in: wp.array(dtype=vec3),
        # Data out:
        elem_bond_force_out: wp.array(dtype=vec3),
        elem_bond_torque_out: wp.array(dtype=vec3),
        bond_force_j_out: wp.array(dtype=vec3),
        bond_torque_i_out: wp.array(dtype=vec3),
        bond_torque_j_out: wp.array(dtype=vec3),
    ):
        """Adds each bond's loads to its two ends' sums (atomics; ``stages.bond_forces`` zeroes them first),
        or with ``ordered`` = 1 writes them in bond order (``gather_bond_loads`` then adds them per element)."""
        b = bond_lo + wp.tid()  # a launch per segment of ``LaunchSize.segments``
        if world_active_in[bond_world[b]] == 0:
            return
        i, j, f_j, t_i, t_j = bond_load(b, bond_elem, bond_len0, bond_dir, bond_ref, bond_stiff, bond_damp,
                                        elem_disp_in, elem_quat_in, elem_vel_in, elem_angvel_in)
        if ordered != 0:
            bond_force_j_out[b] = f_j
            bond_torque_i_out[b] = t_i
            bond_torque_j_out[b] = t_j
        else:
            wp.atomic_add(elem_bond_force_out, j, f_j)
            wp.atomic_sub(elem_bond_force_out, i, f_j)
            wp.atomic_add(elem_bond_torque_out, i, t_i)
            wp.atomic_add(elem_bond_torque_out, j, t_j)

    return bond_forces


@functools.cache
def _gather_bond_loads(p: Precision):
    S, vec3 = p.scalar, p.vec3

    @wp.kernel(module="unique")
    def gather_bond_loads(
        # Model:
        elem_world: wp.array(dtype=wp.int32),
        elem_bond_start: wp.array(dtype=wp.int32),
        elem_bond_list: wp.array(dtype=wp.int32),
        elem_lo: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        bond_force_j_in: wp.array(dtype=vec3),
        bond_torque_i_in: wp.array(dtype=vec3),
        bond_torque_j_in: wp.array(dtype=vec3),
        # Data out:
        elem_bond_force_out: wp.array(dtype=vec3),
        elem_bond_torque_out: wp.array(dtype=vec3),
    ):
        """Element ``i``'s bond sums from its CSR row (``b`` where it is the bond's j end, ``-(b + 1)`` where
        its i end), in row order."""
        i = elem_lo + wp.tid()
        if world_active_in[elem_world[i]] == 0:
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
        elem_bond_force_out[i] = f
        elem_bond_torque_out[i] = t

    return gather_bond_loads


@functools.cache
def _bond_energy(p: Precision):
    S, vec3, vec4, quat = p.scalar, p.vec3, p.vec4, p.quat
    funcs = beam_funcs(p)
    beam_deformation, beam_load, beam_energy = funcs.beam_deformation, funcs.beam_load, funcs.beam_energy

    @wp.kernel(module="unique")
    def bond_energy(
        # Model:
        bond_elem: wp.array(dtype=wp.vec2i),
        bond_world: wp.array(dtype=wp.int32),
        bond_len0: wp.array(dtype=S),
        bond_dir: wp.array(dtype=vec3),
        bond_ref: wp.array(dtype=vec3),
        bond_stiff: wp.array(dtype=vec4),
        elem_role: wp.array(dtype=wp.int32),
        world_flags: wp.array(dtype=wp.int32),
        world_axis: wp.array(dtype=wp.int32),
        world_axis_b: wp.array(dtype=wp.int32),
        bond_lo: int,
        bond_hi: int,
        block: int,
        block_sums: int,
        # Data in:
        world_active_in: wp.array(dtype=wp.int32),
        elem_disp_in: wp.array(dtype=vec3),
        elem_quat_in: wp.array(dtype=quat),
        # Data out:
        world_sums_out: wp.array2d(dtype=wp.float64),
    ):
        """Elastic energy of every bond and, for a shear test, its share of the interior virial
        ``w (d_a f_b + d_b f_a) / 2`` (``shear.py``: w = 1, 1/2, 0 for 2, 1, 0 interior ends) of its
        elastic force ``f`` on ``j`` (the bond damping's, which vanishes at rest, left out: the static stress).
        Launched as (blocks, ``block``) threads (``blocks.py``): a block of one world's
        bonds adds each sum once (``block_sums`` = 1), another adds per bond."""
        blk, lane = wp.tid()
        b, w, live, first, one_world = block_item(bond_world, world_active_in, blk, lane, block, bond_lo, bond_hi, block_sums)
        energy = wp.float64(0.0)
        virial = wp.float64(0.0)
        shear = world_flags[w] & FLAG_SHEAR != 0
        if live:
            e = bond_elem[b]
            n, length, ext, th_i, th_j, tw = beam_deformation(
                elem_disp_in[e[0]], elem_disp_in[e[1]], elem_quat_in[e[0]], elem_quat_in[e[1]],
                bond_len0[b], bond_dir[b], bond_ref[b],
            )
            k = bond_stiff[b]
            energy = wp.float64(beam_energy(ext, th_i, th_j, tw, k[0], k[1], k[2], k[3]))
            if shear:
                inside = wp.where(elem_role[e[0]] == ROLE_INTERIOR, 1, 0) + wp.where(elem_role[e[1]] == ROLE_INTERIOR, 1, 0)
                if inside > 0:
                    d = n * length  # the chord
                    f, _t_i, _t_j = beam_load(n, length, ext, th_i, th_j, tw, k[0], k[1], k[2], k[3])
                    x = world_axis[w]
                    y = world_axis_b[w]
                    virial = wp.float64(S(0.25) * S(float(inside)) * (d[x] * f[y] + d[y] * f[x]))
        if one_world:  # every thread of the block takes this branch or none does
            if world_active_in[first] != 0:
                block_energy = wp.tile_reshape(wp.tile_sum(wp.tile(energy)), shape=(1, 1))
                wp.tile_atomic_add(world_sums_out, block_energy, offset=(first, SUM_BOND_ENERGY))
                if shear:
                    block_virial = wp.tile_reshape(wp.tile_sum(wp.tile(virial)), shape=(1, 1))
                    wp.tile_atomic_add(world_sums_out, block_virial, offset=(first, SUM_VIRIAL))
        elif live:
            if shear:
                wp.atomic_add(world_sums_out, w, SUM_VIRIAL, virial)
            wp.atomic_add(world_sums_out, w, SUM_BOND_ENERGY, energy)

    return bond_energy

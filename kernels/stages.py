"""Host launchers: one function per stage of a step, each over a batch's model ``m`` and data ``d``.

A step is ``world_begin``, ``elem_predict``, ``bond_forces`` and
``elem_correct`` (``step.py``, ``beam.py``); a check is ``measure`` and
``world_check`` (``measure.py``). The world launches cover the batch's live
worlds (``d.live.worlds``); the element and bond launches one launch per
segment of running worlds' elements and bonds (``d.live.segments``, a few
ranges that leave out the finished worlds between them: ``batch.narrow``).
Nothing here synchronises with the host, so a chunk of steps and its check
can be captured in a CUDA graph.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .beam import beam_kernels
from .blocks import launch_blocked
from .measure import measure_kernels
from .step import step_kernels
from .types import CONTACT_PENALTY, CONTACT_RIGID, BatchData, BatchModel


def _contact_model(m: BatchModel) -> int:
    return CONTACT_PENALTY if m.options.contact == "penalty" else CONTACT_RIGID


def bond_forces(m: BatchModel, d: BatchData) -> None:
    """The sums of every live bond's forces and torques on each of its elements, into ``d.elem_bond_force``
    and ``d.elem_bond_torque``: by atomics (zeroed over the running segments first), or written in bond
    order and gathered per element (``m.bond_exchange``, ``beam.py``)."""
    k = beam_kernels(m.p)
    gather = m.bond_exchange == "gather"
    if not gather:
        for e_lo, e_hi, _, _ in d.live.segments:
            d.elem_bond_force[e_lo:e_hi].zero_()
            d.elem_bond_torque[e_lo:e_hi].zero_()
    for _, _, lo, hi in d.live.segments:
        wp.launch(k.bond_forces, hi - lo, device=m.device, inputs=[
            m.bond_elem, m.bond_world, m.bond_len0, m.bond_dir, m.bond_ref, m.bond_stiff, m.bond_damp, lo,
            int(gather), d.world_active, d.elem_disp, d.elem_quat, d.elem_vel, d.elem_angvel,
        ], outputs=[d.elem_bond_force, d.elem_bond_torque, d.bond_force_j, d.bond_torque_i, d.bond_torque_j])
    if gather:
        for e_lo, e_hi, _, _ in d.live.segments:
            wp.launch(k.gather_bond_loads, e_hi - e_lo, device=m.device, inputs=[
                m.elem_world, m.elem_bond_start, m.elem_bond_list, e_lo,
                d.world_active, d.bond_force_j, d.bond_torque_i, d.bond_torque_j,
            ], outputs=[d.elem_bond_force, d.elem_bond_torque])


def world_begin(m: BatchModel, d: BatchData) -> None:
    """Advance each world's step counter and plate; the rigid rotation to remove this step."""
    wp.launch(step_kernels(m.p).world_begin, d.live.worlds, device=m.device, inputs=[
        m.world_dt, m.world_load_steps, m.world_travel, m.world_flags, m.world_axis, m.world_inv_j,
        m.momentum_slots,
        d.world_active,
    ], outputs=[d.world_step, d.world_plate, d.world_plate_vel, d.world_reaction, d.world_momentum,
                d.world_omega, d.world_alpha, d.world_alpha_step, d.world_theta])


def elem_predict(m: BatchModel, d: BatchData) -> None:
    """Half kick and drift of every live element; rigid plates catch the elements that reach them."""
    for lo, hi, _, _ in d.live.segments:
        wp.launch(step_kernels(m.p).elem_predict, hi - lo, device=m.device, inputs=[
            m.elem_world, m.elem_inv_mass, m.elem_inv_inertia, m.elem_pos0, m.elem_gap0, m.elem_role, m.elem_drive,
            m.world_dt, m.world_axis, m.world_flags, m.world_com, _contact_model(m), lo,
            d.world_active, d.world_plate, d.world_plate_vel, d.world_omega, d.world_alpha_step, d.world_theta,
            d.elem_force, d.elem_torque,
        ], outputs=[d.elem_disp, d.elem_quat, d.elem_vel, d.elem_angvel, d.elem_contact])


def elem_correct(m: BatchModel, d: BatchData, kick: float, loads: bool = True) -> None:
    """Gather bond forces, add plate contact and damping, kick by ``kick`` x dt.

    loads: False leaves out plates, damping and the rotation constraint (the power iteration)."""
    for lo, hi, _, _ in d.live.segments:
        launch_blocked(step_kernels(m.p).elem_correct, hi - lo, m.elem_block, m.device, inputs=[
            m.elem_world, m.elem_mass, m.elem_inv_mass, m.elem_inv_inertia,
            m.elem_pos0, m.elem_gap0, m.elem_role, m.world_dt, m.world_axis, m.world_flags, m.world_com,
            m.world_k_contact, m.world_eta, _contact_model(m), m.p.scalar(m.options.local_damping),
            m.p.scalar(kick), int(loads), m.momentum_slots, lo, hi, m.elem_block, int(m.block_sums),
            d.world_active, d.world_plate, d.world_plate_vel, d.world_alpha, d.world_drag_now, d.elem_disp,
            d.elem_quat, d.elem_bond_force, d.elem_bond_torque,
        ], outputs=[d.elem_vel, d.elem_angvel, d.elem_force, d.elem_torque, d.elem_contact, d.world_reaction,
                    d.world_momentum])


def step(m: BatchModel, d: BatchData) -> None:
    """One velocity-Verlet step of every live world."""
    world_begin(m, d)
    elem_predict(m, d)
    bond_forces(m, d)
    elem_correct(m, d, 0.5)


def measure(m: BatchModel, d: BatchData) -> None:
    """Add energies, the strain regression's sums and the certificate's sums of every live world to
    ``d.world_sums``."""
    for e_lo, e_hi, b_lo, b_hi in d.live.segments:
        launch_blocked(beam_kernels(m.p).bond_energy, b_hi - b_lo, m.elem_block, m.device, inputs=[
            m.bond_elem, m.bond_world, m.bond_len0, m.bond_dir, m.bond_ref, m.bond_stiff, m.elem_role, m.world_flags,
            m.world_axis, m.world_axis_b, b_lo, b_hi, m.elem_block, int(m.block_sums), d.world_active, d.elem_disp,
            d.elem_quat,
        ], outputs=[d.world_sums])
        launch_blocked(measure_kernels(m.p).elem_sums, e_hi - e_lo, m.sums_block, m.device, inputs=[
            m.elem_world, m.elem_radius, m.elem_mass, m.elem_inv_inertia,
            m.elem_pos0, m.elem_gap0, m.world_center, m.world_com, m.world_axis, m.world_flags, m.world_k_contact,
            m.elem_role, m.world_axis_b, _contact_model(m), e_lo, e_hi, m.sums_block, int(m.block_sums),
            d.world_active, d.world_plate, d.world_alpha, d.elem_disp, d.elem_quat, d.elem_vel, d.elem_angvel,
            d.elem_contact, d.elem_bond_force, d.elem_bond_torque,
        ], outputs=[d.world_sums])


def chunk(m: BatchModel, d: BatchData) -> None:
    """``check_every`` steps and a check: the unit the host checks between (launched from Python; in
    graphs, a step's graph ``check_every`` times and the check's, ``batch._ChunkGraph``)."""
    for _ in range(m.options.check_every):
        step(m, d)
    check(m, d)


def check(m: BatchModel, d: BatchData) -> None:
    """Measure, record a history row, and stop the worlds whose reading is certified, that ran out of
    steps or diverged."""
    measure(m, d)
    o = m.options
    wp.launch(measure_kernels(m.p).world_check, d.live.worlds, device=m.device, inputs=[
        m.world_load_steps, m.world_max_steps, m.world_area, m.world_inv_j, m.world_window, m.world_flags,
        m.world_cell_volume, m.world_dt, m.world_drag,
        wp.vec3d(o.tolerance, o.residual_tol, o.e_change_tol), d.world_plate, d.world_reaction, d.world_step,
    ], outputs=[d.world_sums, d.world_active, d.world_status, d.world_nrec, d.world_history, d.world_path,
                d.world_result, d.world_drag_now])


def identity_quaternions(n: int, dtype) -> np.ndarray:
    """(n, 4) quaternions (x, y, z, w) of the rest orientation."""
    quat = np.zeros((n, 4), dtype=dtype)
    quat[:, 3] = 1.0
    return quat


def affine_start(m: BatchModel, d: BatchData) -> None:
    """Put every world that starts affine and has not stepped yet at its affine compression (``step.py``)."""
    wp.launch(step_kernels(m.p).affine_start, m.n_elem, device=m.device, inputs=[
        m.elem_world, m.elem_gap0, m.world_axis, m.world_travel, m.world_flags, d.world_step,
    ], outputs=[d.elem_disp])


def reset_to_rest(m: BatchModel, d: BatchData) -> None:
    """No displacement, rest orientations, no velocities, forces or plate contacts."""
    d.elem_quat.assign(identity_quaternions(m.n_elem, m.p.np_dtype))
    for a in (d.elem_disp, d.elem_vel, d.elem_angvel, d.elem_force, d.elem_torque, d.elem_contact):
        a.zero_()

"""Build a batch: the worlds' host arrays concatenated into one ``BatchModel`` and ``BatchData``.

Modulus (eq. 8): ``E = F / (S eps)``, ``F`` the mean of the two plate
reactions, ``S`` the specimen's cross-section normal to the load (extent of the
sphere bounds in the two other axes, before the test), ``eps`` the regression
strain of eqs. (9)–(10) over the elements not in contact with a plate when it
is read.

Loading duration: ``load_periods`` times the period ``2 L / c`` of the first
axial mode of the specimen between plates, with ``c = sqrt(E_v / rho)``,
``E_v`` an affine estimate of the modulus along the load from the bond
stiffnesses (``modulus_estimate``), ``rho`` the specimen's mass over its box
volume.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field, replace

import numpy as np
import warp as wp

from . import tuning
from .bonds import element_mass, stable_time_step
from .expand import expand_kernels, shared_bonds, shared_elements, upload_parts
from .precision import precision
from .registry import preload
from .shear import shear_roles
from .spectrum import power_time_step
from .stages import identity_quaternions
from .step import SUM_COLUMNS
from .types import (
    CONTACTS,
    FLAG_ADAPT_DRAG,
    FLAG_AFFINE,
    FLAG_CONSTRAIN,
    FLAG_PLATES,
    FLAG_SHEAR,
    HISTORY_FIELDS,
    N_PATH,
    N_SUMS,
    RESULT_FIELDS,
    ROTATIONS,
    STARTS,
    TESTS,
    BatchData,
    BatchModel,
    LaunchSize,
    SolverOptions,
    World,
)

class _Memo:
    """Values computed from arrays (or a ``BondModel``), kept while those live (keyed by their identity).

    A study's worlds share their specimen's arrays (positions, radii, bonds): every
    load case of a packing reads the same geometry, so the set-up of a batch does the
    array work once per specimen, not once per world. The arrays are never changed
    after they are built (``World`` holds them read-only by convention). A value is
    dropped as soon as one of its arrays is gone (a worker serving study after study
    keeps none of the last one's)."""

    def __init__(self):
        self._values: dict = {}

    def get(self, arrays: tuple, extra, compute):
        key = (tuple(id(a) for a in arrays), extra)
        hit = self._values.get(key)
        if hit is not None and all(ref() is a for ref, a in zip(hit[0], arrays)):
            return hit[1]
        value = compute()
        drop = lambda _ref: self._values.pop(key, None)  # noqa: E731
        self._values[key] = (tuple(weakref.ref(a, drop) for a in arrays), value)
        return value

    def __len__(self) -> int:
        return len(self._values)


_MEMO = _Memo()


@dataclass(frozen=True)
class Geometry:
    """What a test's set-up reads of a specimen's geometry, once per specimen.

    lo, hi: (3,) bounds of the spheres [m]; mass, inertia: (N,) [kg], [kg m^2];
    com: (3,) centre of mass [m]; inv_j: (3, 3) inverse rotational inertia about
    it [1/(kg m^2)]."""

    lo: np.ndarray
    hi: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    com: np.ndarray
    inv_j: np.ndarray


def geometry(position: np.ndarray, radius: np.ndarray, density: float) -> Geometry:
    """The ``Geometry`` of spheres at ``position`` (N, 3) [m] of ``radius`` (N,) [m] (memoised)."""

    def compute() -> Geometry:
        lo, hi = bounds(position, radius)
        mass, inertia = element_mass(radius, density)
        com, j = rotational_inertia(position, mass, inertia)
        return Geometry(lo, hi, mass, inertia, com, np.linalg.inv(j))

    return _MEMO.get((position, radius), float(density), compute)


def bounds(position: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Low and high corners (3,) [m] of the spheres' bounding box (memoised)."""
    return _MEMO.get((position, radius), "bounds", lambda: ((position - radius[:, None]).min(axis=0),
                                                            (position + radius[:, None]).max(axis=0)))


def cross_section(position: np.ndarray, radius: np.ndarray, axis: int) -> tuple[float, float, float, float]:
    """Extent along ``axis`` of the sphere bounds, its low and high ends [m],
    and the section [m^2] normal to ``axis``."""
    lo, hi = bounds(position, radius)
    ext = hi - lo
    others = [a for a in range(3) if a != axis]
    return float(ext[axis]), float(lo[axis]), float(hi[axis]), float(ext[others[0]] * ext[others[1]])


def axis_moduli(world: World, volume: float) -> np.ndarray:
    """Affine (Voigt) moduli [Pa] (3,) along the three material axes ``m_a``:
    ``E_a = sum_b k_ax L0^2 (n_b . m_a)^4 / V`` (memoised per bond set and frame; the fourth powers
    of the direction cosines per bond geometry and frame, which the studies of a set share: the
    paper sweep's packed studies differ in their moduli alone; docs/internals/kernels.md#memoised-set-up)."""
    b = world.bonds
    frame = np.asarray(world.frame, float).tobytes()

    def fourth_powers() -> np.ndarray:
        c2 = (b.direction @ world.frame) ** 2          # (B, 3) squared direction cosines
        return c2 * c2

    def compute() -> np.ndarray:
        return (b.axial_stiffness() * b.len0**2) @ _MEMO.get((b.direction,), ("c4", frame), fourth_powers)

    return _MEMO.get((b,), frame, compute) / volume


def modulus_estimate(world: World, volume: float) -> float:
    """A priori estimate [Pa] of the modulus along the load, for the ramp length only.

    The affine moduli of ``axis_moduli`` mixed harmonically along the load
    direction ``e``: ``1 / E = sum_a (e . m_a)^2 / E_a``. Exact for the in-axis
    regular lattice, Hankinson-like off-axis.
    """
    moduli = axis_moduli(world, volume)
    along = np.asarray(world.frame, float)[world.axis] ** 2
    used = along > 1e-12
    if np.any(moduli[used] <= 0.0):
        return 0.0
    return 1.0 / float(np.sum(along[used] / moduli[used]))


def first_period(world: World, area: float, length: float) -> float:
    """Period [s] of the first axial mode between plates, ``2 L / sqrt(E_est / rho)`` (memoised per
    specimen, bond set, frame and axis: the duration key, the set-up and the preflight each ask for
    it, and the slowest period asks for every axis)."""

    def compute() -> float:
        volume = area * length
        e_est = modulus_estimate(world, volume)
        rho = geometry(world.position, world.radius, world.density).mass.sum() / volume
        if e_est <= 0.0:
            raise ValueError("a world needs bonds with a component along its load axis")
        return 2.0 * length / math.sqrt(e_est / rho)

    return _MEMO.get((world.position, world.radius, world.bonds),
                     ("period", np.asarray(world.frame, float).tobytes(), world.axis, float(world.density),
                      float(area), float(length)), compute)


def slowest_period(world: World) -> float:
    """The longest first axial period [s] of ``world``'s specimen over the three world axes
    (``first_period`` along each, axes without a bond component left out): its slowest compression
    mode, the one a mass damping is tuned to (``world_setup``)."""

    def compute() -> float:
        periods = []
        for axis in range(3):
            along = replace(world, axis=axis)
            length, _, _, area = cross_section(world.position, world.radius, axis)
            if modulus_estimate(along, area * length) > 0.0:
                periods.append(first_period(along, area, length))
        return max(periods)

    return _MEMO.get((world.position, world.radius, world.bonds), (np.asarray(world.frame, float).tobytes(),
                                                                          float(world.density)), compute)


def duration_key(world: World) -> float:
    """A cheap proxy of a world's step count, to order a batch longest first:
    first-mode period times the frequency ``sqrt(k_max / m_min)`` of its stiffest
    bond on its lightest element (the step scales as its inverse)."""
    if not world.plates:
        return 0.0
    length, _, _, area = cross_section(world.position, world.radius, world.axis)
    m_min = _MEMO.get((world.radius,), ("m_min", float(world.density)),
                      lambda: float(element_mass(world.radius, world.density)[0].min()))
    return first_period(world, area, length) * math.sqrt(stiffest_bond(world) / m_min)


def stiffest_bond(world: World) -> float:
    """The largest axial stiffness [N/m] of ``world``'s bonds (memoised per bond set)."""
    return _MEMO.get((world.bonds,), "k_max", lambda: float(world.bonds.axial_stiffness().max()))


@dataclass
class WorldSetup:
    """Host arrays of the tests' set-up, (W,) unless noted: Gershgorin step [s] (``time_step="bound"``),
    section [m^2], plate travel [m], penalty [N/m], first period [s], mass drag [1/s], regression
    origin (W, 3), centre of mass (W, 3) [m], inverse rotational inertia (W, 3, 3)
    [1/(kg m^2)], flags (``FLAG_*``), the shear plane's second axis, the volume per element [m^3], the
    sphere bounds (W, 3) each [m], and the shear tests' roles and drives by world (``shear.py``)."""

    dt: np.ndarray
    area: np.ndarray
    travel: np.ndarray
    k_contact: np.ndarray
    period: np.ndarray
    drag: np.ndarray
    center: np.ndarray
    com: np.ndarray
    inv_j: np.ndarray
    flags: np.ndarray
    axis_b: np.ndarray
    cell_volume: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    shear: dict = field(default_factory=dict)


def rotational_inertia(position: np.ndarray, mass: np.ndarray, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (3,) [m] and rotational inertia (3, 3) [kg m^2] about it of spheres at ``position``
    (N, 3) [m] with masses (N,) [kg] and own moments of inertia (N,) [kg m^2]:
    ``J = sum m (|r|^2 1 - r r^T) + sum I 1``."""
    com = mass @ position / mass.sum()
    r = position - com
    j = np.eye(3) * (mass @ np.sum(r * r, axis=1) + inertia.sum()) - (r * mass[:, None]).T @ r
    return com, j


def _shear(world: World, opt: SolverOptions, s: WorldSetup, w: int) -> None:
    """The set-up of world ``w``'s shear test (``shear.py``): roles, drive, ramp, section, flags.

    Ramp: ``load_periods`` times twice the longer first axial period along the two axes (a shear
    wave is slower than a compression wave; the relaxation after the ramp removes what is left)."""
    a, b = world.axis, world.shear_axis
    role, drive = shear_roles(world.position, world.radius, a, b, *bounds(world.position, world.radius))
    s.shear[w] = (role, drive * world.strain)
    s.travel[w] = 1.0
    periods = []
    for axis in (a, b):
        length, _, _, area = cross_section(world.position, world.radius, axis)
        periods.append(first_period(replace(world, axis=axis), area, length))
    s.area[w] = area   # the face normal to b: extent along a times extent along the third axis
    s.period[w] = 2.0 * max(periods)
    s.flags[w] = FLAG_SHEAR


def world_setup(worlds: list[World], opt: SolverOptions, bound_step: bool) -> WorldSetup:
    """The set-up of every world's test (plates or shear drive, section, ramp period, step bound).

    The array work is done once per specimen (``geometry``, ``axis_moduli``, memoised); per
    world only scalars are set."""
    W = len(worlds)
    s = WorldSetup(*(np.zeros(W) for _ in range(6)), np.zeros((W, 3)), np.zeros((W, 3)),
                   np.zeros((W, 3, 3)), np.zeros(W, dtype=np.int32), np.zeros(W, dtype=np.int32), np.zeros(W),
                   np.zeros((W, 3)), np.zeros((W, 3)))
    for w, world in enumerate(worlds):
        if world.test not in TESTS:
            raise ValueError(f"test must be one of {TESTS}, not {world.test!r}")
        g = geometry(world.position, world.radius, world.density)
        shear = world.test == "shear"
        penalty = world.plates and opt.contact == "penalty" and not shear
        s.k_contact[w] = opt.contact_stiffness * stiffest_bond(world) if penalty else 0.0
        if bound_step:
            s.dt[w] = _MEMO.get((world.radius, world.bonds), (float(world.density), s.k_contact[w], opt.safety),
                                lambda: stable_time_step(world.radius, world.density, world.bonds, s.k_contact[w],
                                                         opt.safety))
        ext = g.hi - g.lo
        s.lo[w], s.hi[w] = g.lo, g.hi
        s.area[w] = cross_section(world.position, world.radius, world.axis)[3]
        s.center[w] = 0.5 * (g.lo + g.hi)
        s.com[w], s.inv_j[w] = g.com, g.inv_j
        s.axis_b[w] = world.shear_axis if shear else (world.axis + 1) % 3
        s.cell_volume[w] = float(np.prod(ext)) / len(world.radius)
        if shear:
            _shear(world, opt, s, w)
        elif world.plates:
            s.travel[w] = world.strain * ext[world.axis]
            s.period[w] = first_period(world, s.area[w], ext[world.axis])
            s.flags[w] = (FLAG_PLATES | (FLAG_CONSTRAIN if opt.rotation == "suppressed" else 0)
                          | (FLAG_AFFINE if opt.start == "affine" else 0))
        if opt.mass_damping > 0 and s.period[w] > 0:  # at the slowest mode (a shear test's period is its own)
            s.drag[w] = 2.0 * opt.mass_damping * 2.0 * math.pi / (s.period[w] if shear else slowest_period(world))
            if opt.mass_damping_adaptive:
                s.flags[w] |= FLAG_ADAPT_DRAG
    return s


class _Upload:
    """Host arrays to device arrays of one precision (no host copy for arrays already in it)."""

    def __init__(self, p, device):
        self.p, self.device = p, device

    def arr(self, a, dtype) -> wp.array:
        return wp.array(np.ascontiguousarray(a), dtype=dtype, device=self.device)

    def i32(self, a) -> wp.array:
        return self.arr(np.asarray(a, dtype=np.int32), wp.int32)

    def real(self, a, dtype=None) -> wp.array:
        return self.arr(np.asarray(a, dtype=self.p.np_dtype), dtype or self.p.scalar)


def host_arrays(worlds: list[World], opt: SolverOptions, s: WorldSetup) -> dict:
    """The batch's distinct element and bond arrays on the host (``expand.shared_elements``,
    ``expand.shared_bonds``: each specimen's once, expanded to every world on the device), the
    worlds' offsets and scalars, and each world's element masses [kg]."""
    n_elem = np.array([len(w.radius) for w in worlds])
    n_bond = np.array([len(w.bonds.len0) for w in worlds])

    def masses(w: World) -> tuple[np.ndarray, np.ndarray]:
        g = geometry(w.position, w.radius, w.density)
        return g.mass, g.inertia

    return dict(
        n_elem=int(n_elem.sum()), n_bond=int(n_bond.sum()), elem_offset=np.concatenate([[0], np.cumsum(n_elem)]),
        bond_offset=np.concatenate([[0], np.cumsum(n_bond)]), masses=[masses(w)[0] for w in worlds],
        elements=shared_elements(worlds, masses, s.shear),
        bonds=shared_bonds(worlds),
        axis=np.array([w.axis for w in worlds], dtype=np.int32), eta=np.array([w.damping for w in worlds]),
    )


def _expanded(p, device, s: WorldSetup, h: dict) -> dict:
    """The batch's per-element and per-bond model arrays on ``device``, expanded there from each
    distinct specimen's arrays (``expand.py``)."""
    up, e, b = _Upload(p, device), h["elements"], h["bonds"]
    n, nb, W = h["n_elem"], h["n_bond"], len(h["axis"])
    elem_offset, bond_offset = up.i32(h["elem_offset"]), up.i32(h["bond_offset"])
    empty = lambda count, dtype: wp.empty(count, dtype=dtype, device=device)  # noqa: E731
    out = dict(elem_world=empty(n, wp.int32), elem_pos0=empty(n, p.vec3), elem_radius=empty(n, p.scalar),
               elem_mass=empty(n, p.scalar), elem_inv_mass=empty(n, p.scalar), elem_inv_inertia=empty(n, p.scalar),
               elem_bond_start=empty(n + 1, wp.int32), elem_gap0=empty(n, p.vec2), elem_role=empty(n, wp.int32),
               elem_drive=empty(n, p.vec3), elem_bond_list=empty(2 * nb, wp.int32),
               bond_world=empty(nb, wp.int32), bond_elem=empty(nb, wp.vec2i), bond_len0=empty(nb, p.scalar),
               bond_dir=empty(nb, p.vec3), bond_ref=empty(nb, p.vec3), bond_stiff=empty(nb, p.vec4),
               bond_damp=empty(nb, p.vec3))
    kern = expand_kernels(p)
    wp.launch(kern.expand_elements, n, device=device, inputs=[
        W, n, elem_offset, bond_offset, up.i32(e.source), up.i32(e.start_source), up.i32(e.shear_source),
        up.i32(h["axis"]), up.i32((s.flags & FLAG_PLATES) != 0), up.arr(s.lo[np.arange(W), h["axis"]], wp.float64),
        up.arr(s.hi[np.arange(W), h["axis"]], wp.float64), up.arr(e.position, wp.vec3d), up.arr(e.radius, wp.float64),
        up.arr(e.mass, wp.float64), up.arr(e.inv_mass, wp.float64), up.arr(e.inv_inertia, wp.float64),
        up.i32(e.starts), up.i32(e.role), up.arr(e.drive, wp.vec3d),
    ], outputs=[out[k] for k in ("elem_world", "elem_pos0", "elem_radius", "elem_mass", "elem_inv_mass",
                                 "elem_inv_inertia", "elem_bond_start", "elem_gap0", "elem_role", "elem_drive")])
    wp.launch(kern.expand_csr, 2 * nb, device=device, inputs=[W, bond_offset, up.i32(e.entry_source),
                                                                up.i32(e.entries)], outputs=[out["elem_bond_list"]])
    real = lambda parts, dtype: upload_parts(parts, p.np_dtype, dtype, device)  # noqa: E731
    f64 = lambda parts: upload_parts(parts, np.float64, wp.float64, device)  # noqa: E731
    wp.launch(kern.expand_bonds, nb, device=device, inputs=[
        W, bond_offset, elem_offset, up.i32(b.geometry_source), up.i32(b.constant_source),
        up.arr(b.shear_div, wp.float64), up.arr(b.damp2, wp.float64), up.arr(b.kappa, wp.float64),
        upload_parts(b.pairs, np.int32, wp.vec2i, device), f64(b.len0), real(b.direction, p.vec3),
        real(b.reference, p.vec3), f64(b.area), f64(b.inertia), f64(b.m_red), f64(b.i_red), f64(b.young),
    ], outputs=[out[k] for k in ("bond_world", "bond_elem", "bond_len0", "bond_dir", "bond_ref", "bond_stiff",
                                 "bond_damp")])
    return out


def _model(worlds: list[World], opt: SolverOptions, device, s: WorldSetup, h: dict) -> BatchModel:
    """The model arrays of a batch on ``device`` from its host arrays ``h`` (time step and step counts
    still to be set)."""
    p = precision(opt.precision)
    up = _Upload(p, device)
    W = len(worlds)
    return BatchModel(
        p=p, device=device, options=opt, n_world=W, n_elem=h["n_elem"], n_bond=h["n_bond"],
        momentum_slots=tuning.momentum_slots(device), elem_block=tuning.element_block(device),
        bond_exchange=tuning.bond_exchange(device), sums_block=tuning.sums_block(device),
        block_sums=tuning.block_sums(device),
        elem_offset=h["elem_offset"], bond_offset=h["bond_offset"],
        **_expanded(p, device, s, h),
        world_dt=up.real(s.dt), world_load_steps=up.i32(np.ones(W)), world_max_steps=up.i32(np.ones(W)),
        world_travel=up.real(s.travel),
        world_axis=up.i32(h["axis"]),
        world_axis_b=up.i32(s.axis_b), world_cell_volume=up.arr(s.cell_volume, wp.float64),
        world_center=up.real(s.center, p.vec3), world_com=up.real(s.com, p.vec3),
        world_inv_j=up.arr(s.inv_j, wp.mat33d), world_flags=up.i32(s.flags), world_window=up.i32(np.full(W, 2)),
        world_k_contact=up.real(s.k_contact),
        world_eta=up.real(h["eta"]), world_drag=up.real(s.drag),
        world_area=up.arr(s.area, wp.float64),
        dt=s.dt, area=s.area, k_contact=s.k_contact, period=s.period,
        n_load=np.ones(W, dtype=np.int64), n_max=np.ones(W, dtype=np.int64),
    )


def _data(m: BatchModel, records: int) -> BatchData:
    """The state of a batch at rest before its tests."""
    p, dev, W = m.p, m.device, m.n_world
    up = _Upload(p, dev)
    zeros = lambda n, dtype: wp.zeros(n, dtype=dtype, device=dev)  # noqa: E731
    return BatchData(
        elem_disp=zeros(m.n_elem, p.vec3), elem_quat=up.arr(identity_quaternions(m.n_elem, p.np_dtype), p.quat),
        elem_vel=zeros(m.n_elem, p.vec3), elem_angvel=zeros(m.n_elem, p.vec3),
        elem_force=zeros(m.n_elem, p.vec3), elem_torque=zeros(m.n_elem, p.vec3),
        elem_contact=zeros(m.n_elem, wp.int32),
        elem_bond_force=zeros(m.n_elem, p.vec3), elem_bond_torque=zeros(m.n_elem, p.vec3),
        **{name: zeros(m.n_bond if m.bond_exchange == "gather" else 0, p.vec3)
           for name in ("bond_force_j", "bond_torque_i", "bond_torque_j")},
        world_active=up.i32(np.ones(W)), world_status=up.i32(np.zeros(W)), world_step=up.i32(np.zeros(W)),
        world_nrec=up.i32(np.zeros(W)), world_plate=zeros(W, p.scalar), world_plate_vel=zeros(W, p.scalar),
        world_reaction=zeros((W, 2), wp.float64), world_drag_now=zeros(W, p.scalar),
        world_momentum=zeros((W * m.momentum_slots, SUM_COLUMNS), wp.float64),
        world_omega=zeros(W, p.vec3), world_alpha=zeros(W, p.vec3), world_alpha_step=zeros(W, p.vec3), world_theta=zeros(W, p.vec3), world_path=zeros((W, N_PATH), wp.float64),
        world_sums=zeros((W, N_SUMS), wp.float64),
        world_result=zeros((W, len(RESULT_FIELDS)), wp.float64),
        world_history=zeros((W, records, len(HISTORY_FIELDS)), wp.float64),
        live=LaunchSize.whole(W, m.n_elem, m.n_bond),
    )


MAX_DRAG_STEP = 0.25
"""Cap of the mass-damping rate times the step: with the rotation projection, an explicit drag with
c dt above about 0.3 grows without bound. The cap bites only tiny specimens
(docs/internals/kernels.md#mass-drag-cap)."""

E_CHANGE_PERIODS = {"damped": 1.0, "bond damping alone": 2.0}
"""The window of ``e_change`` in first-mode periods: one where a local or mass damping damps the
first mode within about a period, two with bond damping alone, whose damping ratio at the
first mode is that of the stiffest bond times omega_1 / omega_max, so the slow modes creep for
many periods: over one period bond damping alone reads early. A longer window is not free: held two
periods, the paper-size lattice compressed 5 % along its stiff chains leaves the unstable fundamental
path before it is read (docs/guides/studies.md, "Converged by default"), so a damped
relaxation keeps one (figures in docs/internals/kernels.md#certificate-window)."""
MIN_WINDOW = 2
"""Fewest checks in the window of ``e_change``."""
MAX_WINDOW = 128
"""Most checks in the window of ``e_change``."""


def _step_counts(m: BatchModel, opt: SolverOptions) -> None:
    """Ramp steps, step budgets and the ``e_change`` window of every world from its step and first period.

    A world that starts affine (``FLAG_AFFINE``) has its plate at its travel from the first step and is
    held the ramp's steps before it may be read (``step.py``, "Loading")."""
    m.n_load = np.ones(m.n_world, dtype=np.int64)
    plated = m.period > 0.0
    m.n_load[plated] = np.maximum(1, np.ceil(opt.load_periods * m.period[plated] / m.dt[plated]))
    m.n_max = np.full(m.n_world, opt.max_steps, dtype=np.int64) if opt.max_steps else 10 * m.n_load + 50000
    window = np.full(m.n_world, MIN_WINDOW, dtype=np.int64)
    periods = E_CHANGE_PERIODS["damped" if opt.local_damping > 0 or opt.mass_damping > 0 else "bond damping alone"]
    window[plated] = np.ceil(periods * m.period[plated] / m.dt[plated] / opt.check_every)
    m.world_load_steps.assign(m.n_load.astype(np.int32))
    m.world_max_steps.assign(m.n_max.astype(np.int32))
    m.world_window.assign(np.clip(window, MIN_WINDOW, MAX_WINDOW).astype(np.int32))


@dataclass
class Prepared:
    """The host side of a batch (``prepare_batch``): its set-up, its host arrays and their build time [s]."""

    setup: WorldSetup
    arrays: dict
    seconds: float


def prepare_batch(worlds: list[World], options: SolverOptions, dt: float | None = None) -> Prepared:
    """The host work of a batch (no device): checks, set-up and host arrays. Runs in a thread while
    another batch steps (``LocalRunner``): numpy releases the interpreter for the array copies."""
    if not worlds:
        raise ValueError("a batch needs at least one world")
    for name, allowed in (("time_step", ("bound", "power")), ("contact", CONTACTS), ("rotation", ROTATIONS),
                          ("start", STARTS)):
        if getattr(options, name) not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, not {getattr(options, name)!r}")
    if options.mass_damping > 0 and options.local_damping > 0:
        # measured: with the rotation constraint the two together grow a rigid mode without bound
        raise ValueError("mass_damping and local_damping are two relaxations: choose one")
    t0 = time.perf_counter()
    s = world_setup(worlds, options, options.time_step == "bound" and not dt)
    return Prepared(s, host_arrays(worlds, options, s), time.perf_counter() - t0)


def build_batch(worlds: list[World], options: SolverOptions, device, dt: float | None = None,
                prepared: Prepared | None = None) -> tuple[BatchModel, BatchData]:
    """Model and data of ``worlds`` on ``device``; ``dt`` [s] overrides every world's time step;
    ``prepared``: the host work of ``prepare_batch``, done already.

    Time step (docs/method.md §3): the Gershgorin bound of ``bonds.stable_time_step``
    (``time_step="bound"``) or the power-iteration estimate of ``spectrum.py``
    (``"power"``), divided by ``sqrt(1 + local_damping)``.
    """
    t0 = time.perf_counter()
    preload(device, precision(options.precision))  # in parallel threads; at once if loaded already
    t_load = time.perf_counter() - t0
    prepared = prepared or prepare_batch(worlds, options, dt)
    s, h = prepared.setup, prepared.arrays
    timing = {"kernel_load": t_load, "host_build": prepared.seconds}
    t1 = time.perf_counter()
    m = _model(worlds, options, device, s, h)
    d = _data(m, records=1)
    wp.synchronize_device(device)
    t2 = time.perf_counter()
    timing["upload"] = t2 - t1
    if dt:
        m.dt[:] = dt
    else:
        if options.time_step == "power":
            m.dt[:] = power_time_step(m, d, worlds, h["masses"])
        # local damping scales a force by up to 1 + alpha (against the motion): the
        # stiffness seen by the fastest mode, hence the step by 1 / sqrt(1 + alpha)
        m.dt /= math.sqrt(1.0 + options.local_damping)
    m.world_dt.assign(m.dt.astype(m.p.np_dtype))
    if np.any(s.drag * m.dt > MAX_DRAG_STEP):
        m.world_drag.assign(np.minimum(s.drag, MAX_DRAG_STEP / m.dt).astype(m.p.np_dtype))
    wp.copy(d.world_drag_now, m.world_drag)
    _step_counts(m, options)
    records = int(m.n_max.max() // options.check_every + 2)
    d.world_history = wp.zeros((m.n_world, records, len(HISTORY_FIELDS)), dtype=wp.float64, device=m.device)
    wp.synchronize_device(device)
    timing["step_estimate"] = time.perf_counter() - t2
    m.timing = timing
    return m, d

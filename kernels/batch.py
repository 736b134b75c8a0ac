"""Host launcher: many compression tests ("worlds") stepped by one set of launches.

Every world is one specimen under one load case. Their elements, bonds and
world parameters are concatenated into flat device arrays with a world index
per element and per bond, allocated once. One step is four launches for all
worlds together (``step.py``); every ``check_every`` steps three more launches
measure energies, plate force and strain on the device and decide, per world,
whether it has converged (kinetic energy below ``tolerance`` times the elastic
energy after the loading ramp), run out of steps or diverged. A finished
world is masked: its state stays exactly as it was when it finished, so a world
gives the same answer alone or in any batch. On CUDA the ``check_every`` steps
and the check are captured once in a CUDA graph; the host reads only the
per-world status, once per check. Finished worlds at the end of the arrays are
dropped from the launches (``_shrink``): order the worlds longest first
(``duration_key``) and a batch's cost follows its running worlds.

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
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import warp as wp

from .beam import beam_kernels
from .bonds import BondModel, element_mass, stable_time_step
from .precision import Precision, precision
from .spectrum import N_POWER, spectrum_kernels
from .step import HISTORY_FIELDS, N_SUMS, RESULT_FIELDS, CONVERGED, step_kernels

NO_PLATE = 1.0e30


@dataclass(frozen=True)
class SolverOptions:
    """Numerical settings shared by all worlds of a batch.

    safety: fraction of the stable step; tolerance: kinetic/elastic energy ratio
    at which a world is read; check_every: steps between device checks;
    load_periods: ramp length in periods of the first axial mode; max_steps:
    step budget per world (None: ``10 * load_steps + 50000``); contact_stiffness:
    plate penalty stiffness as a multiple of the world's stiffest bond ``E S / L0``;
    mass_damping: damping ratio of an added mass-proportional damping at the
    estimated first-mode frequency (0: off, the paper's bond damping alone);
    time_step: ``"bound"`` (method.md §3, Gershgorin bound of ``omega_max``) or
    ``"power"`` (``omega_max`` and the damping ratio of its mode measured by
    power iteration, ``spectrum.py``): the same formula with a tight estimate,
    a 20-40 times larger step on the paper's specimens; local_damping: alpha of
    the local non-viscous damping of ``step.py`` (0: off).
    """

    safety: float = 0.9
    tolerance: float = 1.0e-4
    check_every: int = 50
    load_periods: float = 3.0
    max_steps: int | None = None
    contact_stiffness: float = 1.0
    mass_damping: float = 0.0
    precision: str = "float64"
    cuda_graph: bool = True
    time_step: str = "bound"
    local_damping: float = 0.0


@dataclass
class World:
    """One specimen under one compression test.

    position: (N, 3) [m]; radius: (N,) [m]; bonds: constants of its B bonds;
    density [kg/m^3]; axis: load direction 0, 1, 2 = X, Y, Z; strain: plate
    travel over the initial extent along the axis; damping: eta of the plate
    contacts (the bonds carry their own); plates: False for a free specimen;
    frame: (3, 3) material axes (columns) in world axes.
    """

    position: np.ndarray
    radius: np.ndarray
    bonds: BondModel
    density: float = 1000.0
    axis: int = 0
    strain: float = 0.05
    damping: float = 0.2
    plates: bool = True
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))


@dataclass
class WorldResult:
    """Outcome of one world: modulus E [Pa], plate force [N], regression strain,
    steps taken, kinetic/elastic energy ratio when read, status code (step.py),
    history (records, fields HISTORY_FIELDS), final positions (N, 3) [m] and
    rotation_deg, the angle of the elements' mean orientation: a specimen with
    jagged faces can turn bodily between frictionless plates (method.md §4.1),
    which this makes visible; poisson: (nu to axis (a+1)%3, nu to axis (a+2)%3)
    for load axis a, lateral expansion over axial compression by the same
    regression over the elements not in contact with a plate."""

    E: float
    force: float
    strain: float
    steps: int
    kinetic_to_elastic: float
    status: int
    dt: float
    area: float
    history: np.ndarray = field(repr=False)
    position: np.ndarray = field(repr=False)
    rotation_deg: float = 0.0
    poisson: tuple[float, float] = (0.0, 0.0)

    @property
    def converged(self) -> bool:
        return self.status == CONVERGED


def cross_section(position: np.ndarray, radius: np.ndarray, axis: int) -> tuple[float, float, float, float]:
    """Extent along ``axis`` of the sphere bounds, its low and high ends [m],
    and the section [m^2] normal to ``axis``."""
    lo = (position - radius[:, None]).min(axis=0)
    hi = (position + radius[:, None]).max(axis=0)
    ext = hi - lo
    others = [a for a in range(3) if a != axis]
    return float(ext[axis]), float(lo[axis]), float(hi[axis]), float(ext[others[0]] * ext[others[1]])


def modulus_estimate(world: World, volume: float) -> float:
    """A priori estimate [Pa] of the modulus along the load, for the ramp length only.

    Affine (Voigt) moduli along the three material axes ``m_a``,
    ``E_a = sum_b k_ax L0^2 (n_b . m_a)^4 / V``, mixed harmonically along the load
    direction ``e``: ``1 / E = sum_a (e . m_a)^2 / E_a``. Exact for the in-axis
    regular lattice, Hankinson-like off-axis.
    """
    b = world.bonds
    e = np.zeros(3)
    e[world.axis] = 1.0
    weights = b.stiff[:, 0] * b.len0**2 / volume
    c2 = (b.direction @ world.frame) ** 2          # (B, 3) squared direction cosines
    moduli = weights @ (c2 * c2)                   # E_a along each material axis
    along = (e @ world.frame) ** 2
    used = along > 1e-12
    if np.any(moduli[used] <= 0.0):
        return 0.0
    return 1.0 / float(np.sum(along[used] / moduli[used]))


def first_period(world: World, area: float, length: float) -> float:
    """Period [s] of the first axial mode between plates, ``2 L / sqrt(E_est / rho)``."""
    volume = area * length
    e_est = modulus_estimate(world, volume)
    mass, _ = element_mass(world.radius, world.density)
    rho = mass.sum() / volume
    if e_est <= 0.0:
        raise ValueError("a world needs bonds with a component along its load axis")
    return 2.0 * length / math.sqrt(e_est / rho)


def identity_quaternions(n: int, dtype) -> np.ndarray:
    """(n, 4) quaternions (x, y, z, w) of the rest orientation."""
    quat = np.zeros((n, 4), dtype=dtype)
    quat[:, 3] = 1.0
    return quat


def duration_key(world: World) -> float:
    """A cheap proxy of a world's step count, to order a batch longest first:
    first-mode period times the frequency ``sqrt(k_max / m_min)`` of its stiffest
    bond on its lightest element (the step scales as its inverse)."""
    if not world.plates:
        return 0.0
    length, _, _, area = cross_section(world.position, world.radius, world.axis)
    mass, _ = element_mass(world.radius, world.density)
    return first_period(world, area, length) * math.sqrt(float(world.bonds.stiff[:, 0].max()) / float(mass.min()))


class Batch:
    """Device arrays of a set of worlds and the launches that step them.

    Use ``run()`` for compression tests; ``evaluate_forces()``, ``steps()`` and
    ``energies()`` are the lower-level stages used by the tests.
    """

    def __init__(self, worlds: list[World], options: SolverOptions = SolverOptions(), device: str = "cpu",
                 dt: float | None = None):
        if not worlds:
            raise ValueError("a batch needs at least one world")
        self.worlds = worlds
        self.options = options
        self.device = wp.get_device(device)
        self.p: Precision = precision(options.precision)
        if options.time_step not in ("bound", "power"):
            raise ValueError(f"time_step must be 'bound' or 'power', not {options.time_step!r}")
        self._graph = None
        self._build(dt)

    # ------------------------------------------------------------------ setup
    def _build(self, dt_override: float | None) -> None:
        p, opt, dev = self.p, self.options, self.device
        n_elem = np.array([len(w.radius) for w in self.worlds])
        n_bond = np.array([len(w.bonds.len0) for w in self.worlds])
        self.elem_offset = np.concatenate([[0], np.cumsum(n_elem)])
        self.bond_offset = np.concatenate([[0], np.cumsum(n_bond)])
        self.n_elem, self.n_bond, self.n_world = int(n_elem.sum()), int(n_bond.sum()), len(self.worlds)
        self._live = (self.n_world, self.n_elem, self.n_bond)  # launch sizes: worlds, elements, bonds

        pos = np.concatenate([w.position for w in self.worlds])
        rad = np.concatenate([w.radius for w in self.worlds])
        mass, inertia = (np.concatenate(m) for m in zip(*(element_mass(w.radius, w.density) for w in self.worlds)))
        pairs = np.concatenate([w.bonds.pairs + o for w, o in zip(self.worlds, self.elem_offset)])
        cat = lambda name: np.concatenate([getattr(w.bonds, name) for w in self.worlds])  # noqa: E731
        elem_world = np.repeat(np.arange(self.n_world), n_elem)
        bond_world = np.repeat(np.arange(self.n_world), n_bond)

        # CSR list of each element's bonds: entry b when it is end j, -(b + 1) when end i;
        # built world by world (a world's elements and bonds are contiguous), its j ends first
        lists, counts = [], np.zeros(self.n_elem, dtype=np.int64)
        for w, world in enumerate(self.worlds):
            local, n_w = world.bonds.pairs, len(world.radius)
            b = np.arange(self.bond_offset[w], self.bond_offset[w + 1])
            ends = np.concatenate([local[:, 1], local[:, 0]]).astype(np.int16 if n_w < 2**15 else np.int32)
            lists.append(np.concatenate([b, -b - 1])[np.argsort(ends, kind="stable")])
            counts[self.elem_offset[w]: self.elem_offset[w + 1]] = np.bincount(ends, minlength=n_w)
        start = np.concatenate([[0], np.cumsum(counts)])

        # per-world test set-up
        W = self.n_world
        self.dt = np.zeros(W)
        self.area = np.zeros(W)
        self.lo0, self.hi0, self.travel = np.zeros(W), np.zeros(W), np.zeros(W)
        self.k_contact = np.zeros(W)
        self.period = np.zeros(W)
        self.drag = np.zeros(W)
        direction = np.zeros((W, 3))
        center = np.zeros((W, 3))
        for w, world in enumerate(self.worlds):
            kc = opt.contact_stiffness * float(world.bonds.stiff[:, 0].max()) if world.plates else 0.0
            self.k_contact[w] = kc
            if opt.time_step == "bound" and not dt_override:
                self.dt[w] = stable_time_step(world.radius, world.density, world.bonds, kc, opt.safety)
            length, lo, hi, area = cross_section(world.position, world.radius, world.axis)
            self.area[w] = area
            direction[w, world.axis] = 1.0
            center[w] = 0.5 * ((world.position - world.radius[:, None]).min(0) + (world.position + world.radius[:, None]).max(0))
            if world.plates:
                self.lo0[w], self.hi0[w], self.travel[w] = lo, hi, world.strain * length
                self.period[w] = first_period(world, area, length)
                self.drag[w] = 2.0 * opt.mass_damping * (2.0 * math.pi / self.period[w])
            else:
                self.lo0[w], self.hi0[w] = -NO_PLATE, NO_PLATE

        S, V, Q = p.np_dtype, p.vec3, p.quat
        arr = lambda a, dtype: wp.array(np.ascontiguousarray(a), dtype=dtype, device=dev)  # noqa: E731
        i32 = lambda a: arr(np.asarray(a, dtype=np.int32), wp.int32)  # noqa: E731
        real = lambda a, dtype: arr(np.asarray(a, dtype=S), dtype)  # noqa: E731  (no host copy when already S)
        # Model
        self.bond_elem = arr(pairs.astype(np.int32), wp.vec2i)
        self.bond_world = i32(bond_world)
        self.bond_len0 = real(cat("len0"), p.scalar)
        self.bond_dir = real(cat("direction"), V)
        self.bond_ref = real(cat("reference"), V)
        self.bond_stiff = real(cat("stiff"), p.vec4)
        self.bond_damp = real(cat("damp"), V)
        self.elem_world = i32(elem_world)
        self.elem_radius = real(rad, p.scalar)
        self.elem_mass = real(mass, p.scalar)
        self.elem_inv_mass = real(1.0 / mass, p.scalar)
        self.elem_inv_inertia = real(1.0 / inertia, p.scalar)
        self.elem_bond_start = i32(start)
        self.elem_bond_list = i32(np.concatenate(lists))
        self.elem_pos0 = real(pos, V)
        self.world_dt = real(self.dt, p.scalar)
        self.world_plate_lo = real(self.lo0, p.scalar)
        self.world_plate_hi0 = real(self.hi0, p.scalar)
        self.world_travel = real(self.travel, p.scalar)
        self.world_dir = real(direction, V)
        self.world_axis = i32([w.axis for w in self.worlds])
        self.world_center = real(center, V)
        self.world_k_contact = real(self.k_contact, p.scalar)
        self.world_eta = arr(np.array([w.damping for w in self.worlds], dtype=S), p.scalar)
        self.world_drag = real(self.drag, p.scalar)
        self.world_zero = wp.zeros(W, dtype=p.scalar, device=dev)  # plates and drag off
        self.world_area = arr(self.area, wp.float64)
        # Data
        self.elem_pos = real(pos, V)
        self.elem_quat = arr(identity_quaternions(self.n_elem, S), Q)
        self.elem_vel = wp.zeros(self.n_elem, dtype=V, device=dev)
        self.elem_angvel = wp.zeros(self.n_elem, dtype=V, device=dev)
        self.elem_force = wp.zeros(self.n_elem, dtype=V, device=dev)
        self.elem_torque = wp.zeros(self.n_elem, dtype=V, device=dev)
        self.bond_force_j = wp.zeros(self.n_bond, dtype=V, device=dev)
        self.bond_torque_i = wp.zeros(self.n_bond, dtype=V, device=dev)
        self.bond_torque_j = wp.zeros(self.n_bond, dtype=V, device=dev)
        self.world_active = i32(np.ones(W))
        self.world_status = i32(np.zeros(W))
        self.world_step = i32(np.zeros(W))
        self.world_nrec = i32(np.zeros(W))
        self.world_plate_hi = real(self.hi0, p.scalar)
        self.world_plate_vel = wp.zeros(W, dtype=p.scalar, device=dev)
        self.world_reaction = wp.zeros((W, 2), dtype=wp.float64, device=dev)
        self.world_sums = wp.zeros((W, N_SUMS), dtype=wp.float64, device=dev)
        self.world_result = wp.zeros((W, len(RESULT_FIELDS)), dtype=wp.float64, device=dev)

        # time step and step counts
        if dt_override:
            self.dt[:] = dt_override
        else:
            if opt.time_step == "power":
                self.dt[:] = self._power_time_step(mass)
            # local damping scales a force by up to 1 + alpha (against the motion): the
            # stiffness seen by the fastest mode, hence the step by 1 / sqrt(1 + alpha)
            self.dt /= math.sqrt(1.0 + opt.local_damping)
        self.world_dt.assign(self.dt.astype(S))
        self.n_load = np.ones(W, dtype=np.int64)
        plated = self.period > 0.0
        self.n_load[plated] = np.maximum(1, np.ceil(opt.load_periods * self.period[plated] / self.dt[plated]))
        self.n_max = np.full(W, opt.max_steps, dtype=np.int64) if opt.max_steps else 10 * self.n_load + 50000
        self.n_records = int(self.n_max.max() // opt.check_every + 2)
        self.world_load_steps = i32(self.n_load)
        self.world_max_steps = i32(self.n_max)
        self.world_history = wp.zeros((W, self.n_records, len(HISTORY_FIELDS)), dtype=wp.float64, device=dev)

    # ----------------------------------------------------------------- stages
    def _bond_forces(self) -> None:
        bond_forces, _ = beam_kernels(self.p)
        wp.launch(bond_forces, self._live[2], device=self.device, inputs=[
            self.bond_elem, self.bond_world, self.bond_len0, self.bond_dir, self.bond_ref,
            self.bond_stiff, self.bond_damp,
            self.world_active, self.elem_pos, self.elem_quat, self.elem_vel, self.elem_angvel,
        ], outputs=[self.bond_force_j, self.bond_torque_i, self.bond_torque_j])

    def _elem_correct(self, kick: float, plates: bool = True) -> None:
        _, _, elem_correct, _, _ = step_kernels(self.p)
        k_contact, drag = (self.world_k_contact, self.world_drag) if plates else (self.world_zero, self.world_zero)
        wp.launch(elem_correct, self._live[1], device=self.device, inputs=[
            self.elem_world, self.elem_radius, self.elem_mass, self.elem_inv_mass, self.elem_inv_inertia,
            self.elem_bond_start, self.elem_bond_list, self.world_dt, self.world_dir, self.world_plate_lo,
            k_contact, self.world_eta, drag, self.p.scalar(self.options.local_damping if plates else 0.0),
            self.p.scalar(kick),
            self.world_active, self.world_plate_hi, self.world_plate_vel, self.elem_pos,
            self.bond_force_j, self.bond_torque_i, self.bond_torque_j,
        ], outputs=[self.elem_vel, self.elem_angvel, self.elem_force, self.elem_torque,
                    self.world_reaction])

    def _step(self) -> None:
        world_begin, elem_predict, _, _, _ = step_kernels(self.p)
        wp.launch(world_begin, self._live[0], device=self.device, inputs=[
            self.world_dt, self.world_load_steps, self.world_plate_hi0, self.world_travel, self.world_active,
        ], outputs=[self.world_step, self.world_plate_hi, self.world_plate_vel, self.world_reaction])
        wp.launch(elem_predict, self._live[1], device=self.device, inputs=[
            self.elem_world, self.elem_inv_mass, self.elem_inv_inertia, self.world_dt,
            self.world_active, self.elem_force, self.elem_torque,
        ], outputs=[self.elem_pos, self.elem_quat, self.elem_vel, self.elem_angvel])
        self._bond_forces()
        self._elem_correct(0.5)

    def _measure(self) -> None:
        _, bond_energy = beam_kernels(self.p)
        _, _, _, elem_sums, _ = step_kernels(self.p)
        wp.launch(bond_energy, self._live[2], device=self.device, inputs=[
            self.bond_elem, self.bond_world, self.bond_len0, self.bond_dir, self.bond_ref,
            self.bond_stiff, self.world_active, self.elem_pos, self.elem_quat,
        ], outputs=[self.world_sums])
        wp.launch(elem_sums, self._live[1], device=self.device, inputs=[
            self.elem_world, self.elem_radius, self.elem_mass, self.elem_inv_inertia, self.elem_pos0,
            self.world_center, self.world_dir, self.world_axis, self.world_plate_lo, self.world_k_contact,
            self.world_active, self.world_plate_hi, self.elem_pos, self.elem_vel, self.elem_angvel,
        ], outputs=[self.world_sums])

    def _check(self) -> None:
        _, _, _, _, world_check = step_kernels(self.p)
        self._measure()
        wp.launch(world_check, self._live[0], device=self.device, inputs=[
            self.world_load_steps, self.world_max_steps, self.world_area, self.world_plate_hi0,
            wp.float64(self.options.tolerance), self.world_plate_hi, self.world_reaction, self.world_step,
        ], outputs=[self.world_sums, self.world_active, self.world_status, self.world_nrec,
                    self.world_history, self.world_result])

    def _chunk(self) -> None:
        for _ in range(self.options.check_every):
            self._step()
        self._check()

    def _power_time_step(self, mass: np.ndarray, iterations: int = 100, seed: int = 0) -> np.ndarray:
        """Stable step [s] per world (W,) from a power-iteration estimate of ``omega_max`` (spectrum.py);
        mass: (N,) element masses [kg] of the batch.

        Bonds only (plates and mass drag off), all worlds at once, from a
        seeded random start; the state is reset to rest afterwards.
        """
        p, dev, W = self.p, self.device, self.n_world
        if any(len(w.bonds.len0) == 0 for w in self.worlds):
            raise ValueError("time_step='power' needs bonds in every world")
        power_state, power_apply, power_normalize = spectrum_kernels(p)
        u0 = np.zeros((self.n_elem, 6))
        eps, m_min = np.zeros(W), np.zeros(W)
        rel = 1e-3 if p.np_dtype == np.float32 else 1e-5  # perturbation / radius: linear, above round-off
        starts: dict[int, np.ndarray] = {}  # by element count: the same start in any batch
        for w, world in enumerate(self.worlds):
            sl = slice(self.elem_offset[w], self.elem_offset[w + 1])
            n = len(world.radius)
            if n not in starts:
                start = np.random.default_rng([seed, n]).standard_normal((n, 6))
                starts[n] = start / np.linalg.norm(start)
            u0[sl] = starts[n]
            m_min[w] = mass[sl].min()
            eps[w] = rel * world.radius.mean() * math.sqrt(mass[sl].mean() * 6 * n)
        u_t = wp.array(u0[:, :3].astype(p.np_dtype), dtype=p.vec3, device=dev)
        u_r = wp.array(u0[:, 3:].astype(p.np_dtype), dtype=p.vec3, device=dev)
        au_t, au_r = wp.zeros_like(u_t), wp.zeros_like(u_r)
        world_eps = wp.array(eps.astype(p.np_dtype), dtype=p.scalar, device=dev)
        sums = wp.zeros((W, N_POWER), dtype=wp.float64, device=dev)
        state = [self.elem_world, self.elem_inv_mass, self.elem_inv_inertia, self.elem_pos0, world_eps]
        data_out = [self.elem_pos, self.elem_quat, self.elem_vel, self.elem_angvel]
        applied = [self.elem_world, self.elem_inv_mass, self.elem_inv_inertia, world_eps]

        def apply(velocity_mode: int) -> None:
            wp.launch(power_state, self.n_elem, device=dev, inputs=state + [velocity_mode, u_t, u_r], outputs=data_out)
            self._bond_forces()
            self._elem_correct(0.0, plates=False)
            wp.launch(power_apply, self.n_elem, device=dev, inputs=applied + [2 * velocity_mode, u_t, u_r,
                      self.elem_force, self.elem_torque], outputs=[au_t, au_r, sums])

        for _ in range(iterations):
            sums.zero_()
            apply(0)
            wp.launch(power_normalize, self.n_elem, device=dev, inputs=[self.elem_world, sums, au_t, au_r],
                      outputs=[u_t, u_r])
        sums.zero_()
        apply(0)  # Rayleigh quotient of the last iterate
        lam_bonds = np.maximum(sums.numpy()[:, 0], 0.0)
        # its damping, at velocities eps omega M^-1/2 u: damping forces of the size of the elastic ones
        world_eps.assign((eps * np.sqrt(lam_bonds)).astype(p.np_dtype))
        apply(1)
        s = sums.numpy()
        omega = np.sqrt(lam_bonds + self.k_contact / m_min)
        zeta = s[:, 2] / (2.0 * omega)
        # back to rest
        self.elem_pos.assign(self.elem_pos0)
        self.elem_quat.assign(identity_quaternions(self.n_elem, p.np_dtype))
        for a in (self.elem_vel, self.elem_angvel, self.elem_force, self.elem_torque):
            a.zero_()
        self.omega_max, self.zeta_max = omega, zeta
        return self.options.safety * 2.0 / omega * (np.sqrt(1.0 + zeta**2) - zeta)

    # ------------------------------------------------------------- lower level
    def evaluate_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Force [N] and torque [N m] (N, 3) on every element at the current state."""
        self._bond_forces()
        self._elem_correct(0.0)
        return self.elem_force.numpy().astype(np.float64), self.elem_torque.numpy().astype(np.float64)

    def steps(self, n: int) -> None:
        """Advance every active world ``n`` steps (no checks)."""
        for _ in range(n):
            self._step()

    def energies(self) -> tuple[np.ndarray, np.ndarray]:
        """Kinetic and elastic (bonds + plates) energy [J] per world, (W,) each."""
        self.world_sums.zero_()
        self._measure()
        s = self.world_sums.numpy().copy()  # on CPU numpy() is a view
        self.world_sums.zero_()
        return s[:, 0].copy(), s[:, 1] + s[:, 2]

    def set_state(self, position=None, quaternion=None, velocity=None, angular_velocity=None) -> None:
        """Overwrite element state arrays (N, 3) / (N, 4) (quaternions x, y, z, w)."""
        for name, value in (("elem_pos", position), ("elem_quat", quaternion),
                            ("elem_vel", velocity), ("elem_angvel", angular_velocity)):
            if value is not None:
                getattr(self, name).assign(np.asarray(value, dtype=self.p.np_dtype))

    # -------------------------------------------------------------- the tests
    def run(self, progress: Callable[[float], None] | None = None,
            cancelled: Callable[[], bool] | None = None) -> list[WorldResult]:
        """Run every world's compression test to its end; returns one result per world.

        progress(fraction) is called once per check; cancelled() returning True
        stops the run with ``InterruptedError``.
        """
        use_graph = self.device.is_cuda and self.options.cuda_graph
        expected = np.minimum(self.n_max, (1.3 * self.n_load + 2 * self.options.check_every)).astype(float)
        try:
            while True:
                if use_graph:
                    if self._graph is None:
                        self._chunk()  # loads the modules, then capture the same launches
                        with wp.ScopedCapture(device=self.device) as capture:
                            self._chunk()
                        self._graph = capture.graph
                    else:
                        wp.capture_launch(self._graph)
                else:
                    self._chunk()
                active = self.world_active.numpy()
                if progress is not None:
                    step = self.world_step.numpy()
                    frac = np.where(active == 0, 1.0, np.minimum(step / expected, 0.99))
                    progress(float(frac.mean()))
                if not active.any():
                    break
                self._shrink(int(np.flatnonzero(active)[-1]) + 1)
                if cancelled is not None and cancelled():
                    raise InterruptedError("run cancelled")
        finally:
            self._live = (self.n_world, self.n_elem, self.n_bond)
            self._graph = None
        return self.results()

    def _shrink(self, n_live: int) -> None:
        """Launch over the first ``n_live`` worlds only (the later ones are all finished)
        once that saves a quarter of the elements; the CUDA graph is captured anew."""
        elems = int(self.elem_offset[n_live])
        if elems < 0.75 * self._live[1]:
            self._live = (n_live, elems, int(self.bond_offset[n_live]))
            self._graph = None

    def results(self) -> list[WorldResult]:
        res = self.world_result.numpy()
        status = self.world_status.numpy()
        nrec = self.world_nrec.numpy()
        hist = self.world_history.numpy()
        pos = self.elem_pos.numpy().astype(np.float64)
        quat = self.elem_quat.numpy().astype(np.float64)
        out = []
        for w in range(self.n_world):
            q = quat[self.elem_offset[w]: self.elem_offset[w + 1]].mean(0)
            angle = 2.0 * math.degrees(math.atan2(np.linalg.norm(q[:3]), abs(q[3])))
            out.append(WorldResult(
                E=float(res[w, 3]), force=float(res[w, 1]), strain=float(res[w, 2]), steps=int(res[w, 0]),
                kinetic_to_elastic=float(res[w, 4]), status=int(status[w]), dt=float(self.dt[w]),
                area=float(self.area[w]), history=hist[w, : nrec[w]].copy(),
                position=pos[self.elem_offset[w]: self.elem_offset[w + 1]], rotation_deg=angle,
                poisson=(float(res[w, 5]), float(res[w, 6])),
            ))
        return out

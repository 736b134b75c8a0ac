"""The data of a batch of compression tests: its model (constants) and its data (state).

A batch holds many worlds (one specimen under one load case each) in flat
device arrays with a world index per element and per bond. ``BatchModel``
holds what does not change while the worlds are stepped, ``BatchData`` what
the kernels update; the stage functions of ``stages.py`` take both
(``bond_forces(m, d)``). Shapes use ``W`` worlds, ``N`` elements and ``B``
bonds; SI units.

Named constants: world status codes (``Status`` on the host, ``STATUS_*``
inside kernels) and the columns of the per-world arrays ``world_sums``,
``world_history`` and ``world_result``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from orthodem.presets import SOLVER_PRESETS

from .bonds import BondModel
from .precision import Precision

_CONVERGED = SOLVER_PRESETS["converged"]


class Status(enum.IntEnum):
    """State of a world: running, or why it stopped."""

    RUNNING = 0
    CONVERGED = 1
    STEP_BUDGET = 2
    DIVERGED = 3
    NO_STRAIN = 4

    @property
    def label(self) -> str:
        """The status as the result JSON names it."""
        return ("running", "converged", "step budget exhausted", "diverged", "no strain reading")[int(self)]

    @property
    def reason(self) -> str | None:
        """The certificate's ``reason`` (docs/reference/result.md): None when converged."""
        return (None, None, "step_budget", "diverged", "no_strain")[int(self)]


STATUS_RUNNING = wp.constant(int(Status.RUNNING))
STATUS_CONVERGED = wp.constant(int(Status.CONVERGED))
STATUS_STEP_BUDGET = wp.constant(int(Status.STEP_BUDGET))
STATUS_DIVERGED = wp.constant(int(Status.DIVERGED))
STATUS_NO_STRAIN = wp.constant(int(Status.NO_STRAIN))

CONTACT_RIGID = wp.constant(0)
"""Plate contact: exact unilateral constraint (an element touching a plate follows it)."""
CONTACT_PENALTY = wp.constant(1)
"""Plate contact: penalty spring on the overlap (the paper's code)."""
CONTACTS = ("rigid", "penalty")
ROTATIONS = ("suppressed", "free")

FLAG_PLATES = wp.constant(1)
"""World flag: loaded between plates."""
FLAG_CONSTRAIN = wp.constant(2)
"""World flag: its rigid rotations are projected out (``rotation="suppressed"``)."""
FLAG_SHEAR = wp.constant(4)
"""World flag: a direct shear test (``shear.py``), its boundary layer driven, no plates."""
FLAG_AFFINE = wp.constant(8)
"""World flag: between plates, it starts from the affine compression with the plate at its travel
(``SolverOptions.start="affine"``, ``step.py``); without it the plate ramps from rest."""
FLAG_ADAPT_DRAG = wp.constant(16)
"""World flag: its mass drag is lowered to critical for the slowest mode still creeping
(``measure.adapted_drag``, ``SolverOptions.mass_damping_adaptive``)."""
STARTS = ("affine", "ramp")
TESTS = ("compression", "shear")
ROLE_INTERIOR, ROLE_DRIVEN, ROLE_SURFACE = wp.constant(0), wp.constant(1), wp.constant(2)
"""``elem_role`` values: measured interior, driven boundary layer of a shear test (``shear.py``), and a
free-face layer (neither)."""

# columns of world_sums (float64, per world), summed at each check and cleared by world_check
SUM_KINETIC = wp.constant(0)          # kinetic energy [J]
SUM_BOND_ENERGY = wp.constant(1)      # elastic energy of the bonds [J]
SUM_CONTACT_ENERGY = wp.constant(2)   # elastic energy of penalty plate contacts [J]
SUM_COUNT = wp.constant(3)            # elements not in contact with a plate
SUM_X0 = wp.constant(4)               # 4 columns: their sums of x0, u, x0 u and x0^2 along the load (eqs. 9-10)
SUM_LATERAL = wp.constant(8)          # then y0, u_y, y0 u_y, y0^2 for lateral axes (axis + 1) % 3 and (axis + 2) % 3
SUM_RESIDUAL = wp.constant(16)        # sum of |out-of-balance force| + |torque| / r [N]
SUM_ROTATION = wp.constant(17)        # 3 columns: sum m r0 x u + I theta [kg m^2]
SUM_MOMENT = wp.constant(20)          # 3 columns: moment of the plates' forces about the centre of mass [N m]
SUM_COUPLE = wp.constant(23)          # 3 columns: the rotation constraint's couple on the specimen [N m]
SUM_VIRIAL = wp.constant(26)          # shear test: interior virial sum w (d_a f_b + d_b f_a) / 2 [N m]
N_SUMS = wp.constant(27)

HISTORY_FIELDS = ("step", "plate_displacement", "force", "strain", "kinetic_energy",
                  "elastic_energy", "force_fixed_plate", "force_moving_plate", "E", "residual")
"""Columns of a world's history rows (one row per check) [-, m, N, -, J, J, N, N, Pa, -]."""

(HIST_STEP, HIST_PLATE, HIST_FORCE, HIST_STRAIN, HIST_KINETIC, HIST_ELASTIC, HIST_FORCE_LO, HIST_FORCE_HI, HIST_E,
 HIST_RESIDUAL) = (wp.constant(k) for k in range(len(HISTORY_FIELDS)))

RESULT_FIELDS = ("step", "force", "strain", "E", "kinetic_to_elastic", "poisson_1", "poisson_2", "residual",
                 "e_change", "rotation_x", "rotation_y", "rotation_z", "couple_x", "couple_y", "couple_z",
                 "plate_work", "rigid_work")
"""Columns of ``world_result``: the values read when a world stopped [-, N, -, Pa, -, -, -, -, -, rad x 3,
N m x 3, J, J]."""

(RESULT_STEP, RESULT_FORCE, RESULT_STRAIN, RESULT_E, RESULT_KE_RATIO, RESULT_POISSON_1, RESULT_POISSON_2,
 RESULT_RESIDUAL, RESULT_E_CHANGE, RESULT_ROTATION, _RY, _RZ, RESULT_COUPLE, _CY, _CZ, RESULT_PLATE_WORK,
 RESULT_RIGID_WORK) = (wp.constant(k) for k in range(len(RESULT_FIELDS)))

# columns of world_path (float64, per world): the previous check, for the work integrals
PATH_PLATE, PATH_FORCE, PATH_ROTATION, PATH_MOMENT, PATH_PLATE_WORK, PATH_RIGID_WORK = (
    wp.constant(k) for k in (0, 1, 2, 5, 8, 9))
N_PATH = wp.constant(10)


@dataclass(frozen=True)
class SolverOptions:
    """Numerical settings shared by all worlds of a batch; the defaults read a certified
    converged modulus (``PAPER_OPTIONS``: the paper's literal method).

    safety: fraction of the stable step; tolerance: kinetic/elastic energy ratio below which a world
    may be read; residual_tol: out-of-balance force of the elements over the plate force
    (``measure.py``) below which it may be read; e_change_tol: how far E may still be from where it
    settles (relative; its largest change over the last first-mode period, two with bond damping
    alone, or the change still to come of a creep extrapolated from two such windows:
    ``measure.e_change``) below which it may be read (a world is read when all three hold after the
    loading ramp, or its length after an affine start); check_every: steps between device checks;
    start: ``"affine"`` (a compression starts from the affine compression between the plates, the
    plate at its travel) or ``"ramp"`` (from rest, the plate ramped over ``load_periods``; ``step.py``, "Loading");
    load_periods: ramp length in periods of the first axial mode; max_steps: step budget per world
    (None: ``10 * load_steps + 50000``, ``load_steps`` the ramp's, which an affine start holds);
    contact: ``"rigid"`` (exact unilateral constraint, ``step.py``) or ``"penalty"``; contact_stiffness: penalty
    stiffness as a multiple of the world's stiffest bond ``E S / L0``;
    rotation: ``"suppressed"`` (the specimen's rigid rotation projected out,
    ``step.py``) or ``"free"``; mass_damping: damping ratio of a
    mass-proportional damping at the specimen's slowest estimated first axial mode (0: off;
    ``build.slowest_period``); mass_damping_adaptive: lower that damping, world by world while it
    runs, to critical for the slowest mode still creeping (``measure.adapted_drag``);
    time_step: ``"bound"`` (docs/method.md §3, Gershgorin bound of ``omega_max``) or
    ``"power"`` (``omega_max`` and the damping ratio of its mode measured by
    power iteration, ``spectrum.py``); local_damping: alpha of the local
    non-viscous damping of ``step.py`` (0: off); graphs: step in graphs where they replay
    (``graphs.graphs_replay_on``: CUDA graphs, Warp's CPU graphs), else launch from Python.
    """

    safety: float = _CONVERGED["safety"]
    tolerance: float = _CONVERGED["tolerance"]
    residual_tol: float = _CONVERGED["residual_tol"]
    e_change_tol: float = _CONVERGED["e_change_tol"]
    check_every: int = _CONVERGED["check_every"]
    load_periods: float = _CONVERGED["load_periods"]
    start: str = _CONVERGED["start"]
    max_steps: int | None = None
    contact: str = _CONVERGED["contact"]
    contact_stiffness: float = _CONVERGED["contact_stiffness"]
    rotation: str = _CONVERGED["rotation"]
    mass_damping: float = _CONVERGED["mass_damping"]
    mass_damping_adaptive: bool = _CONVERGED["mass_damping_adaptive"]
    precision: str = "float64"
    graphs: bool = True
    time_step: str = _CONVERGED["time_step"]
    local_damping: float = _CONVERGED["local_damping"]

    @classmethod
    def preset(cls, name: str, **fields) -> "SolverOptions":
        """The options of preset ``name`` (``orthodem.presets``), ``fields`` overriding; an unchecked
        certificate figure (None) is infinite here."""
        values = {k: (math.inf if v is None else v) for k, v in SOLVER_PRESETS[name].items()}
        return cls(**{**values, **fields})


PAPER_OPTIONS = SolverOptions.preset("paper")
"""The paper's literal method: bond damping alone, Gershgorin step, penalty plates, a free
specimen, read at kinetic/elastic energy below 1e-4 (docs/method.md §2, §3, §6)."""


@dataclass
class World:
    """One specimen under one test.

    position: (N, 3) [m]; radius: (N,) [m]; bonds: constants of its B bonds;
    density [kg/m^3]; axis: load direction 0, 1, 2 = X, Y, Z; strain: plate
    travel over the initial extent along the axis; damping: eta of the plate
    contacts (the bonds carry their own); plates: False for a free specimen;
    frame: (3, 3) material axes (columns) in world axes; test: "compression"
    (between plates) or "shear" (the direct shear test of ``shear.py`` in the
    plane of world axes ``axis`` and ``shear_axis``, ``strain`` its engineering
    shear strain gamma; plates do not apply).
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
    test: str = "compression"
    shear_axis: int = 1


@dataclass
class WorldResult:
    """Outcome of one world, read when it stopped (``RESULT_FIELDS``).

    E [Pa], plate force [N], regression strain (compression positive), steps
    taken, status (``Status``), time step dt [s], section area [m^2], history
    (records, ``HISTORY_FIELDS``), the rest positions (N, 3) [m] (the world's own,
    float64) and the displacements (N, 3) [m] (the state's precision; ``position``
    adds them when asked: a result read for its moduli alone never forms them, 0.35
    GB for the paper sweep in float64); the certificate:
    kinetic/elastic energy, residual (out-of-balance force over the plate
    force) and e_change (how far E may still be from where it settles: ``measure.e_change``);
    poisson: (nu to axis (a+1)%3, nu to axis (a+2)%3) for load axis a, lateral
    expansion over axial compression by the same regression; rotation (3,)
    [rad]: the specimen's rigid rotation about X, Y, Z (mass-weighted, elements'
    own rotations included); couple (3,) [N m]: the reaction couple of the
    rotation constraint on the specimen about its centre of mass (0 for a free
    specimen); plate_work and rigid_work [J]: the work of the moving plate and
    the part of the plates' work done on the rigid rotation."""

    E: float
    force: float
    strain: float
    steps: int
    kinetic_to_elastic: float
    status: int
    dt: float
    area: float
    history: np.ndarray = field(repr=False)
    rest: np.ndarray = field(repr=False)
    displacement: np.ndarray = field(repr=False)
    poisson: tuple[float, float] = (0.0, 0.0)
    residual: float = 0.0
    e_change: float = 0.0
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    couple: tuple[float, float, float] = (0.0, 0.0, 0.0)
    plate_work: float = 0.0
    rigid_work: float = 0.0

    @property
    def converged(self) -> bool:
        return self.status == Status.CONVERGED

    @property
    def position(self) -> np.ndarray:
        """Final positions (N, 3) [m], float64: the rest positions plus the displacements."""
        return np.add(self.rest, self.displacement, dtype=np.float64)

    @property
    def rotation_deg(self) -> float:
        """Angle [deg] of the rigid rotation."""
        return math.degrees(math.sqrt(sum(r * r for r in self.rotation)))

    @property
    def rigid_work_share(self) -> float:
        """Share of the plate work done on the rigid rotation (0 when the plate did no work)."""
        return abs(self.rigid_work) / self.plate_work if self.plate_work > 0.0 else 0.0


@dataclass
class LaunchSize:
    """Threads of the world, element and bond launches: the first ``worlds`` worlds (later ones
    have all finished), and ``segments``, ranges ``(elem_lo, elem_hi, bond_lo, bond_hi)`` of the
    elements and bonds of running worlds, one launch each (finished worlds between them left out)."""

    worlds: int
    segments: tuple[tuple[int, int, int, int], ...]

    @classmethod
    def whole(cls, n_world: int, n_elem: int, n_bond: int) -> "LaunchSize":
        """Every world, element and bond in one segment."""
        return cls(n_world, ((0, n_elem, 0, n_bond),))

    @property
    def elems(self) -> int:
        """Elements launched."""
        return sum(hi - lo for lo, hi, _, _ in self.segments)

    @property
    def bonds(self) -> int:
        """Bonds launched."""
        return sum(hi - lo for _, _, lo, hi in self.segments)


@dataclass
class BatchModel:
    """Constants of a batch (device arrays unless noted ``host``)."""

    p: Precision
    """Warp types of the state (float32 or float64)."""
    device: wp.Device
    """Where the arrays live and the kernels run."""
    options: SolverOptions
    """The numerical settings of every world."""
    n_world: int
    """W, worlds in the batch."""
    n_elem: int
    """N, elements of all worlds."""
    n_bond: int
    """B, bonds of all worlds."""
    elem_offset: np.ndarray
    """host (W + 1,) int: world w owns elements ``elem_offset[w]:elem_offset[w + 1]``."""
    bond_offset: np.ndarray
    """host (W + 1,) int: world w owns bonds ``bond_offset[w]:bond_offset[w + 1]``."""

    # bonds
    bond_elem: wp.array
    """(B,) vec2i: the two elements (i < j) of each bond."""
    bond_world: wp.array
    """(B,) int32: world of each bond."""
    bond_len0: wp.array
    """(B,) [m]: rest length L0."""
    bond_dir: wp.array
    """(B,) vec3: unit chord n0 at rest, in the body frames of both ends."""
    bond_ref: wp.array
    """(B,) vec3: unit torsion reference normal to n0, in both body frames."""
    bond_stiff: wp.array
    """(B,) vec4: (E S / L0 [N/m], E I / L0 [N m], G J / L0 [N m], Timoshenko Phi [-])."""
    bond_damp: wp.array
    """(B,) vec3: (c_ax [N s/m], beta_b [s], c_tor [N m s])."""

    # elements
    elem_world: wp.array
    """(N,) int32: world of each element."""
    elem_radius: wp.array
    """(N,) [m]."""
    elem_mass: wp.array
    """(N,) [kg]."""
    elem_inv_mass: wp.array
    """(N,) [1/kg]."""
    elem_inv_inertia: wp.array
    """(N,) [1/(kg m^2)]."""
    elem_bond_start: wp.array
    """(N + 1,) int32: CSR row starts of each element's bonds in ``elem_bond_list``."""
    elem_bond_list: wp.array
    """(2 B,) int32: bond b where the element is its j end, -(b + 1) where it is its i end."""
    elem_pos0: wp.array
    """(N,) vec3 [m]: positions before the test (the state holds displacements from them)."""
    elem_gap0: wp.array
    """(N,) vec2 [m]: gaps between the element and the fixed and moving plate before the test
    (0 for the extreme elements, ``NO_PLATE`` without plates)."""
    elem_role: wp.array
    """(N,) int32: ``ROLE_*`` of the element in a shear test (``ROLE_INTERIOR`` otherwise)."""
    elem_drive: wp.array
    """(N,) vec3 [m]: displacement of a driven element at the end of the ramp (shear test)."""

    # worlds
    world_dt: wp.array
    """(W,) [s]: time step."""
    world_load_steps: wp.array
    """(W,) int32: steps of the loading ramp."""
    world_max_steps: wp.array
    """(W,) int32: step budget."""
    world_travel: wp.array
    """(W,) [m]: travel of the moving plate (strain x extent)."""
    world_axis: wp.array
    """(W,) int32: load axis 0, 1, 2 = X, Y, Z (shear: the plane's first axis a)."""
    world_axis_b: wp.array
    """(W,) int32: the shear plane's second axis b (compression: unused)."""
    world_cell_volume: wp.array
    """(W,) float64 [m^3]: the specimen's volume (sphere bounds) per element (shear test's virial)."""
    world_center: wp.array
    """(W,) vec3 [m]: centre of the sphere bounds before the test (strain regression origin)."""
    world_com: wp.array
    """(W,) vec3 [m]: centre of mass before the test (the rigid rotation's pivot)."""
    world_inv_j: wp.array
    """(W,) mat33 [1/(kg m^2)]: inverse of the specimen's rotational inertia about its centre of mass,
    elements' own inertia included: ``J = sum m (|r|^2 1 - r r^T) + sum I 1``."""
    world_flags: wp.array
    """(W,) int32: ``FLAG_PLATES`` | ``FLAG_CONSTRAIN``."""
    world_window: wp.array
    """(W,) int32: checks in the window of ``e_change`` (``build.E_CHANGE_PERIODS``)."""
    world_k_contact: wp.array
    """(W,) [N/m]: plate penalty stiffness (0 without plates)."""
    world_eta: wp.array
    """(W,) [-]: damping fraction of the plate contacts."""
    world_drag: wp.array
    """(W,) [1/s]: mass-proportional damping rate of the set-up (``build.world_setup``), the ceiling of
    ``BatchData.world_drag_now``."""
    world_area: wp.array
    """(W,) float64 [m^2]: section normal to the load (eq. 8)."""

    # host copies of the per-world set-up
    dt: np.ndarray = field(repr=False)
    """host (W,) [s]."""
    area: np.ndarray = field(repr=False)
    """host (W,) [m^2]."""
    k_contact: np.ndarray = field(repr=False)
    """host (W,) [N/m]."""
    period: np.ndarray = field(repr=False)
    """host (W,) [s]: estimated first axial period (0 without plates)."""
    n_load: np.ndarray = field(repr=False)
    """host (W,) int: ramp steps (an affine start's plate is at its travel at once, held as long)."""
    n_max: np.ndarray = field(repr=False)
    """host (W,) int: step budgets."""
    omega_max: np.ndarray | None = field(default=None, repr=False)
    """host (W,) [rad/s]: measured highest frequency (``time_step="power"``), else None."""
    zeta_max: np.ndarray | None = field(default=None, repr=False)
    """host (W,) [-]: damping ratio of that mode (``time_step="power"``), else None."""
    timing: dict = field(default_factory=dict, repr=False)
    """host: wall times [s] of the build's phases (``host_build``, ``upload``, ``step_estimate``)."""
    momentum_slots: int = 1
    """Rows of ``world_momentum`` per world (``step.py``: the constraint's sums spread over rows)."""
    elem_block: int = 1
    """Threads per block of ``elem_correct`` (``tuning.element_block``)."""
    bond_exchange: str = "atomics"
    """How the bond loads reach the elements' sums: ``"atomics"`` or ``"gather"`` (``tuning.BOND_EXCHANGE``)."""
    sums_block: int = 1
    """Threads per block of a check's ``elem_sums`` (``tuning.sums_block``)."""
    block_sums: bool = True
    """Whether ``elem_correct``, ``elem_sums`` and ``bond_energy`` sum within a block of one world's
    elements or bonds (``tuning.BLOCK_SUMS``)."""


@dataclass
class BatchData:
    """State of a batch (device arrays), updated by the stage functions."""

    elem_disp: wp.array
    """(N,) vec3 [m]: displacements from ``elem_pos0`` (float32 holds the small increments of a
    specimen creeping to rest, which absolute positions cannot)."""
    elem_quat: wp.array
    """(N,) quat (x, y, z, w): orientations."""
    elem_vel: wp.array
    """(N,) vec3 [m/s]."""
    elem_angvel: wp.array
    """(N,) vec3 [rad/s], world frame."""
    elem_force: wp.array
    """(N,) vec3 [N]: total force of the last step."""
    elem_torque: wp.array
    """(N,) vec3 [N m]: total torque of the last step."""
    elem_contact: wp.array
    """(N,) int32: 0 free, 1 held by the fixed plate, 2 by the moving plate (rigid contact)."""
    elem_bond_force: wp.array
    """(N,) vec3 [N]: the sum of the forces of the element's bonds (``beam.py``)."""
    elem_bond_torque: wp.array
    """(N,) vec3 [N m]: the sum of the torques of the element's bonds."""
    bond_force_j: wp.array
    """(B,) vec3 [N]: force of each bond on its j end (-that on i), where ``BatchModel.bond_exchange`` is
    ``"gather"`` (else empty)."""
    bond_torque_i: wp.array
    """(B,) vec3 [N m]: torque on the i end (likewise)."""
    bond_torque_j: wp.array
    """(B,) vec3 [N m]: torque on the j end (likewise)."""
    world_drag_now: wp.array
    """(W,) [1/s]: the mass-proportional damping rate now: the model's ``world_drag``, lowered by
    ``measure.adapted_drag`` where ``FLAG_ADAPT_DRAG``."""
    world_active: wp.array
    """(W,) int32: 1 while the world runs."""
    world_status: wp.array
    """(W,) int32: ``Status``."""
    world_step: wp.array
    """(W,) int32: steps taken."""
    world_nrec: wp.array
    """(W,) int32: history rows written."""
    world_plate: wp.array
    """(W,) [m]: travel of the moving plate so far (towards the fixed one)."""
    world_plate_vel: wp.array
    """(W,) [m/s]: its rate."""
    world_reaction: wp.array
    """(W, 2) float64 [N]: reactions of the fixed and the moving plate in the last step."""
    world_momentum: wp.array
    """(W momentum_slots, 12) float64, summed over a world's rows: angular momentum [kg m^2/s] and
    moment [N m] of the last step's velocities and forces
    about the centre of mass, the share [kg m^2] of the held elements in the projection's metric (its
    three entries across the load axis, ``step.SUM_COLUMNS``) and the constraint's value ``sum m r x u +
    I theta`` [kg m^2] (``rotation="suppressed"``)."""
    world_omega: wp.array
    """(W,) vec3 [rad/s]: rigid angular velocity to remove in the next predict."""
    world_alpha: wp.array
    """(W,) vec3 [rad/s^2]: the rotation constraint's angular acceleration (its force ``-m alpha x r``)."""
    world_alpha_step: wp.array
    """(W,) vec3 [rad/s^2]: this step's correction of ``world_alpha``, removed from the next half kick."""
    world_theta: wp.array
    """(W,) vec3 [rad]: the rigid rotation to remove from the displacements in the next predict."""
    world_path: wp.array
    """(W, N_PATH) float64: the previous check's plate travel, force, rotation and moment, and the work integrals."""
    world_sums: wp.array
    """(W, N_SUMS) float64: sums of a check (``SUM_*``)."""
    world_result: wp.array
    """(W, len(RESULT_FIELDS)) float64: values read when the world stopped."""
    world_history: wp.array
    """(W, records, len(HISTORY_FIELDS)) float64: one row per check."""
    live: LaunchSize
    """Launch sizes (shrunk once finished worlds at the end hold a quarter of the elements)."""

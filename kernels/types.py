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
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .bonds import BondModel
from .precision import Precision


class Status(enum.IntEnum):
    """State of a world: running, or why it stopped."""

    RUNNING = 0
    CONVERGED = 1
    STEP_BUDGET = 2
    DIVERGED = 3

    @property
    def label(self) -> str:
        """The status as the result JSON names it."""
        return {0: "running", 1: "converged", 2: "step budget exhausted", 3: "diverged"}[int(self)]


STATUS_RUNNING = wp.constant(int(Status.RUNNING))
STATUS_CONVERGED = wp.constant(int(Status.CONVERGED))
STATUS_STEP_BUDGET = wp.constant(int(Status.STEP_BUDGET))
STATUS_DIVERGED = wp.constant(int(Status.DIVERGED))

# columns of world_sums (float64, per world), summed at each check and cleared by world_check
SUM_KINETIC = wp.constant(0)          # kinetic energy [J]
SUM_BOND_ENERGY = wp.constant(1)      # elastic energy of the bonds [J]
SUM_CONTACT_ENERGY = wp.constant(2)   # elastic energy of the plate contacts [J]
SUM_COUNT = wp.constant(3)            # elements not in contact with a plate
SUM_X0 = wp.constant(4)               # their sums of x0, u, x0 u and x0^2 along the load (eqs. 9-10)
SUM_U = wp.constant(5)
SUM_X0U = wp.constant(6)
SUM_X0X0 = wp.constant(7)
SUM_LATERAL = wp.constant(8)          # then y0, u_y, y0 u_y, y0^2 for lateral axes (axis + 1) % 3 and (axis + 2) % 3
N_SUMS = wp.constant(16)

HISTORY_FIELDS = ("step", "plate_displacement", "force", "strain", "kinetic_energy",
                  "elastic_energy", "force_fixed_plate", "force_moving_plate")
"""Columns of a world's history rows (one row per check) [-, m, N, -, J, J, N, N]."""

RESULT_FIELDS = ("step", "force", "strain", "E", "kinetic_to_elastic", "poisson_1", "poisson_2")
"""Columns of ``world_result``: the values read when a world stopped."""

RESULT_STEP, RESULT_FORCE, RESULT_STRAIN, RESULT_E, RESULT_KE_RATIO, RESULT_POISSON_1, RESULT_POISSON_2 = (
    wp.constant(k) for k in range(len(RESULT_FIELDS)))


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
    steps taken, kinetic/elastic energy ratio when read, status code (``Status``),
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
        return self.status == Status.CONVERGED


@dataclass
class LaunchSize:
    """Threads of the world, element and bond launches: the first ``worlds``
    worlds and their elements and bonds (later worlds have all finished)."""

    worlds: int
    elems: int
    bonds: int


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
    """(N,) vec3 [m]: positions before the test."""

    # worlds
    world_dt: wp.array
    """(W,) [s]: time step."""
    world_load_steps: wp.array
    """(W,) int32: steps of the loading ramp."""
    world_max_steps: wp.array
    """(W,) int32: step budget."""
    world_plate_lo: wp.array
    """(W,) [m]: fixed plate, coordinate along the load."""
    world_plate_hi0: wp.array
    """(W,) [m]: moving plate before the test."""
    world_travel: wp.array
    """(W,) [m]: travel of the moving plate (strain x extent)."""
    world_dir: wp.array
    """(W,) vec3: unit load direction."""
    world_axis: wp.array
    """(W,) int32: load axis 0, 1, 2 = X, Y, Z."""
    world_center: wp.array
    """(W,) vec3 [m]: centre of the sphere bounds before the test."""
    world_k_contact: wp.array
    """(W,) [N/m]: plate penalty stiffness (0 without plates)."""
    world_eta: wp.array
    """(W,) [-]: damping fraction of the plate contacts."""
    world_drag: wp.array
    """(W,) [1/s]: mass-proportional damping rate."""
    world_zero: wp.array
    """(W,) zeros: plates and drag off (power iteration)."""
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
    """host (W,) int: ramp steps."""
    n_max: np.ndarray = field(repr=False)
    """host (W,) int: step budgets."""
    omega_max: np.ndarray | None = field(default=None, repr=False)
    """host (W,) [rad/s]: measured highest frequency (``time_step="power"``), else None."""
    zeta_max: np.ndarray | None = field(default=None, repr=False)
    """host (W,) [-]: damping ratio of that mode (``time_step="power"``), else None."""


@dataclass
class BatchData:
    """State of a batch (device arrays), updated by the stage functions."""

    elem_pos: wp.array
    """(N,) vec3 [m]: positions."""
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
    bond_force_j: wp.array
    """(B,) vec3 [N]: force of each bond on its j end (-that on i)."""
    bond_torque_i: wp.array
    """(B,) vec3 [N m]: torque on the i end."""
    bond_torque_j: wp.array
    """(B,) vec3 [N m]: torque on the j end."""
    world_active: wp.array
    """(W,) int32: 1 while the world runs."""
    world_status: wp.array
    """(W,) int32: ``Status``."""
    world_step: wp.array
    """(W,) int32: steps taken."""
    world_nrec: wp.array
    """(W,) int32: history rows written."""
    world_plate_hi: wp.array
    """(W,) [m]: moving plate now."""
    world_plate_vel: wp.array
    """(W,) [m/s]: its velocity along the load."""
    world_reaction: wp.array
    """(W, 2) float64 [N]: reactions of the fixed and the moving plate in the last step."""
    world_sums: wp.array
    """(W, N_SUMS) float64: sums of a check (``SUM_*``)."""
    world_result: wp.array
    """(W, len(RESULT_FIELDS)) float64: values read when the world stopped."""
    world_history: wp.array
    """(W, records, len(HISTORY_FIELDS)) float64: one row per check."""
    live: LaunchSize
    """Launch sizes (shrunk once finished worlds at the end hold a quarter of the elements)."""

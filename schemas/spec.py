"""The study spec (docs/reference/spec.md; body of ``POST /v1/jobs``, file of ``orthodem run``).

Defaults are the paper's (docs/method.md §8): ``{}`` is the paper's packed on–off
study. SI units. Unknown fields, NaN and infinities are refused, and every
number is bounded to what the physics and the kernels can take
(docs/reference/limits.md: each bound was found by running the extremes), so that a
spec that validates runs to a finite answer or fails with a reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

from orthodem.paper import BOND_LAWS, LAWS, PAPER_ANGLES, PAPER_BOND_MODULI, PAPER_RADIUS, PAPER_SIZE, TABLE_LAW
from orthodem.presets import DEFAULT_PRESET, SOLVER_PRESETS

Axis = Literal["x", "y", "z"]
Law = Literal[BOND_LAWS]
PaperLaw = Literal[LAWS]
UNION_TAGS = ("uniform", "per_axis")
"""Tags of the one-value-or-per-axis unions, left out of error messages' field paths."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


def positive(least: float, why: str, **field):
    """A number ``> 0`` and at least ``least`` (the smallest value the kernels were measured to take,
    ``why`` says what breaks below): the two rules have their own messages."""

    def at_least(v: float) -> float:
        if v < least:
            raise ValueError(f"must be >= {least:g} ({why})")
        return v

    extra = {"minimum": least, "x-below-minimum": why}
    return Annotated[float, Field(gt=0, json_schema_extra=extra, **field), AfterValidator(at_least)]


MIN_PER_SIDE = {"regular": 4, "packed": 3}
"""Element diameters per side of the smallest specimen. Regular: the strain regression (eqs. 9-10)
needs two layers of elements out of plate contact (3 per side left one and read E = 0). Packed: 3
diameters read a converged, positive E for every seed tried, 2 read E < 0."""


class BondingBias(_Strict):
    """Direction weights of the closest-gap bonding (kernels/packing.py): candidate pairs are
    ranked by ``gap - 0.25 r_mean (u_i^2 ln w_i + u_j^2 ln w_j + u_k^2 ln w_k)``. Equal
    weights are the paper's rule; only ratios matter; graded over 0.1-10."""

    i: Annotated[float, Field(gt=0, le=100, description="weight of bonds along i")] = 1.0
    j: Annotated[float, Field(gt=0, le=100, description="weight of bonds along j")] = 1.0
    k: Annotated[float, Field(gt=0, le=100, description="weight of bonds along k")] = 1.0


class Specimen(_Strict):
    """Specimen geometry. Regular: ``n = round(size / (2 element_radius))`` spheres per side."""

    arrangement: Literal["regular", "packed"] = "packed"
    size: Annotated[float, Field(gt=0, le=1000, description="side of the cubic specimen [m]")] = PAPER_SIZE
    element_radius: positive(1e-6, "below 1 um an element's rotational inertia leaves float32's range",
                             le=1, description="(mean) element radius [m]") = PAPER_RADIUS
    radius_spread: Annotated[float, Field(ge=0, le=0.8, description=(
        "radii uniform in r (1 +- spread); the smallest element sets the time step"))] = 0.05
    volume_fraction: positive(0.5, "below random loose packing the spheres do not touch: at 0.1-0.3 the "
                                   "interior read 0.1-3.4 times the plates' strain", le=0.74) = 0.654
    coordination: positive(2.5, "below it the bonded packing is a mechanism: at 2 it never came to rest",
                           le=12, description="mean bonds per element") = 4.53
    density: positive(1e-2, "lighter elements leave float32's range", le=1e9, description="[kg/m^3]") = 1000.0
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 1
    replicates: Annotated[int, Field(ge=1, le=100)] = 10
    cut: Literal["centre", "inside"] = "centre"
    bonding_bias: Annotated[BondingBias, Field(description=(
        "direction weights of the closest-gap bonding (packed); 1, 1, 1 = the paper's rule"))] = BondingBias()

    @model_validator(mode="after")
    def _fits(self) -> "Specimen":
        least = MIN_PER_SIDE[self.arrangement]
        if self.per_side() < least:
            why = ("the strain regression needs two layers of elements out of plate contact"
                   if self.arrangement == "regular" else "a packing 4 radii wide read E < 0")
            raise ValueError(f"specimen.size must hold at least {least} elements per side for a {self.arrangement} "
                             f"specimen (size >= {2 * least} element_radius): {why}")
        return self

    def per_side(self) -> float:
        """Element diameters per side (the lattice's ``n`` for a regular specimen)."""
        return self.lattice_n() if self.arrangement == "regular" else self.size / (2 * self.element_radius)

    def lattice_n(self) -> int:
        ratio = self.size / (2 * self.element_radius)
        return int(round(ratio)) if ratio < 1e6 else 10**6  # beyond any element limit

    def estimated_elements(self) -> int:
        """Elements of one specimen, before it is built."""
        if self.arrangement == "regular":
            return self.lattice_n() ** 3
        ratio = self.size / self.element_radius  # no r**3: it underflows for tiny radii
        if not ratio < 1e6:
            return 10**18
        mean_volume = 4.0 / 3.0 * math.pi * (1 + self.radius_spread**2)  # E[r^3] / r^3, r uniform in r(1 +- s)
        return int(math.ceil(self.volume_fraction * ratio**3 / mean_volume))


MAX_CONTRAST = 1e6
"""Largest ratio of the three bond moduli: the stiffest bond sets the time step, the softest the
loading period (1e6 took 64,000 steps on a 5^3 lattice, 1e9 did not end in minutes)."""

MODULUS_BOUNDS = (1.0, 1e13)
"""Smallest and largest modulus of a spec [Pa] (bond moduli, target moduli)."""
Modulus = positive(MODULUS_BOUNDS[0], "softer than any solid: gels are about 100 Pa", le=MODULUS_BOUNDS[1],
                   description="[Pa]")


def _contrast(values: dict[str, float], where: str) -> None:
    if max(values.values()) > MAX_CONTRAST * min(values.values()):
        raise ValueError(f"{where}: the largest over the smallest must be <= {MAX_CONTRAST:g}")


class YoungModulus(_Strict):
    i: Annotated[Modulus, Field(description="E_bi [Pa]")] = PAPER_BOND_MODULI[0]
    j: Annotated[Modulus, Field(description="E_bj [Pa]")] = PAPER_BOND_MODULI[1]
    k: Annotated[Modulus, Field(description="E_bk [Pa]")] = PAPER_BOND_MODULI[2]

    @model_validator(mode="after")
    def _bounded_contrast(self) -> "YoungModulus":
        _contrast(self.model_dump(), "bonds.young_modulus")
        return self


RatioValue = positive(0.1, "thinner bonds leave a packing without stiffness: at 0.01 it never came to rest", le=2)


class RadiusRatio(_Strict):
    """Beam radius over the mean radius of the two elements, by material axis: sections by
    direction, interpolated between the axes by ``bonds.radius_law``."""

    i: Annotated[RatioValue, Field(description="radius ratio of bonds along i")] = 1.0
    j: Annotated[RatioValue, Field(description="radius ratio of bonds along j")] = 1.0
    k: Annotated[RatioValue, Field(description="radius ratio of bonds along k")] = 1.0


def _uniform_or_per_axis(value) -> str:
    return "per_axis" if isinstance(value, (dict, BaseModel)) else "uniform"


RadiusRatioSpec = Annotated[Union[Annotated[RatioValue, Tag("uniform")], Annotated[RadiusRatio, Tag("per_axis")]],
                            Discriminator(_uniform_or_per_axis)]
Grid = Annotated[list[Annotated[float, Field(ge=0, le=90)]], Field(min_length=1, max_length=181)]


class LawTable(_Strict):
    """A user-defined law: values at the nodes of a grid of the folded angles [deg] of
    kernels/laws.py, interpolated bilinearly and clamped to the grid's ends."""

    theta_deg: Annotated[Grid, Field(description="angle from the i axis [deg], increasing in [0, 90]")]
    phi_deg: Annotated[Grid, Field(description="angle in the (j, k) plane from j [deg], increasing in [0, 90]")]
    young_modulus: Annotated[list[list[Modulus]], Field(max_length=181, description=(
        "bond Young's modulus [Pa]: one row per theta_deg, one value per phi_deg; every node within the "
        "bounds of a bond modulus, and the largest over the smallest at most the moduli's contrast limit"))]
    radius_ratio: Annotated[list[list[RatioValue]] | None, Field(max_length=181, description=(
        "optional radius ratio of the bond sections, same shape; default: bonds.radius_ratio"))] = None

    @field_validator("theta_deg", "phi_deg")
    @classmethod
    def _increasing(cls, v: list[float]) -> list[float]:
        if any(b <= a for a, b in zip(v, v[1:])):
            raise ValueError("must increase")
        return v

    @model_validator(mode="after")
    def _shapes(self) -> "LawTable":
        rows, cols = len(self.theta_deg), len(self.phi_deg)
        for name in ("young_modulus", "radius_ratio"):
            grid = getattr(self, name)
            if grid is not None and (len(grid) != rows or any(len(row) != cols for row in grid)):
                raise ValueError(f"bonds.table.{name} must have {rows} rows (one per theta_deg) "
                                 f"of {cols} values (one per phi_deg)")
        nodes = [v for row in self.young_modulus for v in row]
        _contrast({"min": min(nodes), "max": max(nodes)}, "bonds.table.young_modulus")
        return self


class _BondModel(_Strict):
    poisson_ratio: Annotated[float, Field(gt=-1, lt=0.5)] = 0.3
    radius_ratio: Annotated[RadiusRatioSpec, Field(description=(
        "beam radius over the mean element radius: one value, or one per material axis "
        "{i, j, k} interpolated by radius_law"))] = 1.0
    law: Law = "on_off"
    radius_law: Annotated[PaperLaw | None, Field(description=(
        "law interpolating a per-axis radius_ratio between the axes (default: law; with law 'table' "
        "and a per-axis radius_ratio, name one of the paper's laws)"))] = None
    table: Annotated[LawTable | None, Field(description="the tabulated law of law 'table'")] = None
    model: Literal["euler_bernoulli", "timoshenko"] = "euler_bernoulli"
    shear_coefficient: positive(0.1, "shear-softer bonds make a packing a mechanism: at 1e-9 it never came "
                                     "to rest", le=100, description=(
        "Timoshenko shear coefficient k (default 6 (1 + nu) / (7 + 6 nu), a solid circle)")) | None = None

    @model_validator(mode="after")
    def _law_fields(self) -> "_BondModel":
        table = self.law == TABLE_LAW
        if table and self.table is None:
            raise ValueError("bonds.table is required when bonds.law is 'table'")
        if not table and self.table is not None:
            raise ValueError("bonds.table applies only to bonds.law 'table'")
        if self.section_source() == TABLE_LAW and (self.radius_ratio != 1.0 or self.radius_law is not None):
            raise ValueError("bonds.radius_ratio and bonds.radius_law must be left at their defaults (1.0, none) "
                             "when bonds.table.radius_ratio gives the sections")
        if self.section_source() == "per_axis" and self.section_law() == TABLE_LAW:
            raise ValueError("bonds.radius_law is required (one of " + ", ".join(LAWS) + ") when bonds.radius_ratio "
                             "is per axis and bonds.law is 'table' without bonds.table.radius_ratio")
        return self

    def section_source(self) -> str:
        """Where the bond sections come from: ``"uniform"`` (one radius_ratio), ``"per_axis"``
        (radius_ratio by axis and radius_law) or ``"table"`` (table.radius_ratio)."""
        if self.table is not None and self.table.radius_ratio is not None:
            return TABLE_LAW
        return "per_axis" if isinstance(self.radius_ratio, RadiusRatio) else "uniform"

    def section_law(self) -> str:
        """The law interpolating a per-axis radius_ratio: radius_law, else law."""
        return self.radius_law or self.law

    def axis_radius_ratios(self) -> tuple[float, float, float]:
        """The radius ratios (i, j, k) of bonds along the material axes (regular lattice, eq. 2)."""
        r = self.radius_ratio
        return (r.i, r.j, r.k) if isinstance(r, RadiusRatio) else (r, r, r)


class Bonds(_BondModel):
    young_modulus: YoungModulus = YoungModulus()


Plane = Literal["ij", "ik", "jk"]
PLANES = ("ij", "ik", "jk")
Angle = Annotated[float, Field(ge=0, le=90)]


MAX_ANGLES = 91
"""Off-axis angles of one plane of one study (one a degree): each is a run of the whole specimen."""


def _planes_in_order(v: list[str]) -> list[str]:
    """Material planes without repeats, in the order ij, ik, jk."""
    return sorted(set(v), key=PLANES.index)


def _angles_in_order(v: list[float]) -> list[float]:
    """Angles without repeats, ascending."""
    return sorted(set(v))


class OffAxis(_Strict):
    """Off-axis tests in material planes: plane ``ab`` turns the material frame by each angle
    from ``a`` towards ``b`` and loads along the world axis of ``a`` (E(0) = E_a, E(90) = E_b)."""

    planes: Annotated[list[Plane], Field(max_length=3), AfterValidator(_planes_in_order)] = ["ij"]
    angles_deg: Annotated[list[Angle], Field(max_length=MAX_ANGLES), AfterValidator(_angles_in_order)] = \
        list(PAPER_ANGLES)


class Tests(_Strict):
    in_axis: Annotated[list[Axis], Field(max_length=12, description="load axes (repeats are dropped)")] = ["x", "y", "z"]
    off_axis_deg: Annotated[list[Angle], Field(max_length=MAX_ANGLES, description=(
        "off-axis angles of plane ij (rotation about k)")), AfterValidator(_angles_in_order)] = list(PAPER_ANGLES)
    off_axis: OffAxis | None = None
    shear: Annotated[list[Plane], Field(max_length=3, description="direct shear tests of these material planes"),
                     AfterValidator(_planes_in_order)] = []
    constants: Annotated[bool, Field(description=(
        "run the tests the nine constants need: in-axis x, y, z and the three shear tests (and no off-axis "
        "test unless given)"))] = False
    strain: positive(1e-6, "the least strain float64 was measured to read within 1e-3 (float32: 1e-3)",
                     le=0.1, description=("plate travel over the specimen's extent; beyond 0.1 the chains of "
                                          "a 5^3 lattice buckle between rigid plates and never settle")) = 0.05
    small_strain: Annotated[float | None, Field(gt=0, le=0.2, description=(
        "also read every run at this plate strain, side by side (the test's nonlinearity); null: not"))] = 0.001
    shear_strain: Annotated[float, Field(gt=0, le=0.05, description=(
        "engineering shear strain of the direct shear tests"))] = 0.001
    keep_unconverged: Annotated[bool, Field(description=(
        "keep runs that did not converge in means and ratios (they are always flagged)"))] = False

    @field_validator("in_axis")
    @classmethod
    def _unique_axes(cls, v: list[str]) -> list[str]:
        return sorted(set(v), key="xyz".index)

    @model_validator(mode="after")
    def _not_empty(self) -> "Tests":
        if (self.constants or self.off_axis is not None) and "off_axis_deg" not in self.model_fields_set:
            self.off_axis_deg = []  # the paper's default angles only where nothing else is asked
        if self.constants:
            self.in_axis, self.shear = ["x", "y", "z"], list(PLANES)
        if not (self.in_axis or self.off_axis_deg or self.shear or self.off_axis and self.off_axis.angles_deg):
            raise ValueError("tests.in_axis and tests.off_axis_deg must not both be empty")
        if self.small_strain is not None and self.small_strain >= self.strain:
            if "small_strain" in self.model_fields_set:
                raise ValueError(f"tests.small_strain must be < tests.strain ({self.strain:g})")
            self.small_strain = None  # the test's own strain is already small
        return self

    def planes(self) -> dict[str, list[float]]:
        """The off-axis angles [deg] of every tested material plane (``off_axis_deg`` is plane ij's)."""
        out = {"ij": list(self.off_axis_deg)} if self.off_axis_deg else {}
        if self.off_axis is not None:
            for plane in self.off_axis.planes:
                out[plane] = sorted(set(out.get(plane, [])) | set(self.off_axis.angles_deg))
        return {p: out[p] for p in PLANES if p in out}


_UNCHECKABLE = ("residual_tol", "e_change_tol")
"""Solver fields whose explicit null means "not checked"; for the others null is the preset's value."""


MAX_STEPS = 100_000_000
"""Largest step budget of a run (the kernels count steps in int32)."""
MAX_RECORDS = 1_000_000
"""Largest number of checks (history rows, 64 B each) of a run: max_steps / check_every."""
FLOAT32_MAX_OMEGA2 = 1e17
"""Largest E_b / (density r^2) [1/s^2] (the square of the highest frequency) that the power-iteration
step resolves in float32: 1e18 ran, 1.8e19 diverged."""
POWER_MAX_MASS_DAMPING = 1.0
"""Largest mass damping with the power-iteration step, which ignores the drag: 2 ran out of
steps and 3 diverged on a 4^3 lattice, 1 converged."""


class Solver(_Strict):
    """Numerical settings. ``preset`` chooses every field below that the spec leaves out
    (``orthodem.presets``): ``converged`` (default) reads a certified converged modulus,
    ``paper`` is the paper's literal method; explicit fields override the preset's."""

    preset: Literal["converged", "paper"] = DEFAULT_PRESET
    damping: Annotated[float, Field(ge=0, le=1, description="fraction of critical damping of each bond mode")] = 0.2
    device: Annotated[str, Field(pattern=r"^(auto|cpu|cuda(:\d{1,2})?)$")] = "auto"
    precision: Annotated[Literal["auto", "float32", "float64"], Field(description=(
        "precision of the state: 'auto' (the default) steps in float32 on a GPU where float32 is measured "
        "to read float64's moduli within 0.1 % (float32_limits: none apply) and in float64 elsewhere, and "
        "re-runs in float64 a run float32 did not certify"))] = "auto"
    safety: positive(0.1, "the step count grows as 1 / safety: 1e-3 did not end a 5^3 lattice in minutes",
                     le=1, description="fraction of the stable time step") | None = None
    tolerance: positive(1e-12, "a smaller ratio is below what the runs settle to and never converges", le=1e-2,
                        description="kinetic/elastic energy ratio below which E may be read; above 1e-2 the "
                                    "specimen is read while it rings") | None = None
    residual_tol: Annotated[float | None, Field(gt=0, lt=1, description=(
        "out-of-balance force over the plate force below which E may be read; null: not checked"))] = None
    e_change_tol: Annotated[float | None, Field(gt=0, lt=1, description=(
        "how far E may still be from where it settles, relative: its largest change over the last "
        "first-mode period (two with bond damping alone) or the change still to come of a creep, "
        "extrapolated from two such windows; below it E may be read; null: not checked"))] = None
    start: Annotated[Literal["affine", "ramp"] | None, Field(description=(
        "how a compression starts: 'affine' (the specimen compressed affinely between the plates, the plate "
        "at its travel; the default) or 'ramp' (from rest, the plate ramped over load_periods; the paper's)"))] = None
    load_periods: Annotated[float | None, Field(gt=0, le=100, description=(
        "length of the plate's ramp in first axial periods (start 'ramp'; also sets the step budget)"))] = None
    check_every: Annotated[int | None, Field(ge=10, le=10000, description="steps between checks (history rows)")] = None
    max_steps: Annotated[int | None, Field(ge=1, le=MAX_STEPS, description=(
        "step budget per run (default 10 x ramp + 50,000)"))] = None
    contact: Annotated[Literal["rigid", "penalty"] | None, Field(description=(
        "plate contact: 'rigid' (exact unilateral constraint) or 'penalty' (a spring on the overlap)"))] = None
    contact_stiffness: Annotated[float | None, Field(gt=0, le=1e6, description=(
        "penalty stiffness as a multiple of the stiffest bond's E S / L0 (contact 'penalty')"))] = None
    rotation: Annotated[Literal["suppressed", "free"] | None, Field(description=(
        "the specimen's rigid rotation between frictionless plates: 'suppressed' (projected out) or 'free'"))] = None
    mass_damping: Annotated[float | None, Field(ge=0, le=10, description=(
        "mass-proportional damping, as a damping ratio at the specimen's slowest estimated first axial "
        "mode (the default's relaxation, 0.7); at most 1 with time_step 'power'"))] = None
    mass_damping_adaptive: Annotated[bool | None, Field(description=(
        "lower the mass damping, run by run while it relaxes, to critical for the slowest mode still "
        "creeping (read from the decay of its kinetic energy; the default's relaxation: true)"))] = None
    time_step: Annotated[Literal["bound", "power"] | None, Field(description=(
        "'bound': the stable step from a Gershgorin bound (docs/method.md section 3); 'power': the same "
        "formula with omega_max and its damping measured by power iteration, 20-40x fewer steps"))] = None
    local_damping: Annotated[float | None, Field(ge=0, lt=1, description=(
        "alpha of the local non-viscous damping -alpha |f| sign(v) (Cundall); 0 = off"))] = None

    @model_validator(mode="after")
    def _from_preset(self) -> "Solver":
        chosen = {n for n in self.model_fields_set if getattr(self, n) is not None or n in _UNCHECKABLE}
        for name, value in SOLVER_PRESETS[self.preset].items():
            if name not in chosen:
                setattr(self, name, value)
        if "mass_damping" in chosen and self.mass_damping > 0 and "local_damping" not in chosen:
            self.local_damping = 0.0  # mass damping asked for replaces the preset's local damping
        if "local_damping" in chosen and self.local_damping > 0 and "mass_damping" not in chosen:
            self.mass_damping = 0.0  # and local damping asked for the preset's mass damping
        if self.mass_damping > 0 and self.local_damping > 0:
            raise ValueError("solver.mass_damping and solver.local_damping must not both be > 0: they are two "
                             "relaxations, choose one (set the other to 0)")
        return self

    @model_validator(mode="after")
    def _consistent(self) -> "Solver":
        if self.damping == 0 and self.mass_damping == 0 and self.local_damping == 0:
            raise ValueError("solver.damping, solver.mass_damping and solver.local_damping must not all be 0: "
                             "without dissipation a run never comes to rest")
        if self.time_step == "power" and self.mass_damping > POWER_MAX_MASS_DAMPING:
            raise ValueError(f"solver.mass_damping must be <= {POWER_MAX_MASS_DAMPING:g} with time_step 'power' "
                             f"(its step ignores the drag and diverges beyond)")
        if self.max_steps is not None and self.max_steps > MAX_RECORDS * self.check_every:
            raise ValueError(f"solver.max_steps / solver.check_every must be <= {MAX_RECORDS} "
                             f"(the checks recorded per run)")
        return self


FLOAT32_AUTO_MAX_CONTRAST = 1e4
"""Largest bond-modulus contrast (largest / smallest) at which ``precision: auto`` steps in float32:
up to it float32 was measured to read float64's moduli within a few parts per million, beyond it
less closely (``tests/test_precision.py``; figures: docs/internals/study.md#float32-at-a-high-contrast)."""


def float32_limits(specimen: Specimen, moduli: list[float], tests: Tests, solver: Solver,
                   auto: bool = False) -> list[str]:
    """Why a study cannot step in float32 (empty: it can); moduli: its bond moduli [Pa].

    The first reasons are the limits of float32 itself (measured: docs/reference/limits.md); with
    ``auto`` also where float32 was not measured to read as float64 does: a contrast above
    ``FLOAT32_AUTO_MAX_CONTRAST`` or a certificate tighter than the converged preset's (float32
    settles to a floor of its own: at a kinetic/elastic tolerance of 1e-12 it never converges)."""
    out = []
    for name in ("strain", "small_strain", "shear_strain"):
        value = getattr(tests, name)
        if name == "shear_strain" and not tests.shear:
            continue  # no shear test reads it
        if value is not None and value < 1e-3:
            out.append(f"tests.{name} must be >= 0.001 with solver.precision float32 (it is {value:g}: smaller "
                       f"strains stall in float32)")
    omega2 = max(moduli) / (specimen.density * specimen.element_radius**2)
    if solver.time_step == "power" and omega2 > FLOAT32_MAX_OMEGA2:
        out.append(f"the largest bond modulus over (specimen.density * specimen.element_radius^2) must be "
                   f"<= {FLOAT32_MAX_OMEGA2:g} 1/s^2 with solver.precision float32 and time_step 'power' "
                   f"(it is {omega2:.3g})")
    if not auto:
        return out
    if max(moduli) > FLOAT32_AUTO_MAX_CONTRAST * min(moduli):
        out.append(f"the bond-modulus contrast is {max(moduli) / min(moduli):.3g}, above the "
                   f"{FLOAT32_AUTO_MAX_CONTRAST:g} float32 was measured at")
    converged = SOLVER_PRESETS["converged"]
    tighter = [n for n in ("tolerance", "residual_tol", "e_change_tol")
               if getattr(solver, n) is not None and getattr(solver, n) < converged[n]]
    if tighter:
        out.append(f"solver.{tighter[0]} is tighter than the converged preset's {converged[tighter[0]]:g}")
    return out


def _precision_rules(specimen: Specimen, moduli: list[float], tests: Tests, solver: Solver) -> None:
    """A spec that asks for float32 where float32 cannot step is refused (``float32_limits``)."""
    if solver.precision == "float32" and (why := float32_limits(specimen, moduli, tests, solver)):
        raise ValueError(f"{why[0]}: use float64 or auto")


class StudySpec(_Strict):
    kind: Literal["study"] = "study"
    name: Annotated[str, Field(max_length=200)] = "study"
    specimen: Specimen = Specimen()
    bonds: Bonds = Bonds()
    tests: Tests = Tests()
    solver: Solver = Solver()

    @model_validator(mode="after")
    def _regular_has_one_replicate(self) -> "StudySpec":
        if self.specimen.arrangement == "regular":
            _no_table_on_lattice(self.bonds)
            self.specimen.replicates = 1
        _precision_rules(self.specimen, self.bond_moduli(), self.tests, self.solver)
        return self

    def bond_moduli(self) -> list[float]:
        """The bond moduli [Pa] that bound every bond's: E_bi, E_bj, E_bk, or a table law's nodes (its
        bilinear interpolation stays within them)."""
        if self.bonds.law == TABLE_LAW:
            return [v for row in self.bonds.table.young_modulus for v in row]
        y = self.bonds.young_modulus
        return [y.i, y.j, y.k]

    def float32_limits(self) -> list[str]:
        """Why ``precision: auto`` steps this study in float64 on a GPU (empty: in float32)."""
        return float32_limits(self.specimen, self.bond_moduli(), self.tests, self.solver, auto=True)

    def runs(self) -> int:
        """Runs (worlds) of the study, as the planner makes them (``service/study/specimens.py``): per
        replicate the in-axis tests and the off-axis tests of every plane, each twice with a small-strain
        read, and the shear tests."""
        t = self.tests
        compressions = len(t.in_axis) + sum(len(a) for a in t.planes().values())
        return self.specimen.replicates * (compressions * (1 if t.small_strain is None else 2) + len(t.shear))


def _no_table_on_lattice(bonds: _BondModel) -> None:
    """A regular lattice takes its bond values by lattice axis, so a table does not apply."""
    if bonds.law == TABLE_LAW:
        raise ValueError("bonds.law 'table' applies to packed specimens only: a regular lattice takes "
                         "bonds.young_modulus and bonds.radius_ratio by lattice axis")


TARGET_MODULI = ("E_i", "E_j", "E_k", "G_ij", "G_ik", "G_jk")
"""Target quantities that scale with the bond moduli [Pa]: in-axis and shear moduli."""
TARGET_POISSON = ("nu_ij", "nu_ik", "nu_jk")
"""Target Poisson ratios nu_ab = -eps_b / eps_a under a load along a [1]."""
TARGET_RATIOS = ("Ei_Ej", "Ei_Ek", "Ej_Ek")
"""Target degrees of anisotropy: ratios of in-axis moduli [1]."""
TARGET_SHEAR_RATIOS = ("Gij_Ei", "Gik_Ei", "Gjk_Ei")
"""Target shear moduli in dimensionless form: G_ab / E_i [1] (a wood's handbook ratios G_LR/E_L, ...)."""
TARGET_NAMES = TARGET_MODULI + TARGET_POISSON + TARGET_RATIOS + TARGET_SHEAR_RATIOS
NEWTON_TARGET = ("E_i", "E_j", "E_k")
"""What the calibration without a search block meets (Newton on the log-moduli, or eq. 2)."""
LOAD_AXIS = {"i": "x", "j": "y", "k": "z"}
"""The world axis of a material axis at 0 deg (the load axis of its in-axis test)."""


def target_tests(name: str) -> tuple[list[str], list[str]]:
    """The in-axis load axes (x, y, z) and the direct shear planes a target quantity is read from:
    E_a and nu_ab from the load along a, Ea_Eb from the loads along a and b, G_ab from shear ab."""
    if name.startswith("G_"):
        return [], [name[2:]]
    if name in TARGET_SHEAR_RATIOS:        # G_ab / E_i: shear ab and the load along i
        return [LOAD_AXIS["i"]], [name[1:3]]
    if name.startswith(("E_", "nu_")):
        return [LOAD_AXIS[name.split("_")[1][0]]], []
    return [LOAD_AXIS[name[1]], LOAD_AXIS[name[4]]], []


AnisotropyRatio = Annotated[float, Field(gt=0, le=MAX_CONTRAST)]
PoissonTarget = Annotated[float, Field(gt=0, le=1)]


class Target(_Strict):
    """Target quantities of a calibration: any of the nine constants and the ratios of in-axis
    moduli. Without a ``search`` block the calibration meets E_i, E_j and E_k (all three); with
    one, any subset."""

    E_i: Annotated[Modulus | None, Field(description="in-axis modulus along i [Pa]")] = None
    E_j: Annotated[Modulus | None, Field(description="in-axis modulus along j [Pa]")] = None
    E_k: Annotated[Modulus | None, Field(description="in-axis modulus along k [Pa]")] = None
    G_ij: Annotated[Modulus | None, Field(description="shear modulus of plane ij [Pa] (needs tests.shear 'ij')")] = None
    G_ik: Annotated[Modulus | None, Field(description="shear modulus of plane ik [Pa] (needs tests.shear 'ik')")] = None
    G_jk: Annotated[Modulus | None, Field(description="shear modulus of plane jk [Pa] (needs tests.shear 'jk')")] = None
    nu_ij: Annotated[PoissonTarget | None, Field(description="-eps_j / eps_i under a load along i")] = None
    nu_ik: Annotated[PoissonTarget | None, Field(description="-eps_k / eps_i under a load along i")] = None
    nu_jk: Annotated[PoissonTarget | None, Field(description="-eps_k / eps_j under a load along j")] = None
    Ei_Ej: Annotated[AnisotropyRatio | None, Field(description="E_i / E_j")] = None
    Ei_Ek: Annotated[AnisotropyRatio | None, Field(description="E_i / E_k")] = None
    Ej_Ek: Annotated[AnisotropyRatio | None, Field(description="E_j / E_k")] = None
    Gij_Ei: Annotated[AnisotropyRatio | None, Field(description="G_ij / E_i [1] (needs tests.shear 'ij')")] = None
    Gik_Ei: Annotated[AnisotropyRatio | None, Field(description="G_ik / E_i [1] (needs tests.shear 'ik')")] = None
    Gjk_Ei: Annotated[AnisotropyRatio | None, Field(description="G_jk / E_i [1] (needs tests.shear 'jk')")] = None

    @model_validator(mode="after")
    def _named_and_bounded(self) -> "Target":
        given = self.given()
        if not given:
            raise ValueError("bonds.target must name at least one of " + ", ".join(TARGET_NAMES))
        moduli = {k: v for k, v in given.items() if k.startswith("E_")}
        if len(moduli) > 1:
            _contrast(moduli, "bonds.target")
        return self

    def given(self) -> dict[str, float]:
        """The targeted quantities and their values, in the order of ``TARGET_NAMES``."""
        return {name: getattr(self, name) for name in TARGET_NAMES if getattr(self, name) is not None}


@dataclass(frozen=True)
class SearchParameter:
    """A parameter of the search (each a ratio [1], searched on a log scale): the range searched
    by default and the widest a spec may give in ``search.ranges``."""

    name: str
    default_range: tuple[float, float]
    widest: tuple[float, float]
    packed_only: bool
    description: str


SEARCH_PARAMETERS = {p.name: p for p in (
    SearchParameter("young_modulus.i", (1e-2, 1e4), (1 / MAX_CONTRAST, MAX_CONTRAST), False,
                    "E_bi / E_bk (E_bk stays bonds.young_modulus.k, then all scale to meet absolute targets)"),
    SearchParameter("young_modulus.j", (1e-2, 1e4), (1 / MAX_CONTRAST, MAX_CONTRAST), False, "E_bj / E_bk"),
    SearchParameter("radius_ratio.i", (0.1, 2.0), (0.1, 2.0), False, "radius ratio of bonds along i"),
    SearchParameter("radius_ratio.j", (0.1, 2.0), (0.1, 2.0), False, "radius ratio of bonds along j"),
    SearchParameter("radius_ratio.k", (0.1, 2.0), (0.1, 2.0), False, "radius ratio of bonds along k"),
    SearchParameter("bonding_bias.i", (0.1, 10.0), (0.01, 100.0), True,
                    "bonding weight w_i / w_k (w_k stays specimen.bonding_bias.k)"),
    SearchParameter("bonding_bias.j", (0.1, 10.0), (0.01, 100.0), True, "bonding weight w_j / w_k"),
)}
"""The search's parameters by name (docs/guides/calibration.md#parameters)."""

_NOT_SEARCHED = {
    "young_modulus.k": "young_modulus.k is the scale of the bond moduli, not searched: every modulus of a "
                       "specimen scales with it, so absolute targets are met by scaling all bond moduli at the end",
    "bonding_bias.k": "bonding_bias.k is not searched: only ratios of the bonding weights matter",
}


class Validation(_Strict):
    """Fresh packings a search's answer is judged on: ``replicates`` packings whose seeds the search
    never saw (``specimen.seed + seed_offset`` on)."""

    replicates: Annotated[int, Field(ge=1, le=1000, description="fresh packings the answer is read on")] = 10
    seed_offset: Annotated[int, Field(ge=1, le=2**30, description=(
        "the first fresh packing's seed is specimen.seed + seed_offset (at least specimen.replicates)"))] = 1000


class Search(_Strict):
    """The batched search (docs/guides/calibration.md#the-search): CMA-ES over ``parameters``
    (log scale, within ``ranges``), each generation of ``popsize`` candidates x the replicates
    one batch of worlds, until every target is within the calibration's tolerance or ``budget``
    candidates are spent. Objective: ``sum w r^2`` over the targets (docs/guides/calibration.md#objective)."""

    parameters: Annotated[list[str] | None, Field(min_length=1, max_length=len(SEARCH_PARAMETERS), description=(
        "names of the parameters searched (default: all that apply to the arrangement)"))] = None
    ranges: Annotated[dict[str, list[float]], Field(max_length=len(SEARCH_PARAMETERS), description=(
        "[min, max] of a parameter, within its widest range (default: its default range)"))] = {}
    budget: Annotated[int, Field(ge=1, le=100_000, description=(
        "candidate evaluations, spent in whole generations of popsize"))] = 100
    popsize: Annotated[int | None, Field(ge=2, le=1024, description=(
        "candidates per generation, run as one batch (default 4 + floor(3 ln n), n the parameters)"))] = None
    seed: Annotated[int, Field(ge=1, le=2**31 - 1, description="seed of CMA-ES's samples")] = 1
    sigma: Annotated[float, Field(gt=0, le=0.5, description=(
        "initial step of CMA-ES as a share of each parameter's log range"))] = 0.3
    weights: Annotated[dict[str, Annotated[float, Field(gt=0, le=1e6)]], Field(max_length=len(TARGET_NAMES),
                       description="weight of a target in the objective (default 1)")] = {}
    tolerances: Annotated[dict[str, Annotated[float, Field(gt=0, le=1)]], Field(max_length=len(TARGET_NAMES),
                          description="relative tolerance of a target (default: the calibration's tolerance)")] = {}
    validation: Annotated[Validation, Field(description=(
        "the fresh packings the answer is judged on (packed specimens; a regular lattice has one specimen)"))] = \
        Validation()

    @field_validator("parameters")
    @classmethod
    def _known(cls, v: list[str] | None) -> list[str] | None:
        for name in v or []:
            if name in _NOT_SEARCHED:
                raise ValueError(_NOT_SEARCHED[name])
            if name not in SEARCH_PARAMETERS:
                raise ValueError(f"{name!r} is not a search parameter (one of {', '.join(SEARCH_PARAMETERS)})")
        if v is not None and len(set(v)) != len(v):
            raise ValueError("must not name a parameter twice")
        return v

    def range_of(self, name: str) -> tuple[float, float]:
        """The searched [min, max] of parameter ``name`` [1]."""
        lo, hi = self.ranges.get(name, SEARCH_PARAMETERS[name].default_range)
        return float(lo), float(hi)

    def resolve(self, arrangement: str, start: dict[str, float], targets: dict[str, float], tests: Tests) -> None:
        """Fill the defaults that depend on the calibration (parameters, popsize) and refuse what does
        not apply to it: ``start`` the spec's value of every parameter, ``targets`` the targeted quantities."""
        applies = [n for n, p in SEARCH_PARAMETERS.items() if arrangement == "packed" or not p.packed_only]
        self.parameters = applies if self.parameters is None else self.parameters
        for name in self.parameters:
            if name not in applies:
                raise ValueError(f"search.parameters: {name} applies to packed specimens only (a regular lattice "
                                 f"bonds its neighbours along the axes)")
        for name, bounds in self.ranges.items():
            _check_range(name, bounds, self.parameters)
        ratios = [self.range_of(n) if n in self.parameters else (start[n], start[n])
                  for n in ("young_modulus.i", "young_modulus.j")]
        if max(1.0, *(r[1] for r in ratios)) > MAX_CONTRAST * min(1.0, *(r[0] for r in ratios)) * (1 + 1e-9):
            raise ValueError(f"search.ranges: the bond moduli E_bi, E_bj and E_bk may then differ by more than "
                             f"{MAX_CONTRAST:g} (bonds.young_modulus)")
        for name in self.weights:
            if name not in targets:
                raise ValueError(f"search.weights.{name} weighs no target (bonds.target names {', '.join(targets)})")
        for name in self.tolerances:
            if name not in targets:
                raise ValueError(f"search.tolerances.{name} is the tolerance of no target (bonds.target names "
                                 f"{', '.join(targets)})")
        for name in targets:
            axes, planes = target_tests(name)
            for axis in axes:
                if axis not in tests.in_axis:
                    raise ValueError(f"bonds.target.{name} needs tests.in_axis to include {axis!r}")
            for plane in planes:
                if plane not in tests.shear:
                    raise ValueError(f"bonds.target.{name} needs a direct shear test: tests.shear must include "
                                     f"{plane!r}")
        self.popsize = self.popsize or 4 + int(3 * math.log(len(self.parameters)))
        if self.budget < self.popsize:
            raise ValueError(f"search.budget ({self.budget}) must be >= search.popsize ({self.popsize}): "
                             f"one generation")

    def tests(self, targets: dict[str, float], tests: Tests) -> Tests:
        """The tests of a generation: only those the targets are read from, at the spec's strains."""
        need = [target_tests(name) for name in targets]
        return Tests(in_axis=sorted({a for axes, _ in need for a in axes}), off_axis_deg=[],
                     shear=sorted({p for _, planes in need for p in planes}), strain=tests.strain,
                     shear_strain=tests.shear_strain, small_strain=None, keep_unconverged=tests.keep_unconverged)


def _check_range(name: str, bounds: list[float], searched: list[str]) -> None:
    """Refuse a range of ``search.ranges`` that is not [min, max] within the parameter's widest range."""
    where = f"search.ranges.{name}"
    if name not in searched:
        raise ValueError(f"{where}: {name} is not searched (search.parameters)")
    widest = SEARCH_PARAMETERS[name].widest
    if len(bounds) != 2 or not widest[0] <= bounds[0] < bounds[1] <= widest[1]:
        raise ValueError(f"{where} must be [min, max] with {widest[0]:g} <= min < max <= {widest[1]:g}")


class CalibrationBonds(_BondModel):
    target: Target = Target(E_i=5.0e7, E_j=5.0e6, E_k=1.0e6)
    young_modulus: Annotated[YoungModulus | None, Field(description=(
        "a search's start point [Pa] (default the paper's): the search varies E_bi / E_bk and E_bj / E_bk"))] = None


class CalibrationSpec(_Strict):
    """A study spec whose bond moduli (and, with ``search``, sections and bonding) are the
    unknowns (docs/guides/calibration.md)."""

    kind: Literal["calibration"] = "calibration"
    name: Annotated[str, Field(max_length=200)] = "calibration"
    specimen: Specimen = Specimen()
    bonds: CalibrationBonds = CalibrationBonds()
    tests: Tests = Tests(off_axis_deg=[])
    solver: Solver = Solver()
    tolerance: positive(1e-4, "finer than the solver reads a modulus", le=0.5,
                        description="relative tolerance on every target") = 0.01
    search: Annotated[Search | None, Field(description=(
        "the batched search over the specimen space (any targets); absent: the Newton calibration of E_i, E_j, E_k"))
    ] = None

    @model_validator(mode="after")
    def _moduli_to_calibrate(self) -> "CalibrationSpec":
        if self.bonds.law == TABLE_LAW:
            raise ValueError("bonds.law 'table' cannot be calibrated: its moduli are bonds.table.young_modulus, "
                             "not the bond moduli (i, j, k) that a calibration finds")
        targets = self.bonds.target.given()
        if self.search is not None:
            self.search.resolve(self.specimen.arrangement, self.start_values(), targets, self.tests)
            if self.specimen.arrangement == "packed" and self.search.validation.seed_offset < self.specimen.replicates:
                raise ValueError(f"search.validation.seed_offset must be >= specimen.replicates "
                                 f"({self.specimen.replicates}): the fresh packings' seeds would be searched ones")
            ratios = [self.search.range_of(n)[1] if n in self.search.parameters else self.start_values()[n]
                      for n in ("young_modulus.i", "young_modulus.j")]
            e_max = self.start_moduli().k * max(1.0, *ratios)
        else:
            _newton_target(self.bonds, targets)
            e_max = max(targets.values())
        _precision_rules(self.specimen, [e_max], self.tests, self.solver)
        return self

    def batch_runs(self) -> int:
        """Runs of one search generation (popsize candidates x replicates x the tests the targets
        need), or of one calibration iteration (X, Y, Z of every replicate at 4 points; 1 point regular)."""
        if self.search is not None:
            t = self.search.tests(self.bonds.target.given(), self.tests)
            return self.search.popsize * self.specimen.replicates * (len(t.in_axis) + len(t.shear))
        return self.study().specimen.replicates * 3 * (1 if self.specimen.arrangement == "regular" else 4)

    def fresh_runs(self) -> int:
        """Runs of a packed search's fresh packings (``search.validation``: the spec's tests on them); 0 else."""
        if self.search is None or self.specimen.arrangement != "packed":
            return 0
        return self.study().model_copy(update={"tests": self.tests, "specimen": self.specimen.model_copy(
            update={"replicates": self.search.validation.replicates})}).runs()

    def runs(self) -> int:
        """Runs of the calibration's largest batch (what the element limits weigh): a generation or an
        iteration, or the fresh packings' study."""
        return max(self.batch_runs(), self.fresh_runs())

    def start_moduli(self) -> YoungModulus:
        """The bond moduli a search starts from [Pa]: bonds.young_modulus, default the paper's."""
        return self.bonds.young_modulus or YoungModulus()

    def start_values(self) -> dict[str, float]:
        """The value in this spec of every search parameter (``SEARCH_PARAMETERS``) [1]."""
        y, r, b = self.start_moduli(), self.bonds.axis_radius_ratios(), self.specimen.bonding_bias
        return {"young_modulus.i": y.i / y.k, "young_modulus.j": y.j / y.k, "radius_ratio.i": r[0],
                "radius_ratio.j": r[1], "radius_ratio.k": r[2], "bonding_bias.i": b.i / b.k,
                "bonding_bias.j": b.j / b.k}

    def study(self, e_b: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> StudySpec:
        """The in-axis X, Y, Z study of this specimen with bond moduli ``e_b`` [Pa]."""
        bonds = Bonds(young_modulus=YoungModulus(i=e_b[0], j=e_b[1], k=e_b[2]),
                      **self.bonds.model_dump(exclude={"target", "young_modulus"}))
        tests = Tests(in_axis=["x", "y", "z"], off_axis_deg=[], strain=self.tests.strain)
        return StudySpec(name=self.name, specimen=self.specimen, bonds=bonds, tests=tests, solver=self.solver)


def _newton_target(bonds: CalibrationBonds, targets: dict[str, float]) -> None:
    """Refuse what the calibration without a search block cannot take."""
    for name in targets:
        if name not in NEWTON_TARGET:
            raise ValueError(f"bonds.target.{name} needs a \"search\" block: without one the calibration meets "
                             f"E_i, E_j and E_k")
    for name in NEWTON_TARGET:
        if name not in targets:
            raise ValueError(f"bonds.target.{name} is required without a \"search\" block (the calibration meets "
                             f"E_i, E_j and E_k; a search meets any subset)")
    if bonds.young_modulus is not None:
        raise ValueError("bonds.young_modulus (the start point of a search) applies only with a \"search\" block")


JOB_KINDS = ("study", "calibration")


def _kind(value) -> str:
    return value.get("kind", "study") if isinstance(value, dict) else getattr(value, "kind", "study")


JobSpec = Annotated[Union[Annotated[StudySpec, Tag("study")], Annotated[CalibrationSpec, Tag("calibration")]],
                    Discriminator(_kind)]


class SpecError(ValueError):
    """An invalid spec; ``str()`` names each field and its rule."""

    def __init__(self, messages: list[str]):
        super().__init__("; ".join(messages))
        self.messages = messages


_RULES = {
    "greater_than": "must be > {gt}",
    "greater_than_equal": "must be >= {ge}",
    "less_than": "must be < {lt}",
    "less_than_equal": "must be <= {le}",
    "extra_forbidden": "is not a known field",
    "finite_number": "must be a finite number",
    "missing": "is required",
    "too_short": "must have at least {min_length} values",
    "too_long": "must have at most {max_length} items",
    "string_too_long": "must be at most {max_length} characters",
    "string_pattern_mismatch": "must match {pattern}",
}


def error_messages(exc: ValidationError) -> list[str]:
    """Readable ``field.path rule`` messages of a pydantic validation error."""
    out = []
    for err in exc.errors():
        parts = [str(p) for p in err["loc"] if p != "body" and p not in UNION_TAGS]
        if parts and parts[0] in JOB_KINDS:  # the tag of the study/calibration union
            parts = parts[1:]
        loc = ".".join(parts)
        template = _RULES.get(err["type"])
        if template is not None:
            ctx = {k: f"{v:g}" if isinstance(v, float) else v for k, v in (err.get("ctx") or {}).items()}
            msg = template.format(**ctx)
        else:
            msg = err["msg"].removeprefix("Value error, ")
            if msg.startswith(loc.split(".")[0] + ".") or not loc:
                out.append(msg)
                continue
        out.append(f"{loc} {msg}" if loc else f"the request body {msg}")
    return out


def check_element_limit(spec: StudySpec | CalibrationSpec, max_elements: int,
                        max_job_elements: int | None = None) -> None:
    """Refuse a specimen larger than ``max_elements``, or a job whose runs hold more than
    ``max_job_elements`` elements in all (SpecError)."""
    n = spec.specimen.estimated_elements()
    if n > max_elements:
        raise SpecError([f"specimen has about {n} elements, more than the limit of {max_elements} "
                         f"(ORTHODEM_MAX_ELEMENTS); use a larger specimen.element_radius or smaller specimen.size"])
    total = n * spec.runs()
    if max_job_elements is not None and total > max_job_elements:
        raise SpecError([f"the job's {spec.runs()} runs hold about {total} elements in all, more than the limit of "
                         f"{max_job_elements} (ORTHODEM_MAX_JOB_ELEMENTS); use fewer specimen.replicates, "
                         f"tests.in_axis or tests.off_axis_deg, or a smaller specimen"])


def parse_calibration(data: dict, max_elements: int | None = None,
                      max_job_elements: int | None = None) -> CalibrationSpec:
    """Validate a calibration target file into a CalibrationSpec or raise SpecError."""
    try:
        spec = CalibrationSpec.model_validate({**data, "kind": "calibration"})
    except ValidationError as exc:
        raise SpecError(error_messages(exc)) from None
    if max_elements is not None:
        check_element_limit(spec, max_elements, max_job_elements)
    return spec


def parse_spec(data: dict, max_elements: int | None = None, max_job_elements: int | None = None) -> StudySpec:
    """Validate ``data`` into a StudySpec or raise SpecError naming the fields."""
    try:
        spec = StudySpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(error_messages(exc)) from None
    if max_elements is not None:
        check_element_limit(spec, max_elements, max_job_elements)
    return spec

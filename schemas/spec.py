"""The study spec of contract.md (body of ``POST /v1/jobs``, file of ``orthodem run``).

Defaults are the paper's (method.md §8): ``{}`` is the paper's packed on–off
study. SI units. Unknown fields, NaN and infinities are refused.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, field_validator, model_validator

from orthodem.paper import BOND_LAWS, LAWS, PAPER_ANGLES, PAPER_BOND_MODULI, PAPER_RADIUS, PAPER_SIZE, TABLE_LAW
from orthodem.presets import DEFAULT_PRESET, SOLVER_PRESETS

Axis = Literal["x", "y", "z"]
Law = Literal[BOND_LAWS]
PaperLaw = Literal[LAWS]
UNION_TAGS = ("uniform", "per_axis")
"""Tags of the one-value-or-per-axis unions, left out of error messages' field paths."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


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
    size: Annotated[float, Field(gt=0, description="side of the cubic specimen [m]")] = PAPER_SIZE
    element_radius: Annotated[float, Field(gt=0, description="(mean) element radius [m]")] = PAPER_RADIUS
    radius_spread: Annotated[float, Field(ge=0, lt=1, description="radii uniform in r (1 +- spread)")] = 0.05
    volume_fraction: Annotated[float, Field(gt=0, le=0.74)] = 0.654
    coordination: Annotated[float, Field(gt=0, le=12, description="mean bonds per element")] = 4.53
    density: Annotated[float, Field(gt=0, description="[kg/m^3]")] = 1000.0
    seed: Annotated[int, Field(ge=0)] = 1
    replicates: Annotated[int, Field(ge=1, le=100)] = 10
    cut: Literal["centre", "inside"] = "centre"
    bonding_bias: Annotated[BondingBias, Field(description=(
        "direction weights of the closest-gap bonding (packed); 1, 1, 1 = the paper's rule"))] = BondingBias()

    @model_validator(mode="after")
    def _fits(self) -> "Specimen":
        if self.arrangement == "regular" and self.lattice_n() < 3:
            raise ValueError("specimen.size must hold at least 3 elements per side (size >= 6 element_radius)")
        return self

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


class YoungModulus(_Strict):
    i: Annotated[float, Field(gt=0, description="E_bi [Pa]")] = PAPER_BOND_MODULI[0]
    j: Annotated[float, Field(gt=0, description="E_bj [Pa]")] = PAPER_BOND_MODULI[1]
    k: Annotated[float, Field(gt=0, description="E_bk [Pa]")] = PAPER_BOND_MODULI[2]


RatioValue = Annotated[float, Field(gt=0, le=2)]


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
    young_modulus: Annotated[list[list[Annotated[float, Field(gt=0)]]], Field(max_length=181, description=(
        "bond Young's modulus [Pa]: one row per theta_deg, one value per phi_deg"))]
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
    shear_coefficient: Annotated[float | None, Field(gt=0, description=(
        "Timoshenko shear coefficient k (default 6 (1 + nu) / (7 + 6 nu), a solid circle)"))] = None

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


class OffAxis(_Strict):
    """Off-axis tests in material planes: plane ``ab`` turns the material frame by each angle
    from ``a`` towards ``b`` and loads along the world axis of ``a`` (E(0) = E_a, E(90) = E_b)."""

    planes: list[Plane] = ["ij"]
    angles_deg: list[Angle] = list(PAPER_ANGLES)

    @field_validator("planes")
    @classmethod
    def _unique_planes(cls, v: list[str]) -> list[str]:
        return sorted(set(v), key=PLANES.index)

    @field_validator("angles_deg")
    @classmethod
    def _unique_angles(cls, v: list[float]) -> list[float]:
        return sorted(set(v))


class Tests(_Strict):
    in_axis: list[Axis] = ["x", "y", "z"]
    off_axis_deg: Annotated[list[Angle], Field(description="off-axis angles of plane ij (rotation about k)")] = \
        list(PAPER_ANGLES)
    off_axis: OffAxis | None = None
    shear: Annotated[list[Plane], Field(description="direct shear tests of these material planes")] = []
    constants: Annotated[bool, Field(description=(
        "run the tests the nine constants need: in-axis x, y, z and the three shear tests (and no off-axis "
        "test unless given)"))] = False
    strain: Annotated[float, Field(gt=0, le=0.2, description="plate travel over the specimen's extent")] = 0.05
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

    @field_validator("off_axis_deg")
    @classmethod
    def _unique_angles(cls, v: list[float]) -> list[float]:
        return sorted(set(v))

    @field_validator("shear")
    @classmethod
    def _unique_planes(cls, v: list[str]) -> list[str]:
        return sorted(set(v), key=PLANES.index)

    @model_validator(mode="after")
    def _not_empty(self) -> "Tests":
        if (self.constants or self.off_axis is not None) and "off_axis_deg" not in self.model_fields_set:
            self.off_axis_deg = []  # the paper's default angles only where nothing else is asked
        if self.constants:
            self.in_axis, self.shear = ["x", "y", "z"], list(PLANES)
        if not (self.in_axis or self.off_axis_deg or self.shear or self.off_axis and self.off_axis.angles_deg):
            raise ValueError("tests.in_axis and tests.off_axis_deg must not both be empty")
        if self.small_strain is not None and self.small_strain >= self.strain:
            raise ValueError(f"tests.small_strain must be < tests.strain ({self.strain:g})")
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


class Solver(_Strict):
    """Numerical settings. ``preset`` chooses every field below that the spec leaves out
    (``orthodem.presets``): ``converged`` (default) reads a certified converged modulus,
    ``paper`` is the paper's literal method; explicit fields override the preset's."""

    preset: Literal["converged", "paper"] = DEFAULT_PRESET
    damping: Annotated[float, Field(ge=0, le=1, description="fraction of critical damping of each bond mode")] = 0.2
    device: Annotated[str, Field(pattern=r"^(auto|cpu|cuda(:\d+)?)$")] = "auto"
    precision: Literal["float32", "float64"] = "float64"
    safety: Annotated[float | None, Field(gt=0, le=1, description="fraction of the stable time step")] = None
    tolerance: Annotated[float | None, Field(gt=0, lt=1, description=(
        "kinetic/elastic energy ratio below which E may be read"))] = None
    residual_tol: Annotated[float | None, Field(gt=0, lt=1, description=(
        "out-of-balance force over the plate force below which E may be read; null: not checked"))] = None
    e_change_tol: Annotated[float | None, Field(gt=0, lt=1, description=(
        "relative change of E over the last first-mode period below which E may be read; null: not checked"))] = None
    load_periods: Annotated[float | None, Field(gt=0, le=100)] = None
    check_every: Annotated[int | None, Field(ge=1, le=10000)] = None
    max_steps: Annotated[int | None, Field(ge=1, description="step budget per run (default 10 x ramp + 50,000)")] = None
    contact: Annotated[Literal["rigid", "penalty"] | None, Field(description=(
        "plate contact: 'rigid' (exact unilateral constraint) or 'penalty' (a spring on the overlap)"))] = None
    contact_stiffness: Annotated[float | None, Field(gt=0, le=1e6, description=(
        "penalty stiffness as a multiple of the stiffest bond's E S / L0 (contact 'penalty')"))] = None
    rotation: Annotated[Literal["suppressed", "free"] | None, Field(description=(
        "the specimen's rigid rotation between frictionless plates: 'suppressed' (projected out) or 'free'"))] = None
    mass_damping: Annotated[float | None, Field(ge=0, le=10, description=(
        "optional mass-proportional damping, as a damping ratio at the estimated first-mode frequency"))] = None
    time_step: Annotated[Literal["bound", "power"] | None, Field(description=(
        "'bound': the stable step from a Gershgorin bound (method.md section 3); 'power': the same "
        "formula with omega_max and its damping measured by power iteration, 20-40x fewer steps"))] = None
    local_damping: Annotated[float | None, Field(ge=0, lt=1, description=(
        "alpha of the local non-viscous damping -alpha |f| sign(v) (Cundall); 0 = off"))] = None

    @model_validator(mode="after")
    def _from_preset(self) -> "Solver":
        for name, value in SOLVER_PRESETS[self.preset].items():
            unset = name not in self.model_fields_set or getattr(self, name) is None and name not in _UNCHECKABLE
            if unset:
                setattr(self, name, value)
        if self.mass_damping > 0 and self.local_damping > 0:
            raise ValueError("solver.mass_damping and solver.local_damping must not both be > 0: they are two "
                             "relaxations, choose one (set the other to 0)")
        return self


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
        return self


def _no_table_on_lattice(bonds: _BondModel) -> None:
    """A regular lattice takes its bond values by lattice axis, so a table does not apply."""
    if bonds.law == TABLE_LAW:
        raise ValueError("bonds.law 'table' applies to packed specimens only: a regular lattice takes "
                         "bonds.young_modulus and bonds.radius_ratio by lattice axis")


class Target(_Strict):
    E_i: Annotated[float, Field(gt=0, description="target in-axis modulus along i [Pa]")] = 5.0e7
    E_j: Annotated[float, Field(gt=0, description="[Pa]")] = 5.0e6
    E_k: Annotated[float, Field(gt=0, description="[Pa]")] = 1.0e6


class CalibrationBonds(_BondModel):
    target: Target = Target()


class CalibrationSpec(_Strict):
    """A study spec whose bond moduli are the unknowns (contract.md, Calibration)."""

    kind: Literal["calibration"] = "calibration"
    name: Annotated[str, Field(max_length=200)] = "calibration"
    specimen: Specimen = Specimen()
    bonds: CalibrationBonds = CalibrationBonds()
    tests: Tests = Tests(off_axis_deg=[])
    solver: Solver = Solver()
    tolerance: Annotated[float, Field(gt=0, lt=1, description="relative tolerance on every target")] = 0.01

    @model_validator(mode="after")
    def _moduli_to_calibrate(self) -> "CalibrationSpec":
        if self.bonds.law == TABLE_LAW:
            raise ValueError("bonds.law 'table' cannot be calibrated: its moduli are bonds.table.young_modulus, "
                             "not the bond moduli (i, j, k) that a calibration finds")
        return self

    def study(self, e_b: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> StudySpec:
        """The in-axis X, Y, Z study of this specimen with bond moduli ``e_b`` [Pa]."""
        bonds = Bonds(young_modulus=YoungModulus(i=e_b[0], j=e_b[1], k=e_b[2]),
                      **self.bonds.model_dump(exclude={"target"}))
        tests = Tests(in_axis=["x", "y", "z"], off_axis_deg=[], strain=self.tests.strain)
        return StudySpec(name=self.name, specimen=self.specimen, bonds=bonds, tests=tests, solver=self.solver)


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
    "too_long": "must have at most {max_length} values",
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


def check_element_limit(spec: StudySpec, max_elements: int) -> None:
    """Refuse a specimen larger than ``max_elements`` (SpecError)."""
    n = spec.specimen.estimated_elements()
    if n > max_elements:
        raise SpecError([f"specimen has about {n} elements, more than the limit of {max_elements} "
                         f"(ORTHODEM_MAX_ELEMENTS); use a larger specimen.element_radius or smaller specimen.size"])


def parse_calibration(data: dict, max_elements: int | None = None) -> CalibrationSpec:
    """Validate a calibration target file into a CalibrationSpec or raise SpecError."""
    try:
        spec = CalibrationSpec.model_validate({**data, "kind": "calibration"})
    except ValidationError as exc:
        raise SpecError(error_messages(exc)) from None
    if max_elements is not None:
        check_element_limit(spec.study(), max_elements)
    return spec


def parse_spec(data: dict, max_elements: int | None = None) -> StudySpec:
    """Validate ``data`` into a StudySpec or raise SpecError naming the fields."""
    try:
        spec = StudySpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(error_messages(exc)) from None
    if max_elements is not None:
        check_element_limit(spec, max_elements)
    return spec

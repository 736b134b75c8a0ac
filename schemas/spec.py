"""The study spec of contract.md (body of ``POST /v1/jobs``, file of ``orthodem run``).

Defaults are the paper's (method.md §8): ``{}`` is the paper's packed on–off
study. SI units. Unknown fields, NaN and infinities are refused, and every
number is bounded to what the physics and the kernels can take (README,
"Limits of a spec": each bound was found by running the extremes), so that a
spec that validates runs to a finite answer or fails with a reason.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

from pydantic import (AfterValidator, BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, field_validator,
                      model_validator)

from orthodem.paper import LAWS, PAPER_ANGLES, PAPER_BOND_MODULI, PAPER_RADIUS, PAPER_SIZE

Axis = Literal["x", "y", "z"]
Law = Literal[LAWS]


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

Modulus = positive(1, "softer than any solid: gels are about 100 Pa", le=1e13, description="[Pa]")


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


class _BondModel(_Strict):
    poisson_ratio: Annotated[float, Field(gt=-1, lt=0.5)] = 0.3
    radius_ratio: positive(0.1, "thinner bonds leave a packing without stiffness: at 0.01 it never came to rest",
                           le=2, description="bond radius over the mean element radius") = 1.0
    law: Law = "on_off"
    model: Literal["euler_bernoulli", "timoshenko"] = "euler_bernoulli"
    shear_coefficient: positive(0.1, "shear-softer bonds make a packing a mechanism: at 1e-9 it never came "
                                     "to rest", le=100, description=(
        "Timoshenko shear coefficient k (default 6 (1 + nu) / (7 + 6 nu), a solid circle)")) | None = None


class Bonds(_BondModel):
    young_modulus: YoungModulus = YoungModulus()


MAX_ANGLES = 91
"""Off-axis angles of one study (one a degree): each is a run of the whole specimen."""


class Tests(_Strict):
    in_axis: Annotated[list[Axis], Field(max_length=12, description="load axes (repeats are dropped)")] = ["x", "y", "z"]
    off_axis_deg: Annotated[list[Annotated[float, Field(ge=0, le=90)]], Field(max_length=MAX_ANGLES)] = \
        list(PAPER_ANGLES)
    strain: positive(1e-6, "the least strain float64 was measured to read within 1e-3 (float32: 1e-3)",
                     le=0.2, description="plate travel over the specimen's extent") = 0.05

    @field_validator("in_axis")
    @classmethod
    def _unique_axes(cls, v: list[str]) -> list[str]:
        return sorted(set(v), key="xyz".index)

    @field_validator("off_axis_deg")
    @classmethod
    def _unique_angles(cls, v: list[float]) -> list[float]:
        return sorted(set(v))

    @model_validator(mode="after")
    def _not_empty(self) -> "Tests":
        if not self.in_axis and not self.off_axis_deg:
            raise ValueError("tests.in_axis and tests.off_axis_deg must not both be empty")
        return self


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
    damping: Annotated[float, Field(ge=0, le=1, description="fraction of critical damping of each bond mode")] = 0.2
    device: Annotated[str, Field(pattern=r"^(auto|cpu|cuda(:\d{1,2})?)$")] = "auto"
    precision: Literal["float32", "float64"] = "float64"
    safety: positive(0.1, "the step count grows as 1 / safety: 1e-3 did not end a 5^3 lattice in minutes",
                     le=1, description="fraction of the stable time step") = 0.9
    tolerance: positive(1e-12, "a smaller ratio is below what the runs settle to and never converges", le=1e-2,
                        description="kinetic/elastic energy ratio to read E; above 1e-2 the specimen is read "
                                    "while it rings") = 1e-4
    load_periods: Annotated[float, Field(gt=0, le=100)] = 3.0
    check_every: Annotated[int, Field(ge=10, le=10000, description="steps between checks (history rows)")] = 50
    max_steps: Annotated[int | None, Field(ge=1, le=MAX_STEPS, description=(
        "step budget per run (default 10 x ramp + 50,000)"))] = None
    mass_damping: Annotated[float, Field(ge=0, le=10, description=(
        "optional mass-proportional damping, as a damping ratio at the estimated first-mode frequency; "
        "0 = the paper's bond damping alone; at most 1 with time_step 'power'"))] = 0.0
    time_step: Annotated[Literal["bound", "power"], Field(description=(
        "'bound': the stable step from a Gershgorin bound (method.md section 3); 'power': the same "
        "formula with omega_max and its damping measured by power iteration, 20-40x fewer steps"))] = "bound"
    local_damping: Annotated[float, Field(ge=0, lt=1, description=(
        "alpha of the optional local non-viscous damping -alpha |f| sign(v) (Cundall); 0 = off. "
        "With time_step 'power', 0.5 and tolerance 1e-6: the fast relaxation"))] = 0.0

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


def _precision_rules(specimen: Specimen, e_max: float, tests: Tests, solver: Solver) -> None:
    """Limits of float32 (measured: README, "Limits of a spec"); e_max: the largest bond modulus [Pa]."""
    if solver.precision != "float32":
        return
    if tests.strain < 1e-3:
        raise ValueError("tests.strain must be >= 0.001 with solver.precision float32 "
                         "(smaller strains stall in float32: use float64)")
    omega2 = e_max / (specimen.density * specimen.element_radius**2)
    if solver.time_step == "power" and omega2 > FLOAT32_MAX_OMEGA2:
        raise ValueError(f"the largest bond modulus over (specimen.density * specimen.element_radius^2) must be "
                         f"<= {FLOAT32_MAX_OMEGA2:g} 1/s^2 with solver.precision float32 and time_step 'power' "
                         f"(it is {omega2:.3g}): use float64")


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
            self.specimen.replicates = 1
        y = self.bonds.young_modulus
        _precision_rules(self.specimen, max(y.i, y.j, y.k), self.tests, self.solver)
        return self

    def runs(self) -> int:
        """Runs (worlds) of the study: every test of every replicate."""
        return self.specimen.replicates * (len(self.tests.in_axis) + len(self.tests.off_axis_deg))


class Target(_Strict):
    E_i: Annotated[Modulus, Field(description="target in-axis modulus along i [Pa]")] = 5.0e7
    E_j: Annotated[Modulus, Field(description="[Pa]")] = 5.0e6
    E_k: Annotated[Modulus, Field(description="[Pa]")] = 1.0e6

    @model_validator(mode="after")
    def _bounded_contrast(self) -> "Target":
        _contrast(self.model_dump(), "bonds.target")
        return self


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
    tolerance: positive(1e-4, "finer than the solver reads a modulus", le=0.5,
                        description="relative tolerance on every target") = 0.01

    @model_validator(mode="after")
    def _precision(self) -> "CalibrationSpec":
        t = self.bonds.target
        _precision_rules(self.specimen, max(t.E_i, t.E_j, t.E_k), self.tests, self.solver)
        return self

    def runs(self) -> int:
        """Runs of one calibration iteration: X, Y, Z of every replicate at 4 points (packed; 1 regular)."""
        return self.study().runs() * (1 if self.specimen.arrangement == "regular" else 4)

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
    "too_long": "must have at most {max_length} items",
    "string_too_long": "must be at most {max_length} characters",
    "string_pattern_mismatch": "must match {pattern}",
}


def error_messages(exc: ValidationError) -> list[str]:
    """Readable ``field.path rule`` messages of a pydantic validation error."""
    out = []
    for err in exc.errors():
        parts = [str(p) for p in err["loc"] if p != "body"]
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

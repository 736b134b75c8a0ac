"""The result models: a study, a study set, a calibration and a search.

Every model forbids keys it does not declare, so the JSON a user reads is the
JSON documented here (``orthodem schema`` writes these models as JSON Schema;
``docs/reference/result.md`` is generated from it). Numbers are SI: moduli and
stresses [Pa], strains and ratios [1], angles [deg], times [s]. A figure the
data leave undefined is null, with a ``*_reason`` beside it where the study
knows one and a line in ``warnings``; never NaN.
"""

from __future__ import annotations

import math
from typing import Literal

import re

from pydantic import BaseModel, ConfigDict, Field, computed_field, model_validator

from .spec import StudySpec

Number = float | None
"""A figure [SI units]; null where it is undefined."""

Axis = Literal["x", "y", "z"]
"""A specimen axis: x, y, z carry the material axes i, j, k."""

Plane = Literal["ij", "ik", "jk"]
"""A material plane."""

Precision = Literal["float32", "float64"]
"""What a run's state stepped in."""


WARNING_KINDS = (
    ("buckled", r"runs did not give a certified reading \([^)]*buckled"),
    ("unconverged", r"did not give a certified reading"),
    ("precision", r"re-run in float64"),
    ("rotation", r"turned bodily"),
    ("nonlinear", r"apart at tests\.strain and at tests\.small_strain"),
    ("buckling", r"may be past microbuckling"),
    ("scatter", r"replicates scatter widely"),
    ("non-finite", r"was not a finite number"),
    ("search", r"final run of the best candidate"),
)
"""The stable code of each kind of warning and what its sentence says; the first that matches
names it (docs/guides/warnings.md has a section per code)."""
WARNINGS_DOC = "docs/guides/warnings.md"


class WarningDetail(BaseModel):
    """One warning, for programs: a stable code, the sentence and the page that explains it."""

    model_config = ConfigDict(extra="forbid")

    code: str = Field(description="Stable code: " + ", ".join(code for code, _ in WARNING_KINDS) + " or other")
    message: str = Field(description="The warning, as in warnings")
    doc: str = Field(description="Where the docs explain it and what to do (docs/guides/warnings.md#code)")


def warning_detail(message: str) -> WarningDetail:
    """The code and page of a warning sentence."""
    code = next((code for code, pattern in WARNING_KINDS if re.search(pattern, message)), "other")
    return WarningDetail(code=code, message=message, doc=f"{WARNINGS_DOC}#{code}" if code != "other" else WARNINGS_DOC)


class Strict(BaseModel):
    """A result model: every key declared, none other accepted."""

    model_config = ConfigDict(extra="forbid")

    def json_dict(self) -> dict:
        """The JSON of the result as a dict: the keys the study set (an absent figure stays absent)."""
        return self.model_dump(mode="json", exclude_unset=True)


def fully_set(model: BaseModel) -> BaseModel:
    """A copy of ``model`` whose every field counts as set, nested models too: ``json_dict`` then
    writes all of it (a spec echoed in a result, defaults filled in), without validating it again."""
    out = model.model_copy()
    for name in type(out).model_fields:
        value = getattr(out, name)
        if isinstance(value, BaseModel):
            object.__setattr__(out, name, fully_set(value))
        elif isinstance(value, list):
            object.__setattr__(out, name, [fully_set(v) if isinstance(v, BaseModel) else v for v in value])
        elif isinstance(value, dict):
            object.__setattr__(out, name, {k: fully_set(v) if isinstance(v, BaseModel) else v for k, v in value.items()})
    object.__setattr__(out, "__pydantic_fields_set__", set(type(out).model_fields))
    return out


def _f(description: str, default=..., **kw):
    return Field(default, description=description, **kw)


class Warned(Strict):
    """A result with ``warnings``: ``warning_details`` is formed from them whenever it is written
    (and dropped where a stored result is read back: it is never out of step with ``warnings``)."""

    warnings: list[str] = _f("What a user must know about these numbers; [] when clean", [])

    @model_validator(mode="before")
    @classmethod
    def _derived(cls, data):
        if isinstance(data, dict) and "warning_details" in data:
            data = {k: v for k, v in data.items() if k != "warning_details"}
        return data

    @computed_field(description="One per warning: its stable code, the sentence and the page of the docs")
    @property
    def warning_details(self) -> list[WarningDetail]:
        return [warning_detail(w) for w in self.warnings]


class Fabric(Strict):
    """The bond network's fabric (docs/method.md §4)."""

    tensor: list[list[float]] = _f("Fabric tensor <n ⊗ n> in material axes [1], shape [3, 3], trace 1")
    axis_share: list[float] = _f("Share of bonds within 10° of the material axes i, j, k [1], shape [3]")


class SpecimenRecord(Strict):
    """One specimen (replicate) of a study."""

    replicate: int = _f("Replicate index (its packing seed is specimen.seed + replicate)")
    elements: int = _f("Spheres in the specimen")
    bonds: int = _f("Beam bonds in the specimen")
    volume_fraction: float = _f("Solid volume over the specimen's volume [1]")
    coordination: float = _f("Mean bonds per sphere, 2 bonds / elements [1]")
    reattached_bonds: int = _f("Bonds added to attach spheres the bonding rule left unbonded (rattlers)", 0)
    fabric: Fabric | None = _f("Fabric of the bonds", None)


class Certificate(Strict):
    """Why a run's reading can be trusted (docs/guides/studies.md, converged by default)."""

    converged: bool = _f("Whether every figure of the certificate was met")
    reason: Literal["step_budget", "diverged", "cancelled", "no_strain", "buckled"] | None = _f(
        "Why the run is not certified (buckled: read on a buckled branch, its force collapsed); null when it is")
    kinetic_to_elastic: Number = _f("Kinetic over elastic energy at the reading [1]")
    residual: Number = _f("Out-of-balance force of the interior elements over the plate force [1]")
    e_change: Number = _f("Relative change of E over the last checks [1]")


class RunRecord(Strict):
    """One run (world): a specimen under one test at one strain level."""

    test: Literal["in_axis", "off_axis", "shear"] = _f("The test")
    axis: Axis = _f("Load axis of an in-axis test (x for off-axis and shear tests)")
    angle_deg: float | None = _f("Off-axis angle [deg]; null for other tests")
    replicate: int = _f("Replicate (specimen) index")
    plane: Plane | None = _f("Material plane of an off-axis or shear test; null for in-axis tests")
    strain_level: Literal["test", "small"] = _f("Read at tests.strain ('test') or tests.small_strain ('small')")
    plate_strain: float = _f("Plate strain (or shear strain) applied [1]")
    E: Number = _f("Modulus read [Pa]: Young's modulus, or the shear modulus G of a shear test; null unread")
    force: Number = _f("Plate force at the reading [N]")
    strain: Number = _f("Strain of the regression over the interior elements [1]")
    steps: int = _f("Time steps taken")
    kinetic_to_elastic: Number = _f("Kinetic over elastic energy at the reading [1]")
    converged: bool = _f("Whether the reading is certified")
    status: Literal["running", "converged", "step budget exhausted", "diverged", "no strain reading", "buckled"] = _f(
        "How the run ended")
    certificate: Certificate = _f("The run's certificate")
    rotation_deg: Number = _f("Rigid rotation of the specimen at the reading [deg]")
    rigid_rotation_deg: list[Number] = _f("Rigid rotation about x, y, z [deg], shape [3]")
    constraint_couple: list[Number] = _f("Couple of the rotation constraint about x, y, z [N m], shape [3]")
    rigid_work_share: Number = _f("Work of the rotation constraint over the elastic energy [1]")
    poisson: dict[Axis, Number] = _f("Poisson ratio -ε_lateral/ε_load per lateral axis [1]; null for shear")
    dt: float = _f("Time step [s]")
    elements: int = _f("Spheres of the run's specimen")
    bonds: int = _f("Bonds of the run's specimen")
    precision: Precision | None = _f("What the run stepped in (a float32 run auto re-ran says float64)", None)


class AxisModulus(Strict):
    """The in-axis modulus along one axis, over replicates."""

    E: Number = _f("Mean Young's modulus over the certified replicates [Pa]")
    E_std: Number = _f("Standard deviation over replicates [Pa]")
    E_replicates: list[float] = _f("Each certified replicate's modulus [Pa]")
    E_reason: str | None = _f("Why E is null", None)
    converged: bool = _f("Whether every replicate's run is certified")
    replicates_left_out: list[int] = _f("Replicates left out of the mean (uncertified)")
    poisson: dict[Axis, Number] = _f("Mean Poisson ratio ν_load,lateral per lateral axis [1]")
    E_small_strain: Number = _f("Mean modulus at tests.small_strain [Pa]", None)
    E_small_strain_std: Number = _f("Its standard deviation [Pa]", None)
    nonlinearity: Number = _f("E / E_small_strain - 1 [1]", None)


class AnisotropyStd(Strict):
    Ei_Ej: Number = _f("Standard deviation of E_i/E_j over replicates [1]")
    Ei_Ek: Number = _f("Standard deviation of E_i/E_k over replicates [1]")
    Ej_Ek: Number = _f("Standard deviation of E_j/E_k over replicates [1]")


class Anisotropy(Strict):
    """Degrees of anisotropy: ratios of the in-axis means (paired over complete replicates)."""

    Ei_Ej: Number = _f("E_i / E_j [1]")
    Ei_Ek: Number = _f("E_i / E_k [1]")
    Ej_Ek: Number = _f("E_j / E_k [1]")
    std: AnisotropyStd | None = _f("Scatter over replicates (two or more complete replicates)", None)


class OrthotropicFit(Strict):
    """Least-squares fit of the orthotropic off-axis law to a curve (docs/method.md §7)."""

    G: Number = _f("Fitted shear modulus of the plane [Pa]")
    nu: Number = _f("The plane's in-axis Poisson ratio used [1]")
    E_fit: list[float] | None = _f("Fitted modulus at each angle [Pa]")
    rmse: Number = _f("Root-mean-square misfit [Pa]")
    reason: str | None = _f("Why the fit is null", None)


class OffAxisCurve(Strict):
    """The off-axis curve of one material plane, with its Hankinson reference (docs/method.md §7)."""

    plane: Plane = _f("Material plane (ij = rotation about k)")
    angles_deg: list[float] = _f("Angles [deg]")
    E: list[Number] = _f("Mean modulus at each angle [Pa]")
    E_std: list[Number] = _f("Standard deviation at each angle [Pa]")
    E_small_strain: list[Number] | None = _f("Mean modulus at tests.small_strain at each angle [Pa]", None)
    E_hankinson: list[float] | None = _f("Hankinson's reference at each angle (eq. 11) [Pa]")
    relative_error: list[Number] | None = _f("(E - E_hankinson) / E_hankinson at each angle [1]")
    nrmse: Number = _f("Normalised root-mean-square error against Hankinson (eq. 13) [1]")
    hankinson_reason: str | None = _f("Why the Hankinson reference is null", None)
    nrmse_reason: str | None = _f("Why nrmse is null", None)
    hankinson_rmse: Number = _f("Root-mean-square error against Hankinson [Pa]", None)
    orthotropic_fit: OrthotropicFit | None = _f("The orthotropic law fitted to the curve", None)


class ShearModulus(Strict):
    """A direct shear test's modulus over replicates."""

    G: Number = _f("Mean shear modulus [Pa]")
    G_std: Number = _f("Standard deviation over replicates [Pa]")
    G_replicates: list[float] = _f("Each certified replicate's modulus [Pa]")
    G_reason: str | None = _f("Why G is null", None)


_CONSTANT = "[Pa] for E and G, [1] for ν"


class Constants(Strict):
    """The twelve engineering constants of an orthotropic material (nine independent)."""

    E_i: Number = _f("Young's modulus along i [Pa]")
    E_j: Number = _f("Young's modulus along j [Pa]")
    E_k: Number = _f("Young's modulus along k [Pa]")
    G_ij: Number = _f("Shear modulus of plane ij [Pa]")
    G_ik: Number = _f("Shear modulus of plane ik [Pa]")
    G_jk: Number = _f("Shear modulus of plane jk [Pa]")
    nu_ij: Number = _f("Poisson ratio ν_ij = -ε_j/ε_i under load along i [1]")
    nu_ik: Number = _f("Poisson ratio ν_ik [1]")
    nu_jk: Number = _f("Poisson ratio ν_jk [1]")
    nu_ji: Number = _f("Poisson ratio ν_ji [1]")
    nu_ki: Number = _f("Poisson ratio ν_ki [1]")
    nu_kj: Number = _f("Poisson ratio ν_kj [1]")


class PlaneFigures(Strict):
    ij: Number = _f("Plane ij [1]")
    ik: Number = _f("Plane ik [1]")
    jk: Number = _f("Plane jk [1]")


class Phases(Strict):
    """Wall time of each phase of a study set [s]."""

    kernel_load: float = _f("Loading (and compiling) kernels [s]", 0.0)
    specimens: float = _f("Building and packing specimens [s]", 0.0)
    host_build: float = _f("Building the batches' host arrays [s]", 0.0)
    upload: float = _f("Copying batches to the device [s]", 0.0)
    step_estimate: float = _f("Estimating the time step (power iteration) [s]", 0.0)
    stepping: float = _f("Stepping [s]", 0.0)
    read_back: float = _f("Reading results back [s]", 0.0)


class Launches(Strict):
    launched_bond_steps: float = _f("Bond-steps launched, finished worlds included [1]", 0.0)
    running_bond_steps: float = _f("Bond-steps of worlds still running [1]", 0.0)
    tail_s: float = _f("Stepping time after the first world of a batch finished [s]", 0.0)


class Timing(Strict):
    wall_s: Number = _f("Wall time of the study (its set) [s]")
    device: str = _f("Device the runs stepped on (cpu, cuda, cuda:N)")
    steps: int = _f("Most time steps of a run")
    bond_steps_per_s: Number = _f("Bond-steps per second of the stepping [1/s]")
    phases: Phases | None = _f("Wall time by phase", None)
    launches: Launches | None = _f("Launched against running bond-steps", None)
    processes: int = _f("Processes that stepped the runs", 1)


class StudyResult(Warned):
    """The result of one study (``GET /v1/jobs/{id}/result``, ``orthodem run --out``)."""

    spec: StudySpec = _f("The spec as given, defaults filled in")
    specimens: list[SpecimenRecord] = _f("One record per specimen (replicate)")
    in_axis: dict[Axis, AxisModulus] = _f("In-axis moduli per tested axis", {})
    anisotropy: Anisotropy | None = _f("Degrees of anisotropy (x, y, z tested)", None)
    off_axis_planes: dict[Plane, OffAxisCurve] | None = _f("Off-axis curve per tested plane", None)
    off_axis: OffAxisCurve | None = _f("The curve of plane ij (shorthand)", None)
    shear: dict[Plane, ShearModulus] | None = _f("Direct shear moduli per tested plane", None)
    constants: Constants | None = _f(f"The engineering constants ({_CONSTANT}); null where unmeasured", None)
    constants_std: Constants | None = _f(f"Their standard deviation over replicates ({_CONSTANT})", None)
    constants_strain: Number = _f("Plate strain the constants were read at [1]", None)
    compliance: list[list[float]] | None = _f(
        "Compliance S [1/Pa], shape [6, 6], Voigt order (i, j, k, jk, ik, ij); all nine constants needed", None)
    compliance_reason: str | None = _f("Why the compliance is missing", None)
    reciprocity: PlaneFigures | None = _f("Relative asymmetry |ν_ab/E_a - ν_ba/E_b| / mean per plane [1]", None)
    reciprocity_reason: dict[Plane, str] | None = _f("Why a plane's reciprocity is null", None)
    positive_definite: bool | None = _f("Whether the symmetric part of the compliance is positive definite", None)
    cauchy_ratios: PlaneFigures | None = _f(
        "Cauchy ratios of the stiffness C = S⁻¹ [1]: C_jk/C_44 (jk), C_ik/C_55 (ik), C_ij/C_66 (ij); 1 for central "
        "forces deformed affinely (docs/method.md §10)", None)
    cauchy_ratios_reason: str | None = _f("Why the Cauchy ratios are missing", None)
    runs: list[RunRecord] = _f("Every run")
    timing: Timing = _f("Where and how long")


class SetTiming(Strict):
    wall_s: Number = _f("Wall time of the set [s]")
    runs: int = _f("Runs of all studies")
    device: str = _f("Device the runs stepped on")


class SetResult(Strict):
    """The result of a study set (``orthodem sweep``)."""

    name: str = _f("The set's name")
    studies: list[StudyResult] = _f("One result per study, each the result it gets alone")
    timing: SetTiming = _f("Where and how long")


class CalibrationEntry(Strict):
    bond_young_modulus: dict[Literal["i", "j", "k"], Number] = _f("Bond Young's moduli E_bi, E_bj, E_bk [Pa]")
    achieved: dict[str, Number] = _f("What they read, per target name [Pa or 1]")


class SearchGeneration(Strict):
    """One generation of a search."""

    generation: int = _f("Generation number, from 1")
    evaluations: int = _f("Candidates evaluated so far")
    best: float = _f("Best objective so far (never increasing) [1]")
    mean: Number = _f("Mean objective of the generation's candidates with a reading [1]")
    generation_best: float = _f("Best objective of this generation [1]")
    failed: int = _f("Candidates of the generation without a reading of every target")
    unconverged_runs: int = _f("Runs of the generation without a certified reading")
    wall_s: float = _f("Wall time of the generation [s]")
    best_parameters: dict[str, float] = _f("Best parameter values so far")


class SearchValidation(Strict):
    """The best candidate read on packings the search never saw: the answer is judged here."""

    seeds: list[int] = _f("Seeds of the fresh packings")
    achieved: dict[str, Number] = _f("Mean over the fresh packings per target [Pa or 1]")
    std: dict[str, Number] = _f("Standard deviation over the fresh packings [Pa or 1]")
    std_of_mean: dict[str, Number] = _f("Standard deviation of the mean: std / sqrt(packings read) [Pa or 1]")
    residuals: dict[str, Number] = _f("achieved / target - 1 per target [1]")
    within_tolerance: bool = _f("Whether every target is within its tolerance on the fresh packings")
    unconverged_runs: int = _f("Runs on the fresh packings without a certified reading")


class SearchTiming(Strict):
    wall_s: float = _f("Wall time of the search [s]")
    device: str = _f("Device the runs stepped on")


class CalibrationResult(Warned):
    """The answer of a calibration (``orthodem calibrate``, job kind ``calibration``); a search (a
    target with a ``search`` block) fills the fields from ``parameters`` on."""

    reachable: bool = _f("Whether every target was met within its tolerance (a packed search: on the fresh "
                         "packings of validation)")
    bond_young_modulus: dict[Literal["i", "j", "k"], Number] = _f("The answer's bond moduli [Pa]")
    achieved: dict[str, Number] = _f("What the answer reads per target name [Pa or 1]")
    iterations: list[CalibrationEntry] = _f("Each iteration's point (a search: each generation's best)")
    message: str = _f("Why the target is not reachable; empty when it is")
    unconverged_runs: int = _f("Runs without a certified reading, left out", 0)
    runs_by_precision: dict[Precision, int] | None = _f("Runs by what they stepped in", None)
    parameters: dict[str, float] | None = _f("A search's best parameter values", None)
    scale: float | None = _f("Factor of the bond moduli that best meets the moduli targets [1]", None)
    targets: dict[str, float] | None = _f("The targets [Pa or 1]", None)
    achieved_std: dict[str, Number] | None = _f("Standard deviation of achieved over replicates", None)
    residuals: dict[str, Number] | None = _f("achieved / target - 1 per target [1]", None)
    objective: float | None = _f("The best candidate's objective [1]", None)
    evaluations: int | None = _f("Candidates evaluated", None)
    generations: int | None = _f("Generations run", None)
    stopped: str | None = _f("Why the search stopped: tolerance, budget or CMA-ES's reason", None)
    history: list[SearchGeneration] | None = _f("Every generation", None)
    constants: Constants | None = _f(f"The best candidate's constants ({_CONSTANT})", None)
    constants_std: Constants | None = _f(f"Their standard deviation ({_CONSTANT})", None)
    cauchy_ratios: PlaneFigures | None = _f("The best candidate's Cauchy ratios [1] (its study's)", None)
    search: dict | None = _f("The search block as run, defaults filled in", None)
    study: StudyResult | None = _f("The final study of the best candidate", None)
    validation: SearchValidation | None = _f("The best candidate on fresh packings (packed specimens)", None)
    timing: SearchTiming | None = _f("Where and how long", None)


def strip_non_finite(obj, path: str = ""):
    """``obj`` (JSON-like: dicts, lists, numbers) with every NaN or infinity replaced by None,
    and the dotted paths where it was (``off_axis.nrmse``, ``runs.3.E``). A path is written only
    where a number is replaced (a paper sweep's results hold about 10^5 numbers)."""
    where: list[str] = []
    keys: list = [path] if path else []

    def clean(x):  # a container: its numbers checked in the loop, no call per number
        out = {}
        for key, value in (x.items() if isinstance(x, dict) else enumerate(x)):
            if isinstance(value, float):
                if not math.isfinite(value):
                    where.append(".".join(map(str, [*keys, key])))
                    value = None
            elif isinstance(value, (dict, list, tuple)):
                keys.append(key)
                value = clean(value)
                keys.pop()
            out[key] = value
        return out if isinstance(x, dict) else list(out.values())

    if isinstance(obj, (dict, list, tuple)):
        return clean(obj), where
    if isinstance(obj, float) and not math.isfinite(obj):
        return None, [path]
    return obj, []


def with_finite_numbers(result: dict, warnings: list[str] = ()) -> dict:
    """``result`` with every NaN or infinity replaced by None, and ``warnings``: its own, then
    ``warnings``, then one line per number replaced (where it was)."""
    clean, where = strip_non_finite(result)
    clean["warnings"] = [*result.get("warnings", []), *warnings,
                         *(f"{path} was not a finite number: reported as null" for path in where)]
    return clean


RESULT_MODELS = {"study": StudyResult, "set": SetResult, "calibration": CalibrationResult}
"""Every result model by the kind of job or command that answers it."""

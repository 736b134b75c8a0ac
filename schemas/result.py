"""The study result of contract.md (``GET /v1/jobs/{id}/result``, ``orthodem run --out``).

Numbers are finite or null: a figure the data leave undefined is null (with a
reason beside it where the study knows one, and a line in ``warnings``).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class Fabric(_Open):
    tensor: list[list[float]]
    axis_share: list[float]


class SpecimenRecord(_Open):
    replicate: int
    elements: int
    bonds: int
    volume_fraction: float
    coordination: float
    fabric: Fabric | None = None


Number = float | None
"""A figure [SI units]; null where it is undefined."""


class AxisModulus(_Open):
    E: Number
    E_std: Number
    E_replicates: list[Number]


class Anisotropy(_Open):
    Ei_Ej: Number
    Ei_Ek: Number
    Ej_Ek: Number


class OffAxis(_Open):
    angles_deg: list[float]
    E: list[Number]
    E_std: list[Number]
    E_hankinson: list[Number] | None = None
    relative_error: list[Number] | None = None
    nrmse: Number = None


class Certificate(_Open):
    """Why a run's reading can be trusted (contract.md, "Converged answers")."""

    converged: bool
    reason: Literal["step_budget", "diverged", "cancelled", "no_strain"] | None
    kinetic_to_elastic: float | None
    residual: float | None
    e_change: float | None


class RunRecord(_Open):
    test: Literal["in_axis", "off_axis", "shear"]
    axis: Literal["x", "y", "z"]
    angle_deg: float | None
    replicate: int
    E: Number
    force: Number
    strain: Number
    steps: int
    kinetic_to_elastic: Number
    converged: bool
    certificate: Certificate | None = None


class Timing(_Open):
    wall_s: Number
    device: str
    steps: int
    bond_steps_per_s: Number


class StudyResult(_Open):
    spec: dict
    warnings: list[str] = []
    specimens: list[SpecimenRecord]
    in_axis: dict[str, AxisModulus] = {}
    anisotropy: Anisotropy | None = None
    off_axis: OffAxis | None = None
    runs: list[RunRecord]
    timing: Timing
    warnings: list[str] = []


class CalibrationEntry(_Open):
    bond_young_modulus: dict[str, Number]
    achieved: dict[str, Number]


class SearchGeneration(_Open):
    """One generation of a search: the best objective so far (never increasing), the mean of the
    generation's candidates with a reading, and the best parameters so far."""

    generation: int
    evaluations: int
    best: float
    mean: Number
    best_parameters: dict[str, float]


class CalibrationResult(_Open):
    """The calibration answer of contract.md (``GET /v1/jobs/{id}/result`` of a calibration job);
    a search (a target with a ``search`` block) adds ``parameters``, ``targets``, ``achieved_std``,
    ``residuals`` and ``history`` (README, "The search")."""

    reachable: bool
    bond_young_modulus: dict[str, Number]
    achieved: dict[str, Number]
    iterations: list[CalibrationEntry]
    message: str
    warnings: list[str] = []
    unconverged_runs: int = 0
    parameters: dict[str, float] | None = None
    targets: dict[str, float] | None = None
    achieved_std: dict[str, Number] | None = None
    residuals: dict[str, Number] | None = None
    history: list[SearchGeneration] | None = None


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

"""The study result of contract.md (``GET /v1/jobs/{id}/result``, ``orthodem run --out``)."""

from __future__ import annotations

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


class AxisModulus(_Open):
    """Mean modulus [Pa] of an axis over the certified runs (None, with ``E_reason``, when none is)."""

    E: float | None
    E_std: float | None
    E_replicates: list[float]


class Anisotropy(_Open):
    Ei_Ej: float
    Ei_Ek: float
    Ej_Ek: float


class OffAxis(_Open):
    angles_deg: list[float]
    E: list[float | None]
    E_std: list[float | None]
    E_hankinson: list[float] | None = None
    relative_error: list[float] | None = None
    nrmse: float | None = None


class Certificate(_Open):
    """Why a run's reading can be trusted (contract.md, "Converged answers")."""

    converged: bool
    reason: Literal["step_budget", "diverged", "cancelled", "no_strain"] | None
    kinetic_to_elastic: float | None
    residual: float | None
    e_change: float | None


class RunRecord(_Open):
    test: Literal["in_axis", "off_axis"]
    axis: Literal["x", "y", "z"]
    angle_deg: float | None
    replicate: int
    E: float | None
    force: float | None
    strain: float | None
    steps: int
    kinetic_to_elastic: float | None
    converged: bool
    certificate: Certificate | None = None


class Timing(_Open):
    wall_s: float
    device: str
    steps: int
    bond_steps_per_s: float


class StudyResult(_Open):
    spec: dict
    warnings: list[str] = []
    specimens: list[SpecimenRecord]
    in_axis: dict[str, AxisModulus] = {}
    anisotropy: Anisotropy | None = None
    off_axis: OffAxis | None = None
    runs: list[RunRecord]
    timing: Timing


class CalibrationEntry(_Open):
    bond_young_modulus: dict[str, float]
    achieved: dict[str, float]


class CalibrationResult(_Open):
    """The calibration answer of contract.md (``GET /v1/jobs/{id}/result`` of a calibration job)."""

    reachable: bool
    bond_young_modulus: dict[str, float]
    achieved: dict[str, float]
    iterations: list[CalibrationEntry]
    message: str

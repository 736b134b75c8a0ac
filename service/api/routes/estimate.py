"""``POST /v1/estimate``: what a job would cost, before it is submitted (the same body as
``POST /v1/jobs``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body

from orthodem.schemas.http import ERRORS, Estimate
from orthodem.schemas.spec import CalibrationSpec, JobSpec, SpecError, check_element_limit
from orthodem.service import study
from orthodem.service.api.deps import OwnerDep, SettingsDep
from orthodem.service.api.errors import ApiError

router = APIRouter(prefix="/v1", tags=["jobs"], responses={k: ERRORS[k] for k in (422, 500)})


@router.post("/estimate", response_model=Estimate)
def estimate(spec: Annotated[JobSpec, Body()], settings: SettingsDep, owner: OwnerDep) -> Estimate:
    """Runs, elements of a specimen, expected steps and seconds of the job on the device the workers
    use (``ORTHODEM_DEVICE``, else the spec's ``solver.device``): a rule of thumb from the measured
    rates, for the dashboard's cost line; refused as ``POST /v1/jobs`` refuses (422)."""
    try:
        check_element_limit(spec, settings.max_elements, settings.max_job_elements)
    except SpecError as exc:
        raise ApiError(422, exc.messages, "invalid_request") from None
    name = settings.device or spec.solver.device
    try:
        device = study.resolve_device(name)
    except SpecError:  # a GPU the workers have and this process does not (or Ray's): estimate for it
        device = name
    cost = study.calibration_cost(spec, device) if isinstance(spec, CalibrationSpec) else study.study_cost(spec, device)
    return Estimate(**cost)

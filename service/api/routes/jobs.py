"""``/v1/jobs``: submit studies, follow them, fetch their results (contract.md, HTTP API)."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated, Literal

from fastapi import APIRouter, Body, Header, HTTPException, Query, Request, Response, status
from fastapi.responses import FileResponse
from sse_starlette.sse import EventSourceResponse

from orthodem.schemas.http import ERRORS, RunElements
from orthodem.schemas.job import TERMINAL, Job, JobList
from orthodem.schemas.result import CalibrationResult, StudyResult
from orthodem.schemas.spec import CalibrationSpec, JobSpec, SpecError, StudySpec, check_element_limit
from orthodem.service.api.deps import OwnerDep, QueueDep, SettingsDep
from orthodem.service.jobs.results import result_paths

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], responses={422: ERRORS[422]})

EXAMPLE_SPEC = {
    "name": "regular lattice, in-axis, 7^3",
    "specimen": {"arrangement": "regular", "size": 0.0033334, "element_radius": 0.0002381},
    "bonds": {"young_modulus": {"i": 1.0e8, "j": 5.0e6, "k": 1.0e6}},
    "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": []},
}


EXAMPLE_CALIBRATION = {
    "kind": "calibration", "name": "regular lattice to 50 / 5 / 1 MPa",
    "specimen": {"arrangement": "regular", "size": 0.0033334, "element_radius": 0.0002381},
    "bonds": {"target": {"E_i": 5.0e7, "E_j": 5.0e6, "E_k": 1.0e6}}, "tolerance": 0.01,
}


def _found(job: Job | None) -> Job:
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "job not found")
    return job


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=Job,
             responses={200: {"model": Job, "description": "the job of a known Idempotency-Key"}})
def submit(
    spec: Annotated[JobSpec, Body(openapi_examples={
        "regular": {"summary": "small regular lattice", "value": EXAMPLE_SPEC},
        "calibration": {"summary": "calibrate a regular lattice", "value": EXAMPLE_CALIBRATION}})],
    queue: QueueDep, owner: OwnerDep, settings: SettingsDep, response: Response,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
) -> Job:
    """Queue a study, or a calibration (``"kind": "calibration"``) (202).
    The same ``Idempotency-Key`` returns the same job."""
    try:
        check_element_limit(spec, settings.max_elements, settings.max_job_elements)
    except SpecError as exc:
        raise HTTPException(422, exc.messages) from None
    job, created = queue.submit(spec.model_dump(mode="json"), spec.name, owner or "", idempotency_key, spec.kind)
    if not created:
        response.status_code = status.HTTP_200_OK
    return job


@router.get("", response_model=JobList)
def list_jobs(queue: QueueDep, owner: OwnerDep,
              status_: Annotated[Literal["queued", "running", "succeeded", "failed", "cancelled"] | None,
                                 Query(alias="status")] = None,
              limit: Annotated[int, Query(ge=1, le=500)] = 50,
              offset: Annotated[int, Query(ge=0, le=1_000_000_000)] = 0) -> JobList:
    """Jobs, newest first."""
    jobs, count = queue.list(owner, status_, limit, offset)
    return JobList(data=jobs, count=count)


@router.get("/{job_id}", response_model=Job, responses={404: ERRORS[404]})
def get_job(job_id: str, queue: QueueDep, owner: OwnerDep) -> Job:
    return _found(queue.get(job_id, owner))


def _finished(job_id: str, queue, owner, settings, which: int):
    job = _found(queue.get(job_id, owner))
    if job.status != "succeeded":
        raise HTTPException(status.HTTP_409_CONFLICT, f"job is {job.status}, the result exists once it has succeeded")
    path = result_paths(settings, job_id)[which]
    if not path.exists():
        raise HTTPException(status.HTTP_409_CONFLICT, "result file missing")
    return path


@router.get("/{job_id}/result", response_model=StudyResult | CalibrationResult,
            responses={404: ERRORS[404], 409: ERRORS[409]})
def get_result(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep) -> StudyResult | CalibrationResult:
    """The study result (or the calibration answer) of a job; 409 while the job has not succeeded."""
    job = _found(queue.get(job_id, owner))
    data = json.loads(_finished(job_id, queue, owner, settings, 0).read_text())
    return (CalibrationResult if job.kind == "calibration" else StudyResult).model_validate(data)


@router.get("/{job_id}/result.h5", response_class=FileResponse, responses={
    200: {"content": {"application/x-hdf5": {}}, "description": "the whole study (contract.md, Files)"},
    404: ERRORS[404], 409: ERRORS[409]})
def get_result_h5(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep):
    """The whole study as HDF5."""
    path = _finished(job_id, queue, owner, settings, 1)
    return FileResponse(path, media_type="application/x-hdf5", filename=f"{job_id}.h5")


@router.get("/{job_id}/spec", response_model=StudySpec | CalibrationSpec, responses={404: ERRORS[404]})
def get_spec(job_id: str, queue: QueueDep, owner: OwnerDep) -> StudySpec | CalibrationSpec:
    """The normalised spec the job was submitted with (to re-run it)."""
    job = _found(queue.get(job_id, owner))
    return (CalibrationSpec if job.kind == "calibration" else StudySpec).model_validate(queue.spec(job_id))


@router.get("/{job_id}/specimen.vtu", response_class=Response, responses={
    200: {"content": {"application/xml": {}}, "description": "a VTK unstructured grid"},
    404: ERRORS[404], 409: ERRORS[409]})
def get_specimen_vtk(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep,
                     replicate: Annotated[int, Query(ge=0)] = 0):
    """One specimen of the study as a VTK unstructured grid (ParaView)."""
    from orthodem.service.study.files import specimen_vtk_bytes

    path = _finished(job_id, queue, owner, settings, 1)
    try:
        data = specimen_vtk_bytes(path, replicate)
    except KeyError:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no replicate {replicate}") from None
    return Response(data, media_type="application/xml",
                    headers={"Content-Disposition": f'attachment; filename="{job_id}_{replicate}.vtu"'})


MAX_VIEW_ELEMENTS = 20_000


@router.get("/{job_id}/runs/{index}/elements", response_model=RunElements,
            responses={404: ERRORS[404], 409: ERRORS[409]})
def get_run_elements(job_id: str, index: int, queue: QueueDep, owner: OwnerDep, settings: SettingsDep) -> RunElements:
    """Initial positions [m] and final displacements [m] of a run's elements (for the 3D view)."""
    import h5py

    path = _finished(job_id, queue, owner, settings, 1)
    with h5py.File(path) as f:
        if f"runs/{index}" not in f:
            raise HTTPException(status.HTTP_404_NOT_FOUND, f"no run {index}")
        final = f[f"runs/{index}/final_position"][:]
        initial = f[f"runs/{index}/initial_position"][:]
    if len(final) > MAX_VIEW_ELEMENTS:
        raise HTTPException(status.HTTP_409_CONFLICT, f"{len(final)} elements: the 3D view is for at most {MAX_VIEW_ELEMENTS}")
    return RunElements(position=initial.tolist(), displacement=(final - initial).tolist())


@router.get("/{job_id}/events", response_class=EventSourceResponse, responses={
    200: {"content": {"text/event-stream": {}}, "description": "events `job` with the job's JSON"},
    404: ERRORS[404]})
async def events(job_id: str, request: Request, queue: QueueDep, owner: OwnerDep, settings: SettingsDep):
    """Server-sent events: the job (status, progress) on every change, until it ends."""
    _found(queue.get(job_id, owner))

    async def stream():
        last = None
        while True:
            job = await asyncio.to_thread(queue.get, job_id, owner)
            if job is None:
                return
            payload = job.model_dump_json()
            if payload != last:
                last = payload
                yield {"event": "job", "data": payload}
            if job.status in TERMINAL or await request.is_disconnected():
                return
            await asyncio.sleep(settings.poll_s)

    return EventSourceResponse(stream())


@router.delete("/{job_id}", response_model=Job, responses={404: ERRORS[404]})
def cancel(job_id: str, queue: QueueDep, owner: OwnerDep) -> Job:
    """Cancel: a queued job never starts; a running one stops within seconds."""
    return _found(queue.cancel(job_id, owner))

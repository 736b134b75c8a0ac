"""``/v1/jobs``: submit studies, follow them, fetch their results (docs/reference/http.md)."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated, Literal

from fastapi import APIRouter, Body, Header, Query, Request, Response, status
from fastapi.responses import FileResponse, JSONResponse
from pydantic import ValidationError
from sse_starlette.sse import EventSourceResponse

from orthodem.schemas.http import ERRORS, ErrorBody, RunElements
from orthodem.schemas.job import TERMINAL, Job, JobList
from orthodem.schemas.result import CalibrationResult, StudyResult, with_finite_numbers
from orthodem.schemas.spec import CalibrationSpec, JobSpec, SpecError, StudySpec, check_element_limit
from orthodem.service.api.deps import ClientDep, OwnerDep, QueueDep, SettingsDep
from orthodem.service.study import StudyFile, StudyFileError
from orthodem.service.api.errors import ApiError, ResultCorrupt
from orthodem.service.jobs.queue import IdempotencyConflict
from orthodem.service.jobs.results import result_paths, verified
from orthodem.service.jobs.storage import free_bytes

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], responses={k: ERRORS[k] for k in (422, 500, 503)})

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
        raise ApiError(status.HTTP_404_NOT_FOUND, "job not found", "not_found")
    return job


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=Job, responses={
    200: {"model": Job, "description": "the job of a known Idempotency-Key (sent with the same spec)"},
    409: {"model": ErrorBody, "description": "the Idempotency-Key was used with another spec: "
                                             "code idempotency_key_reused"},
    413: ERRORS[413]})
def submit(
    spec: Annotated[JobSpec, Body(openapi_examples={
        "regular": {"summary": "small regular lattice", "value": EXAMPLE_SPEC},
        "calibration": {"summary": "calibrate a regular lattice", "value": EXAMPLE_CALIBRATION}})],
    queue: QueueDep, owner: OwnerDep, client: ClientDep, settings: SettingsDep, response: Response,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
) -> Job:
    """Queue a study, or a calibration (``"kind": "calibration"``) (202).
    The same ``Idempotency-Key`` with the same spec returns the same job (200); with another spec, 409.
    Refused: a spec larger than ``ORTHODEM_MAX_SPEC_BYTES`` (422), a client with
    ``ORTHODEM_MAX_ACTIVE_JOBS`` queued or running already (429), a data directory with less than
    ``ORTHODEM_MIN_FREE_BYTES`` free (503 disk_full)."""
    try:
        check_element_limit(spec, settings.max_elements, settings.max_job_elements)
    except SpecError as exc:
        raise ApiError(422, exc.messages, "invalid_request") from None
    data = spec.model_dump(mode="json")
    size = len(json.dumps(data, separators=(",", ":")))
    if size > settings.max_spec_bytes:
        raise ApiError(422, [f"spec: {size} bytes as JSON, more than {settings.max_spec_bytes} "
                             f"(ORTHODEM_MAX_SPEC_BYTES)"], "invalid_request")
    known = idempotency_key is not None and queue.has_key(owner or "", idempotency_key)
    free = free_bytes(settings.data_dir)
    if not known and free is not None and free < settings.min_free_bytes:
        raise ApiError(503, f"the data directory's disk has {free} bytes free, less than {settings.min_free_bytes} "
                            f"(ORTHODEM_MIN_FREE_BYTES): no new job until space is freed", "disk_full",
                       headers={"Retry-After": "60"})
    if not known and queue.active_count(client) >= settings.max_active_jobs:
        raise ApiError(429, f"{settings.max_active_jobs} jobs of yours are queued or running "
                            f"(ORTHODEM_MAX_ACTIVE_JOBS): submit again once some have ended", "too_many_jobs",
                       headers={"Retry-After": "30"})
    try:
        job, created = queue.submit(data, spec.name, owner or "", idempotency_key, spec.kind, client)
    except IdempotencyConflict as exc:
        raise ApiError(409, f"{exc}: send a new Idempotency-Key for a new spec", "idempotency_key_reused") from None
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


def _finished(job_id: str, queue, owner, settings, which: int, checked: bool = True):
    """The result file (0: JSON, 1: HDF5) of a succeeded job, checked against its checksums where it is
    served whole (``checked``; a part of it read for a view is read through h5py alone)."""
    job = _found(queue.get(job_id, owner))
    if job.status != "succeeded":
        raise ApiError(status.HTTP_409_CONFLICT, f"job is {job.status}, the result exists once it has succeeded",
                       "not_ready")
    path = result_paths(settings, job_id)[which]
    if not path.exists():
        if job.kind == "calibration" and which == 1:
            raise ApiError(status.HTTP_409_CONFLICT, "a calibration has no HDF5 file", "not_ready")
        raise ResultCorrupt(f"the result file of succeeded job {job_id} is missing")
    problem = verified(settings, job_id, path, queue.result_sha256(job_id)) if checked else None
    if problem is not None:
        raise ResultCorrupt(problem)
    return path


def _study_file(path) -> StudyFile:
    """The study HDF5 file opened for reading; ResultCorrupt if it does not open as one."""
    try:
        return StudyFile(path)
    except StudyFileError as exc:
        raise ResultCorrupt(str(exc)) from None


def read_result(path, model) -> dict:
    """A stored result JSON, validated by ``model``; non-finite numbers (results written before they
    were refused) become null with a warning; ResultCorrupt if it does not read back."""
    try:
        data = with_finite_numbers(json.loads(path.read_text()))
        model.model_validate(data)
    except (ValueError, ValidationError, AttributeError) as exc:   # JSON, UTF-8, or the model
        raise ResultCorrupt(f"the result {path.name} does not read back: {str(exc)[:200]}") from None
    return data


@router.get("/{job_id}/result", response_model=StudyResult | CalibrationResult,
            responses={404: ERRORS[404], 409: ERRORS[409]})
def get_result(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep):
    """The study result (or the calibration answer) of a job; 409 while the job has not succeeded."""
    job = _found(queue.get(job_id, owner))
    model = CalibrationResult if job.kind == "calibration" else StudyResult
    return JSONResponse(read_result(_finished(job_id, queue, owner, settings, 0), model))


@router.get("/{job_id}/result.h5", response_class=FileResponse, responses={
    200: {"content": {"application/x-hdf5": {}}, "description": "the whole study (docs/reference/files.md)"},
    404: ERRORS[404], 409: ERRORS[409]})
def get_result_h5(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep):
    """The whole study as HDF5 (checked to open as one before it is sent: 500 result_corrupt if not)."""
    path = _finished(job_id, queue, owner, settings, 1)
    with _study_file(path):
        pass
    return FileResponse(path, media_type="application/x-hdf5", filename=f"{job_id}.h5")


@router.get("/{job_id}/spec", response_model=StudySpec | CalibrationSpec, responses={404: ERRORS[404]})
def get_spec(job_id: str, queue: QueueDep, owner: OwnerDep):
    """The normalised spec the job was submitted with (to re-run it), as stored (a spec accepted
    under earlier limits is returned as it was)."""
    _found(queue.get(job_id, owner))
    return JSONResponse(queue.spec(job_id))


@router.get("/{job_id}/specimen.vtu", response_class=Response, responses={
    200: {"content": {"application/xml": {}}, "description": "a VTK unstructured grid"},
    404: ERRORS[404], 409: ERRORS[409]})
def get_specimen_vtk(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep,
                     replicate: Annotated[int, Query(ge=0)] = 0):
    """One specimen of the study as a VTK unstructured grid (ParaView)."""
    path = _finished(job_id, queue, owner, settings, 1, checked=False)
    with _study_file(path) as f:
        if not f.has_specimen(replicate):
            raise ApiError(status.HTTP_404_NOT_FOUND, f"no replicate {replicate}", "not_found")
        try:
            data = f.specimen_vtk(replicate)
        except StudyFileError as exc:
            raise ResultCorrupt(str(exc)) from None
    return Response(data, media_type="application/xml",
                    headers={"Content-Disposition": f'attachment; filename="{job_id}_{replicate}.vtu"'})


MAX_VIEW_ELEMENTS = 20_000


@router.get("/{job_id}/runs/{index}/elements", response_model=RunElements,
            responses={404: ERRORS[404], 409: ERRORS[409]})
def get_run_elements(job_id: str, index: int, queue: QueueDep, owner: OwnerDep, settings: SettingsDep) -> RunElements:
    """Initial positions [m] and final displacements [m] of a run's elements (for the 3D view)."""
    path = _finished(job_id, queue, owner, settings, 1, checked=False)
    with _study_file(path) as f:
        if not f.has_run(index):
            raise ApiError(status.HTTP_404_NOT_FOUND, f"no run {index}", "not_found")
        try:
            initial, final = f.run_positions(index)
        except StudyFileError as exc:
            raise ResultCorrupt(str(exc)) from None
    if len(final) > MAX_VIEW_ELEMENTS:
        raise ApiError(status.HTTP_409_CONFLICT,
                       f"{len(final)} elements: the 3D view is for at most {MAX_VIEW_ELEMENTS}", "too_many_elements")
    return RunElements(position=initial.tolist(), displacement=(final - initial).tolist())


@router.get("/{job_id}/events", response_class=EventSourceResponse, responses={
    200: {"content": {"text/event-stream": {}}, "description": "events `job` with the job's JSON"},
    404: ERRORS[404]})
async def events(job_id: str, request: Request, queue: QueueDep, owner: OwnerDep, client: ClientDep,
                 settings: SettingsDep):
    """Server-sent events: the job (status, progress) on every change, until it ends. One watcher
    reads the queue for every open stream (``api/events.py``); at most ``ORTHODEM_MAX_STREAMS`` open
    streams per client (429)."""
    hub = request.app.state.events
    _found(await hub.lookup(job_id, owner))
    if hub.open_streams(client) >= settings.max_streams:
        raise ApiError(429, f"{settings.max_streams} event streams of yours are open (ORTHODEM_MAX_STREAMS)",
                       "too_many_streams", headers={"Retry-After": "10"})
    inbox = hub.subscribe(job_id, client)

    async def stream():
        try:
            while True:
                try:
                    job = await asyncio.wait_for(inbox.get(), timeout=15.0)
                except TimeoutError:
                    if await request.is_disconnected():
                        return
                    continue
                yield {"event": "job", "data": job.model_dump_json()}
                if job.status in TERMINAL:
                    return
        finally:
            hub.unsubscribe(job_id, inbox, client)

    return EventSourceResponse(stream())


@router.delete("/{job_id}", response_model=Job, responses={404: ERRORS[404]})
def cancel(job_id: str, queue: QueueDep, owner: OwnerDep) -> Job:
    """Cancel: a queued job never starts; a running one stops within seconds."""
    return _found(queue.cancel(job_id, owner))

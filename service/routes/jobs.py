"""``/v1/jobs``: submit studies, follow them, fetch their results (contract.md, HTTP API)."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated, Literal

from fastapi import APIRouter, Body, Header, HTTPException, Query, Request, status
from fastapi.responses import FileResponse, JSONResponse, Response
from sse_starlette.sse import EventSourceResponse

from schemas.job import TERMINAL, Job, JobList
from schemas.spec import CalibrationSpec, JobSpec, SpecError, check_element_limit
from service.deps import OwnerDep, QueueDep, SettingsDep
from service.worker import result_paths

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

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


@router.post("", status_code=status.HTTP_202_ACCEPTED, response_model=Job)
def submit(
    spec: Annotated[JobSpec, Body(openapi_examples={
        "regular": {"summary": "small regular lattice", "value": EXAMPLE_SPEC},
        "calibration": {"summary": "calibrate a regular lattice", "value": EXAMPLE_CALIBRATION}})],
    queue: QueueDep, owner: OwnerDep, settings: SettingsDep,
    idempotency_key: Annotated[str | None, Header(max_length=200)] = None,
):
    """Queue a study, or a calibration (``"kind": "calibration"``) (202).
    The same ``Idempotency-Key`` returns the same job."""
    try:
        check_element_limit(spec.study() if isinstance(spec, CalibrationSpec) else spec, settings.max_elements)
    except SpecError as exc:
        raise HTTPException(422, exc.messages) from None
    job, created = queue.submit(spec.model_dump(mode="json"), spec.name, owner or "", idempotency_key, spec.kind)
    return JSONResponse(job.model_dump(), status_code=status.HTTP_202_ACCEPTED if created else status.HTTP_200_OK)


@router.get("", response_model=JobList)
def list_jobs(queue: QueueDep, owner: OwnerDep,
              status_: Annotated[Literal["queued", "running", "succeeded", "failed", "cancelled"] | None,
                                 Query(alias="status")] = None,
              limit: Annotated[int, Query(ge=1, le=500)] = 50,
              offset: Annotated[int, Query(ge=0, le=1_000_000_000)] = 0) -> JobList:
    """Jobs, newest first."""
    jobs, count = queue.list(owner, status_, limit, offset)
    return JobList(data=jobs, count=count)


@router.get("/{job_id}", response_model=Job)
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


@router.get("/{job_id}/result")
def get_result(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep):
    """The study result JSON (409 while the job has not succeeded)."""
    return JSONResponse(json.loads(_finished(job_id, queue, owner, settings, 0).read_text()))


@router.get("/{job_id}/result.h5")
def get_result_h5(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep):
    """The whole study as HDF5."""
    path = _finished(job_id, queue, owner, settings, 1)
    return FileResponse(path, media_type="application/x-hdf5", filename=f"{job_id}.h5")


@router.get("/{job_id}/spec")
def get_spec(job_id: str, queue: QueueDep, owner: OwnerDep) -> dict:
    """The normalised spec the job was submitted with (to re-run it)."""
    _found(queue.get(job_id, owner))
    return queue.spec(job_id)


@router.get("/{job_id}/specimen.vtu")
def get_specimen_vtk(job_id: str, queue: QueueDep, owner: OwnerDep, settings: SettingsDep,
                     replicate: Annotated[int, Query(ge=0)] = 0):
    """One specimen of the study as a VTK unstructured grid (ParaView)."""
    from service.files import specimen_vtk_bytes

    path = _finished(job_id, queue, owner, settings, 1)
    try:
        data = specimen_vtk_bytes(path, replicate)
    except KeyError:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no replicate {replicate}") from None
    return Response(data, media_type="application/xml",
                    headers={"Content-Disposition": f'attachment; filename="{job_id}_{replicate}.vtu"'})


MAX_VIEW_ELEMENTS = 20_000


@router.get("/{job_id}/runs/{index}/elements")
def get_run_elements(job_id: str, index: int, queue: QueueDep, owner: OwnerDep, settings: SettingsDep) -> dict:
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
    return {"position": initial.tolist(), "displacement": (final - initial).tolist()}


@router.get("/{job_id}/events")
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


@router.delete("/{job_id}", response_model=Job)
def cancel(job_id: str, queue: QueueDep, owner: OwnerDep) -> Job:
    """Cancel: a queued job never starts; a running one stops within seconds."""
    return _found(queue.cancel(job_id, owner))

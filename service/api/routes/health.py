"""``GET /healthz``: 200 only when the queue is whole, takes a write and results can be stored;
``GET /readyz``: and at least one worker is alive to run jobs."""

import time

from fastapi import APIRouter

from orthodem.schemas.http import ErrorBody, Health
from orthodem.service.api.deps import QueueDep, SettingsDep
from orthodem.service.api.errors import ApiError
from orthodem.service.jobs.data_dir import live_workers
from orthodem.service.jobs.storage import (
    DATABASE_CORRUPT,
    DATABASE_UNAVAILABLE,
    StorageFault,
    classify,
    probe_directory,
)

router = APIRouter(tags=["health"])
INTEGRITY_EVERY_S = 30.0
"""How often ``/healthz`` runs SQLite's ``quick_check`` (it reads the whole database)."""
_checked: dict[str, tuple[float, str | None]] = {}


def _integrity(queue) -> str | None:
    """``queue.integrity()``, at most every ``INTEGRITY_EVERY_S`` per database."""
    key = str(queue.path)
    at, problem = _checked.get(key, (-1e9, None))
    if time.monotonic() - at > INTEGRITY_EVERY_S or problem is not None:
        problem = queue.integrity()
        _checked[key] = (time.monotonic(), problem)
    return problem


def queue_fault(queue) -> StorageFault | None:
    """What keeps the queue from committing a write or makes it untrustworthy, or None."""
    try:
        queue.check_writable()
    except Exception as exc:
        return classify(exc) or StorageFault(DATABASE_UNAVAILABLE, f"the job database fails: {exc}")
    problem = _integrity(queue)
    if problem is not None:
        return StorageFault(DATABASE_CORRUPT, f"the job database is damaged ({problem}): restart with "
                                              f"`orthodem recover` (docs/guides/service.md)")
    return None


@router.get("/healthz", response_model=Health, responses={503: {
    "model": ErrorBody, "description": "the queue or the results' disk refuses writes; `code` says which "
                                       "(database_read_only, disk_full, storage_read_only, database_unavailable)"}})
def healthz(queue: QueueDep, settings: SettingsDep) -> Health:
    """200 when the queue commits a write and the data directory takes a file (and has
    ``ORTHODEM_MIN_FREE_BYTES`` free); 503 with the reason and its code otherwise. Workers back
    off on the same faults, so a 503 here is also why jobs do not progress."""
    fault = queue_fault(queue) or probe_directory(settings.results_dir, settings.min_free_bytes)
    if fault is not None:
        raise ApiError(503, fault.detail, fault.code, headers={"Retry-After": "30"})
    return Health(status="ok", workers=live_workers(settings))


@router.get("/readyz", response_model=Health, responses={503: {
    "model": ErrorBody, "description": "no worker is alive (code no_workers), or a fault of /healthz"}})
def readyz(queue: QueueDep, settings: SettingsDep) -> Health:
    """200 when ``/healthz`` is and a worker is alive to run jobs (its beat is fresh); 503 otherwise."""
    health = healthz(queue, settings)
    if health.workers < 1:
        raise ApiError(503, "no worker is alive: jobs are accepted but none runs", "no_workers",
                       headers={"Retry-After": "10"})
    return Health(status="ready", workers=health.workers)

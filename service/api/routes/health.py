"""``GET /healthz``: 200 only when the queue can take a write and results can be stored."""

from fastapi import APIRouter

from orthodem.schemas.http import ErrorBody, Health
from orthodem.service.api.deps import QueueDep, SettingsDep
from orthodem.service.api.errors import ApiError
from orthodem.service.jobs.storage import DATABASE_UNAVAILABLE, StorageFault, classify, probe_directory

router = APIRouter(tags=["health"])


def queue_fault(queue) -> StorageFault | None:
    """What keeps the queue from committing a write, or None."""
    try:
        queue.check_writable()
    except Exception as exc:
        return classify(exc) or StorageFault(DATABASE_UNAVAILABLE, f"the job database fails: {exc}")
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
    return Health(status="ok")

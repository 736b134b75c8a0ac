from fastapi import APIRouter, HTTPException

from orthodem.schemas.http import ErrorBody, Health
from orthodem.service.api.deps import QueueDep

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, responses={503: {"model": ErrorBody, "description": "queue unavailable"}})
def healthz(queue: QueueDep) -> Health:
    """200 when the API and its queue answer."""
    try:
        queue.ping()
    except Exception as exc:  # the database is the queue
        raise HTTPException(503, f"queue unavailable: {exc}") from None
    return Health(status="ok")

from fastapi import APIRouter, HTTPException

from service.deps import QueueDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz(queue: QueueDep) -> dict:
    """200 when the API and its queue answer."""
    try:
        queue.ping()
    except Exception as exc:  # the database is the queue
        raise HTTPException(503, f"queue unavailable: {exc}") from None
    return {"status": "ok"}

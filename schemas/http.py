"""Models of the HTTP API's own answers (docs/reference/http.md): errors, health, a run's elements."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field


class ErrorBody(BaseModel):
    """Every error answer: ``{"detail": ..., "code": ...}``: a message for people and a stable code
    for programs (``service/api/errors.py`` lists them)."""

    detail: str
    code: str


class ValidationErrorBody(BaseModel):
    """The 422 answer: one ``field rule`` message per invalid field (``specimen.size must be > 0``)."""

    detail: list[str]
    code: Literal["invalid_request"] = "invalid_request"


class Health(BaseModel):
    """``GET /healthz``: the API and its queue answer; ``GET /readyz``: and a worker is alive."""

    status: str
    workers: int = 0
    """Workers whose beat is fresh (younger than ``ORTHODEM_WORKER_TIMEOUT_S``)."""


class Estimate(BaseModel):
    """``POST /v1/estimate``: what a job would cost (a rule of thumb, docs/reference/http.md)."""

    runs: int = Field(description="Runs (worlds) of the job")
    elements: int = Field(description="Elements of one specimen")
    expected_steps: int = Field(description="Time steps of all runs together, as typical runs take")
    seconds: float = Field(description="Expected wall time on the device [s]")
    device: str = Field(description="The device the workers use (cpu, cuda, cuda:N)")


class RunElements(BaseModel):
    """Initial positions [m] and final displacements [m] of a run's elements, (N, 3) each."""

    position: list[list[float]]
    displacement: list[list[float]]


ERRORS = {
    404: {"model": ErrorBody, "description": "unknown job (or another owner's): code not_found"},
    409: {"model": ErrorBody, "description": "the job has no result (yet): code not_ready"},
    413: {"model": ErrorBody, "description": "the body is larger than ORTHODEM_MAX_BODY_BYTES: code body_too_large"},
    422: {"model": ValidationErrorBody, "description": "invalid spec or parameter: one message per field"},
    500: {"model": ErrorBody, "description": "a stored result that does not read back (result_corrupt) or an "
                                             "unexpected error (internal_error)"},
    429: {"model": ErrorBody, "description": "too many queued jobs or open streams for this client: code "
                                             "too_many_jobs or too_many_streams (Retry-After)"},
    503: {"model": ErrorBody, "description": "the storage refuses writes: database_read_only, disk_full, "
                                             "storage_read_only, database_unavailable"},
}
"""The error answers of the job routes, for the OpenAPI document."""

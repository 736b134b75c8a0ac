"""Models of the HTTP API's own answers (contract.md, HTTP API): errors, health, a run's elements."""

from __future__ import annotations

from pydantic import BaseModel


class ErrorBody(BaseModel):
    """Every error answer: ``{"detail": ...}``, a message or (422) a list of ``field rule`` messages."""

    detail: str | list[str]
    code: str | None = None


class Health(BaseModel):
    """``GET /healthz``: the API and its queue answer."""

    status: str


class RunElements(BaseModel):
    """Initial positions [m] and final displacements [m] of a run's elements, (N, 3) each."""

    position: list[list[float]]
    displacement: list[list[float]]


ERRORS = {
    404: {"model": ErrorBody, "description": "unknown job (or another owner's)"},
    409: {"model": ErrorBody, "description": "the job has no result (yet)"},
    422: {"model": ErrorBody, "description": "invalid spec or parameter: one message per field"},
}
"""The error answers of the job routes, for the OpenAPI document."""

"""The job (``GET /v1/jobs/{id}``; docs/reference/http.md#the-job)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel

Status = Literal["queued", "running", "succeeded", "failed", "cancelled"]
TERMINAL = ("succeeded", "failed", "cancelled")


class Job(BaseModel):
    id: str
    name: str
    kind: Literal["study", "calibration"] = "study"
    status: Status
    progress: float
    message: str = ""
    created_at: str
    started_at: str | None = None
    finished_at: str | None = None
    error: str | None = None
    attempts: int = 0


class JobList(BaseModel):
    data: list[Job]
    count: int

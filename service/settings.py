"""One settings class for the service, from ``ORTHODEM_*`` environment variables."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


class Settings(BaseSettings):
    """Service settings (environment prefix ``ORTHODEM_``).

    data_dir: SQLite queue, results and HDF5 files; max_elements: the largest
    specimen accepted; max_job_elements: the most elements a job's runs may hold in
    all (elements x runs: replicates x tests; a calibration iteration runs 4 points);
    max_body_bytes: the largest request body (413 beyond); api_tokens: comma-separated bearer tokens (empty: no
    auth, and the server binds to 127.0.0.1); lease_s: a running job's lease,
    renewed by its worker's heartbeat every heartbeat_s; a job whose lease
    expires goes back to the queue, up to max_attempts runs; executor: "local"
    (runs in the worker process) or "ray" (runs as Ray tasks, service/study/runners/ray.py)
    on the cluster at ray_address (empty: a local Ray instance), in batches of at
    most ray_batch_elements elements; device: the runs' device instead of the spec's;
    reap_every_s: how often the API puts jobs of lost workers back to the queue;
    backoff_max_s: the longest a worker waits between tries while the database or
    the disk refuses writes (it starts at poll_s and doubles); min_free_bytes: free
    space under data_dir below which /healthz reports the disk full and new jobs are refused;
    max_active_jobs: queued and running jobs one client (token, else address) may have (429
    beyond); max_spec_bytes: the largest spec, as normalised JSON (422 beyond); retention_s: how
    long a job that ended is kept, with its files (0: forever); max_streams: open event streams
    per client (429 beyond); worker_timeout_s: a worker whose beat is older is hung: ``serve``
    ends it and starts another.
    """

    model_config = SettingsConfigDict(env_prefix="ORTHODEM_")

    data_dir: Path = Path("./orthodem-data")
    max_elements: int = 2_000_000
    max_job_elements: int = 20_000_000
    max_body_bytes: int = 1_000_000
    api_tokens: Annotated[list[str], NoDecode] = Field(default_factory=list)
    lease_s: float = 30.0
    heartbeat_s: float = 1.0
    max_attempts: int = 3
    poll_s: float = 0.5
    executor: Literal["local", "ray"] = "local"
    ray_address: str = ""
    ray_batch_elements: int = 500_000
    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = 1
    device: str | None = None
    reap_every_s: float = 5.0
    backoff_max_s: float = 60.0
    min_free_bytes: int = 20_000_000
    max_active_jobs: int = 100
    max_spec_bytes: int = 131_072
    retention_s: float = 30 * 86400.0
    max_streams: int = 20
    worker_timeout_s: float = 60.0

    @field_validator("api_tokens", mode="before")
    @classmethod
    def _split_tokens(cls, v):
        if isinstance(v, str):
            return [t.strip() for t in v.split(",") if t.strip()]
        return v

    @property
    def db_path(self) -> Path:
        return self.data_dir / "queue.sqlite3"

    @property
    def workers_dir(self) -> Path:
        """Where each worker process writes its beat (``<worker id>.beat``)."""
        return self.data_dir / "workers"

    @property
    def results_dir(self) -> Path:
        return self.data_dir / "results"

"""One settings class for the service, from ``ORTHODEM_*`` environment variables."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


class Settings(BaseSettings):
    """Service settings (environment prefix ``ORTHODEM_``).

    data_dir: SQLite queue, results and HDF5 files; max_elements: the largest
    specimen accepted; api_tokens: comma-separated bearer tokens (empty: no
    auth, and the server binds to 127.0.0.1); lease_s: a running job's lease,
    renewed by its worker's heartbeat every heartbeat_s; a job whose lease
    expires goes back to the queue, up to max_attempts runs; executor: "local"
    (runs in the worker process) or "ray" (runs as Ray tasks, service/ray_executor.py)
    on the cluster at ray_address (empty: a local Ray instance), in batches of at
    most ray_batch_elements elements; device: the runs' device instead of the spec's.
    """

    model_config = SettingsConfigDict(env_prefix="ORTHODEM_")

    data_dir: Path = Path("./orthodem-data")
    max_elements: int = 2_000_000
    api_tokens: Annotated[list[str], NoDecode] = Field(default_factory=list)
    lease_s: float = 30.0
    heartbeat_s: float = 2.0
    max_attempts: int = 3
    poll_s: float = 0.5
    executor: Literal["local", "ray"] = "local"
    ray_address: str = ""
    ray_batch_elements: int = 500_000
    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = 1
    device: str | None = None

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
    def results_dir(self) -> Path:
        return self.data_dir / "results"

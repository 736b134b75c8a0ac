"""The journal: an append-only record of every accepted job, beside the results, so that no job
answered 202 is lost with its database (docs/guides/service.md, "Recovery").

One JSON object a line, flushed and synced before the job's transaction commits:

- ``{"event": "accepted", "id", "owner", "client", "idempotency_key", "name", "kind", "spec",
  "created_at", "created_ns"}`` when a job is queued;
- ``{"event": "ended", "id", "status", "finished_at"}`` when it ends (succeeded, failed or
  cancelled).

``orthodem recover`` (``Queue.recover``) rebuilds the queue from it: a job that ended keeps its
end, a job with a complete result on disk is succeeded, every other accepted job is queued
again. A line cut short by a crash is skipped. The retention purge rewrites the journal without
the jobs it removed (``compact``).
"""

from __future__ import annotations

import fcntl
import json
import os
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable

_LOCKS: dict[str, threading.Lock] = {}
_LOCKS_GUARD = threading.Lock()


class Journal:
    """The journal file ``path`` (created on first append). Appends and a compaction exclude one
    another in every thread of a process (one lock per path) and across processes (``flock`` on
    ``<path>.lock``), so no line appended while the journal is rewritten is lost."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        with _LOCKS_GUARD:
            self.lock = _LOCKS.setdefault(str(self.path.resolve()), threading.Lock())

    @contextmanager
    def _exclusive(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.lock:
            fd = os.open(self.path.with_name(self.path.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                yield
            finally:
                os.close(fd)  # releases the flock

    def append(self, record: dict) -> None:
        """Append ``record`` as one line and sync it to disk; raises OSError where the disk refuses."""
        line = json.dumps(record, separators=(",", ":")) + "\n"
        with self._exclusive():
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(fd, line.encode())
                os.fsync(fd)
            finally:
                os.close(fd)

    def records(self) -> Iterable[dict]:
        """Every whole record, in order (a line cut short by a crash is skipped)."""
        if not self.path.exists():
            return
        with open(self.path, encoding="utf-8", errors="replace") as f:
            for line in f:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(record, dict) and "id" in record and "event" in record:
                    yield record

    def jobs(self) -> dict[str, dict]:
        """Every accepted job by id, its accepted record with ``status`` and ``finished_at`` of its end
        where it ended."""
        out: dict[str, dict] = {}
        for r in self.records():
            if r["event"] == "accepted":
                out[r["id"]] = {**r, "status": "queued", "finished_at": None}
            elif r["event"] == "ended" and r["id"] in out:
                out[r["id"]].update(status=r.get("status", "failed"), finished_at=r.get("finished_at"))
        return out

    def compact(self, removed: set[str]) -> None:
        """Rewrite the journal without the records of the jobs ``removed`` (atomically)."""
        if not removed or not self.path.exists():
            return
        with self._exclusive():
            tmp = self.path.with_name(self.path.name + ".tmp")
            with open(tmp, "w", encoding="utf-8") as out:
                for r in self.records():
                    if r["id"] not in removed:
                        out.write(json.dumps(r, separators=(",", ":")) + "\n")
                out.flush()
                os.fsync(out.fileno())
            tmp.replace(self.path)

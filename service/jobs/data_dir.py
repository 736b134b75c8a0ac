"""A data directory: its queue (with journal and result adoption), the check at start, recovery
and retention. Every process of the service (API, workers, ``orthodem recover``) opens the queue
here, so they all journal and adopt the same way."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from orthodem.service.settings import Settings

from .journal import Journal
from .queue import DatabaseDamaged, Queue
from .results import complete_result, remove_result

log = logging.getLogger("orthodem.data")


def journal_of(settings: Settings) -> Journal:
    return Journal(settings.data_dir / "journal.jsonl")


def open_queue(settings: Settings) -> Queue:
    """The data directory's queue, journalled, adopting complete results."""
    return Queue(settings.db_path, settings.lease_s, settings.max_attempts, journal=journal_of(settings),
                 adopt=lambda job_id: complete_result(settings, job_id))


def check_at_start(settings: Settings) -> Queue:
    """The queue a server or worker may start on: a missing database with a journal is rebuilt from
    it (logged); a damaged one raises ``DatabaseDamaged`` naming ``orthodem recover``."""
    missing = not settings.db_path.exists()
    queue = open_queue(settings)
    if missing:
        added = queue.recover(journal_of(settings))
        if added:
            log.warning("the job database was missing: rebuilt from the journal (%s)",
                        ", ".join(f"{n} {s}" for s, n in sorted(added.items())))
        return queue
    problem = queue.integrity()
    if problem is not None:
        raise DatabaseDamaged(f"the job database {settings.db_path} is damaged ({problem}); "
                              f"`orthodem recover` moves it aside and rebuilds the queue from the journal")
    return queue


def recover(settings: Settings) -> tuple[Path | None, dict[str, int]]:
    """Rebuild the queue from the journal: a damaged database is moved aside first (returned);
    jobs it lacks are added (their count by status)."""
    moved = None
    if settings.db_path.exists():
        problem = open_queue(settings).integrity()
        if problem is not None:
            moved = settings.db_path.with_name(f"{settings.db_path.name}.damaged-{int(time.time())}")
            settings.db_path.replace(moved)
            for suffix in ("-wal", "-shm"):
                side = settings.db_path.with_name(settings.db_path.name + suffix)
                if side.exists():
                    side.replace(moved.with_name(moved.name + suffix))
    return moved, open_queue(settings).recover(journal_of(settings))


def purge_expired(settings: Settings, queue: Queue) -> int:
    """Remove the jobs that ended more than ``retention_s`` ago, their files and journal lines;
    returns how many."""
    if settings.retention_s <= 0:
        return 0
    ids = queue.purge(settings.retention_s)
    for job_id in ids:
        remove_result(settings, job_id)
    journal_of(settings).compact(set(ids))
    return len(ids)


def beats(settings: Settings) -> dict[int, float]:
    """The last beat [s since the epoch] of every worker that wrote one (``Worker.beat``), by pid (the
    newest where a dead worker's file shares its pid)."""
    out: dict[int, float] = {}
    for path in settings.workers_dir.glob("*.beat"):
        try:
            pid, stamp = path.read_text().split()
            out[int(pid)] = max(out.get(int(pid), 0.0), float(stamp))
        except (OSError, ValueError):
            continue
    return out


def live_workers(settings: Settings, now: float | None = None) -> int:
    """Workers whose beat is younger than ``worker_timeout_s``."""
    now = time.time() if now is None else now
    return sum(now - stamp < settings.worker_timeout_s for stamp in beats(settings).values())

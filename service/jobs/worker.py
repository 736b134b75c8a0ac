"""Workers: claim a job, run it through an executor, keep its lease alive, store its result.

Studies and calibrations both run through the executor (``executors.py``:
in this process, or as Ray tasks on a cluster). Results are written
atomically (``results.py``); a job that runs again after a lost worker
overwrites the same files, so there is never a duplicate result.

How a job can end besides its own success or failure:

- cancel (``DELETE``): the heartbeat sees it and the run stops at its next
  poll (every check of a batch, every packing stage, every specimen and test
  built); if it has not stopped ``CANCEL_GRACE_S`` later the heartbeat marks
  the job ``cancelled`` itself, so the status keeps the promise even inside a
  phase that cannot be interrupted;
- shutdown (SIGTERM, or ``serve`` gone): the run stops the same way and the
  job goes back to ``queued`` (``Queue.release``), not counted as an attempt;
- a storage fault (read-only database, full disk: ``storage.py``): the job
  goes back to ``queued`` and the worker waits, doubling the wait from
  ``poll_s`` up to ``backoff_max_s``, and logs why. A fault after the result
  is written costs nothing: the worker tries the finish again with the same
  backoff, and where its lease ran out meanwhile the queue adopts the result
  it finds complete on disk (``Queue.adopt``) instead of running it again.

While it runs, a worker writes its beat (``<worker id>.beat`` under
``workers_dir``) every ``heartbeat_s``: ``serve`` ends a worker whose beat is
older than ``worker_timeout_s`` (hung, or stopped) and starts another, and
``/healthz`` counts the workers whose beat is fresh.

A failed job's ``error`` is the reason in a sentence; the traceback goes to
the worker's log, never to the user.
"""

from __future__ import annotations

import logging
import os
import re
import socket
import threading
import time
import uuid
from dataclasses import dataclass

from orthodem.schemas.job import Job
from orthodem.schemas.spec import SpecError, parse_spec
from orthodem.service.settings import Settings

from .data_dir import open_queue
from .executors import Executor, make_executor
from .results import write_calibration, write_result
from .storage import StorageFault, classify

log = logging.getLogger("orthodem.worker")
CANCEL_GRACE_S = 2.0
"""Seconds a cancelled run has to stop before its heartbeat marks the job cancelled itself."""


class StorageError(RuntimeError):
    """The storage refused a write the worker needs; ``fault`` says which."""

    def __init__(self, fault: StorageFault):
        super().__init__(fault.detail)
        self.fault = fault


def user_reason(exc: BaseException) -> str:
    """The reason of a failed job for its user: the exception in one line, without server paths."""
    text = re.sub(r"(/[\w.+-]+){2,}", "<path>", f"{type(exc).__name__}: {exc}")
    return text if len(text) <= 300 else text[:297] + "..."


@dataclass
class Outcome:
    """How a run ended: ``status`` (a terminal status, ``released`` or ``storage``), its error and message."""

    status: str
    error: str | None = None
    message: str = ""
    fault: StorageFault | None = None
    result_sha256: str | None = None


class Lease:
    """The heartbeat of a running job: renews its lease with the progress, and tells the run to stop
    (``cancelled()``) when a cancel is asked, the job is lost or the worker shuts down."""

    def __init__(self, queue: Queue, job: Job, worker_id: str, heartbeat_s: float, shutdown: threading.Event):
        self.queue, self.job, self.worker_id, self.heartbeat_s = queue, job, worker_id, heartbeat_s
        self.shutdown, self.stop, self.done = shutdown, threading.Event(), threading.Event()
        self.progress, self.message, self.settled = 0.0, "started", False
        self.thread = threading.Thread(target=self._beat, daemon=True)

    def cancelled(self) -> bool:
        return self.stop.is_set() or self.shutdown.is_set()

    def report(self, fraction: float, message: str) -> None:
        self.progress, self.message = fraction, message

    def _beat(self) -> None:
        stop_seen = None
        while not self.done.wait(self.heartbeat_s):
            try:
                job = self.job
                if not self.queue.heartbeat(job.id, self.worker_id, job.attempts, self.progress, self.message):
                    self.stop.set()
            except Exception as exc:  # a storage fault: the run goes on, the lease may expire
                log.warning("job %s: heartbeat failed: %s", self.job.id, exc)
            if self.stop.is_set():
                stop_seen = stop_seen or time.monotonic()
                if time.monotonic() - stop_seen > CANCEL_GRACE_S and not self.settled:
                    self._settle_cancel()

    def _settle_cancel(self) -> None:
        """The run did not stop in time: mark the job cancelled now (the run stops at its next poll)."""
        try:
            self.queue.finish(self.job.id, self.worker_id, self.job.attempts, "cancelled",
                              message="cancelled while running")
            self.settled = True   # by this, or it was not this worker's job any more
        except Exception as exc:
            log.warning("job %s: could not mark it cancelled: %s", self.job.id, exc)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.done.set()
        self.thread.join()


class Worker:
    def __init__(self, settings: Settings, executor: Executor | None = None):
        self.settings = settings
        self.queue = open_queue(settings)
        self.executor = executor or make_executor(settings)
        self.id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.shutdown = threading.Event()
        """Set to stop: the running job goes back to the queue and ``serve_forever`` returns."""
        self.beat_path = settings.workers_dir / f"{self.id.replace(':', '_')}.beat"

    def beat(self) -> None:
        """Write this worker's beat: its pid and the time [s since the epoch] (``serve`` and
        ``/healthz`` read it)."""
        try:
            self.beat_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.beat_path.with_name(self.beat_path.name + ".tmp")
            tmp.write_text(f"{os.getpid()} {time.time():.3f}\n")
            tmp.replace(self.beat_path)
        except OSError as exc:  # a full or read-only disk: the beat goes stale, which is what it is
            log.warning("worker %s: could not write its beat: %s", self.id, exc)

    def _beat_forever(self, stop: threading.Event) -> None:
        while not stop.wait(self.settings.heartbeat_s):
            self.beat()

    def _finish(self, job: Job, outcome: Outcome) -> None:
        """``Queue.finish``, tried again with backoff while the storage refuses it (for at most a
        lease: after that the queue adopts a complete result or runs the job again)."""
        wait, deadline = self.settings.poll_s, time.monotonic() + self.settings.lease_s
        while True:
            try:
                self.queue.finish(job.id, self.id, job.attempts, outcome.status, error=outcome.error,
                                  message=outcome.message, result_sha256=outcome.result_sha256)
                return
            except Exception as exc:
                fault = classify(exc)
                if fault is None or time.monotonic() + wait > deadline or self.shutdown.is_set():
                    raise StorageError(fault) if fault is not None else exc
                log.warning("job %s: could not record its end (%s); trying again in %.1f s", job.id, fault.detail,
                            wait)
                self.shutdown.wait(wait)
                wait = min(2 * wait, self.settings.backoff_max_s)

    def run_one(self) -> bool:
        """Run the oldest queued job, if any; returns whether one was run. Raises StorageError
        (the job back in the queue where the database allows) when the storage refused a write."""
        claimed = self.queue.claim(self.id)
        if claimed is None:
            return False
        job, spec_data = claimed
        with Lease(self.queue, job, self.id, self.settings.heartbeat_s, self.shutdown) as lease:
            outcome = self._execute(job, spec_data, lease)
        if outcome.status == "released":
            self.queue.release(job.id, self.id, job.attempts, "queued again: worker stopped")
        elif outcome.status == "storage":
            try:
                self.queue.release(job.id, self.id, job.attempts, f"queued again: {outcome.fault.detail}")
            except Exception as exc:  # the database is on the same full disk: the reaper requeues it
                log.warning("job %s: could not put it back (%s); its lease expires and it is requeued", job.id, exc)
            raise StorageError(outcome.fault)
        elif not lease.settled:
            self._finish(job, outcome)
        return True

    def _execute(self, job: Job, spec_data: dict, lease: Lease) -> Outcome:
        """Run the job; every way it can end, as an Outcome."""
        try:
            if job.kind == "calibration":
                answer = self.executor.calibration(spec_data, lease.report, lease.cancelled)
                digest = write_calibration(self.settings, job.id, answer)
                return Outcome("succeeded", message="reachable" if answer.reachable else answer.message[:200],
                               result_sha256=digest)
            spec = parse_spec(spec_data, self.settings.max_elements, self.settings.max_job_elements)
            outcome = self.executor.study(spec, lease.report, lease.cancelled)
            digest = write_result(self.settings, job.id, outcome)
            failed = [r for r in outcome.result.runs if not r.converged]
            return Outcome("succeeded", message=f"{len(failed)} run(s) did not converge" if failed else "done",
                           result_sha256=digest)
        except InterruptedError:
            if self.shutdown.is_set() and not lease.stop.is_set():
                return Outcome("released")
            return Outcome("cancelled", message="cancelled while running")
        except SpecError as exc:
            return Outcome("failed", error=str(exc), message="failed: the spec cannot run")
        except Exception as exc:  # a failed study must not kill the worker
            fault = classify(exc)
            if fault is not None:
                log.warning("job %s: storage fault while running: %s", job.id, fault.detail)
                return Outcome("storage", fault=fault)
            log.exception("job %s failed", job.id)
            return Outcome("failed", error=user_reason(exc), message="failed (details in the worker log)")

    def serve_forever(self, stop: threading.Event | None = None) -> None:
        """Run jobs until ``stop`` (default ``self.shutdown``) is set; back off while the storage refuses writes."""
        if stop is not None:
            self.shutdown = stop
        self.beat()
        beating = threading.Event()
        threading.Thread(target=self._beat_forever, args=(beating,), daemon=True).start()
        try:
            self._serve(beating)
        finally:
            beating.set()
            self.beat_path.unlink(missing_ok=True)

    def _serve(self, beating: threading.Event) -> None:
        failures = 0
        while not self.shutdown.is_set():
            try:
                ran = self.run_one()
            except Exception as exc:
                fault = exc.fault if isinstance(exc, StorageError) else classify(exc)
                if fault is None:
                    raise
                wait = min(self.settings.backoff_max_s, self.settings.poll_s * 2**failures)
                failures += 1
                log.warning("worker %s: %s [%s]; trying again in %.1f s", self.id, fault.detail, fault.code, wait)
                self.shutdown.wait(wait)
                continue
            if failures:
                log.warning("worker %s: the storage takes writes again", self.id)
                failures = 0
            if not ran:
                self.shutdown.wait(self.settings.poll_s)

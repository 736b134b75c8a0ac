"""Workers: claim a job, run it through an executor, keep its lease alive, store its result.

Studies and calibrations both run through the executor (``executors.py``:
in this process, or as Ray tasks on a cluster). Results are written
atomically (``results.py``); a job that runs again after a lost worker
overwrites the same files, so there is never a duplicate result.
"""

from __future__ import annotations

import os
import socket
import threading
import traceback
import uuid

from orthodem.schemas.spec import SpecError, parse_spec
from orthodem.service.settings import Settings

from .executors import Executor, make_executor
from .queue import Queue
from .results import write_calibration, write_result


class Worker:
    def __init__(self, settings: Settings, executor: Executor | None = None):
        self.settings = settings
        self.queue = Queue(settings.db_path, settings.lease_s, settings.max_attempts)
        self.executor = executor or make_executor(settings)
        self.id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"

    def run_one(self) -> bool:
        """Run the oldest queued job, if any; returns whether one was run."""
        claimed = self.queue.claim(self.id)
        if claimed is None:
            return False
        job, spec_data = claimed
        stop = threading.Event()      # cancel requested or job lost
        done = threading.Event()
        state = {"progress": 0.0, "message": "started"}

        def beat():
            while not done.wait(self.settings.heartbeat_s):
                if not self.queue.heartbeat(job.id, self.id, job.attempts, state["progress"], state["message"]):
                    stop.set()

        beater = threading.Thread(target=beat, daemon=True)
        beater.start()

        def progress(fraction: float, message: str) -> None:
            state["progress"], state["message"] = fraction, message

        status, error, message = "failed", None, ""
        try:
            if job.kind == "calibration":
                answer = self.executor.calibration(spec_data, progress, stop.is_set)
                write_calibration(self.settings, job.id, answer)
                message = "reachable" if answer["reachable"] else answer["message"][:200]
            else:
                spec = parse_spec(spec_data, self.settings.max_elements, self.settings.max_job_elements)
                outcome = self.executor.study(spec, progress, stop.is_set)
                write_result(self.settings, job.id, outcome)
                failed = [r for r in outcome.result["runs"] if not r["converged"]]
                message = f"{len(failed)} run(s) did not converge" if failed else "done"
            status = "succeeded"
        except InterruptedError:
            status, message = "cancelled", "cancelled while running"
        except SpecError as exc:
            error = str(exc)
        except Exception as exc:  # a failed study must not kill the worker
            error, message = f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=3)[-500:]
        finally:
            done.set()
            beater.join()
        self.queue.finish(job.id, self.id, job.attempts, status, error=error, message=message)
        return True

    def serve_forever(self, stop: threading.Event | None = None) -> None:
        stop = stop or threading.Event()
        while not stop.is_set():
            if not self.run_one():
                stop.wait(self.settings.poll_s)

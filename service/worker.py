"""Workers: claim a job, run it through an executor, keep its lease alive, store its result.

The executor is a small interface (``run(spec, progress, cancelled)`` returning
a ``StudyOutcome``) so that another engine can run a study's runs elsewhere;
``LocalExecutor`` runs it in the worker process, ``RayExecutor``
(``service/ray_executor.py``) as Ray tasks on a cluster. Results are written
atomically (temporary file + rename) as ``results/<job id>.json`` and
``.h5``; a job that runs again after a lost worker overwrites the same files,
so there is never a duplicate result.
"""

from __future__ import annotations

import os
import socket
import threading
import traceback
import uuid
from pathlib import Path
from typing import Callable, Protocol

from schemas.spec import SpecError, parse_spec
from service.queue import Queue
from service.settings import Settings


class Executor(Protocol):
    def run(self, spec, progress: Callable[[float, str], None], cancelled: Callable[[], bool]): ...


class LocalExecutor:
    """Runs the whole study in this process (all runs batched as worlds)."""

    def __init__(self, device: str | None = None):
        self.device = device

    def run(self, spec, progress, cancelled):
        from service.study import run_study

        return run_study(spec, device=self.device, progress=progress, cancelled=cancelled)


def make_executor(settings: Settings) -> Executor:
    if settings.executor == "ray":
        from service.ray_executor import RayExecutor

        return RayExecutor(settings.ray_address, settings.device, settings.ray_batch_elements)
    return LocalExecutor(settings.device)


def result_paths(settings: Settings, job_id: str) -> tuple[Path, Path]:
    return settings.results_dir / f"{job_id}.json", settings.results_dir / f"{job_id}.h5"


def write_result(settings: Settings, job_id: str, outcome) -> None:
    from service.files import write_json, write_study_h5

    settings.results_dir.mkdir(parents=True, exist_ok=True)
    json_path, h5_path = result_paths(settings, job_id)
    write_study_h5(h5_path, outcome)
    write_json(json_path, outcome.result)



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
                from service.calibrate import calibrate
                from service.files import write_json

                answer = calibrate(spec_data, device=self.settings.device, progress=progress, cancelled=stop.is_set,
                                   max_elements=self.settings.max_elements)
                write_json(result_paths(self.settings, job.id)[0], answer)
                message = "reachable" if answer["reachable"] else answer["message"][:200]
            else:
                spec = parse_spec(spec_data, max_elements=self.settings.max_elements)
                outcome = self.executor.run(spec, progress, stop.is_set)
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

"""The worker under faults (issue 14): storage that refuses writes, cancels a run cannot honour,
shutdown. In process, on a real queue; storage faults on a real tmpfs (tests/faults.py)."""

import logging
import re
import threading
import time

import pytest

from orthodem.paper import PAPER_RADIUS as R
from orthodem.service.jobs.queue import Queue
from orthodem.service.jobs.worker import StorageError, Worker
from orthodem.service.settings import Settings
from tests.faults import fill, read_only, tmpfs

STUDY = {"name": "tiny", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
         "tests": {"in_axis": ["x"], "off_axis_deg": []}, "solver": {"device": "cpu", "time_step": "power"}}


class Stubborn:
    """An executor whose study ignores ``cancelled`` for ``seconds`` (a phase that cannot be interrupted),
    then honours it."""

    def __init__(self, seconds: float):
        self.seconds, self.started = seconds, threading.Event()

    def study(self, spec, progress, cancelled):
        self.started.set()
        time.sleep(self.seconds)
        if cancelled():
            raise InterruptedError("cancelled")
        raise AssertionError("the job should have been cancelled")


class Polite:
    """An executor whose study polls ``cancelled`` every 50 ms and stops at once."""

    def __init__(self):
        self.started = threading.Event()

    def study(self, spec, progress, cancelled):
        self.started.set()
        while not cancelled():
            time.sleep(0.05)
        raise InterruptedError("cancelled")


def _settings(tmp_path, **kw) -> Settings:
    return Settings(data_dir=tmp_path, heartbeat_s=0.2, lease_s=5, poll_s=0.1, **kw)


def test_a_cancel_the_run_cannot_honour_is_still_cancelled_within_5_s(tmp_path):
    settings = _settings(tmp_path)
    worker = Worker(settings, executor=Stubborn(8.0))
    job, _ = worker.queue.submit(STUDY, "stubborn")
    runner = threading.Thread(target=worker.run_one)
    runner.start()
    assert worker.executor.started.wait(10)
    t0 = time.monotonic()
    worker.queue.cancel(job.id)
    while worker.queue.get(job.id).status != "cancelled" and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    latency = time.monotonic() - t0
    assert worker.queue.get(job.id).status == "cancelled" and latency < 5.0, latency
    runner.join()                                       # the run's own late end changes nothing
    assert worker.queue.get(job.id).status == "cancelled"


def test_shutdown_puts_the_running_job_back_to_the_queue(tmp_path):
    worker = Worker(_settings(tmp_path), executor=Polite())
    job, _ = worker.queue.submit(STUDY, "polite")
    loop = threading.Thread(target=worker.serve_forever)
    loop.start()
    assert worker.executor.started.wait(10)
    worker.shutdown.set()                               # what SIGTERM does
    loop.join(5)
    assert not loop.is_alive()
    back = worker.queue.get(job.id)
    assert (back.status, back.attempts, back.message) == ("queued", 0, "queued again: worker stopped")


def test_a_full_disk_while_writing_the_result_requeues_the_job_then_it_succeeds(tmp_path):
    """The disk fills while the study runs: the result cannot be written, and neither can the queue
    (SQLite's WAL is on the same disk), so the job is not failed: its lease runs out and it runs again."""
    with tmpfs(tmp_path / "data", size="8m") as data:
        settings = Settings(data_dir=data, heartbeat_s=0.2, lease_s=1.0, poll_s=0.1)
        worker = Worker(settings)
        job, _ = worker.queue.submit(STUDY, "full")
        filler = None

        class FillsTheDisk:
            def study(self, spec, progress, cancelled):
                nonlocal filler
                outcome = worker.executor_real.study(spec, progress, cancelled)
                filler = fill(data)
                return outcome

        worker.executor_real, worker.executor = worker.executor, FillsTheDisk()
        with pytest.raises(StorageError, match="disk is full"):
            worker.run_one()
        filler.unlink()
        assert worker.queue.get(job.id).status in ("running", "queued")    # not failed
        worker.executor = worker.executor_real
        time.sleep(1.2)                                                     # the lease of the first run expires
        assert worker.run_one()
        done = worker.queue.get(job.id)
        assert (done.status, done.error, done.attempts) == ("succeeded", None, 2)


def test_a_worker_backs_off_while_the_database_is_read_only_and_says_why(tmp_path, caplog):
    with tmpfs(tmp_path / "data") as data:
        settings = _settings(data, backoff_max_s=0.8)
        worker = Worker(settings)
        job, _ = worker.queue.submit(STUDY, "later")
        read_only(data)
        loop = threading.Thread(target=worker.serve_forever)
        with caplog.at_level(logging.WARNING, logger="orthodem.worker"):
            loop.start()
            time.sleep(4.0)
            waits = [float(w) for w in re.findall(r"read-only.*trying again in ([\d.]+) s", caplog.text)]
            read_only(data, False)
            deadline = time.time() + 20
            while Queue(settings.db_path).get(job.id).status != "succeeded" and time.time() < deadline:
                time.sleep(0.1)
            worker.shutdown.set()
            loop.join(10)
    assert waits[:5] == [0.1, 0.2, 0.4, 0.8, 0.8], caplog.text     # doubling from poll_s, capped
    assert "[database_read_only]" in caplog.text and "takes writes again" in caplog.text
    assert len(waits) < 10                                          # not a tight loop: 4 s, a handful of tries


def test_serve_restarts_a_crash_looping_worker_with_a_doubling_pause(tmp_path, monkeypatch, caplog):
    """Workers that die at once (as when their storage is gone) are restarted after 0.4, 0.8, 1.6 s...
    (doubling from poll_s, capped at backoff_max_s), not once a second."""
    import subprocess
    import sys

    from orthodem.service import server

    monkeypatch.setattr(server.Workers, "_spawn", lambda self: subprocess.Popen([sys.executable, "-c", "exit(3)"]))
    workers = server.Workers(Settings(data_dir=tmp_path, poll_s=0.2, backoff_max_s=1.6), 1)
    loop = threading.Thread(target=workers.supervise)
    with caplog.at_level(logging.WARNING, logger="orthodem.server"):
        loop.start()
        time.sleep(9)
        workers.stop()
        loop.join(5)
    pauses = [float(p) for p in re.findall(r"exited \(3\) soon after its start; starting another in ([\d.]+) s", caplog.text)]
    assert pauses[:4] == [0.4, 0.8, 1.6, 1.6], caplog.text
    assert len(pauses) <= 6                                       # 9 s: a handful of restarts, not nine

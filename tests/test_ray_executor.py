"""The Ray executor on a local Ray instance (2 CPUs): same answer as the local
executor, progress from finished batches, cancel, and the worker's env switch."""

import json
import threading
import time

import numpy as np
import pytest
import ray

from orthodem.paper import PAPER_RADIUS
from orthodem.schemas.spec import parse_spec
from orthodem.service.jobs.executors import make_executor
from orthodem.service.jobs.queue import Queue
from orthodem.service.jobs.executors import RayExecutor
from orthodem.service.jobs.results import result_paths
from orthodem.service.jobs.worker import Worker
from orthodem.service.settings import Settings
from orthodem.service.study.driver import run_study

R = PAPER_RADIUS
SPEC = {
    "name": "ray regular",
    "specimen": {"arrangement": "regular", "size": 5 * 2 * R, "element_radius": R},
    "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [0, 45, 90], "strain": 0.02, "small_strain": None},
    "solver": {"device": "cpu", "time_step": "power"},
}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def test_ray_result_equals_local(local_ray):
    spec = parse_spec(SPEC)
    fractions = []
    remote = RayExecutor().study(spec, lambda f, m: fractions.append(f), lambda: False).result.json_dict()
    local = run_study(spec, device="cpu").result.json_dict()
    assert len(remote["runs"]) == 6
    for a, b in zip(remote["runs"], local["runs"]):
        assert (a["test"], a["axis"], a["angle_deg"]) == (b["test"], b["axis"], b["angle_deg"])
        assert a["steps"] == b["steps"] and a["converged"]
        assert a["E"] == pytest.approx(b["E"], rel=1e-12)
    assert remote["anisotropy"]["Ei_Ej"] == pytest.approx(local["anisotropy"]["Ei_Ej"], rel=1e-12)
    assert remote["off_axis"]["nrmse"] == pytest.approx(local["off_axis"]["nrmse"], rel=1e-12)
    # two CPUs -> two batches: progress passes through a value strictly between start and end
    running = [f for f in fractions if 0.05 < f < 1.0]
    assert running and fractions[-1] == 1.0


def test_ray_cancel_stops_the_tasks(local_ray):
    long = dict(SPEC, specimen=dict(SPEC["specimen"], size=11 * 2 * R),
                tests={"in_axis": ["x", "y", "z", "x"], "off_axis_deg": [], "strain": 0.02},
                solver={"device": "cpu", "preset": "paper"})  # the bound step: minutes of stepping
    spec = parse_spec(long)
    t0 = time.time()
    cancel_at = t0 + 3.0
    with pytest.raises(InterruptedError):
        RayExecutor().study(spec, lambda f, m: None, lambda: time.time() > cancel_at)
    assert time.time() - cancel_at < 5.0


def test_worker_with_ray_executor_from_env(local_ray, tmp_path, monkeypatch):
    monkeypatch.setenv("ORTHODEM_EXECUTOR", "ray")
    monkeypatch.setenv("ORTHODEM_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("ORTHODEM_HEARTBEAT_S", "0.2")
    settings = Settings()
    assert isinstance(make_executor(settings), RayExecutor)
    worker = Worker(settings)
    job, _ = worker.queue.submit(SPEC, "ray job")
    progress = []

    def watch():
        while not done.is_set():
            j = Queue(settings.db_path).get(job.id)
            progress.append(j.progress)
            time.sleep(0.2)

    done = threading.Event()
    watcher = threading.Thread(target=watch)
    watcher.start()
    assert worker.run_one()
    done.set()
    watcher.join()
    final = Queue(settings.db_path).get(job.id)
    assert final.status == "succeeded" and final.attempts == 1
    result = json.loads(result_paths(settings, job.id)[0].read_text())
    e = [result["in_axis"][a]["E"] for a in "xyz"]
    np.testing.assert_allclose(e, np.array([1e8, 5e6, 1e6]) * np.pi / 4, rtol=5e-3)
    assert max(progress) > 0.0

"""Several processes (one per device: GPUs, or a CPU's cores) give the one-process answer, world by world."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orthodem.kernels.types import SolverOptions
from orthodem.schemas.spec import parse_spec
from orthodem.service.study.driver import run_studies
from orthodem.service.study.runners.processes import ProcessRunner, balanced_groups, default_runner, predicted_cost
from orthodem.service.study.runners import LocalRunner

SPECS = [
    {"name": "regular", "specimen": {"arrangement": "regular", "size": 0.003},
     "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [30, 60]}},
    {"name": "packed", "specimen": {"arrangement": "packed", "size": 0.002, "replicates": 2},
     "bonds": {"law": "hankinson"}, "tests": {"in_axis": ["x", "y"], "off_axis_deg": [45], "shear": ["ij"]}},
]


def _records(outcomes):
    return [(r["test"], r["axis"], r["angle_deg"], r["replicate"], r["strain_level"], r["E"], r["steps"])
            for o in outcomes for r in o.result.json_dict()["runs"]]


def test_two_cpu_processes_give_the_one_process_answer():
    specs = [parse_spec(s) for s in SPECS]
    one = run_studies(specs, device="cpu", processes=1)
    runner = ProcessRunner(["cpu", "cpu"])
    two = run_studies(specs, device="cpu", runner=runner)
    assert runner.processes == 2 and two[0].result.json_dict()["timing"]["processes"] == 2 and "processes" not in runner.phases
    running = sum(r["steps"] * r["bonds"] for o in two for r in o.result.json_dict()["runs"])  # summed over the processes
    assert runner.launches["running_bond_steps"] == running == one[0].result.json_dict()["timing"]["launches"]["running_bond_steps"]
    assert _records(two) == _records(one)  # bitwise: a world's answer does not depend on its batch
    assert [o.result.json_dict()["in_axis"] for o in two] == [o.result.json_dict()["in_axis"] for o in one]


@pytest.mark.parametrize("n", [2, 3, 5])
def test_groups_are_balanced_by_predicted_cost(n):
    from orthodem.service.study.specimens import plan_regular

    spec = parse_spec({"name": "r", "specimen": {"arrangement": "regular", "size": 0.004},
                       "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]}})
    worlds = [run.world for run in plan_regular(spec, None)[1]]
    groups = balanced_groups(worlds, n)
    assert sorted(k for g in groups for k in g) == list(range(len(worlds)))
    loads = [sum(predicted_cost(worlds[k]) for k in g) for g in groups]
    # greedy longest-first: no group exceeds the mean by more than the largest single world
    assert max(loads) - np.mean(loads) <= max(predicted_cost(w) for w in worlds) + 1e-9 * max(loads)


def test_a_small_set_stays_in_this_process():
    from orthodem.service.study.specimens import plan_regular

    spec = parse_spec(SPECS[0])
    worlds = [run.world for run in plan_regular(spec, None)[1]]
    assert isinstance(default_runner("cpu", worlds), LocalRunner)
    assert isinstance(default_runner("cpu", worlds, processes=2), ProcessRunner)
    assert isinstance(default_runner("cpu", worlds, processes=1), LocalRunner)


def test_every_gpu_of_the_host(device):
    """On a host with several GPUs (``pytest --device cuda``): one process per GPU, the one-GPU answer."""
    import warp as wp

    if not device.startswith("cuda") or wp.get_cuda_device_count() < 2:
        pytest.skip("needs two or more CUDA devices")
    specs = [parse_spec({**s, "solver": {"device": "cuda"}}) for s in SPECS]
    one = run_studies(specs, device="cuda:0", processes=1)
    runner = ProcessRunner([f"cuda:{k}" for k in range(wp.get_cuda_device_count())])
    many = run_studies(specs, device="cuda", runner=runner)
    a, b = _records(one), _records(many)
    assert [x[:5] for x in a] == [x[:5] for x in b]
    # float reductions by atomics differ in order between runs on a GPU: moduli agree to 1e-9
    assert np.allclose([x[5] for x in a], [x[5] for x in b], rtol=1e-9, atol=0)


def test_several_batches_in_one_process_give_the_one_batch_answer():
    """LocalRunner splits a set by its element budget and prepares the next batch in a thread while
    one steps: the answers are those of one batch."""
    specs = [parse_spec(s) for s in SPECS]
    one = run_studies(specs, device="cpu", runner=LocalRunner("cpu"))
    split = LocalRunner("cpu", max_batch_elements=300)
    many = run_studies(specs, device="cpu", runner=split)
    assert _records(many) == _records(one)
    n_worlds = sum(len(o.result.json_dict()["runs"]) for o in one)
    assert split.phases["host_build"] > 0 and n_worlds > 4


LONG = {"name": "long", "specimen": {"arrangement": "regular", "size": 0.004},
        "tests": {"in_axis": [], "off_axis_deg": [30, 45, 60], "small_strain": None},
        "solver": {"tolerance": 1e-12, "residual_tol": 1e-12, "e_change_tol": 1e-12,
                   "precision": "float32"}}  # float32 never settles to 1e-12: each run to max_steps (minutes)


def test_cancel_stops_the_thread_and_the_processes():
    """Cancelled a second in, a run over three devices (the first group in this process's thread, two
    processes) raises InterruptedError within seconds, and no process or thread keeps stepping."""
    import threading

    from orthodem.service.study.driver import solver_options
    from orthodem.service.study.specimens import plan_regular

    spec = parse_spec(LONG)
    worlds = [run.world for run in plan_regular(spec, None)[1]]
    threads = threading.active_count()
    t0 = time.monotonic()
    with pytest.raises(InterruptedError):
        ProcessRunner(["cpu"] * 3).run(worlds, solver_options(spec), lambda f: None,
                                       lambda: time.monotonic() - t0 > 1.0)
    assert time.monotonic() - t0 < 20.0
    assert threading.active_count() == threads
    assert not [p for p in _workers(os.getpid()) if _alive(p)]


PARENT = f"""
from orthodem.kernels.types import SolverOptions
from orthodem.schemas.spec import parse_spec
from orthodem.service.study.driver import run_studies
from orthodem.service.study.runners.processes import ProcessRunner
spec = parse_spec({LONG!r})
run_studies([spec], device="cpu", runner=ProcessRunner(["cpu", "cpu", "cpu"]))  # 1st run here, 2 in processes
"""


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _workers(pid: int) -> list[int]:
    """The spawned worker processes among ``pid``'s children (not multiprocessing's resource tracker)."""
    def cmdline(p: int) -> str:
        try:
            return Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")
        except OSError:  # ended meanwhile
            return ""

    return [p for p in _children(pid) if "spawn_main" in cmdline(p)]


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("signal_", [signal.SIGTERM, signal.SIGKILL])
def test_the_processes_end_with_their_parent(tmp_path, signal_):
    """``kill`` of a sweep (SIGTERM, as docker and systemd send, or SIGKILL) leaves no process
    stepping its worlds: each watches its parent and exits. The runs never converge (float32 at
    the finest tolerances) and read past their expected length, where the progress a process sends has stopped
    at 0.99 and a closed pipe would not stop it (an orphan ran on for minutes before the fix)."""
    parent = subprocess.Popen([sys.executable, "-c", PARENT], cwd=tmp_path)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2 and time.monotonic() < deadline and parent.poll() is None:
            time.sleep(0.2)
            workers = _workers(parent.pid)
        assert len(workers) == 2, "the two processes did not start"
        time.sleep(8.0)                    # stepping, past the runs' expected length
        assert parent.poll() is None and all(map(_alive, workers)), "the runs ended before the signal"
        parent.send_signal(signal_)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(map(_alive, workers)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(map(_alive, workers)), "a process outlived its parent"
    finally:
        parent.kill()
        for pid in filter(_alive, workers):   # no orphan left behind by a failure
            os.kill(pid, signal.SIGKILL)


class _Events:
    """A stand-in for multiprocessing's spawn context that logs when each process starts and when it is
    sent its worlds; each process answers at once (its worlds' results are placeholders)."""

    def __init__(self):
        self.log = []
        events = self

        class Conn:
            def __init__(self):
                self.worlds, self.answered = None, False

            def send(self, message):
                events.log.append("send")
                self.worlds = message[0]

            def poll(self, timeout=0.0):
                return self.worlds is not None and not self.answered

            def recv(self):
                self.answered = True
                return ("done", [None] * len(self.worlds), {}, {})

            def close(self):
                pass

        class Process:
            exitcode = 0

            def __init__(self, **kw):
                pass

            def start(self):
                events.log.append("start")

            def is_alive(self):
                return False

            def join(self, timeout=None):
                pass

        self.Pipe = lambda: (lambda c: (c, c))(Conn())
        self.Process = Process


def test_every_process_starts_before_any_is_sent_its_worlds(monkeypatch):
    """A send waits until its process has started (Python, Warp, the kernels: about 1 s) and reads;
    sending as each started made the starts one after another: 16 lattices over 16 processes of a
    16-core host took 15.7 s, against 4.1 s with every process started first (19.1 s in one)."""
    from orthodem.service.study.runners import processes as parallel
    from orthodem.service.study.specimens import plan_regular

    events = _Events()
    monkeypatch.setattr(parallel.mp, "get_context", lambda method: events)
    spec = parse_spec({**SPECS[0], "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [30]}})
    worlds = [run.world for run in plan_regular(spec, None)[1]]
    out = ProcessRunner(["cpu"] * 4).run(worlds, parallel.SolverOptions(), lambda f: None, None)
    assert events.log == ["start"] * 3 + ["send"] * 3
    assert sum(r is not None for r in out) == len(balanced_groups(worlds, 4)[0])  # the group stepped here


def test_a_set_over_processes_starts_them_before_its_specimens(monkeypatch):
    """``run_studies`` over two CPU processes starts the other process before it builds the specimens
    (``parallel.early_runner``), so that its start overlaps them, and gives the one-process answer;
    no process is left after."""
    from orthodem.service.study import driver

    order = []
    plan, start = driver.plan_studies, ProcessRunner.start

    def logged_start(self, *args, **kwargs):
        before = len(self._started)
        out = start(self, *args, **kwargs)
        order.extend(["start"] * (len(self._started) - before))
        return out

    monkeypatch.setattr(driver, "plan_studies", lambda *a, **k: (order.append("plan"), plan(*a, **k))[1])
    monkeypatch.setattr(ProcessRunner, "start", logged_start)
    specs = [parse_spec(s) for s in SPECS]
    two = run_studies(specs, device="cpu", processes=2)
    assert order == ["start", "plan"] and two[0].result.json_dict()["timing"]["processes"] == 2
    assert not [p for p in _workers(os.getpid()) if _alive(p)]
    assert _records(two) == _records(run_studies(specs, device="cpu", processes=1))


def test_processes_started_and_not_needed_end():
    """A runner started over three devices that steps a set of two worlds uses one process and ends
    the other; one started and closed without a run ends its process."""
    from orthodem.service.study.specimens import plan_regular

    spec = parse_spec({**SPECS[0], "tests": {"in_axis": ["x", "z"], "off_axis_deg": [], "small_strain": None}})
    worlds = [run.world for run in plan_regular(spec, None)[1]]
    runner = ProcessRunner(["cpu"] * 3).start()
    assert len(_workers(os.getpid())) == 2
    out = runner.run(worlds, SolverOptions(), lambda f: None, None)
    assert runner.processes == 2 and not [p for p in _workers(os.getpid()) if _alive(p)]
    assert [(r.E, r.steps) for r in out] == [(r.E, r.steps) for r in LocalRunner("cpu").run(
        worlds, SolverOptions(), lambda f: None, None)]
    unused = ProcessRunner(["cpu", "cpu"]).start()
    assert len(_workers(os.getpid())) == 1
    unused.close()
    assert not [p for p in _workers(os.getpid()) if _alive(p)]


def test_only_a_set_that_will_use_processes_starts_them_early():
    from orthodem.service.study.runners.processes import early_runner, estimated_bonds
    from orthodem.service.study.specimens import plan_regular

    small = parse_spec(SPECS[0])  # 10 runs of a 6^3 lattice and its cuts: below PARALLEL_MIN_BONDS
    built = sum(len(run.world.bonds.len0) for run in plan_regular(small, None)[1])
    assert estimated_bonds(small) == pytest.approx(built, rel=0.05)
    assert early_runner("cpu", [small]) is None
    assert early_runner("cpu", [small], processes=1) is None
    one_run = parse_spec({**SPECS[0], "tests": {"in_axis": ["x"], "off_axis_deg": [], "small_strain": None}})
    assert early_runner("cpu", [one_run], processes=2) is None
    runner = early_runner("cpu", [small], processes=2)
    try:
        assert isinstance(runner, ProcessRunner) and len(_workers(os.getpid())) == 1
    finally:
        runner.close()

"""A set's worlds over several devices at once: one group of worlds per device.

``ProcessRunner(devices)`` splits the worlds into one group per device,
balanced by their predicted cost (``predicted_cost``: steps times the bonds
and elements each step moves). Devices are all GPUs of the host (``cuda:0``
... ``cuda:N-1``) or, on a CPU, as many ``cpu`` devices as it has cores:
Warp's CPU kernels run on one thread, so the cores of a CPU are put to work
by processes.

The first group steps in this process, in a thread, on the first device;
each other group steps in a process of its own (``multiprocessing`` spawn:
CUDA and Warp are never forked) with the local runner on its device. A
process takes about 1 s to start (Python, Warp, the kernels' load); this
process steps through that second instead of waiting for it. Every process
starts before any is sent its worlds: a send waits until its process has
started and reads, so sending as each started would make the starts one
after another. (Figures: docs/internals/study.md#processes.) A world's
result does not depend on its batch (``kernels/batch.py``), so the answer is
the single-process one, world by world.

Worlds go to a process in one pickle per group, so arrays shared by its
worlds (a specimen's positions, a bond set read along X, Y and Z) travel
once. Progress: each group reports its share; cancel terminates the
processes and stops the thread at its next check. A process ends by itself
when its parent does, however the parent ended (SIGTERM or SIGKILL of
``orthodem sweep``, a worker killed): it watches the parent's sentinel, so
no orphan keeps a core or a GPU busy.
"""

from __future__ import annotations

import heapq
import multiprocessing as mp
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import wait as futures_wait
from typing import Callable

import warp as wp

from orthodem.kernels.build import duration_key
from orthodem.kernels.types import SolverOptions, World, WorldResult

from .local import LocalRunner

PARALLEL_MIN_BONDS = 200_000
"""Bonds of a set's worlds below which it runs in this process (a process costs about 2 s to start)."""


def predicted_cost(world: World) -> float:
    """A relative cost of stepping ``world`` to its answer: steps (``duration_key``, which scales as the
    step count) times the bonds and elements a step moves."""
    return max(duration_key(world), 1.0) * (len(world.bonds.len0) + len(world.radius))


def balanced_groups(worlds: list[World], n: int) -> list[list[int]]:
    """World indices in ``n`` groups of about equal predicted cost (longest first to the least loaded
    group); every group keeps its worlds in their given order."""
    costs = [predicted_cost(w) for w in worlds]
    heap = [(0.0, g) for g in range(n)]
    groups: list[list[int]] = [[] for _ in range(n)]
    for k in sorted(range(len(worlds)), key=lambda k: -costs[k]):
        load, g = heapq.heappop(heap)
        groups[g].append(k)
        heapq.heappush(heap, (load + costs[k], g))
    return [sorted(g) for g in groups if g]


def devices_for(device: str, processes: int | None = None) -> list[str]:
    """The devices a set on ``device`` runs over: every GPU of the host for ``cuda`` (one for
    ``cuda:N``), ``processes`` (default: the cores) CPU processes for ``cpu``."""
    if device == "cuda":
        n = wp.get_cuda_device_count() if processes is None else min(processes, wp.get_cuda_device_count())
        return [f"cuda:{k}" for k in range(max(1, n))]
    if device == "cpu":
        return ["cpu"] * max(1, processes if processes is not None else (os.cpu_count() or 1))
    return [device]


def _exit_with_parent() -> None:
    """In a child process: end it (exit code 1) as soon as its parent process has ended."""
    parent = mp.parent_process()
    if parent is not None:
        threading.Thread(target=lambda: (parent.join(), os._exit(1)), daemon=True).start()


def _serve(device: str, conn) -> None:
    """A child process: start Warp, receive (worlds, options), step them on ``device``, send the
    results back; None instead of worlds ends it (not needed after all). Its kernels load once its
    worlds have come: by then the parent has loaded (on a cold cache: compiled) them all, whereas
    processes loading them beside the parent's compiles slow its kernel load many times over
    (docs/internals/study.md#processes)."""
    _exit_with_parent()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    wp.init()  # while the parent builds the worlds (``ProcessRunner.start``)
    message = conn.recv()
    if message is None:
        return
    worlds, options = message
    runner = LocalRunner(device)
    last = [0.0]

    def progress(f: float) -> None:
        if f - last[0] >= 0.01:
            last[0] = f
            conn.send(("progress", f))

    try:
        conn.send(("done", runner.run(worlds, options, progress, None), runner.phases, runner.launches))
    except Exception as exc:  # the parent re-raises it
        conn.send(("error", f"{type(exc).__name__}: {exc}"))


class ProcessRunner:
    """Runs worlds over ``devices``: the first here, in a thread, each other one in a process of its
    own (see the module docstring)."""

    def __init__(self, devices: list[str], poll_s: float = 0.2):
        self.devices = devices
        self._started: list[tuple] = []  # (process, connection) of devices[1:], started ahead of ``run``
        self.device = devices[0].split(":")[0] if len(set(devices)) > 1 else devices[0]
        self.poll_s = poll_s
        self.phases: dict[str, float] = {}
        self.processes = 0  # the most groups a run stepped at once (this process and the others)
        self.launches: dict[str, float] = {}
        """Bond-steps summed over the processes, the tail's wall time the slowest process's."""

    def start(self, n: int | None = None) -> "ProcessRunner":
        """Start now the processes of ``devices[1:n]`` (default: all), each importing orthodem and
        starting Warp, then waiting for its worlds: that part of a process's start (most of it:
        docs/internals/study.md#processes) then overlaps the caller's work, such as building a set's
        specimens. The next ``run`` uses them; ``close`` ends those it does not."""
        ctx = mp.get_context("spawn")
        try:
            for device in self.devices[1 + len(self._started): n or len(self.devices)]:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(device, child), daemon=True)
                proc.start()
                child.close()
                self._started.append((proc, parent))
        except BaseException:
            self.close()  # those started before the failure
            raise
        return self

    def close(self) -> None:
        """End the processes started (``start``) that no ``run`` has used: each is told so at once
        (a message that never blocks), then all are joined together."""
        started, self._started = self._started, []
        for proc, conn in started:
            try:
                conn.send(None)
            except OSError:  # it has ended already
                pass
            conn.close()
        for proc, _ in started:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()

    def run(self, worlds: list[World], options: SolverOptions, progress: Callable[[float], None],
            cancelled: Callable[[], bool] | None) -> list[WorldResult]:
        groups = balanced_groups(worlds, len(self.devices))
        total = sum(predicted_cost(w) for w in worlds)
        share = [sum(predicted_cost(worlds[k]) for k in g) / total for g in groups]
        results: list[WorldResult | None] = [None] * len(worlds)
        done, fraction = [False] * len(groups), [0.0] * len(groups)
        stop = threading.Event()

        def collect(g: int, answers: list[WorldResult], phases: dict, launches: dict) -> None:
            for k, res in zip(groups[g], answers):
                results[k] = res
            for name, t in phases.items():  # the slowest process's phase times
                self.phases[name] = max(self.phases.get(name, 0.0), t)
            for name, x in launches.items():
                merge = max if name == "tail_s" else (lambda a, b: a + b)
                self.launches[name] = merge(self.launches.get(name, 0.0), x)
            done[g], fraction[g] = True, 1.0

        # the first group steps here, in a thread, while the others' processes start and step
        local = LocalRunner(self.devices[0])
        pool = ThreadPoolExecutor(max_workers=1)
        here = pool.submit(local.run, [worlds[k] for k in groups[0]], options,
                           lambda f: fraction.__setitem__(0, f), stop.is_set)
        procs, conns = [], []
        try:
            self.start(len(groups))  # every process starts before any is sent its worlds
            started, self._started = self._started[: len(groups) - 1], self._started[len(groups) - 1:]
            procs, conns = [p for p, _ in started], [c for _, c in started]
            for conn, group in zip(conns, groups[1:]):  # a send waits until its process has started
                conn.send(([worlds[k] for k in group], options))
            self.close()  # those started ahead for more groups than this set has
            while not all(done):
                if not done[0] and here.done():
                    collect(0, here.result(), local.phases, local.launches)
                for g, conn in enumerate(conns, start=1):
                    while not done[g] and conn.poll():
                        msg = conn.recv()
                        if msg[0] == "progress":
                            fraction[g] = msg[1]
                        elif msg[0] == "error":
                            raise RuntimeError(f"the process on {self.devices[g]} failed: {msg[1]}")
                        else:
                            collect(g, *msg[1:])
                    if not done[g] and not procs[g - 1].is_alive() and not conn.poll():
                        raise RuntimeError(f"the process on {self.devices[g]} ended without an answer "
                                           f"(exit code {procs[g - 1].exitcode})")
                progress(sum(s * f for s, f in zip(share, fraction)))
                if cancelled is not None and cancelled():
                    raise InterruptedError("run cancelled")
                if not all(done):
                    if conns and not all(done[1:]):
                        conns[done[1:].index(False)].poll(self.poll_s)
                    else:
                        futures_wait([here], timeout=self.poll_s)
        finally:
            self.close()  # any started ahead that a failed start left unused
            stop.set()  # the thread stops at its next check
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
                proc.join(timeout=5)
            for conn in conns:
                conn.close()
            pool.shutdown(wait=True)
        self.processes = max(self.processes, len(groups))
        return results


def default_runner(device: str, worlds: list[World], processes: int | None = None):
    """The runner of a set on ``device``: a ``ProcessRunner`` over several devices when there are
    several (all GPUs; a CPU's cores) and the set is large enough to repay the processes (or
    ``processes`` asks for them), else the local runner."""
    devices = devices_for(device, processes)
    if uses_processes(len(devices), len(worlds), sum(len(w.bonds.len0) for w in worlds), processes):
        return ProcessRunner(devices[: len(worlds)])
    return LocalRunner(device)


def uses_processes(devices: int, worlds: int, bonds: float, processes: int | None) -> bool:
    """Whether a set of ``worlds`` holding ``bonds`` steps over several of ``devices``: where there
    are several and the set is large enough to repay the processes, or ``processes`` asks for them."""
    return devices > 1 and worlds > 1 and (processes is not None or bonds >= PARALLEL_MIN_BONDS)


def estimated_bonds(spec) -> float:
    """Bonds of all of a study spec's worlds, before they are built: runs times a specimen's bonds,
    ``3 n^2 (n - 1)`` on a lattice of ``n`` per side (its cuts hold about as many), half the
    coordination per element in a packing."""
    if spec.specimen.arrangement == "regular":
        n = spec.specimen.lattice_n()
        return spec.runs() * 3.0 * n * n * (n - 1)
    return spec.runs() * spec.specimen.estimated_elements() * spec.specimen.coordination / 2


def early_runner(device: str, specs, processes: int | None = None) -> ProcessRunner | None:
    """A ``ProcessRunner`` with its processes started (``ProcessRunner.start``) where
    ``default_runner`` will choose one (on the bonds the specs are estimated to hold:
    ``estimated_bonds``), so that the processes start while the specimens are built; else None.
    The caller closes it. Figures: docs/internals/study.md#processes."""
    devices = devices_for(device, processes)
    runs = sum(spec.runs() for spec in specs)
    if not uses_processes(len(devices), runs, sum(estimated_bonds(spec) for spec in specs), processes):
        return None
    return ProcessRunner(devices[:runs]).start()

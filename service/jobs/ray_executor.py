"""Ray executor (``ORTHODEM_EXECUTOR=ray``): a study's runs as Ray tasks on a cluster.

The worker process plans the study as the local executor does (specimens are
built, and packed, where the worker runs), then splits the runs into batches
and submits each batch as one Ray task that steps its worlds together
(``Batch.run``) on the node that takes it: ``num_gpus=1`` and device
``cuda`` when the study asks for CUDA (or says ``auto`` and the cluster has
GPUs), ``num_cpus=1`` and device ``cpu`` otherwise. Worlds do not depend on
their batch (``kernels/batch.py``), so the result is the local executor's.

Batches: at most ``batch_elements`` elements each, and at least as many
batches as the cluster has slots for the task kind (CPUs or GPUs), so every
slot gets work. Progress is the share of elements in finished batches; the
job's cancel is polled while waiting and cancels every unfinished task.

Connecting: ``address`` (``ORTHODEM_RAY_ADDRESS``, e.g. ``ray://head:10001``
or ``auto``) is passed to ``ray.init``; empty starts a local Ray instance. If
Ray is already initialised in the process (tests: ``ray.init(num_cpus=2)``),
that connection is used. With an address the
package ``orthodem`` is shipped to the cluster (``runtime_env py_modules``: the
installed package, or a wheel built from a source checkout); the nodes need
orthodem's dependencies installed (the same ``pip install`` as here).
"""

from __future__ import annotations

import math
from typing import Callable

from orthodem.kernels.types import SolverOptions, World, WorldResult
from orthodem.service.study.driver import resolve_device
from orthodem.service.study.runner import batches

from .executors import RunnerExecutor


def _run_batch(worlds: list[World], options: SolverOptions, device: str) -> list[WorldResult]:
    """Body of one Ray task: step ``worlds`` together on ``device`` (as the local executor does)."""
    from orthodem.service.study.runner import LocalRunner

    return LocalRunner(device).run(worlds, options, lambda f: None, None)


class RayRunner:
    """Runs worlds as Ray tasks (see the module docstring)."""

    steps_here = False
    """Its batches step in Ray tasks: this process loads no batch kernels (``driver.KernelLoads``)."""

    def __init__(self, device: str, batch_elements: int = 500_000, poll_s: float = 0.5):
        import ray

        self.ray = ray
        self.device = device
        self.batch_elements = batch_elements
        self.poll_s = poll_s
        gpu = device.startswith("cuda")
        slots = int(ray.cluster_resources().get("GPU" if gpu else "CPU", 0))
        if slots < 1:
            raise RuntimeError(f"the Ray cluster has no {'GPU' if gpu else 'CPU'} for device {device!r}")
        self.slots = slots
        self.task = ray.remote(num_gpus=1, num_cpus=1)(_run_batch) if gpu else ray.remote(num_cpus=1)(_run_batch)

    def run(self, worlds: list[World], options: SolverOptions, progress: Callable[[float], None],
            cancelled: Callable[[], bool] | None) -> list[WorldResult]:
        ray = self.ray
        per_batch = max(1, math.ceil(len(worlds) / self.slots))
        groups = batches(worlds, self.batch_elements, per_batch)
        device = "cuda" if self.device.startswith("cuda") else "cpu"  # Ray gives the task its own GPU
        options_ref = ray.put(options)
        pending = {self.task.remote([worlds[k] for k in g], options_ref, device): g for g in groups}
        total = sum(len(w.radius) for w in worlds)
        results: list[WorldResult | None] = [None] * len(worlds)
        done = 0
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=self.poll_s)
                for ref in ready:
                    group = pending.pop(ref)
                    for k, res in zip(group, ray.get(ref)):
                        results[k] = res
                    done += sum(len(worlds[k].radius) for k in group)
                    progress(done / total)
                if cancelled is not None and cancelled():
                    raise InterruptedError("run cancelled")
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
        return results


def _package_module():
    """What ``runtime_env py_modules`` ships so that the cluster imports ``orthodem``: the installed
    package folder, or, from a source checkout (editable install, where the subpackages live in
    separate folders), a wheel built from it."""
    import os
    import subprocess
    import sys
    import tempfile

    import orthodem
    import orthodem.kernels

    root = os.path.dirname(orthodem.__file__)
    if os.path.dirname(os.path.dirname(orthodem.kernels.__file__)) == root:
        return root
    source = os.path.dirname(os.path.dirname(orthodem.kernels.__file__))
    out = tempfile.mkdtemp(prefix="orthodem-wheel-")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", out, source], check=True)
    return os.path.join(out, next(f for f in os.listdir(out) if f.endswith(".whl")))


class RayExecutor(RunnerExecutor):
    """The worker's executor on a Ray cluster: specimens built here, batches as Ray tasks."""

    def __init__(self, address: str | None = None, device: str | None = None, batch_elements: int = 500_000,
                 max_elements: int | None = None):
        super().__init__(device, max_elements)
        self.address = address or None
        self.batch_elements = batch_elements

    def _connect(self):
        import ray

        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "ignore_reinit_error": True}
            if self.address:
                kwargs.update(address=self.address, runtime_env={"py_modules": [_package_module()]})
            ray.init(**kwargs)
        return ray

    def resolve(self, spec_device: str) -> str:
        """The runs' device: the executor's or the spec's; ``auto`` is CUDA when the cluster has GPUs."""
        ray = self._connect()
        name = self.device or spec_device
        if name == "auto":
            return "cuda" if ray.cluster_resources().get("GPU", 0) > 0 else "cpu"
        return name

    def specimen_device(self, run_device: str) -> str:
        """Specimens are built here: on this machine's GPU if it has one, else its CPU."""
        return resolve_device("auto")

    def runner(self, device: str) -> RayRunner:
        self._connect()
        return RayRunner(device, self.batch_elements)

"""Ray runner (``ORTHODEM_EXECUTOR=ray``): a study's worlds as Ray tasks on a cluster.

The worker process plans the study as the local executor does (specimens are
built, and packed, where the worker runs), then splits the worlds into batches
and submits each batch as one Ray task that steps its worlds together
(``Batch.run``) on the node that takes it: ``num_gpus=1`` and device
``cuda`` when the study asks for CUDA (or says ``auto`` and the cluster has
GPUs), ``num_cpus=1`` and device ``cpu`` otherwise. Worlds do not depend on
their batch (``kernels/batch.py``), so the result is the local runner's.

Batches: at most ``batch_elements`` elements each, and at least as many
batches as the cluster has slots for the task kind (CPUs or GPUs), so every
slot gets work. Progress is the share of elements in finished batches; the
job's cancel is polled while waiting and cancels every unfinished task.

Connecting (``ray_connect``): ``address`` (``ORTHODEM_RAY_ADDRESS``, e.g.
``ray://head:10001`` or ``auto``) is passed to ``ray.init``; empty starts a
local Ray instance. If Ray is already initialised in the process (tests:
``ray.init(num_cpus=2)``), that connection is used. With an address the
package ``orthodem`` is shipped to the cluster (``runtime_env py_modules``: the
installed package, or a wheel built from a source checkout); the nodes need
orthodem's dependencies installed (the same ``pip install`` as here).

Ray is an optional dependency (``pip install 'orthodem[ray]'``): it is
imported only when a Ray runner is made.
"""

from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys
import tempfile
from typing import Callable

from orthodem.kernels.types import SolverOptions, World, WorldResult

from .local import LocalRunner, batches


def _run_batch(worlds: list[World], options: SolverOptions, device: str) -> list[WorldResult]:
    """Body of one Ray task: step ``worlds`` together on ``device`` (as the local runner does)."""
    return LocalRunner(device).run(worlds, options, lambda f: None, None)


def _ray():
    import ray  # noqa: PLC0415 (optional dependency)

    return ray


def package_module() -> str:
    """What ``runtime_env py_modules`` ships so that the cluster imports ``orthodem``: the installed
    package folder, or, from a source checkout (editable install, where the subpackages live in
    separate folders), a wheel built from it."""
    root = os.path.dirname(importlib.util.find_spec("orthodem").origin)
    kernels = os.path.dirname(importlib.util.find_spec("orthodem.kernels").origin)
    if os.path.dirname(kernels) == root:
        return root
    source = os.path.dirname(kernels)
    out = tempfile.mkdtemp(prefix="orthodem-wheel-")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", out, source], check=True)
    return os.path.join(out, next(f for f in os.listdir(out) if f.endswith(".whl")))


def ray_connect(address: str | None = None):
    """The ``ray`` module, connected: to ``address`` (shipping this package), else a local instance,
    unless Ray is initialised already."""
    ray = _ray()
    if not ray.is_initialized():
        kwargs = {"include_dashboard": False, "ignore_reinit_error": True}
        if address:
            kwargs.update(address=address, runtime_env={"py_modules": [package_module()]})
        ray.init(**kwargs)
    return ray


def ray_device(name: str) -> str:
    """The runs' device on the connected cluster: ``auto`` is CUDA when the cluster has GPUs."""
    if name == "auto":
        return "cuda" if _ray().cluster_resources().get("GPU", 0) > 0 else "cpu"
    return name


class RayRunner:
    """Runs worlds as Ray tasks (see the module docstring); Ray must be connected (``ray_connect``)."""

    steps_here = False
    """Its batches step in Ray tasks: this process loads no batch kernels (``driver.KernelLoads``)."""

    def __init__(self, device: str, batch_elements: int = 500_000, poll_s: float = 0.5):
        ray = _ray()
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

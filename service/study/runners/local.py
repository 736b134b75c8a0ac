"""Run worlds in batches: the local runner, and the split of a set of worlds into batches."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np
import warp as wp

from orthodem.kernels.batch import Batch
from orthodem.kernels.build import duration_key, prepare_batch
from orthodem.kernels.types import SolverOptions, World, WorldResult


def batches(worlds: list[World], max_elements: int, max_worlds: int | None = None) -> list[list[int]]:
    """Split world indices into consecutive batches of at most ``max_elements``
    elements (and ``max_worlds`` worlds); a larger world gets a batch of its own."""
    out, current, count = [], [], 0
    for k, world in enumerate(worlds):
        n = len(world.radius)
        if current and (count + n > max_elements or (max_worlds and len(current) >= max_worlds)):
            out.append(current)
            current, count = [], 0
        current.append(k)
        count += n
    if current:
        out.append(current)
    return out


# device memory of a batch per element, its bonds included (float64: about 220 B of
# element arrays, 200 B per bond at up to 3 bonds per element, power-iteration
# vectors and history rows), rounded up
BATCH_BYTES_PER_ELEMENT = 1500


def batch_elements_for(device: str) -> int:
    """Elements per batch: 2,000,000 on a CPU, what fits in 60 % of the free memory of a GPU."""
    if not device.startswith("cuda"):
        return 2_000_000
    return max(100_000, int(0.6 * wp.get_device(device).free_memory / BATCH_BYTES_PER_ELEMENT))


class LocalRunner:
    """Runs worlds in this process on ``device``, batched by ``max_batch_elements``
    (default ``batch_elements_for(device)``: on a GPU, as many as fit in memory),
    longest first (``duration_key``) so that finished worlds drop off the launches."""

    def __init__(self, device: str, max_batch_elements: int | None = None):
        self.device = device
        self.max_batch_elements = max_batch_elements or batch_elements_for(device)
        self.phases: dict[str, float] = {}
        """Wall times [s] of the batches' phases (``Batch.timing``), summed over every batch run;
        ``host_build`` includes the order of the worlds (their duration keys) and their split."""
        self.launches: dict[str, float] = {}
        """``Batch.launches`` summed over every batch run."""

    def run(self, worlds: list[World], options: SolverOptions, progress: Callable[[float], None],
            cancelled: Callable[[], bool] | None) -> list[WorldResult]:
        # longest first: finished worlds then sit at the end of the arrays, off the launches
        t0 = time.perf_counter()
        order = np.argsort([-duration_key(w) for w in worlds], kind="stable")
        groups = [[int(order[k]) for k in g] for g in batches([worlds[k] for k in order], self.max_batch_elements)]
        self.phases["host_build"] = self.phases.get("host_build", 0.0) + time.perf_counter() - t0  # the order too
        total = sum(len(w.radius) for w in worlds)
        results: list[WorldResult | None] = [None] * len(worlds)
        done = 0.0
        # the host work of the next batch runs in a thread while this one steps
        with ThreadPoolExecutor(max_workers=1) as pool:
            pending = pool.submit(prepare_batch, [worlds[k] for k in groups[0]], options)
            for b, group in enumerate(groups):
                if cancelled is not None and cancelled():
                    raise InterruptedError("cancelled before a batch")
                prepared = pending.result()
                if b + 1 < len(groups):
                    pending = pool.submit(prepare_batch, [worlds[k] for k in groups[b + 1]], options)
                share = sum(len(worlds[k].radius) for k in group) / total
                batch = Batch([worlds[k] for k in group], options, device=self.device, prepared=prepared)
                for k, res in zip(group, batch.run(progress=lambda f, b=done, s=share: progress(b + s * f),
                                                  cancelled=cancelled)):
                    results[k] = res
                for name, t in batch.timing.items():
                    self.phases[name] = self.phases.get(name, 0.0) + t
                for name, x in batch.launches.items():
                    self.launches[name] = self.launches.get(name, 0.0) + x
                done += share
        return results

"""What steps a set of worlds: in this process (``LocalRunner``), over several processes, one
per GPU or CPU core (``ProcessRunner``), or as Ray tasks on a cluster (``RayRunner``).

Every runner meets the ``Runner`` protocol; a world's result does not depend on the runner, its
batch or its process (``kernels/batch.py``).
"""

from __future__ import annotations

from typing import Callable, Protocol

from orthodem.kernels.types import SolverOptions, World, WorldResult

from .local import LocalRunner, batch_elements_for, batches
from .processes import ProcessRunner, default_runner, early_runner
from .ray import RayRunner, ray_connect, ray_device


class Runner(Protocol):
    """Steps worlds to their answers on ``device``."""

    device: str
    """Where the worlds step (``cpu``, ``cuda``, ``cuda:N``)."""

    def run(self, worlds: list[World], options: SolverOptions, progress: Callable[[float], None],
            cancelled: Callable[[], bool] | None) -> list[WorldResult]:
        """One ``WorldResult`` per world, in order; ``progress(fraction)`` along the way;
        ``cancelled()`` polled (``InterruptedError`` when it says so)."""
        ...


__all__ = ["Runner", "LocalRunner", "ProcessRunner", "RayRunner", "batches", "batch_elements_for",
           "default_runner", "early_runner", "ray_connect", "ray_device"]

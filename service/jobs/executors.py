"""Executors: where a job's runs are stepped, behind one interface.

An executor runs a study (``study(spec, progress, cancelled)`` returning a
``StudyOutcome``) and a calibration (``calibration(target, progress,
cancelled)`` returning its answer; a target with a ``search`` block is the
batched search, each generation one call of the runner). Both build their
specimens in the worker process and hand their batches of worlds to the
executor's runner:
``LocalExecutor`` steps them in this process, ``RayExecutor``
(``ray_executor.py``) as Ray tasks on a cluster.
"""

from __future__ import annotations

from typing import Callable, Protocol

from orthodem.service.settings import Settings

Progress = Callable[[float, str], None]
Cancelled = Callable[[], bool]


class Executor(Protocol):
    def study(self, spec, progress: Progress, cancelled: Cancelled): ...

    def calibration(self, target: dict, progress: Progress, cancelled: Cancelled) -> dict: ...


class RunnerExecutor:
    """An executor whose runs go to ``runner(device)``; subclasses choose the runner and the device."""

    def __init__(self, device: str | None = None, max_elements: int | None = None):
        self.device = device
        self.max_elements = max_elements

    def runner(self, device: str):
        """The object that steps batches of worlds (``run(worlds, options, progress, cancelled)``)."""
        from orthodem.service.study.runner import LocalRunner

        return LocalRunner(device)

    def resolve(self, spec_device: str) -> str:
        """The device of the runs: the executor's own, or the spec's."""
        from orthodem.service.study.driver import resolve_device

        return resolve_device(self.device or spec_device)

    def specimen_device(self, run_device: str) -> str:
        """Where specimens are packed (the runs' device by default)."""
        return run_device

    def study(self, spec, progress: Progress, cancelled: Cancelled):
        from orthodem.service.study.driver import run_study

        device = self.resolve(spec.solver.device)
        return run_study(spec, device=self.specimen_device(device), progress=progress, cancelled=cancelled,
                         runner=self.runner(device))

    def calibration(self, target: dict, progress: Progress, cancelled: Cancelled) -> dict:
        from orthodem.schemas.spec import parse_calibration
        from orthodem.service.study.calibrate import calibrate

        device = self.resolve(parse_calibration(target, self.max_elements).solver.device)
        return calibrate(target, device=self.specimen_device(device), progress=progress, cancelled=cancelled,
                         max_elements=self.max_elements, runner=self.runner(device))


class LocalExecutor(RunnerExecutor):
    """Runs every batch in the worker process (all runs of a study batched as worlds)."""


def make_executor(settings: Settings) -> Executor:
    """The executor the settings name (``ORTHODEM_EXECUTOR``: ``local`` or ``ray``)."""
    if settings.executor == "ray":
        from .ray_executor import RayExecutor

        return RayExecutor(settings.ray_address, settings.device, settings.ray_batch_elements, settings.max_elements)
    return LocalExecutor(settings.device, settings.max_elements)

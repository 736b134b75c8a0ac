"""Executors: where a job's runs are stepped, behind one interface.

An executor runs a study (``study(spec, progress, cancelled)`` returning a
``StudyOutcome``) and a calibration (``calibration(target, progress,
cancelled)`` returning its answer; a target with a ``search`` block is the
batched search, each generation one call of the runner). Both build their
specimens in the worker process and hand their batches of worlds to the
executor's runner: ``LocalExecutor`` steps them in this process,
``RayExecutor`` as Ray tasks on a cluster (``study.RayRunner``).
"""

from __future__ import annotations

from typing import Callable, Protocol

from orthodem.schemas.result import CalibrationResult
from orthodem.schemas.spec import parse_calibration
from orthodem.service import study
from orthodem.service.settings import Settings

Progress = Callable[[float, str], None]
Cancelled = Callable[[], bool]


class Executor(Protocol):
    def study(self, spec, progress: Progress, cancelled: Cancelled) -> study.StudyOutcome: ...

    def calibration(self, target: dict, progress: Progress, cancelled: Cancelled) -> CalibrationResult: ...


class LocalExecutor:
    """Runs every batch in the worker process (all runs of a study batched as worlds); subclasses
    choose another runner and device."""

    def __init__(self, device: str | None = None, max_elements: int | None = None):
        self.device = device
        self.max_elements = max_elements

    def runner(self, device: str) -> study.Runner:
        """What steps the batches of worlds."""
        return study.LocalRunner(device)

    def resolve(self, spec_device: str) -> str:
        """The device of the runs: the executor's own, or the spec's."""
        return study.resolve_device(self.device or spec_device)

    def specimen_device(self, run_device: str) -> str:
        """Where specimens are packed (the runs' device by default)."""
        return run_device

    def study(self, spec, progress: Progress, cancelled: Cancelled) -> study.StudyOutcome:
        device = self.resolve(spec.solver.device)
        return study.run_study(spec, device=self.specimen_device(device), progress=progress, cancelled=cancelled,
                               runner=self.runner(device))

    def calibration(self, target: dict, progress: Progress, cancelled: Cancelled) -> CalibrationResult:
        device = self.resolve(parse_calibration(target, self.max_elements).solver.device)
        return study.calibrate(target, device=self.specimen_device(device), progress=progress, cancelled=cancelled,
                               max_elements=self.max_elements, runner=self.runner(device))


class RayExecutor(LocalExecutor):
    """The worker's executor on a Ray cluster: specimens built here, batches as Ray tasks."""

    def __init__(self, address: str | None = None, device: str | None = None, batch_elements: int = 500_000,
                 max_elements: int | None = None):
        super().__init__(device, max_elements)
        self.address = address or None
        self.batch_elements = batch_elements

    def resolve(self, spec_device: str) -> str:
        """The runs' device: the executor's or the spec's; ``auto`` is CUDA when the cluster has GPUs."""
        study.ray_connect(self.address)
        return study.ray_device(self.device or spec_device)

    def specimen_device(self, run_device: str) -> str:
        """Specimens are built here: on this machine's GPU if it has one, else its CPU."""
        return study.resolve_device("auto")

    def runner(self, device: str) -> study.RayRunner:
        study.ray_connect(self.address)
        return study.RayRunner(device, self.batch_elements)


def make_executor(settings: Settings) -> Executor:
    """The executor the settings name (``ORTHODEM_EXECUTOR``: ``local`` or ``ray``)."""
    if settings.executor == "ray":
        return RayExecutor(settings.ray_address, settings.device, settings.ray_batch_elements, settings.max_elements)
    return LocalExecutor(settings.device, settings.max_elements)

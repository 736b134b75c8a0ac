"""What a spec's runs step with: the device, the kernels' solver options and the precision.

The precision of every run is decided here, once (``run_precision``): the study driver, the
calibration, the kernel loads and the benchmark all ask it.
"""

from __future__ import annotations

import math

import warp as wp

from orthodem.kernels.types import SolverOptions
from orthodem.presets import SOLVER_PRESETS
from orthodem.schemas.spec import SpecError, StudySpec


def resolve_device(name: str) -> str:
    """``auto`` → ``cuda`` when Warp sees a GPU, else ``cpu``."""
    wp.init()
    if name == "auto":
        return "cuda" if wp.is_cuda_available() else "cpu"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise SpecError([f"solver.device {name!r} asked for, but no CUDA device is available"])
    if name.startswith("cuda:") and int(name[5:]) >= wp.get_cuda_device_count():
        raise SpecError([f"solver.device {name!r} asked for, but this machine has {wp.get_cuda_device_count()} "
                         f"CUDA device(s), cuda:0 to cuda:{wp.get_cuda_device_count() - 1}"])
    return name


def solver_options(spec: StudySpec) -> SolverOptions:
    """The kernels' solver options of a spec (an unchecked certificate figure is infinite there)."""
    s = spec.solver
    fields = {name: (math.inf if getattr(s, name) is None else getattr(s, name)) for name in SOLVER_PRESETS[s.preset]}
    return SolverOptions(**fields, max_steps=s.max_steps, precision=s.precision)


def float32_gains(device: str) -> bool:
    """Whether float32 steps faster than float64 on ``device``: on a GPU, where it steps the paper's
    sweep faster with moduli well within 0.1 % of float64's; not on a CPU, where it steps no faster
    (figures: docs/internals/study.md#float32-on-a-gpu)."""
    return device.startswith("cuda")


def run_precision(spec: StudySpec, device: str) -> str:
    """The precision ``spec``'s runs step in on ``device`` (where they step): ``solver.precision``
    where it names one; ``auto``: float32 where it gains (``float32_gains``) and
    ``spec.float32_limits()`` is empty, else float64."""
    if spec.solver.precision != "auto":
        return spec.solver.precision
    return "float32" if float32_gains(device) and not spec.float32_limits() else "float64"


def with_precision(spec: StudySpec, device: str) -> StudySpec:
    """``spec`` with ``solver.precision`` the one it steps in on ``device`` (``run_precision``)."""
    name = run_precision(spec, device)
    if name == spec.solver.precision:
        return spec
    return spec.model_copy(update={"solver": spec.solver.model_copy(update={"precision": name})})

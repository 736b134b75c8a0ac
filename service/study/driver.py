"""The study driver: a validated spec in, its result (docs/reference/result.md) out.

Builds the specimens of a study (``specimens.py``), turns every requested
test into a world, runs all worlds together in as few batches as the element
budget allows (``LocalRunner``, or the Ray executor's runner), and reduces the
per-run moduli to the study's result (``summary.py``, docs/method.md §7).
Knows nothing of HTTP or the queue.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields, replace
from typing import Callable

import numpy as np

from orthodem.kernels.bonds import BondModel
from orthodem.kernels.precision import precision
from orthodem.kernels.registry import module_loads, submit_loads
from orthodem.kernels.types import SolverOptions, World, WorldResult
from orthodem.schemas.result import Launches, Phases, StudyResult
from orthodem.schemas.spec import StudySpec

from .runners import default_runner, early_runner
from .preflight import check_budgets
from .solver import resolve_device, run_precision, solver_options, with_precision
from .specimens import Run, SpecimenData, plan_packed, plan_regular, prepare_packings
from .summary import summarize


@dataclass
class StudyOutcome:
    """The study's result and the arrays behind it (for HDF5 and VTK)."""

    result: StudyResult
    specimens: list[SpecimenData]
    runs: list[Run]
    run_results: list[WorldResult]


def run_study(
    spec: StudySpec,
    device: str | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    runner=None,
    processes: int | None = None,
) -> StudyOutcome:
    """Run every test of ``spec``; progress(fraction, message) is called along the way.

    device: where specimens are packed and, without ``runner``, where the runs
    run; runner: an object with ``device`` and ``run(worlds, options,
    progress, cancelled)`` (default ``LocalRunner(device)``; the Ray executor
    passes its own).
    """
    return run_studies([spec], device, progress, cancelled, runner, processes)[0]


def distinct_worlds(worlds: list[World]) -> tuple[list[World], list[int]]:
    """The distinct worlds of ``worlds`` and, for each world, the index of its distinct one.

    Two worlds are one test where they hold the same arrays (positions, radii, bond constants: by
    identity) and equal scalars and frame: a study's off-axis run at 0 deg and its in-axis run
    along the plane's first axis (``specimens.plan_packed`` and, where the cut is the lattice,
    ``plan_regular`` give both the same arrays; a frame's -0 entries, ``sin 0``, compare as 0);
    worlds built apart are never merged. A world
    steps as it would alone in any batch, so one stepping serves both runs, which share its
    ``WorldResult`` (the study's bond-steps count it once: ``summary.summarize``)."""
    index, distinct, keys = [], [], {}
    for w in worlds:
        values = [getattr(w, f.name) for f in fields(World) if f.name != "frame"]
        key = (*(id(v) if isinstance(v, (np.ndarray, BondModel)) else v for v in values),
               (w.frame + 0.0).tobytes())  # + 0.0: a -0 entry (sin 0 deg) as 0
        if key not in keys:
            keys[key] = len(distinct)
            distinct.append(w)
        index.append(keys[key])
    return distinct, index


def plan_studies(specs: list[StudySpec], device: str, report: Callable[[float, str], None],
                 cancelled: Callable[[], bool] | None, packings: dict) -> list[tuple[list[SpecimenData], list[Run]]]:
    """Specimens and runs of every spec: the packings first, one study after another in this thread
    (compactions on ``device``, shared through ``packings``), then every study's runs in threads.

    A study's runs are numpy work on its own specimens (bond moduli by law and frame, beam
    constants) that releases the interpreter; with every packing in ``packings`` a study reads the
    cache only, and each is built as alone (an entry two threads compute is the same value), so the
    plans are those of one thread, in spec order (figures: docs/internals/study.md#planning-in-threads)."""
    packed = [k for k, spec in enumerate(specs) if spec.specimen.arrangement != "regular"]
    for n, k in enumerate(packed):
        prepare_packings(specs[k], device, cancelled, packings)
        report(0.05 * (n + 1) / len(packed), "packing")

    def plan(spec: StudySpec):
        if spec.specimen.arrangement == "regular":
            return plan_regular(spec, cancelled)
        return plan_packed(spec, device, None, cancelled, packings)

    if len(specs) < 2:
        return [plan(spec) for spec in specs]
    with ThreadPoolExecutor(max_workers=min(len(specs), os.cpu_count() or 1)) as pool:
        return list(pool.map(plan, specs))


class KernelLoads:
    """Every kernel module a set of studies launches on ``device``, loading in a pool of threads,
    one a core (``registry.module_loads``, ``submit_loads``): the packing kernels' first, where a
    study packs (``packing``: their futures), then the batch kernels' of each precision named
    (``batch``; only where ``batches``: the runs step on this machine). The specimens wait for the
    packing kernels alone; the batch kernels load while they are built. Leaving the ``with``
    block cancels the loads not begun.

    From an empty kernel cache the compiles then overlap one another and the specimens instead of
    queueing, so a cold cache costs little more than a warm one (figures:
    docs/internals/study.md#kernel-loads)."""

    def __init__(self, specs: list[StudySpec], device: str, batches: bool = True):
        packs = any(spec.specimen.arrangement != "regular" for spec in specs)
        packing = module_loads(device, None, True) if packs else []
        names = dict.fromkeys(run_precision(spec, device) for spec in specs) if batches else {}
        batch = [load for name in names for load in module_loads(device, precision(name))]
        self.pool = ThreadPoolExecutor(max_workers=os.cpu_count() or 1)
        futures = submit_loads(self.pool, device, packing + batch)
        self.packing, self.batch = futures[: len(packing)], futures[len(packing):]

    @staticmethod
    def wait(futures: list) -> None:
        for future in futures:
            future.result()

    def __enter__(self) -> "KernelLoads":
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown(cancel_futures=True)


def load_kernels(specs: list[StudySpec], device: str, batches: bool = True) -> None:
    """Load every module of ``KernelLoads(specs, device, batches)`` before the studies start (a
    batch's own ``preload`` then finds them loaded)."""
    with KernelLoads(specs, device, batches) as loads:
        loads.wait(loads.packing + loads.batch)


def run_studies(
    specs: list[StudySpec],
    device: str | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    runner=None,
    processes: int | None = None,
    packings: dict | None = None,
) -> list[StudyOutcome]:
    """Run a set of studies as one: every run of every study is a world of the
    same batches (studies with equal solver options; others run after), packings
    are shared between studies of equal specimen geometry. Returns one outcome
    per spec, each the same as ``run_study`` of that spec alone.

    Without ``runner``: ``runners.default_runner`` (every GPU of the host for
    ``cuda``, the cores of a CPU, for a set large enough; ``processes`` sets
    the number of processes, 1 for this process alone). packings: a cache of
    packings to share with later calls (``plan_packed``), e.g. the
    generations of a search, which then re-use every compaction. A spec's
    ``precision: auto`` is resolved on the device its runs step on
    (``run_precision``); its outcome keeps the spec as given, and each run
    record says the precision it stepped in (``mark_precision``)."""
    t0 = time.perf_counter()
    device = resolve_device(device or specs[0].solver.device)
    given, auto = specs, [spec.solver.precision == "auto" for spec in specs]
    specs = [with_precision(spec, getattr(runner, "device", None) or device) for spec in specs]
    report = progress or (lambda f, m: None)
    # a set that will step over several processes starts them now, to start while its specimens are built
    early = None if runner is not None else early_runner(device, specs, processes)
    try:
        report(0.0, "loading kernels")
        packings = {} if packings is None else packings
        with KernelLoads(specs, device, batches=getattr(runner, "steps_here", True)) as loads:
            loads.wait(loads.packing)
            t_load = time.perf_counter() - t0
            report(0.0, "building specimens")
            plans = plan_studies(specs, device, report, cancelled, packings)
            t_planned = time.perf_counter()
            t_plan = t_planned - t0 - t_load
            loads.wait(loads.batch)
        t_load += time.perf_counter() - t_planned  # what the batch kernels took past the specimens
        runner = runner or early or default_runner(device, [run.world for _, runs in plans for run in runs],
                                                   processes)
        report(0.05, f"{sum(len(runs) for _, runs in plans)} runs on {runner.device}")
        t_run = time.perf_counter()
        results, rerun = step_studies(specs, auto, [runs for _, runs in plans], runner, report, cancelled)
        wall_run = time.perf_counter() - t_run
        wall = time.perf_counter() - t0
        outcomes = [StudyOutcome(summarize(spec, specimens, runs, res, runner.device, wall, wall_run),
                                 specimens, runs, res) for spec, (specimens, runs), res in zip(given, plans, results)]
        batch_phases = dict(getattr(runner, "phases", {}))
        phases = {"kernel_load": t_load + batch_phases.pop("kernel_load", 0.0), "specimens": t_plan, **batch_phases}
        for o, spec, again in zip(outcomes, specs, rerun):
            mark_precision(o, spec.solver.precision, again)
            o.result.timing.phases = Phases(**phases)
            o.result.timing.launches = Launches(**getattr(runner, "launches", {}))
            o.result.timing.processes = getattr(runner, "processes", 1)
        report(1.0, "done")
        return outcomes
    finally:
        if early is not None:
            early.close()


def step_studies(specs: list[StudySpec], auto: list[bool], plans: list[list[Run]], runner, report,
                 cancelled) -> tuple[list[list[WorldResult]], list[list[bool]]]:
    """Every run of every study stepped by ``runner`` (plans: each study's runs): the studies of equal
    solver options as one set, whose equal worlds step once (``distinct_worlds``), their step budgets
    checked first; a float32 run of a study whose precision was ``auto`` (``auto``: per study) that
    did not certify re-runs in float64 (``rerun_in_float64``). Returns each study's results and,
    run by run, whether it was re-run."""
    n_runs = sum(len(runs) for runs in plans)
    results: list[list[WorldResult]] = [[] for _ in specs]
    rerun: list[list[bool]] = [[] for _ in specs]
    groups: dict[SolverOptions, list[int]] = {}
    for k, spec in enumerate(specs):
        groups.setdefault(solver_options(spec), []).append(k)
    for options, members in groups.items():
        check_budgets([run.world for k in members for run in plans[k]], options,
                      [f"{run.test} {run.axis} of {specs[k].name!r}" for k in members for run in plans[k]])
    finished = 0.0
    for options, members in groups.items():
        worlds, index = distinct_worlds([run.world for k in members for run in plans[k]])
        share = len(index) / n_runs
        out = runner.run(worlds, options,
                         lambda f, b=finished, s=share: report(0.05 + 0.95 * (b + s * f), "running"), cancelled)
        retry = [False] * len(worlds)
        for i, k in zip(index, (k for k in members for _ in plans[k])):
            retry[i] |= auto[k]
        again = rerun_in_float64(runner, worlds, out, retry, options, cancelled,
                                 lambda f, b=finished + share: report(0.05 + 0.95 * b, "re-running in float64"))
        out, redone = [out[i] for i in index], [i in again for i in index]
        for k in members:
            results[k], out = out[: len(plans[k])], out[len(plans[k]):]
            rerun[k], redone = redone[: len(plans[k])], redone[len(plans[k]):]
        finished += share
    return results, rerun


def rerun_in_float64(runner, worlds: list[World], out: list[WorldResult], retry: list[bool],
                     options: SolverOptions, cancelled, progress) -> set[int]:
    """Run again in float64 the worlds of ``out`` that float32 did not certify, where ``retry``
    (the worlds of ``precision: auto`` studies), replacing their results in ``out``; returns the
    indices (in ``worlds``) of the worlds re-run. float32 settles to a round-off floor of its own, so a run that ends
    on its step budget (or diverges) in float32 may certify in float64."""
    if options.precision != "float32":
        return set()
    redo = [i for i, res in enumerate(out) if retry[i] and not res.converged]
    if not redo:
        return set()
    again = runner.run([worlds[i] for i in redo], replace(options, precision="float64"), progress, cancelled)
    for i, res in zip(redo, again):
        out[i] = res
    return set(redo)


def mark_precision(outcome: StudyOutcome, name: str, rerun: list[bool]) -> None:
    """Each run record's ``precision``: the study's, or float64 where it was re-run
    (``rerun``, run by run: ``rerun_in_float64``), with a warning that says how many."""
    for record, again in zip(outcome.result.runs, rerun):
        record.precision = "float64" if again else name
    if again := sum(rerun):
        outcome.result.warnings.append(
            f"{again} run(s) did not certify in float32 and were re-run in float64 (solver.precision 'auto'); "
            f"see runs[].precision")

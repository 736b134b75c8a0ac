"""Host runner: many compression tests ("worlds") stepped by one set of launches.

Every world is one specimen under one load case. ``build.py`` concatenates
their elements, bonds and world parameters into one ``BatchModel`` and
``BatchData`` (``types.py``), allocated once; ``stages.py`` steps all worlds
together. Every ``check_every`` steps a check measures energies, plate force
and strain on the device and decides, per world, whether it has converged
(kinetic energy below ``tolerance`` times the elastic energy after the
loading ramp), run out of steps or diverged. A finished world is masked: its
state stays exactly as it was when it finished, so a world gives the same
answer alone or in any batch. A step and the check are each captured in a
graph (``_ChunkGraph``: CUDA graphs, or Warp's CPU graphs on a CPU, ``graphs_replay_on``);
the host reads only the per-world status,
once per check. Finished worlds are dropped from the launches (``narrow``):
the element and bond kernels launch over at most ``MAX_SEGMENTS`` ranges of
running worlds, so a batch's cost follows its running worlds; ordering the
worlds longest first (``duration_key``) keeps those ranges few and long.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import warp as wp

from . import stages
from .build import build_batch
from .graphs import capture, graphs_replay_on
from .types import (
    RESULT_COUPLE,
    RESULT_E,
    RESULT_E_CHANGE,
    RESULT_FORCE,
    RESULT_KE_RATIO,
    RESULT_PLATE_WORK,
    RESULT_POISSON_1,
    RESULT_POISSON_2,
    RESULT_RESIDUAL,
    RESULT_RIGID_WORK,
    RESULT_ROTATION,
    RESULT_STEP,
    RESULT_STRAIN,
    LaunchSize,
    SolverOptions,
    World,
    WorldResult,
)


def run_fraction(step: np.ndarray, expected: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Progress (W,) [1] of each world at ``step`` (W,) of its ``expected`` length (W,) [steps]: 1 once
    done (``active`` 0); else ``step / expected`` up to 0.9, then ``0.9 + 0.09 (1 - 0.9 expected / step)``,
    still rising and below 0.99 for a run past its expected length (a long tail shows it moves)."""
    knee = 0.9 * expected
    late = 0.9 + 0.09 * (1.0 - knee / np.maximum(step, 1))
    return np.where(active == 0, 1.0, np.where(step <= knee, step / expected, late))


class Batch:
    """The model and data of a set of worlds and the loop that runs their tests.

    Use ``run()`` for compression tests; ``evaluate_forces()``, ``steps()`` and
    ``energies()`` are the lower-level stages used by the tests.
    """

    def __init__(self, worlds: list[World], options: SolverOptions = SolverOptions(), device: str = "cpu",
                 dt: float | None = None, prepared=None):
        self.worlds = worlds
        self.options = options
        self.model, self.data = build_batch(worlds, options, wp.get_device(device), dt, prepared)
        self.timing = dict(self.model.timing)
        """Wall times [s] of the phases: ``kernel_load``, ``host_build``, ``upload``, ``step_estimate``
        (``build_batch``), ``stepping`` and ``read_back`` (``run``)."""
        self.launches = {"launched_bond_steps": 0.0, "running_bond_steps": 0.0, "tail_s": 0.0}
        """Where ``run``'s stepping went: bond-steps launched (running worlds and the finished ones still
        inside the launch), bond-steps of running worlds, and the wall time [s] of the chunks that began
        with less than half the batch's bonds running (the tail)."""

    @property
    def dt(self) -> np.ndarray:
        """Time step [s] of every world (W,)."""
        return self.model.dt

    # ------------------------------------------------------------- lower level
    def evaluate_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """Force [N] and torque [N m] (N, 3) on every element at the current state."""
        stages.bond_forces(self.model, self.data)
        stages.elem_correct(self.model, self.data, 0.0)
        return self.data.elem_force.numpy().astype(np.float64), self.data.elem_torque.numpy().astype(np.float64)

    def steps(self, n: int) -> None:
        """Advance every active world ``n`` steps (no checks)."""
        for _ in range(n):
            stages.step(self.model, self.data)

    def energies(self) -> tuple[np.ndarray, np.ndarray]:
        """Kinetic and elastic (bonds + plates) energy [J] per world, (W,) each."""
        sums = self.data.world_sums
        sums.zero_()
        stages.measure(self.model, self.data)
        s = sums.numpy().copy()  # on CPU numpy() is a view
        sums.zero_()
        return s[:, 0].copy(), s[:, 1] + s[:, 2]

    def set_state(self, position=None, quaternion=None, velocity=None, angular_velocity=None) -> None:
        """Overwrite element state arrays (N, 3) / (N, 4): positions [m], quaternions (x, y, z, w),
        velocities [m/s], angular velocities [rad/s]."""
        d = self.data
        if position is not None:
            position = np.asarray(position, dtype=np.float64) - self.model.elem_pos0.numpy().astype(np.float64)
        for array, value in ((d.elem_disp, position), (d.elem_quat, quaternion),
                             (d.elem_vel, velocity), (d.elem_angvel, angular_velocity)):
            if value is not None:
                array.assign(np.asarray(value, dtype=self.model.p.np_dtype))

    # -------------------------------------------------------------- the tests
    def run(self, progress: Callable[[float], None] | None = None,
            cancelled: Callable[[], bool] | None = None) -> list[WorldResult]:
        """Run every world's compression test to its end; returns one result per world.

        progress(fraction) is called once per check; cancelled() returning True
        stops the run with ``InterruptedError``.
        """
        m, d = self.model, self.data
        t0 = time.perf_counter()
        stages.affine_start(m, d)
        graph = _ChunkGraph(m, d) if self.options.graphs and graphs_replay_on(m.device) else None
        expected = np.minimum(m.n_max, (1.3 * m.n_load + 2 * self.options.check_every)).astype(float)
        world_bonds = np.diff(np.asarray(m.bond_offset))
        running = float(world_bonds[d.world_active.numpy() != 0].sum())
        t_chunk = t0
        try:
            while True:
                launched = d.live.bonds
                graph.launch() if graph else stages.chunk(m, d)
                active = d.world_active.numpy()
                now = time.perf_counter()
                self._count_chunk(launched, running, now - t_chunk)
                running, t_chunk = float(world_bonds[active != 0].sum()), now
                if progress is not None:
                    progress(float(run_fraction(d.world_step.numpy(), expected, active).mean()))
                if not active.any():
                    break
                if narrow(m, d, active) and graph:
                    graph.reset()
                if cancelled is not None and cancelled():
                    raise InterruptedError("run cancelled")
        finally:
            d.live = LaunchSize.whole(m.n_world, m.n_elem, m.n_bond)
        t1 = time.perf_counter()
        out = self.results()
        self.timing.update(stepping=t1 - t0, read_back=time.perf_counter() - t1)
        return out

    def _count_chunk(self, launched: int, running: float, seconds: float) -> None:
        """Add one chunk to ``launches``: every world running at its start runs all its steps (worlds stop
        only at the check)."""
        n = self.options.check_every
        self.launches["launched_bond_steps"] += float(launched) * n
        self.launches["running_bond_steps"] += running * n
        if running < 0.5 * self.model.n_bond:
            self.launches["tail_s"] += seconds

    def results(self) -> list[WorldResult]:
        """The outcome of every world, as it stands."""
        m, d = self.model, self.data
        res, status = d.world_result.numpy().copy(), d.world_status.numpy()
        nrec, hist = d.world_nrec.numpy(), d.world_history.numpy()
        disp = d.elem_disp.numpy()  # the rest positions are the worlds' own (``elem_pos0`` is them, rounded)
        if m.device.is_cpu:
            disp = disp.copy()  # a view of the state there: the results keep it as it stands now
        out = []
        for w in range(m.n_world):
            sl = slice(m.elem_offset[w], m.elem_offset[w + 1])
            r = res[w]
            out.append(WorldResult(
                E=float(r[RESULT_E]), force=float(r[RESULT_FORCE]), strain=float(r[RESULT_STRAIN]),
                steps=int(r[RESULT_STEP]), kinetic_to_elastic=float(r[RESULT_KE_RATIO]),
                status=int(status[w]), dt=float(m.dt[w]), area=float(m.area[w]), history=hist[w, : nrec[w]].copy(),
                rest=self.worlds[w].position, displacement=disp[sl],
                poisson=(float(r[RESULT_POISSON_1]), float(r[RESULT_POISSON_2])),
                residual=float(r[RESULT_RESIDUAL]), e_change=float(r[RESULT_E_CHANGE]),
                rotation=tuple(float(x) for x in r[RESULT_ROTATION: RESULT_ROTATION + 3]),
                couple=tuple(float(x) for x in r[RESULT_COUPLE: RESULT_COUPLE + 3]),
                plate_work=float(r[RESULT_PLATE_WORK]), rigid_work=float(r[RESULT_RIGID_WORK]),
            ))
        return out


class _ChunkGraph:
    """Graphs of a chunk (``check_every`` steps and a check): one of a step, launched
    ``check_every`` times, and one of the check, captured on first use and again after every
    narrowing (``narrow``). The modules are loaded before the batch steps (``registry.preload``), so a
    capture does not run its launches first.

    A graph of one step, not of the whole chunk: a capture is Python launching every kernel of what
    it captures, a dozen launches a step, while the GPU waits (the host has just read the worlds'
    status); the chunk's 50 steps made it some 650 launches at every narrowing. Replaying a step's
    graph is the same launches in the same order on the same stream."""

    def __init__(self, m, d):
        self.m, self.d, self.step, self.check = m, d, None, None

    def launch(self) -> None:
        if self.step is None:
            m, d = self.m, self.d
            self.step = capture(m.device, lambda: stages.step(m, d))
            self.check = capture(m.device, lambda: stages.check(m, d))
        for _ in range(self.m.options.check_every):
            wp.capture_launch(self.step)
        wp.capture_launch(self.check)

    def reset(self) -> None:
        self.step = self.check = None


MAX_SEGMENTS = 4
"""Most element (bond) launches per stage: each segment of running worlds is a launch of every
element and bond kernel (on a GPU, nodes of the chunk's graph)."""


def running_segments(elem_offset: np.ndarray, bond_offset: np.ndarray, active: np.ndarray,
                     max_segments: int = MAX_SEGMENTS) -> tuple[tuple[int, int, int, int], ...]:
    """The running worlds' elements and bonds as at most ``max_segments`` ranges
    ``(elem_lo, elem_hi, bond_lo, bond_hi)``: the runs of consecutive running worlds, cut only at
    the ``max_segments - 1`` largest gaps (finished elements) between runs, i.e. the runs with the
    smallest gaps between them merged.

    elem_offset, bond_offset: (W + 1,) first element and bond of each world; active: (W,) nonzero
    for a running world (at least one)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], (np.asarray(active) != 0).astype(np.int8), [0]])))
    starts, ends = edges[0::2], edges[1::2]  # world ranges [start, end) of the runs
    gaps = np.asarray(elem_offset)[starts[1:]] - np.asarray(elem_offset)[ends[:-1]]
    cuts = np.sort(np.argsort(-gaps, kind="stable")[:max_segments - 1])  # the gaps kept apart
    starts, ends = np.concatenate([starts[:1], starts[cuts + 1]]), np.concatenate([ends[cuts], ends[-1:]])
    return tuple((int(elem_offset[a]), int(elem_offset[b]), int(bond_offset[a]), int(bond_offset[b]))
                 for a, b in zip(starts, ends))


def narrow(m, d, active: np.ndarray) -> bool:
    """Launch over the running worlds' segments only (``running_segments``) once that saves a
    quarter of the elements launched; returns whether the launch sizes changed. Segments rather
    than the running prefix alone: far fewer finished worlds' bond-steps are launched, for the same
    steps and moduli bit for bit, and a finished world inside a launch still costs a little
    (figures in docs/internals/kernels.md#narrowed-launches)."""
    live = LaunchSize(int(np.flatnonzero(active)[-1]) + 1,
                      running_segments(m.elem_offset, m.bond_offset, active))
    if live.elems < 0.75 * d.live.elems:
        d.live = live
        return True
    return False

"""The study driver: a validated spec in, the contract's result out.

Builds the specimens of a study, turns every requested test into a world,
runs all worlds together in as few batches as the element budget allows
(``LocalRunner``, or the Ray executor's runner), and reduces the per-run moduli to the contract's
result (method.md §7). Knows nothing of HTTP or the queue.

Runs of a regular study: the ``n^3`` lattice loaded along X, Y, Z (in-axis),
and for each off-axis angle the rotated-and-cut lattice loaded along X.
Runs of a packed study: each replicate's packing loaded along X, Y, Z, and
the same packing with its material frame rotated by each angle about Z.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from kernels.batch import Batch, SolverOptions, World, WorldResult, duration_key
from kernels.bonds import BondGeometry, BondModel, bond_geometry, bonds_from_geometry
from kernels.lattice import cubic_lattice, rotated_cut_lattice, rotation_z
from schemas.spec import SpecError, StudySpec
from service.analysis import anisotropy, hankinson, mean_std, nrmse, orthotropic_fit, relative_error

AXES = "xyz"


@dataclass
class SpecimenData:
    """One built specimen: position (N, 3) [m], radius (N,) [m], bond_pairs (B, 2),
    bond_radius (B,) [m], bond_young_modulus (B,) [Pa] (material frame at 0 deg)."""

    replicate: int
    position: np.ndarray
    radius: np.ndarray
    bond_pairs: np.ndarray
    bond_radius: np.ndarray
    bond_young_modulus: np.ndarray
    volume_fraction: float
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    reattached: int = 0

    @property
    def coordination(self) -> float:
        return 2.0 * len(self.bond_pairs) / len(self.radius)


@dataclass
class Run:
    test: str            # "in_axis" | "off_axis"
    axis: str            # load axis
    angle_deg: float | None
    replicate: int
    world: World


@dataclass
class StudyOutcome:
    """The result JSON (dict) and the arrays behind it (for HDF5 and VTK)."""

    result: dict
    specimens: list[SpecimenData]
    runs: list[Run]
    run_results: list[WorldResult]


def resolve_device(name: str) -> str:
    """``auto`` → ``cuda`` when Warp sees a GPU, else ``cpu``."""
    import warp as wp

    wp.init()
    if name == "auto":
        return "cuda" if wp.is_cuda_available() else "cpu"
    if name.startswith("cuda") and not wp.is_cuda_available():
        raise SpecError([f"solver.device {name!r} asked for, but no CUDA device is available"])
    return name


def regular_bond_moduli(spec: StudySpec, bond_axis: np.ndarray) -> np.ndarray:
    y = spec.bonds.young_modulus
    return np.array([y.i, y.j, y.k])[bond_axis]


def _specimen_record(spec: StudySpec, replicate: int, position, radius, pairs, young, frame) -> SpecimenData:
    rb = spec.bonds.radius_ratio * 0.5 * (radius[pairs[:, 0]] + radius[pairs[:, 1]])
    volume = np.prod((position + radius[:, None]).max(0) - (position - radius[:, None]).min(0))
    vf = float(np.sum(4.0 / 3.0 * np.pi * radius**3) / volume)
    return SpecimenData(replicate, position, radius, pairs, rb, young, vf, frame)


def _bonds(spec: StudySpec, geometry: BondGeometry, young) -> BondModel:
    b = spec.bonds
    return bonds_from_geometry(geometry, young, poisson=b.poisson_ratio, damping=spec.solver.damping, model=b.model,
                               shear_coefficient=b.shear_coefficient)


def _geometry(spec: StudySpec, position, radius, pairs) -> BondGeometry:
    return bond_geometry(position, radius, pairs, spec.bonds.radius_ratio, spec.specimen.density)


def _world(spec: StudySpec, position, radius, bonds: BondModel, axis: int, frame) -> World:
    return World(position, radius, bonds, density=spec.specimen.density, axis=axis,
                 strain=spec.tests.strain, damping=spec.solver.damping, frame=frame)


def plan_regular(spec: StudySpec) -> tuple[list[SpecimenData], list[Run]]:
    sp = spec.specimen
    lat = cubic_lattice(sp.lattice_n(), sp.element_radius)
    young = regular_bond_moduli(spec, lat.bond_axis)
    specimens = [_specimen_record(spec, 0, lat.position, lat.radius, lat.bond_pairs, young, lat.frame)]
    bonds = _bonds(spec, _geometry(spec, lat.position, lat.radius, lat.bond_pairs), young)
    runs = [Run("in_axis", a, None, 0, _world(spec, lat.position, lat.radius, bonds, AXES.index(a), lat.frame))
            for a in spec.tests.in_axis]
    for angle in spec.tests.off_axis_deg:
        cut = rotated_cut_lattice(sp.size, sp.element_radius, angle, sp.cut)
        cut_bonds = _bonds(spec, _geometry(spec, cut.position, cut.radius, cut.bond_pairs),
                           regular_bond_moduli(spec, cut.bond_axis))
        runs.append(Run("off_axis", "x", float(angle), 0, _world(spec, cut.position, cut.radius, cut_bonds, 0, cut.frame)))
    return specimens, runs


def _packing_key(spec: StudySpec, replicate: int) -> tuple:
    """What a packing depends on: the specimen geometry and the seed."""
    sp = spec.specimen
    return (sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction, sp.coordination, sp.seed + replicate)


def packed_specimen(spec: StudySpec, replicate: int, device: str = "cpu", cancelled=None,
                    packings: dict | None = None) -> SpecimenData:
    """Replicate ``replicate`` of a packed spec: packing from ``seed + replicate``, bond moduli at 0 deg.

    packings: optional cache of packings shared by the studies of a set (the
    packing depends on the geometry and seed only, not on the bonds)."""
    from kernels.packing import pack_specimen

    sp = spec.specimen
    key = _packing_key(spec, replicate)
    pk = packings.get(key) if packings is not None else None
    if pk is None:
        pk = pack_specimen(sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction,
                           sp.coordination, sp.seed + replicate, device=device, cancelled=cancelled)
        if packings is not None:
            packings[key] = pk
    rec = _specimen_record(spec, replicate, pk.position, pk.radius, pk.bond_pairs,
                           packed_bond_moduli(spec, pk.position, pk.bond_pairs, 0.0), np.eye(3))
    rec.volume_fraction, rec.reattached = pk.volume_fraction, pk.reattached
    return rec


def packed_bond_moduli(spec: StudySpec, position, pairs, angle_deg: float) -> np.ndarray:
    """Bond moduli [Pa] of the spec's law with the material frame rotated by ``angle_deg`` about Z."""
    from kernels.laws import direction_cosines, law_modulus

    b = spec.bonds
    branch = position[pairs[:, 1]] - position[pairs[:, 0]]
    e_b = (b.young_modulus.i, b.young_modulus.j, b.young_modulus.k)
    return law_modulus(direction_cosines(branch, rotation_z(angle_deg)), e_b, b.law)


def plan_packed(spec: StudySpec, device: str = "cpu", progress=None, cancelled=None,
                packings: dict | None = None) -> tuple[list[SpecimenData], list[Run]]:
    """Packings of every replicate and their runs; progress(fraction) after each packing.

    packings: optional cache shared by the studies of a set (packings, and the
    bond geometry of each, are computed once)."""
    cache = packings if packings is not None else {}
    specimens, runs = [], []
    for rep in range(spec.specimen.replicates):
        s = packed_specimen(spec, rep, device, cancelled, cache)
        if progress is not None:
            progress((rep + 1) / spec.specimen.replicates)
        specimens.append(s)
        key = ("geometry", *_packing_key(spec, rep), spec.bonds.radius_ratio, spec.specimen.density)
        if key not in cache:
            cache[key] = _geometry(spec, s.position, s.radius, s.bond_pairs)
        geometry = cache[key]
        bonds = _bonds(spec, geometry, s.bond_young_modulus)
        for a in spec.tests.in_axis:
            runs.append(Run("in_axis", a, None, rep, _world(spec, s.position, s.radius, bonds, AXES.index(a), np.eye(3))))
        for angle in spec.tests.off_axis_deg:
            young = packed_bond_moduli(spec, s.position, s.bond_pairs, angle)
            runs.append(Run("off_axis", "x", float(angle), rep,
                            _world(spec, s.position, s.radius, _bonds(spec, geometry, young), 0, rotation_z(angle))))
    return specimens, runs


def solver_options(spec: StudySpec) -> SolverOptions:
    s = spec.solver
    return SolverOptions(safety=s.safety, tolerance=s.tolerance, check_every=s.check_every,
                         load_periods=s.load_periods, max_steps=s.max_steps, precision=s.precision,
                         mass_damping=s.mass_damping, time_step=s.time_step,
                         local_damping=s.local_damping)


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
    import warp as wp

    return max(100_000, int(0.6 * wp.get_device(device).free_memory / BATCH_BYTES_PER_ELEMENT))


class LocalRunner:
    """Runs worlds in this process on ``device``, batched by ``max_batch_elements``
    (default ``batch_elements_for(device)``: on a GPU, as many as fit in memory),
    longest first (``duration_key``) so that finished worlds drop off the launches."""

    def __init__(self, device: str, max_batch_elements: int | None = None):
        self.device = device
        self.max_batch_elements = max_batch_elements or batch_elements_for(device)

    def run(self, worlds: list[World], options: SolverOptions, progress: Callable[[float], None],
            cancelled: Callable[[], bool] | None) -> list[WorldResult]:
        # longest first: finished worlds then sit at the end of the arrays, off the launches
        order = np.argsort([-duration_key(w) for w in worlds], kind="stable")
        groups = [[int(order[k]) for k in g] for g in batches([worlds[k] for k in order], self.max_batch_elements)]
        total = sum(len(w.radius) for w in worlds)
        results: list[WorldResult | None] = [None] * len(worlds)
        done = 0.0
        for group in groups:
            share = sum(len(worlds[k].radius) for k in group) / total
            batch = Batch([worlds[k] for k in group], options, device=self.device)
            for k, res in zip(group, batch.run(progress=lambda f, b=done, s=share: progress(b + s * f),
                                              cancelled=cancelled)):
                results[k] = res
            done += share
        return results


def run_study(
    spec: StudySpec,
    device: str | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    runner=None,
) -> StudyOutcome:
    """Run every test of ``spec``; progress(fraction, message) is called along the way.

    device: where specimens are packed and, without ``runner``, where the runs
    run; runner: an object with ``device`` and ``run(worlds, options,
    progress, cancelled)`` (default ``LocalRunner(device)``; the Ray executor
    passes its own).
    """
    return run_studies([spec], device, progress, cancelled, runner)[0]


def run_studies(
    specs: list[StudySpec],
    device: str | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    runner=None,
) -> list[StudyOutcome]:
    """Run a set of studies as one: every run of every study is a world of the
    same batches (studies with equal solver options; others run after), packings
    are shared between studies of equal specimen geometry. Returns one outcome
    per spec, each the same as ``run_study`` of that spec alone."""
    t0 = time.perf_counter()
    device = resolve_device(device or specs[0].solver.device)
    runner = runner or LocalRunner(device)
    report = progress or (lambda f, m: None)
    report(0.0, "building specimens")
    packings: dict = {}
    plans = []
    for k, spec in enumerate(specs):
        if spec.specimen.arrangement == "regular":
            plans.append(plan_regular(spec))
        else:
            plans.append(plan_packed(spec, device, lambda f, k=k: report(0.05 * (k + f) / len(specs), "packing"),
                                     cancelled, packings))
    n_runs = sum(len(runs) for _, runs in plans)
    report(0.05, f"{n_runs} runs on {runner.device}")
    t_run = time.perf_counter()
    results: list[list] = [[] for _ in specs]
    groups: dict[SolverOptions, list[int]] = {}
    for k, spec in enumerate(specs):
        groups.setdefault(solver_options(spec), []).append(k)
    finished = 0
    for options, members in groups.items():
        worlds = [run.world for k in members for run in plans[k][1]]
        share = len(worlds) / n_runs
        out = runner.run(worlds, options, lambda f, b=finished, s=share: report(0.05 + 0.95 * (b + s * f), "running"),
                         cancelled)
        for k in members:
            results[k], out = out[: len(plans[k][1])], out[len(plans[k][1]):]
        finished += share
    wall_run = time.perf_counter() - t_run
    wall = time.perf_counter() - t0
    outcomes = [StudyOutcome(summarize(spec, specimens, runs, res, runner.device, wall, wall_run), specimens, runs, res)
                for spec, (specimens, runs), res in zip(specs, plans, results)]
    report(1.0, "done")
    return outcomes


def summarize(spec: StudySpec, specimens, runs: list[Run], results: list[WorldResult],
              device: str, wall_s: float, wall_run: float) -> dict:
    """The contract's result dict from per-run results."""
    records = []
    for run, res in zip(runs, results):
        records.append({
            "test": run.test, "axis": run.axis, "angle_deg": run.angle_deg, "replicate": run.replicate,
            "E": res.E, "force": res.force, "strain": res.strain, "steps": res.steps,
            "kinetic_to_elastic": res.kinetic_to_elastic, "converged": res.converged,
            "status": ["running", "converged", "step budget exhausted", "diverged"][res.status],
            "poisson": {AXES[(AXES.index(run.axis) + 1 + k) % 3]: res.poisson[k] for k in range(2)},
            "dt": res.dt, "rotation_deg": res.rotation_deg, "elements": len(run.world.radius), "bonds": len(run.world.bonds.len0),
        })
    out: dict = {
        "spec": spec.model_dump(mode="json"),
        "specimens": [{"replicate": s.replicate, "elements": int(len(s.radius)), "bonds": int(len(s.bond_pairs)),
                       "volume_fraction": s.volume_fraction, "coordination": s.coordination,
                       "reattached_bonds": s.reattached} for s in specimens],
        "in_axis": {},
        "runs": records,
    }
    for axis in spec.tests.in_axis:
        mine = [r for r in records if r["test"] == "in_axis" and r["axis"] == axis]
        values = [r["E"] for r in mine]
        e, sd = mean_std(values)
        poisson = {lat: mean_std([r["poisson"][lat] for r in mine])[0] for lat in mine[0]["poisson"]}
        out["in_axis"][axis] = {"E": e, "E_std": sd, "E_replicates": values, "poisson": poisson,
                                "converged": all(r["converged"] for r in mine)}
    if set(spec.tests.in_axis) == set(AXES):
        ratios = [anisotropy(*(r["E"] for r in sorted(
            (r for r in records if r["test"] == "in_axis" and r["replicate"] == rep), key=lambda r: AXES.index(r["axis"]))))
            for rep in range(len(specimens))]
        out["anisotropy"] = anisotropy(*(out["in_axis"][a]["E"] for a in AXES))
        if len(ratios) > 1:
            out["anisotropy"]["std"] = {k: mean_std([r[k] for r in ratios])[1] for k in ratios[0]}
    angles = spec.tests.off_axis_deg
    if angles:
        e_mean, e_std, per_rep = [], [], []
        for a in angles:
            values = [r["E"] for r in records if r["test"] == "off_axis" and r["angle_deg"] == a]
            m, s = mean_std(values)
            e_mean.append(m)
            e_std.append(s)
        off = {"angles_deg": list(angles), "E": e_mean, "E_std": e_std,
               "E_hankinson": None, "relative_error": None, "nrmse": None}
        if 0 in angles and 90 in angles:
            th = hankinson(angles, e_mean[angles.index(0)], e_mean[angles.index(90)])
            off["E_hankinson"] = th.tolist()
            off["relative_error"] = relative_error(e_mean, th).tolist()
            off["nrmse"] = nrmse(angles, e_mean, th)
            for rep in range(len(specimens)):
                e_rep = [next(r["E"] for r in records if r["test"] == "off_axis" and r["angle_deg"] == a
                              and r["replicate"] == rep) for a in angles]
                th_rep = hankinson(angles, e_rep[angles.index(0)], e_rep[angles.index(90)])
                per_rep.append(nrmse(angles, e_rep, th_rep))
            if len(per_rep) > 1:
                off["nrmse_replicates"] = per_rep
            nu = out["in_axis"].get("x", {}).get("poisson", {}).get("y", 0.0)
            off["orthotropic_fit"] = orthotropic_fit(angles, e_mean, nu)
            off["hankinson_rmse"] = float(np.sqrt(np.mean((np.asarray(e_mean) - th) ** 2)))
        out["off_axis"] = off
    steps = max((r["steps"] for r in records), default=0)
    bond_steps = sum(r["steps"] * r["bonds"] for r in records)
    out["timing"] = {"wall_s": wall_s, "device": device, "steps": steps,
                     "bond_steps_per_s": bond_steps / wall_run if wall_run > 0 else 0.0}
    return out

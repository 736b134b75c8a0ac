"""The study driver: a validated spec in, the contract's result out.

Builds the specimens of a study, turns every requested test into a world,
runs all worlds together in as few batches as the element budget allows
(``max_batch_elements``), and reduces the per-run moduli to the contract's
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

from kernels.batch import Batch, SolverOptions, World, WorldResult
from kernels.bonds import build_bonds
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


def _world(spec: StudySpec, position, radius, pairs, young, axis: int, frame) -> World:
    b = spec.bonds
    bonds = build_bonds(position, radius, pairs, young, poisson=b.poisson_ratio, radius_ratio=b.radius_ratio,
                        density=spec.specimen.density, damping=spec.solver.damping, model=b.model,
                        shear_coefficient=b.shear_coefficient)
    return World(position, radius, bonds, density=spec.specimen.density, axis=axis,
                 strain=spec.tests.strain, damping=spec.solver.damping, frame=frame)


def plan_regular(spec: StudySpec) -> tuple[list[SpecimenData], list[Run]]:
    sp = spec.specimen
    lat = cubic_lattice(sp.lattice_n(), sp.element_radius)
    young = regular_bond_moduli(spec, lat.bond_axis)
    specimens = [_specimen_record(spec, 0, lat.position, lat.radius, lat.bond_pairs, young, lat.frame)]
    runs = [Run("in_axis", a, None, 0, _world(spec, lat.position, lat.radius, lat.bond_pairs, young, AXES.index(a), lat.frame))
            for a in spec.tests.in_axis]
    for angle in spec.tests.off_axis_deg:
        cut = rotated_cut_lattice(sp.size, sp.element_radius, angle, sp.cut)
        runs.append(Run("off_axis", "x", float(angle), 0,
                        _world(spec, cut.position, cut.radius, cut.bond_pairs,
                               regular_bond_moduli(spec, cut.bond_axis), 0, cut.frame)))
    return specimens, runs


def packed_specimen(spec: StudySpec, replicate: int, device: str = "cpu", cancelled=None) -> SpecimenData:
    """Replicate ``replicate`` of a packed spec: packing from ``seed + replicate``, bond moduli at 0 deg."""
    from kernels.packing import pack_specimen

    sp = spec.specimen
    pk = pack_specimen(sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction,
                       sp.coordination, sp.seed + replicate, device=device, cancelled=cancelled)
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


def plan_packed(spec: StudySpec, device: str = "cpu", progress=None, cancelled=None) -> tuple[list[SpecimenData], list[Run]]:
    """Packings of every replicate and their runs; progress(fraction) after each packing."""
    specimens, runs = [], []
    for rep in range(spec.specimen.replicates):
        s = packed_specimen(spec, rep, device, cancelled)
        if progress is not None:
            progress((rep + 1) / spec.specimen.replicates)
        specimens.append(s)
        for a in spec.tests.in_axis:
            runs.append(Run("in_axis", a, None, rep, _world(spec, s.position, s.radius, s.bond_pairs,
                                                            s.bond_young_modulus, AXES.index(a), np.eye(3))))
        for angle in spec.tests.off_axis_deg:
            young = packed_bond_moduli(spec, s.position, s.bond_pairs, angle)
            runs.append(Run("off_axis", "x", float(angle), rep,
                            _world(spec, s.position, s.radius, s.bond_pairs, young, 0, rotation_z(angle))))
    return specimens, runs


def solver_options(spec: StudySpec) -> SolverOptions:
    s = spec.solver
    return SolverOptions(safety=s.safety, tolerance=s.tolerance, check_every=s.check_every,
                         load_periods=s.load_periods, max_steps=s.max_steps, precision=s.precision,
                         mass_damping=s.mass_damping)


def batches(runs: list[Run], max_elements: int) -> list[list[int]]:
    """Split run indices into consecutive batches of at most ``max_elements`` elements."""
    out, current, count = [], [], 0
    for k, run in enumerate(runs):
        n = len(run.world.radius)
        if current and count + n > max_elements:
            out.append(current)
            current, count = [], 0
        current.append(k)
        count += n
    if current:
        out.append(current)
    return out


def run_study(
    spec: StudySpec,
    device: str | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    max_batch_elements: int = 2_000_000,
) -> StudyOutcome:
    """Run every test of ``spec``; progress(fraction, message) is called along the way."""
    t0 = time.perf_counter()
    device = resolve_device(device or spec.solver.device)
    report = progress or (lambda f, m: None)
    report(0.0, "building specimens")
    if spec.specimen.arrangement == "regular":
        specimens, runs = plan_regular(spec)
    else:
        specimens, runs = plan_packed(spec, device, lambda f: report(0.05 * f, "packing"), cancelled)
    report(0.05, f"{len(runs)} runs on {device}")

    groups = batches(runs, max_batch_elements)
    total_elems = sum(len(r.world.radius) for r in runs)
    results: list[WorldResult | None] = [None] * len(runs)
    done = 0
    t_run = time.perf_counter()
    for group in groups:
        share = sum(len(runs[k].world.radius) for k in group) / total_elems
        batch = Batch([runs[k].world for k in group], solver_options(spec), device=device)
        base = done

        def on_progress(f: float, base=base, share=share) -> None:
            report(0.05 + 0.95 * (base + share * f), "running")

        for k, res in zip(group, batch.run(progress=on_progress, cancelled=cancelled)):
            results[k] = res
        done += share
    wall_run = time.perf_counter() - t_run
    result = summarize(spec, specimens, runs, results, device, time.perf_counter() - t0, wall_run)
    report(1.0, "done")
    return StudyOutcome(result, specimens, runs, results)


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

"""``orthodem bench``: throughput of the kernels, memory traffic, time-to-answer.

Figures, per device and world count K (K copies of the paper's n = 21 regular
lattice, 26,460 bonds each, loaded along X):

- ``bond_kernel``: bond-steps/s of the bond force kernel alone;
- ``full_step``: bond-steps/s of whole steps (all four launches; a CUDA graph
  of ``--steps`` steps on GPU);
- ``bandwidth``: the bytes each kernel must move at least once per step (its
  bond and element arrays, ``traffic_bytes``) over its time, beside the
  device's peak (CUDA: memory clock x bus width from the driver; both: a
  plain device-to-device copy measured here, the bandwidth a kernel can reach
  in practice);
- ``stage_ms``: one launch of each stage of a step (``world_begin``,
  ``elem_predict``, ``bond_forces``, ``elem_correct``) and of a check's sums
  (``measure``), each repeated alone;
- ``answer``: wall time [s] to a certified answer of the complete in-axis X
  compression test of all K worlds (modules already compiled) with the
  default solver (preset ``converged``) and with the paper's literal method
  (preset ``paper``), their steps and E over the closed form.

``--packed`` measures the kernel figures on K copies of a paper-size packed
on-off specimen loaded along X instead (no time-to-answer).

``--sweep`` adds the time-to-answer of the paper's full sweep
(``service/study/sweep.py``: 1,253 runs read at 5 %) with the default solver
and where its stepping went (``Batch.launches``: bond-steps launched against
those of running worlds, the wall time of the tail);
``--sweep-replicates`` and ``--sweep-size`` shrink it for a CPU,
``--sweep-small-strain`` adds each run's small-strain read (2,506 runs).

``--certificate`` measures the numerical devices at paper size (docs/reference/cli.md#orthodem-bench):
the regular lattice (X, Y, Z and cuts at 30/45/60 deg) and ``--sweep-replicates``
packings of each law (X, Y, Z, 30/45/60 deg), each run with the default
solver, with a tight read (kinetic/elastic energy 1e-9, residual 1e-6, change
of E 1e-7) and with the paper preset, each at the test strain (5 %) and at
the small strain (0.1 %): the largest |E/E_tight - 1| of the default and of
the paper preset at each strain level, their steps and wall times. A run
whose tight read is below half its default read is counted as bifurcated, not
as a deviation: held far past its certificate, a perfect lattice compressed
5 % along its stiff chains leaves the unstable fundamental path by shear
microbuckling (its axial stress E_x eps exceeds its shear modulus;
docs/design/known-limits.md), a branch the default and the paper read do not reach.

``--search`` adds the wall time of a batched search (``service/study/search.py``)
at paper size: a packed on-off specimen searched for E_i/E_j = 11.1, E_i/E_k =
22.5 over every parameter, ``--search-popsize`` candidates x
``--search-replicates`` replicates x X, Y, Z per generation (one batch), for
``--search-generations`` generations, with the default solver: the first
generation (packing the replicates included), each later one, per candidate,
and the final run of the best candidate.

Timings synchronise the device before and after; the first launch of each
kernel (compilation, module load) is outside the timed region.
"""

from __future__ import annotations

import json
import ctypes
import os
import subprocess
import sys
import time

import numpy as np
import warp as wp

from orthodem.kernels import stages
from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.graphs import capture
from orthodem.kernels.lattice import cubic_lattice
from orthodem.kernels.tuning import bond_exchange
from orthodem.kernels.types import SolverOptions, World
from orthodem.paper import LAWS, PAPER_BOND_MODULI, PAPER_RADIUS
from orthodem.schemas.spec import parse_spec

from .calibrate import calibrate
from .driver import run_studies
from .runners import LocalRunner, ProcessRunner
from .solver import float32_gains
from .specimens import plan_packed
from .summary import stepped_once
from .sweep import paper_sweep

PAPER_E = np.array(PAPER_BOND_MODULI)


def paper_worlds(k: int, n: int) -> list[World]:
    lat = cubic_lattice(n, PAPER_RADIUS)
    bonds = build_bonds(lat.position, lat.radius, lat.bond_pairs, PAPER_E[lat.bond_axis])
    return [World(lat.position, lat.radius, bonds, axis=0) for _ in range(k)]


def packed_worlds(k: int, size: float = 0.01, device: str = "cpu") -> list[World]:
    """``k`` copies of the X test of one packed on-off specimen of side ``size`` [m] (the paper's packing,
    numbered in Z-order, rigid plates and the rotation constraint as in the sweep)."""

    spec = parse_spec({"name": "bench packed", "specimen": {"arrangement": "packed", "size": size},
                       "bonds": {"law": "on_off"}, "tests": {"in_axis": ["x"], "small_strain": None}})
    _, runs = plan_packed(spec, device)
    return [runs[0].world for _ in range(k)]


STAGES = ("world_begin", "elem_predict", "bond_forces", "elem_correct", "measure")


def stage_times(batch: Batch, steps: int, device: str) -> dict:
    """Wall time [ms] of one launch of each stage of a step (and of a check's sums), over ``steps`` launches
    (a CUDA graph of them on GPU). Each stage is repeated alone, so the state drifts: a timing, not a run."""
    m, d = batch.model, batch.data
    calls = {"world_begin": lambda: stages.world_begin(m, d), "elem_predict": lambda: stages.elem_predict(m, d),
             "bond_forces": lambda: stages.bond_forces(m, d), "elem_correct": lambda: stages.elem_correct(m, d, 0.5),
             "measure": lambda: stages.measure(m, d)}
    out = {}
    for name in STAGES:
        def repeat(call=calls[name]):
            for _ in range(steps):
                call()
        if m.device.is_cuda:
            graph = capture(m.device, repeat)
            out[name] = 1e3 * _timed(lambda: wp.capture_launch(graph), device) / steps
        else:
            out[name] = 1e3 * _timed(repeat, device) / steps
    return out


def traffic_bytes(scalar_bytes: int, n_bond: int, n_elem: int, exchange: str = "atomics") -> tuple[int, int]:
    """Bytes the bond stage and a whole step must move at least once (each array
    element read or written once; re-reads served by caches are not counted), for the
    bond loads' ``exchange`` (``tuning.BOND_EXCHANGE``).

    Bond stage: per bond the pair and world index (12 B) and ``len0, dir, ref,
    stiff, damp`` (14 scalars) read; per element the position, quaternion,
    velocity and angular velocity (13 scalars) read and its bond sums (6
    scalars) written. With ``"atomics"`` the sums are zeroed first and each
    atomic reads and writes them (12 scalars more); with ``"gather"`` the bond
    kernel writes three vec3 per bond and the gather reads them and two CSR
    entries per bond (8 B + 18 scalars a bond) and each element's row start (4 B).
    Step: the bond stage, plus ``elem_predict`` (per element 4 B + 33 scalars)
    and ``elem_correct`` (per element 12 B + 25 scalars, and the bond sums read,
    6 scalars).
    """
    s = scalar_bytes
    bond_stage = n_bond * (12 + 14 * s) + n_elem * (13 + 6) * s
    if exchange == "atomics":
        bond_stage += n_elem * 12 * s
    else:
        bond_stage += n_bond * (8 + 18 * s) + n_elem * 4
    step = bond_stage + n_elem * (4 + 33 * s) + n_elem * (12 + 31 * s)
    return bond_stage, step


def peak_bandwidth(device: str) -> float | None:
    """Nominal peak memory bandwidth [B/s] of a CUDA device (DDR: 2 x clock x bus width)."""
    if not device.startswith("cuda"):
        return None

    try:
        lib = ctypes.CDLL("libcuda.so.1")
        ordinal = wp.get_device(device).ordinal
        handle, clock, width = ctypes.c_int(), ctypes.c_int(), ctypes.c_int()
        lib.cuInit(0)
        lib.cuDeviceGet(ctypes.byref(handle), ordinal)
        lib.cuDeviceGetAttribute(ctypes.byref(clock), 36, handle)  # CU_DEVICE_ATTRIBUTE_MEMORY_CLOCK_RATE [kHz]
        lib.cuDeviceGetAttribute(ctypes.byref(width), 37, handle)  # CU_DEVICE_ATTRIBUTE_GLOBAL_MEMORY_BUS_WIDTH [bit]
    except (OSError, AttributeError):
        return None
    return 2.0 * clock.value * 1e3 * width.value / 8.0


def copy_bandwidth(device: str, megabytes: int = 1024) -> float:
    """Measured bandwidth [B/s] of a device-to-device copy (read + write counted)."""
    n = megabytes * 2**20 // 4
    src = wp.zeros(n, dtype=wp.float32, device=device)
    dst = wp.empty_like(src)
    wp.copy(dst, src)
    t = _timed(lambda: [wp.copy(dst, src) for _ in range(5)], device)
    return 2.0 * 5 * n * 4 / t


def _timed(fn, device) -> float:
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(device)
    return time.perf_counter() - t0


def kernel_precision(name: str, device: str) -> str:
    """The precision of the kernel figures: ``auto`` as the default solver picks it on ``device``
    for a spec within float32's limits (``solver.float32_gains``)."""

    if name != "auto":
        return name
    return "float32" if float32_gains(device) else "float64"


def measure(device: str, k: int, n: int, steps: int, answer: bool, precision: str = "float64",
            packed: list[World] | None = None) -> dict:
    """Kernel figures of ``k`` paper lattices of ``n`` per side (or of ``packed``: worlds of a packing)."""
    options = SolverOptions(precision=precision)
    batch = Batch(packed or paper_worlds(k, n), options, device=device)
    m, d = batch.model, batch.data
    batch.steps(2)  # compile and load every module

    def kernel_only():
        for _ in range(steps):
            stages.bond_forces(m, d)

    def full_steps():
        if m.device.is_cuda:
            graph = capture(m.device, lambda: batch.steps(steps))
            return _timed(lambda: wp.capture_launch(graph), device)
        return _timed(lambda: batch.steps(steps), device)

    t_kernel = _timed(kernel_only, device)
    t_step = full_steps()
    bytes_kernel, bytes_step = traffic_bytes(m.p.np_dtype().itemsize, m.n_bond, m.n_elem, m.bond_exchange)
    out = {
        "device": device, "worlds": k, "bonds": m.n_bond, "elements": m.n_elem, "precision": precision,
        "specimen": "packed" if packed else "regular", "stage_ms": stage_times(batch, steps, device),
        "bond_kernel_bond_steps_per_s": m.n_bond * steps / t_kernel,
        "full_step_bond_steps_per_s": m.n_bond * steps / t_step,
        "step_ms": 1e3 * t_step / steps,
        "bond_kernel_bandwidth": bytes_kernel * steps / t_kernel,
        "full_step_bandwidth": bytes_step * steps / t_step,
    }
    if answer and not packed:
        for label, preset in (("", "converged"), ("paper_", "paper")):
            t0 = time.perf_counter()
            fresh = Batch(paper_worlds(k, n), SolverOptions.preset(preset, precision=precision), device=device)
            res = fresh.run()
            wp.synchronize_device(device)
            out[f"answer_{label}s"] = time.perf_counter() - t0
            out[f"answer_{label}steps"] = max(r.steps for r in res)
            out[f"answer_{label}E_over_exact"] = float(np.mean([r.E for r in res]) / (PAPER_E[0] * np.pi / 4))
            out[f"answer_{label}converged"] = sum(bool(r.converged) for r in res)
    return out


def measure_processes(n: int, k: int, processes: int) -> dict:
    """CPU: bond-steps/s of ``k`` worlds (paper lattice, ``n`` per side, X) stepped to their certified
    answer in this process alone and in ``processes`` processes (``runners.ProcessRunner``), the same
    worlds and answers both ways. Timed in the order one, all, all, one, so that a drift of the
    machine's speed (docs/internals/study.md#timing-drift) weighs on both alike; each figure is
    the sum of its two runs."""


    worlds = paper_worlds(k, n)
    bonds = len(worlds[0].bonds.len0)
    out = {"device": "cpu", "cores": os.cpu_count(), "processes": processes, "worlds": k, "n": n,
           "one_s": 0.0, "all_s": 0.0}
    answers = {}
    for label in ("one", "all", "all", "one"):
        runner = LocalRunner("cpu") if label == "one" else ProcessRunner(["cpu"] * processes)
        t0 = time.perf_counter()
        res = runner.run(worlds, SolverOptions(), lambda f: None, None)
        out[f"{label}_s"] += time.perf_counter() - t0
        answers.setdefault(label, []).append([(r.E, r.steps) for r in res])
    for label in ("one", "all"):
        steps = sum(s for _, s in answers[label][0])
        out[f"{label}_bond_steps_per_s"] = 2 * steps * bonds / out[f"{label}_s"]
        out[f"{label}_s"] /= 2
    out["speedup"] = out["all_bond_steps_per_s"] / out["one_bond_steps_per_s"]
    out["same_answers"] = all(a == answers["one"][0] for a in answers["one"] + answers["all"])
    return out


def start_time() -> float:
    """Wall time [s] of a fresh Python process importing orthodem and initialising Warp."""

    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import warp; import orthodem.service.cli; warp.init()"], check=True,
                   capture_output=True)
    return time.perf_counter() - t0


def measure_sweep(device: str, replicates: int, size: float, precision: str = "float64",
                  small_strain: float | None = None, solver: dict | None = None) -> dict:
    """Wall time of the paper's full sweep as one set with the default solver (``solver``: fields
    overriding it), and its phases (``small_strain``: each run also read at that strain, twice the
    runs)."""

    specs = paper_sweep(replicates, size, {**(solver or {}), "device": device, "precision": precision}, small_strain)
    t0 = time.perf_counter()
    outcomes = run_studies(specs, device=device)
    wall = time.perf_counter() - t0
    results = [o.result.json_dict() for o in outcomes]
    runs = [r for res in results for r in res["runs"]]
    stepped = stepped_once(runs, [res for o in outcomes for res in o.run_results])
    phases = dict(results[0]["timing"]["phases"])
    phases["summary"] = wall - sum(phases.values())
    phases = {"start": start_time(), **phases}
    exchange = bond_exchange(device)
    moved = sum(traffic_bytes(4 if r["precision"] == "float32" else 8, r["steps"] * r["bonds"],
                              r["steps"] * r["elements"], exchange)[1] for r in stepped)
    precision = " + ".join(f"{sum(r['precision'] == p for r in runs)} {p}" for p in ("float32", "float64")
                           if any(r["precision"] == p for r in runs)) if precision == "auto" else precision
    return {"device": device, "sweep_runs": len(runs), "sweep_s": wall, "sweep_replicates": replicates,
            "sweep_size": size, "sweep_precision": precision, "sweep_converged": sum(r["converged"] for r in runs),
            "sweep_max_steps": max(r["steps"] for r in runs),
            "sweep_bond_steps": float(sum(r["steps"] * r["bonds"] for r in stepped)),
            "sweep_phases": phases, "sweep_step_bandwidth": moved / phases["stepping"],
            "sweep_launches": dict(results[0]["timing"].get("launches", {})),
            "sweep_processes": results[0]["timing"].get("processes", 1),
            "sweep_moduli": [r["E"] for r in runs], "sweep_steps": [r["steps"] for r in runs],
            "sweep_bonds": [r["bonds"] for r in runs]}


def format_sweep(row: dict, peak: float | None, copy: float) -> str:
    ph = row["sweep_phases"]
    ref, name = (peak, "peak") if peak else (copy, "copy")
    return (f"{row['device']:>6}  full sweep ({row['sweep_precision']}): {row['sweep_runs']} runs in "
            f"{row['sweep_s']:.1f} s + {ph['start']:.1f} s start ({row.get('sweep_processes', 1)} process(es); "
            f"{row['sweep_converged']} certified, at most "
            f"{row['sweep_max_steps']} steps, {row['sweep_bond_steps']:.3g} bond-steps)\n        phases [s]: "
            + ", ".join(f"{k} {v:.2f}" for k, v in ph.items())
            + f"\n        stepping moves {row['sweep_step_bandwidth'] / 1e9:.0f} GB/s, "
              f"{100 * row['sweep_step_bandwidth'] / ref:.0f} % of {name}" + format_launches(row.get("sweep_launches")))


def format_launches(launches: dict | None) -> str:
    """Where stepping went (``Batch.launches``): launched against running bond-steps, and the tail."""
    if not launches or not launches.get("launched_bond_steps"):
        return ""
    launched, running = launches["launched_bond_steps"], launches["running_bond_steps"]
    return (f"\n        launches: {launched:.3g} bond-steps launched for {running:.3g} running "
            f"({100 * running / launched:.0f} %); {launches['tail_s']:.2f} s in chunks with under half "
            f"the batch's bonds running")


def measure_search(device: str, size: float, replicates: int, popsize: int, generations: int) -> dict:
    """Wall times of a batched search at ``size`` [m] (module docstring): per generation and per candidate."""
    target = {"name": "bench search", "specimen": {"size": size, "replicates": replicates},
              "bonds": {"law": "on_off", "target": {"Ei_Ej": 11.1, "Ei_Ek": 22.5}},
              "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [], "small_strain": None},
              "solver": {"device": device}, "tolerance": 1e-4,
              "search": {"popsize": popsize, "budget": popsize * generations}}
    t0 = time.perf_counter()
    answer = calibrate(target, device=device).json_dict()
    wall = time.perf_counter() - t0
    walls = [h["wall_s"] for h in answer["history"]]
    later = float(np.mean(walls[1:])) if len(walls) > 1 else walls[0]
    study = answer["study"]
    return {"device": device, "search_size": size, "search_replicates": replicates, "search_popsize": popsize,
            "search_generations": len(walls), "search_worlds": popsize * replicates * 3,
            "search_elements": study["specimens"][0]["elements"], "search_s": wall,
            "search_first_generation_s": walls[0], "search_generation_s": later,
            "search_candidate_s": later / popsize, "search_final_s": answer["timing"]["wall_s"] - sum(walls),
            "search_max_steps": max(r["steps"] for r in study["runs"]),
            "search_unconverged": answer["unconverged_runs"], "search_best": answer["objective"]}


def format_search(r: dict) -> str:
    return (f"{r['device']:>6}  search: {r['search_generations']} generations x {r['search_popsize']} candidates x "
            f"{r['search_replicates']} replicates ({r['search_worlds']} worlds of {r['search_elements']} elements "
            f"a generation) in {r['search_s']:.1f} s: first generation {r['search_first_generation_s']:.1f} s "
            f"(packing included), then {r['search_generation_s']:.2f} s per generation, "
            f"{r['search_candidate_s']:.3f} s per candidate; final run {r['search_final_s']:.1f} s; "
            f"{r['search_unconverged']} run(s) unconverged")


def main(args) -> int:
    wp.init()
    devices = args.device or (["cpu"] + (["cuda"] if wp.is_cuda_available() else []))
    worlds = [int(x) for x in args.worlds.split(",")]
    rows = []
    for device in devices:
        peak, copy = peak_bandwidth(device), copy_bandwidth(device, 1024 if device.startswith("cuda") else 256)
        print(f"{device:>6}  copy bandwidth {copy / 1e9:.0f} GB/s" + (f", peak {peak / 1e9:.0f} GB/s" if peak else ""))
        packing = packed_worlds(1, device=device) if getattr(args, "packed", False) else None
        for k in ([1] if device == "cpu" else worlds):
            row = measure(device, k, args.n, args.steps, not args.skip_answer,
                          kernel_precision(args.precision, device), packing and packing * k)
            row.update(copy_bandwidth=copy, peak_bandwidth=peak)
            rows.append(row)
            print(format_row(row), flush=True)
        if device == "cpu" and not args.skip_answer:
        
            # 8 paper-size worlds per core: a set above PARALLEL_MIN_BONDS, where the default runner uses processes
            row = measure_processes(args.n, 8 * (os.cpu_count() or 1), os.cpu_count() or 1)
            rows.append(row)
            print(f"{device:>6}  {row['worlds']} worlds to their answer: one process {row['one_bond_steps_per_s']:.3e} "
                  f"bond-steps/s ({row['one_s']:.1f} s), {row['processes']} processes "
                  f"{row['all_bond_steps_per_s']:.3e} ({row['all_s']:.1f} s): {row['speedup']:.2f}x, answers "
                  f"{'the same' if row['same_answers'] else 'DIFFER'}", flush=True)
        if getattr(args, "certificate", False):
            rows.append(measure_certificate(device, args.sweep_replicates, args.sweep_size,
                                             args.certificate_solvers.split(",")))
        if args.sweep:
            row = measure_sweep(device, args.sweep_replicates, args.sweep_size, args.precision,
                                getattr(args, "sweep_small_strain", None), getattr(args, "sweep_solver", None))
            rows.append(row)
            print(format_sweep(row, peak, copy), flush=True)
        if getattr(args, "search", False):
            row = measure_search(device, args.search_size, args.search_replicates, args.search_popsize,
                                 args.search_generations)
            rows.append(row)
            print(format_search(row), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


def format_row(r: dict) -> str:
    ref = r["peak_bandwidth"] or r["copy_bandwidth"]
    s = (f"{r['device']:>6}  K={r['worlds']:<3d} {r.get('specimen', 'regular')} bonds={r['bonds']:<8d} "
         f"{r['precision']}  "
         f"bond kernel {r['bond_kernel_bond_steps_per_s']:.3e} bond-steps/s "
         f"({r['bond_kernel_bandwidth'] / 1e9:.0f} GB/s, {100 * r['bond_kernel_bandwidth'] / ref:.0f} % of "
         f"{'peak' if r['peak_bandwidth'] else 'copy'})   "
         f"full step {r['full_step_bond_steps_per_s']:.3e} bond-steps/s ({r['step_ms']:.3f} ms/step, "
         f"{r['full_step_bandwidth'] / 1e9:.0f} GB/s)")
    if "stage_ms" in r:
        s += "\n        one launch [ms]: " + ", ".join(f"{k} {v:.3f}" for k, v in r["stage_ms"].items())
    if "answer_s" in r:
        s += (f"\n        certified answer: default {r['answer_s']:.2f} s ({r['answer_steps']} steps, "
              f"E/exact {r['answer_E_over_exact']:.6f}, {r['answer_converged']}/{r['worlds']} certified), "
              f"paper preset {r['answer_paper_s']:.2f} s ({r['answer_paper_steps']} steps, "
              f"E/exact {r['answer_paper_E_over_exact']:.6f}, {r['answer_paper_converged']}/{r['worlds']} read)")
    return s


TIGHT = {"tolerance": 1e-9, "residual_tol": 1e-6, "e_change_tol": 1e-7}
"""The tight read of ``--certificate``: the default's devices, read far past its certificate."""


def certificate_specs(replicates: int, size: float) -> list:
    """The ``--certificate`` set: the regular lattice and each law's packings, X/Y/Z and 30/45/60 deg."""

    tests = {"in_axis": ["x", "y", "z"], "off_axis_deg": [30, 45, 60], "small_strain": 0.001}
    specs = [{"name": "regular", "specimen": {"arrangement": "regular", "size": size}, "tests": tests}]
    specs += [{"name": f"packed {law}", "specimen": {"arrangement": "packed", "size": size, "replicates": replicates},
               "bonds": {"law": law}, "tests": tests} for law in LAWS]
    return [parse_spec(s) for s in specs]


def measure_certificate(device: str, replicates: int, size: float, solvers=("default", "paper")) -> dict:
    """``solvers`` (default and/or the paper preset) against the tight read on the ``--certificate`` set
    (the paper preset at paper size takes hours on a CPU: ``--certificate-solvers default`` there)."""

    specs = certificate_specs(replicates, size)
    out: dict = {"device": device, "certificate_size": size, "certificate_replicates": replicates}
    moduli = {}
    chosen = [("tight", TIGHT)] + [(k, v) for k, v in (("default", {}), ("paper", {"preset": "paper"})) if k in solvers]
    for label, solver in chosen:
        run_specs = [s.model_copy(update={"solver": s.solver.model_validate({**solver, "device": device})})
                     for s in specs]
        t0 = time.perf_counter()
        outcomes = run_studies(run_specs, device=device)
        runs = [(s.name, r) for s, o in zip(run_specs, outcomes) for r in o.result.json_dict()["runs"]]
        out[f"{label}_s"] = time.perf_counter() - t0
        out[f"{label}_steps"] = int(sum(r["steps"] for _, r in runs))
        out[f"{label}_max_steps"] = int(max(r["steps"] for _, r in runs))
        out[f"{label}_certified"] = int(sum(r["converged"] for _, r in runs))
        out["runs"] = len(runs)
        moduli[label] = {(name, r["strain_level"], r["test"], r["axis"], r["angle_deg"], r["replicate"]): r["E"]
                         for name, r in runs}
        if label != "tight":
            _certificate_deviations(out, moduli, label)
            print(format_certificate(out, [label]), flush=True)
    return out


def _certificate_deviations(out: dict, moduli: dict, label: str) -> None:
    """``label``'s largest and mean |E/E_tight - 1| at each strain level, and its bifurcated runs."""
    tight = moduli["tight"]
    for level in ("test", "small"):
        keys = [k for k in tight if k[1] == level and tight[k] and moduli[label].get(k)]
        split = [k for k in keys if tight[k] < 0.5 * moduli[label][k]]
        dev = [(abs(moduli[label][k] / tight[k] - 1.0), k) for k in keys if k not in split]
        worst = max(dev)
        out[f"{label}_{level}_max_dev"] = worst[0]
        out[f"{label}_{level}_worst_run"] = " ".join(str(x) for x in worst[1] if x is not None)
        out[f"{label}_{level}_mean_dev"] = float(np.mean([d for d, _ in dev]))
        out[f"{label}_{level}_bifurcated"] = [" ".join(str(x) for x in k if x is not None) for k in split]


def format_certificate(r: dict, labels=("default", "paper")) -> str:
    lines = [f"{r['device']:>6}  numerical devices, {r['runs']} runs (size {r['certificate_size']} m, "
             f"{r['certificate_replicates']} packings per law) against the tight read "
             f"({r['tight_steps']} steps, {r['tight_s']:.1f} s, {r['tight_certified']} certified)"]
    for label in labels:
        lines.append(f"        {label:8s} {r[f'{label}_steps']} steps (at most {r[f'{label}_max_steps']} per run), "
                     f"{r[f'{label}_s']:.1f} s, {r[f'{label}_certified']} of {r['runs']} certified")
        for level in ("test", "small"):
            split = r[f"{label}_{level}_bifurcated"]
            worst = 100 * r[f"{label}_{level}_max_dev"]
            lines.append(f"          at the {level} strain: max |E/E_tight - 1| {worst:.3f} % "
                         f"({r[f'{label}_{level}_worst_run']}), mean {100 * r[f'{label}_{level}_mean_dev']:.3f} %"
                         + (f"; bifurcated in the tight read: {', '.join(split)}" if split else ""))
    return "\n".join(lines)

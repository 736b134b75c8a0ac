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
- ``answer``: wall time [s] of the complete in-axis X compression test of all
  K worlds (modules already compiled) with the default solver, with
  ``time_step="power"`` and with the fast relaxation (``FAST_SOLVER``), their
  steps and E over the closed form.

``--sweep`` adds the time-to-answer of the paper's full sweep
(``service/sweep.py``: about 1,250 runs) with the fast relaxation;
``--sweep-replicates`` and ``--sweep-size`` shrink it for a CPU.

``--search`` adds the wall time of a batched search (``service/study/search.py``)
at paper size: a packed on-off specimen searched for E_i/E_j = 11.1, E_i/E_k =
22.5 over every parameter, ``--search-popsize`` candidates x
``--search-replicates`` replicates x X, Y, Z per generation (one batch), for
``--search-generations`` generations, with the fast relaxation: the first
generation (packing the replicates included), each later one, per candidate,
and the final run of the best candidate.

Timings synchronise the device before and after; the first launch of each
kernel (compilation, module load) is outside the timed region.
"""

from __future__ import annotations

import json
import time

import numpy as np
import warp as wp

from orthodem.kernels import stages
from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import cubic_lattice
from orthodem.kernels.types import SolverOptions, World
from orthodem.paper import PAPER_BOND_MODULI, PAPER_RADIUS
from orthodem.service.study.sweep import FAST_SOLVER

PAPER_E = np.array(PAPER_BOND_MODULI)


def paper_worlds(k: int, n: int) -> list[World]:
    lat = cubic_lattice(n, PAPER_RADIUS)
    bonds = build_bonds(lat.position, lat.radius, lat.bond_pairs, PAPER_E[lat.bond_axis])
    return [World(lat.position, lat.radius, bonds, axis=0) for _ in range(k)]


def traffic_bytes(scalar_bytes: int, n_bond: int, n_elem: int) -> tuple[int, int]:
    """Bytes the bond kernel and a whole step must move at least once (each array
    element read or written once; re-reads served by caches are not counted).

    Bond kernel: per bond the pair and world index (12 B), ``len0, dir, ref,
    stiff, damp`` (14 scalars) read and three vec3 written; per element the
    position, quaternion, velocity and angular velocity (13 scalars) read.
    Step: the bond kernel, plus ``elem_predict`` (per element 4 B + 33
    scalars) and ``elem_correct`` (per element 12 B + 25 scalars, per bond two
    CSR entries and the three results read, 8 B + 12 scalars).
    """
    s = scalar_bytes
    bond_kernel = n_bond * (12 + 23 * s) + n_elem * 13 * s
    step = bond_kernel + n_elem * (4 + 33 * s) + n_elem * (12 + 25 * s) + n_bond * (8 + 12 * s)
    return bond_kernel, step


def peak_bandwidth(device: str) -> float | None:
    """Nominal peak memory bandwidth [B/s] of a CUDA device (DDR: 2 x clock x bus width)."""
    if not device.startswith("cuda"):
        return None
    import ctypes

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


def measure(device: str, k: int, n: int, steps: int, answer: bool, precision: str = "float64") -> dict:
    options = SolverOptions(precision=precision)
    batch = Batch(paper_worlds(k, n), options, device=device)
    m, d = batch.model, batch.data
    batch.steps(2)  # compile and load every module

    def kernel_only():
        for _ in range(steps):
            stages.bond_forces(m, d)

    def full_steps():
        if m.device.is_cuda:
            with wp.ScopedCapture(device=m.device) as cap:
                batch.steps(steps)
            return _timed(lambda: wp.capture_launch(cap.graph), device)
        return _timed(lambda: batch.steps(steps), device)

    t_kernel = _timed(kernel_only, device)
    t_step = full_steps()
    bytes_kernel, bytes_step = traffic_bytes(m.p.np_dtype().itemsize, m.n_bond, m.n_elem)
    out = {
        "device": device, "worlds": k, "bonds": m.n_bond, "elements": m.n_elem, "precision": precision,
        "bond_kernel_bond_steps_per_s": m.n_bond * steps / t_kernel,
        "full_step_bond_steps_per_s": m.n_bond * steps / t_step,
        "step_ms": 1e3 * t_step / steps,
        "bond_kernel_bandwidth": bytes_kernel * steps / t_kernel,
        "full_step_bandwidth": bytes_step * steps / t_step,
    }
    if answer:
        for label, extra in (("", {}), ("power_", {"time_step": "power"}), ("fast_", FAST_SOLVER)):
            t0 = time.perf_counter()
            fresh = Batch(paper_worlds(k, n), SolverOptions(precision=precision, **extra), device=device)
            res = fresh.run()
            wp.synchronize_device(device)
            out[f"answer_{label}s"] = time.perf_counter() - t0
            out[f"answer_{label}steps"] = max(r.steps for r in res)
            out[f"answer_{label}E_over_exact"] = float(np.mean([r.E for r in res]) / (PAPER_E[0] * np.pi / 4))
    return out


def measure_sweep(device: str, replicates: int, size: float) -> dict:
    """Wall time of the paper's full sweep as one set, with the fast relaxation (``FAST_SOLVER``)."""
    from orthodem.service.study.driver import run_studies
    from orthodem.service.study.sweep import paper_sweep

    specs = paper_sweep(replicates, size, {"device": device, **FAST_SOLVER})
    t0 = time.perf_counter()
    outcomes = run_studies(specs, device=device)
    wall = time.perf_counter() - t0
    runs = [r for o in outcomes for r in o.result["runs"]]
    return {"device": device, "sweep_runs": len(runs), "sweep_s": wall, "sweep_replicates": replicates,
            "sweep_size": size, "sweep_converged": sum(r["converged"] for r in runs),
            "sweep_max_steps": max(r["steps"] for r in runs),
            "sweep_bond_steps": float(sum(r["steps"] * r["bonds"] for r in runs))}


def measure_search(device: str, size: float, replicates: int, popsize: int, generations: int) -> dict:
    """Wall times of a batched search at ``size`` [m] (module docstring): per generation and per candidate."""
    from orthodem.service.study.calibrate import calibrate

    target = {"name": "bench search", "specimen": {"size": size, "replicates": replicates},
              "bonds": {"law": "on_off", "target": {"Ei_Ej": 11.1, "Ei_Ek": 22.5}},
              "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [], "small_strain": None},
              "solver": {"device": device, **FAST_SOLVER}, "tolerance": 1e-4,
              "search": {"popsize": popsize, "budget": popsize * generations}}
    t0 = time.perf_counter()
    answer = calibrate(target, device=device)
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
        for k in ([1] if device == "cpu" else worlds):
            row = measure(device, k, args.n, args.steps, not args.skip_answer, args.precision)
            row.update(copy_bandwidth=copy, peak_bandwidth=peak)
            rows.append(row)
            print(format_row(row), flush=True)
        if args.sweep:
            row = measure_sweep(device, args.sweep_replicates, args.sweep_size)
            rows.append(row)
            print(f"{device:>6}  full sweep: {row['sweep_runs']} runs in {row['sweep_s']:.1f} s "
                  f"({row['sweep_converged']} converged, at most {row['sweep_max_steps']} steps, "
                  f"{row['sweep_bond_steps']:.3g} bond-steps)", flush=True)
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
    s = (f"{r['device']:>6}  K={r['worlds']:<3d} bonds={r['bonds']:<8d} {r['precision']}  "
         f"bond kernel {r['bond_kernel_bond_steps_per_s']:.3e} bond-steps/s "
         f"({r['bond_kernel_bandwidth'] / 1e9:.0f} GB/s, {100 * r['bond_kernel_bandwidth'] / ref:.0f} % of "
         f"{'peak' if r['peak_bandwidth'] else 'copy'})   "
         f"full step {r['full_step_bond_steps_per_s']:.3e} bond-steps/s ({r['step_ms']:.3f} ms/step, "
         f"{r['full_step_bandwidth'] / 1e9:.0f} GB/s)")
    if "answer_s" in r:
        s += (f"   answer {r['answer_s']:.2f} s ({r['answer_steps']} steps, E/exact {r['answer_E_over_exact']:.5f})"
              f", power step {r['answer_power_s']:.2f} s ({r['answer_power_steps']} steps, "
              f"E/exact {r['answer_power_E_over_exact']:.5f}), fast {r['answer_fast_s']:.2f} s "
              f"({r['answer_fast_steps']} steps, E/exact {r['answer_fast_E_over_exact']:.5f})")
    return s

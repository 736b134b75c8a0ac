"""``orthodem bench``: throughput of the kernels and time-to-answer of paper-size runs.

Figures, per device and world count K (K copies of the paper's n = 21 regular
lattice, 26,460 bonds each, loaded along X):

- ``bond_kernel``: bond-steps/s of the bond force kernel alone;
- ``full_step``: bond-steps/s of whole steps (all four launches; a CUDA graph
  of ``--steps`` steps on GPU);
- ``answer``: wall time [s] of the complete in-axis X compression test of all
  K worlds (modules already compiled), and its steps.

Timings synchronise the device before and after; the first launch of each
kernel (compilation, module load) is outside the timed region.
"""

from __future__ import annotations

import json
import time

import numpy as np
import warp as wp

from kernels.batch import Batch, SolverOptions, World
from kernels.beam import beam_kernels
from kernels.bonds import build_bonds
from kernels.lattice import cubic_lattice

PAPER_E = np.array([1.0e8, 5.0e6, 1.0e6])
PAPER_R = 2.381e-4


def paper_worlds(k: int, n: int) -> list[World]:
    lat = cubic_lattice(n, PAPER_R)
    bonds = build_bonds(lat.position, lat.radius, lat.bond_pairs, PAPER_E[lat.bond_axis])
    return [World(lat.position, lat.radius, bonds, axis=0) for _ in range(k)]


def _timed(fn, device) -> float:
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    fn()
    wp.synchronize_device(device)
    return time.perf_counter() - t0


def measure(device: str, k: int, n: int, steps: int, answer: bool, precision: str = "float32") -> dict:
    options = SolverOptions(precision=precision)
    batch = Batch(paper_worlds(k, n), options, device=device)
    bond_forces, _ = beam_kernels(batch.p)
    batch.steps(2)  # compile and load every module

    def kernel_only():
        for _ in range(steps):
            batch._bond_forces()

    def full_steps():
        if batch.device.is_cuda:
            with wp.ScopedCapture(device=batch.device) as cap:
                batch.steps(steps)
            t = _timed(lambda: wp.capture_launch(cap.graph), device)
            return t
        return _timed(lambda: batch.steps(steps), device)

    t_kernel = _timed(kernel_only, device)
    t_step = full_steps()
    out = {
        "device": device, "worlds": k, "bonds": batch.n_bond, "elements": batch.n_elem, "precision": precision,
        "bond_kernel_bond_steps_per_s": batch.n_bond * steps / t_kernel,
        "full_step_bond_steps_per_s": batch.n_bond * steps / t_step,
        "step_ms": 1e3 * t_step / steps,
    }
    if answer:
        fresh = Batch(paper_worlds(k, n), options, device=device)
        t0 = time.perf_counter()
        res = fresh.run()
        wp.synchronize_device(device)
        out["answer_s"] = time.perf_counter() - t0
        out["answer_steps"] = max(r.steps for r in res)
        out["answer_E_over_exact"] = float(np.mean([r.E for r in res]) / (PAPER_E[0] * np.pi / 4))
    return out


def main(args) -> int:
    wp.init()
    devices = args.device or (["cpu"] + (["cuda"] if wp.is_cuda_available() else []))
    worlds = [int(x) for x in args.worlds.split(",")]
    rows = []
    for device in devices:
        for k in ([1] if device == "cpu" else worlds):
            row = measure(device, k, args.n, args.steps, not args.skip_answer)
            rows.append(row)
            print(format_row(row), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


def format_row(r: dict) -> str:
    s = (f"{r['device']:>6}  K={r['worlds']:<3d} bonds={r['bonds']:<8d} "
         f"bond kernel {r['bond_kernel_bond_steps_per_s']:.3e} bond-steps/s   "
         f"full step {r['full_step_bond_steps_per_s']:.3e} bond-steps/s ({r['step_ms']:.3f} ms/step)")
    if "answer_s" in r:
        s += f"   answer {r['answer_s']:.2f} s ({r['answer_steps']} steps, E/exact {r['answer_E_over_exact']:.5f})"
    return s

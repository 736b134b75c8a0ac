"""Calibration: which bond moduli give the in-axis moduli I want? (docs/guides/calibration.md)

Regular arrangement: eq. (2) in closed form, checked by one run of X, Y, Z.
Packed arrangement: Newton iterations on the log-moduli, ``x = log E_b``,
``y = log E_measured`` (mean over replicates). Each iteration runs the current
point and three points perturbed by ``log(1.25)`` in one batch (worlds of the
same packings), builds the sensitivity matrix ``J = dy/dx`` by differences and
steps ``x += J^-1 (y* - y)``, the step limited to a factor 3 per modulus. It
stops when every modulus is within ``tolerance`` of its target. A target that
the law cannot reach (packed specimens saturate in anisotropy, the paper's
finding) ends after ``max_iterations`` or when the bond-moduli ratio passes
1e5, with the closest point met, the ratio out of reach and a suggestion.

A target file with a ``search`` block (any of the nine constants and the ratios
of in-axis moduli, over sections, bonding and moduli ratios) is answered by the
batched search of ``search.py`` instead.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from typing import Callable

import numpy as np

from orthodem.kernels.laws import in_axis_bond_moduli
from orthodem.schemas.result import CalibrationResult, with_finite_numbers
from orthodem.schemas.spec import CalibrationSpec, StudySpec, parse_calibration

from .driver import rerun_in_float64
from .runners import LocalRunner
from .search import certified, search
from .solver import resolve_device, run_precision, solver_options
from .specimens import (
    bond_model,
    geometry_of,
    packed_bond_moduli,
    packed_specimen,
    plan_regular,
    world_of,
)

KEYS = ("E_i", "E_j", "E_k")
STEP = np.log(1.25)
MAX_RATIO = 1e5


def parse_target(data: dict, max_elements: int | None = None) -> tuple[StudySpec, np.ndarray, float]:
    """The in-axis study of the target's specimen, the target moduli [Pa] (3,) and the tolerance
    (a target without a search block)."""
    return newton_target(parse_calibration(data, max_elements))


def newton_target(cal: CalibrationSpec) -> tuple[StudySpec, np.ndarray, float]:
    """What the calibration without a search block needs of ``cal``: its in-axis study, the target
    moduli [Pa] (3,) and the tolerance."""
    t = cal.bonds.target
    return cal.study(), np.array([t.E_i, t.E_j, t.E_k]), cal.tolerance


def _measure(spec: StudySpec, specimens, points: list[np.ndarray], runner, cancelled,
             tally: Counter) -> tuple[np.ndarray, int]:
    """Mean in-axis moduli (len(points), 3) [Pa] for bond moduli ``points``, all run together by ``runner``,
    and the number of runs that did not give a certified reading (their E is not used; an axis without a
    certified run makes the point's modulus NaN, which stops the iteration). ``tally`` counts the runs
    by the precision they stepped in, and those re-run in float64 (``"re-run"``)."""
    worlds, at_points = [], []
    geometry = [geometry_of(spec, sp.position, sp.radius, sp.bond_pairs) for sp in specimens]
    for e_b in points:
        s = spec.model_copy(deep=True)
        s.bonds.young_modulus.i, s.bonds.young_modulus.j, s.bonds.young_modulus.k = (float(v) for v in e_b)
        at_points.append(s)
        for sp, g in zip(specimens, geometry):
            young = packed_bond_moduli(s, sp.position, sp.bond_pairs) if spec.specimen.arrangement == "packed" \
                else np.asarray(e_b)[_lattice_axis(sp)]
            bonds = bond_model(s, g, young)
            worlds += [world_of(s, sp.position, sp.radius, bonds, a, np.eye(3)) for a in range(3)]
    # one precision for the points (driver.run_precision): float64 where any point needs it
    names = {run_precision(s, runner.device) for s in at_points}
    options = replace(solver_options(spec), precision="float64" if "float64" in names else "float32")
    res = runner.run(worlds, options, lambda f: None, cancelled)
    again = rerun_in_float64(runner, worlds, res, [spec.solver.precision == "auto"] * len(worlds), options,
                             cancelled, lambda f: None)
    tally[options.precision] += len(res) - len(again)
    tally["float64"] += len(again)
    tally["re-run"] += len(again)
    e = np.array([r.E if r.converged and r.E > 0 else np.nan for r in res]).reshape(len(points), len(specimens), 3)
    with np.errstate(all="ignore"):
        return np.nanmean(e, axis=1), sum(not r.converged for r in res)


def _lattice_axis(specimen) -> np.ndarray:
    d = specimen.position[specimen.bond_pairs[:, 1]] - specimen.position[specimen.bond_pairs[:, 0]]
    return np.argmax(np.abs(d), axis=1)


def _entry(e_b, achieved) -> dict:
    achieved = [float(a) if np.isfinite(a) else None for a in achieved]
    return {"bond_young_modulus": dict(zip("ijk", map(float, e_b))), "achieved": dict(zip(KEYS, achieved))}


def calibrate(data: dict, device: str | None = None, progress: Callable[[float, str], None] | None = None,
              cancelled: Callable[[], bool] | None = None, max_iterations: int = 8,
              max_elements: int | None = None, runner=None) -> CalibrationResult:
    """The calibration answer for the target file ``data``, strict: a number that is
    not finite (a run that diverged) is null, and ``warnings`` says where. A target with a
    ``search`` block is answered by the batched search (``search.py``).

    device: where specimens are packed and, without ``runner``, where the runs run;
    runner: what steps the batches (default ``LocalRunner(device)``; executors pass theirs)."""
    answer = _calibrate(data, device, progress, cancelled, max_iterations, max_elements, runner)
    return CalibrationResult.model_validate(with_finite_numbers(answer))


def _calibrate(data: dict, device, progress, cancelled, max_iterations: int, max_elements, runner) -> dict:
    cal = parse_calibration(data, max_elements)
    device = resolve_device(device or cal.solver.device)
    runner = runner or LocalRunner(device)
    report = progress or (lambda f, m: None)
    if cal.search is not None:
        return search(cal, device, runner, report, cancelled)
    spec, target, tol = newton_target(cal)
    tally: Counter = Counter()
    if spec.specimen.arrangement == "regular":
        e_b = np.array(in_axis_bond_moduli(tuple(target), spec.bonds.axis_radius_ratios()))
        specimens = plan_regular(spec, cancelled)[0]
        e, bad = _measure(spec, specimens, [e_b], runner, cancelled, tally)
        achieved = e[0]
        ok = bool(np.all(np.abs(achieved / target - 1) <= tol))
        report(1.0, "done")
        return certified({"reachable": ok, **_entry(e_b, achieved), "iterations": [_entry(e_b, achieved)],
                           "message": "" if ok else "the regular lattice missed the closed form (eq. 2): "
                                                    "check the solver settings"}, bad, tally)

    specimens = [packed_specimen(spec, r, device, cancelled) for r in range(spec.specimen.replicates)]
    x = np.log(target)
    y_star = np.log(target)
    iterations, best, bad = [], None, 0
    for it in range(max_iterations):
        report(it / max_iterations, f"iteration {it + 1}")
        points = [np.exp(x)] + [np.exp(x + STEP * np.eye(3)[m]) for m in range(3)]
        e, n_bad = _measure(spec, specimens, points, runner, cancelled, tally)
        bad += n_bad
        if not np.all(np.isfinite(e)):
            break
        iterations.append(_entry(points[0], e[0]))
        err = np.abs(e[0] / target - 1)
        if best is None or err.max() < best[2].max():
            best = (points[0], e[0], err)
        if err.max() <= tol:
            report(1.0, "done")
            return certified({"reachable": True, **_entry(points[0], e[0]), "iterations": iterations,
                               "message": ""}, bad, tally)
        y = np.log(e)
        jac = (y[1:] - y[0]).T / STEP          # J[a, m] = d log E_a / d log E_bm
        try:
            dx = np.linalg.solve(jac, y_star - y[0])
        except np.linalg.LinAlgError:
            break
        x = x + np.clip(dx, -np.log(3.0), np.log(3.0))
        if np.exp(x.max() - x.min()) > MAX_RATIO:
            break
    if best is None:
        report(1.0, "done")
        return certified({"reachable": False, **_entry(np.exp(x), np.full(3, np.nan)), "iterations": iterations,
                           "message": "no certified reading of the starting point: see the warnings"}, bad, tally)
    e_b, achieved, err = best
    ratios = {"E_i/E_j": (0, 1), "E_i/E_k": (0, 2), "E_j/E_k": (1, 2)}
    miss = {name: (achieved[a] / achieved[b], target[a] / target[b]) for name, (a, b) in ratios.items()}
    worst = max(miss, key=lambda k: abs(np.log(miss[k][0] / miss[k][1])))
    got, want = miss[worst]
    report(1.0, "done")
    return certified({"reachable": False, **_entry(e_b, achieved), "iterations": iterations,
                       "message": (f"{worst} = {want:.3g} is out of reach of the packed arrangement with the "
                                   f"{spec.bonds.law} law (closest reached: {got:.3g}, moduli within "
                                   f"{100 * err.max():.1f} %); try another law, or the regular arrangement, whose "
                                   f"anisotropy is the bond moduli's own")}, bad, tally)

"""The result dict of a study (docs/reference/result.md) from its per-run results (docs/method.md §7).

Every run carries its certificate (docs/guides/studies.md#converged-by-default). A run
whose reading is not certified (step budget, divergence, no strain reading)
is marked and left out of every mean and ratio unless ``tests.keep_unconverged``
is set; the result's ``warnings`` say so, and say when a run turned bodily on
the plates by more than ``rotation_threshold`` (a free specimen: its rigid
rotation moved the reading). A figure that cannot be formed is ``null`` with
a ``*_reason`` beside it, never NaN and never E = 0 as an answer.

Runs at ``tests.small_strain`` (``strain_level: "small"``) give the moduli
``E_small_strain`` beside each modulus at the test's plate strain.
"""

from __future__ import annotations

import math

import numpy as np

from orthodem.kernels.types import Status, WorldResult
from orthodem.schemas.result import StudyResult, fully_set, with_finite_numbers
from orthodem.schemas.spec import StudySpec

from .analysis import anisotropy, hankinson, mean_std, nrmse, nrmse_undefined, orthotropic_fit, relative_error
from .constants import constants_summary
from .specimens import AXES, Run
from .stability import buckled, buckling_warnings, scatter_warnings

ROTATION_STRAIN_SHARE = 1e-3
"""A rigid rotation theta moves the strain regression along the load by theta^2 / 2 (second order,
``x0 (cos theta - 1)``): a run warns when that exceeds this share of its plate strain."""


def rotation_threshold(plate_strain: float) -> float:
    """Rigid rotation [deg] above which a run warns: ``theta^2 / 2 = 1e-3 x plate strain``."""
    return math.degrees(math.sqrt(2.0 * ROTATION_STRAIN_SHARE * plate_strain))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) and abs(x) < 1e299 else None


def run_record(run: Run, res: WorldResult) -> dict:
    """One run of the result: what it read and its certificate (a run read on a buckled branch,
    ``stability.buckled``, is not certified)."""
    status = Status(res.status)
    readable = status not in (Status.NO_STRAIN, Status.DIVERGED)
    if res.converged and run.test != "shear" and buckled(run.world, res):
        return {**_record(run, res, status, readable), "converged": False, "status": "buckled",
                "certificate": {**_certificate(res, status), "converged": False, "reason": "buckled"}}
    return _record(run, res, status, readable)


def _certificate(res: WorldResult, status: Status) -> dict:
    return {"converged": res.converged, "reason": status.reason, "kinetic_to_elastic": _finite(res.kinetic_to_elastic),
            "residual": _finite(res.residual), "e_change": _finite(res.e_change)}


def _record(run: Run, res: WorldResult, status: Status, readable: bool) -> dict:
    return {
        "test": run.test, "axis": run.axis, "angle_deg": run.angle_deg, "replicate": run.replicate,
        "plane": run.plane, "strain_level": run.level, "plate_strain": run.world.strain,
        "E": _finite(res.E) if readable else None, "force": _finite(res.force), "strain": _finite(res.strain),
        "steps": res.steps, "kinetic_to_elastic": _finite(res.kinetic_to_elastic), "converged": res.converged,
        "status": status.label,
        "certificate": _certificate(res, status),
        "rotation_deg": res.rotation_deg, "rigid_rotation_deg": [math.degrees(r) for r in res.rotation],
        "constraint_couple": list(res.couple), "rigid_work_share": res.rigid_work_share,
        "poisson": {AXES[(AXES.index(run.axis) + 1 + k) % 3]: None if run.test == "shear" else _finite(res.poisson[k])
                    for k in range(2)},
        "dt": res.dt, "elements": len(run.world.radius), "bonds": len(run.world.bonds.len0),
    }


def counts(e: float | None, converged: bool, keep: bool) -> bool:
    """Whether a run that read ``e`` [Pa] counts in the means: a positive reading, certified (or ``keep``)."""
    return e is not None and e > 0 and (converged or keep)


def _usable(record: dict, keep: bool) -> bool:
    return counts(record["E"], record["converged"], keep)


def _mean(records: list[dict], key=lambda r: r["E"]) -> tuple[float | None, float | None, list[float]]:
    values = [key(r) for r in records]
    if not values:
        return None, None, []
    m, s = mean_std(values)
    return m, s, values


def selected_runs(records, keep, level="test", **match) -> list[dict]:
    """The run records at strain ``level`` ("test" or "small") that count (certified, or ``keep``)
    and whose fields equal ``match`` (e.g. ``test="in_axis", axis="x"``)."""
    return [r for r in records if r["strain_level"] == level and _usable(r, keep)
            and all(r[k] == v for k, v in match.items())]


def in_axis_summary(spec: StudySpec, records: list[dict], keep: bool) -> dict:
    """Mean modulus, Poisson ratios and small-strain modulus of every tested axis."""
    out = {}
    for axis in spec.tests.in_axis:
        mine = [r for r in records if r["test"] == "in_axis" and r["axis"] == axis and r["strain_level"] == "test"]
        used = selected_runs(records, keep, test="in_axis", axis=axis)
        e, sd, values = _mean(used)
        entry = {"E": e, "E_std": sd, "E_replicates": values, "converged": all(r["converged"] for r in mine),
                 "replicates_left_out": sorted({r["replicate"] for r in mine} - {r["replicate"] for r in used})}
        if e is None:
            entry["E_reason"] = "no run of this axis gave a certified reading"
        lateral = [a for a in AXES if a != axis]
        entry["poisson"] = {a: _mean([r for r in used if r["poisson"][a] is not None],
                                     key=lambda r, a=a: r["poisson"][a])[0] for a in lateral}
        small = _mean(selected_runs(records, keep, "small", test="in_axis", axis=axis))
        if spec.tests.small_strain is not None:
            entry["E_small_strain"], entry["E_small_strain_std"] = small[0], small[1]
            entry["nonlinearity"] = e / small[0] - 1.0 if e and small[0] else None
        out[axis] = entry
    return out


def anisotropy_summary(in_axis: dict, records: list[dict], keep: bool) -> dict | None:
    """Degrees of anisotropy of the means, and their scatter over replicates with all three axes.

    Where a run is left out (uncertified), its replicate lacks that axis and the axes' means would
    cover different packings; the ratios are then those of the means over the replicates that have
    all three axes (paired), so that a stiffer or softer packing missing on one axis does not bias
    them. With every replicate complete these are the ``in_axis`` means; with none, those are used.
    """
    if any(in_axis[a]["E"] is None for a in AXES):
        return None
    by_rep: dict[int, dict] = {}
    for r in selected_runs(records, keep, test="in_axis"):
        by_rep.setdefault(r["replicate"], {})[r["axis"]] = r["E"]
    complete = [e for e in by_rep.values() if len(e) == 3]
    out = anisotropy(*(mean_std([e[a] for e in complete])[0] if complete else in_axis[a]["E"] for a in AXES))
    ratios = [anisotropy(*(e[a] for a in AXES)) for e in complete]
    if len(ratios) > 1:
        out["std"] = {k: mean_std([r[k] for r in ratios])[1] for k in ratios[0]}
    return out


def off_axis_summary(spec: StudySpec, records: list[dict], keep: bool, plane: str, nu: float | None) -> dict:
    """The off-axis curve of a material plane, its Hankinson reference, relative error, NRMSE and
    orthotropic fit (``nu``: the plane's in-axis Poisson ratio nu_ab)."""
    angles = spec.tests.planes()[plane]
    at = lambda level, a: selected_runs(records, keep, level, test="off_axis", plane=plane, angle_deg=float(a))  # noqa: E731
    curve = [_mean(at("test", a)) for a in angles]
    off = {"plane": plane, "angles_deg": angles, "E": [c[0] for c in curve], "E_std": [c[1] for c in curve],
           "E_hankinson": None, "relative_error": None, "nrmse": None}
    if spec.tests.small_strain is not None:
        off["E_small_strain"] = [_mean(at("small", a))[0] for a in angles]
    e = off["E"]
    if not (0 in angles and 90 in angles) or e[angles.index(0)] is None or e[angles.index(90)] is None:
        off["hankinson_reason"] = off["nrmse_reason"] = "the Hankinson reference needs a certified E at 0 and at 90 deg"
        return off
    if any(v is None for v in e):
        off["nrmse_reason"] = "an angle has no certified reading"
        return off
    th = hankinson(angles, e[angles.index(0)], e[angles.index(90)])
    off["E_hankinson"] = th.tolist()
    off["relative_error"] = relative_error(e, th).tolist()
    off["nrmse"] = nrmse(angles, e, th)
    if off["nrmse"] is None:
        off["nrmse_reason"] = nrmse_undefined(angles, e)
    off["hankinson_rmse"] = float(np.sqrt(np.mean((np.asarray(e) - th) ** 2)))
    off["orthotropic_fit"] = orthotropic_fit(angles, e, nu or 0.0)
    return off


def shear_summary(spec: StudySpec, records: list[dict], keep: bool) -> dict:
    """G [Pa] of every direct shear test's plane: mean, std and replicates of the certified runs."""
    out = {}
    for plane in spec.tests.shear:
        g, sd, values = _mean(selected_runs(records, keep, test="shear", plane=plane))
        out[plane] = {"G": g, "G_std": sd, "G_replicates": values}
        if g is None:
            out[plane]["G_reason"] = "no shear test of this plane gave a certified reading"
    return out


NONLINEAR_WARN = 0.02
"""Relative gap between the test-strain and small-strain reads of a run above which a study warns."""


def study_warnings(spec: StudySpec, records: list[dict]) -> list[str]:
    """What a user must know about the numbers: uncertified runs, bodily turns."""
    out = []
    bad = [r for r in records if not r["converged"]]
    if bad:
        reasons = sorted({r["status"] for r in bad})
        what = "kept in the means (tests.keep_unconverged)" if spec.tests.keep_unconverged else \
            "left out of every mean and ratio"
        out.append(f"{len(bad)} of {len(records)} runs did not give a certified reading ({', '.join(reasons)}): "
                   f"{what}; see runs[].certificate")
    turned = [r for r in records if r["rotation_deg"] > rotation_threshold(r["plate_strain"])]
    if turned:
        worst = max(turned, key=lambda r: r["rotation_deg"])
        out.append(f"{len(turned)} run(s) turned bodily between the plates, up to {worst['rotation_deg']:.3g} deg "
                   f"({worst['test']} {worst['axis']} {worst['angle_deg'] or ''}); above "
                   f"{rotation_threshold(worst['plate_strain']):.2g} deg the turn moves the strain reading by more "
                   f"than 0.1 %: solver.rotation 'suppressed' removes this mechanism of the set-up")
    test_of = lambda r: (r["test"], r["axis"], r["angle_deg"], r["plane"], r["replicate"])  # noqa: E731
    small = {test_of(r): r["E"] for r in records if r["strain_level"] == "small" and r["converged"] and r["E"]}
    apart = [(abs(r["E"] / e - 1.0), r) for r in records if r["strain_level"] == "test" and r["converged"] and r["E"]
             and (e := small.get(test_of(r)))]
    apart = [(d, r) for d, r in apart if d > NONLINEAR_WARN]
    if apart:
        d, r = max(apart, key=lambda x: x[0])
        out.append(f"{len(apart)} run(s) read more than {100 * NONLINEAR_WARN:g} % apart at tests.strain and at "
                   f"tests.small_strain, up to {100 * d:.3g} % ({r['test']} {r['axis']} {r['angle_deg'] or ''}): the "
                   f"test is not linear at {r['plate_strain']:g} strain (geometric nonlinearity, a jagged cut seating "
                   f"on the plates, or a lattice buckling past its shear modulus): report both "
                   f"(docs/guides/warnings.md)")
    return out


def stepped_once(records: list, results: list[WorldResult]) -> list:
    """The run records of the worlds stepped, one per ``WorldResult``: runs that share a world
    (``driver.distinct_worlds``) share one result object, stepped once, so their steps count once."""
    return list({id(res): r for r, res in zip(records, results)}.values())


def summarize(spec: StudySpec, specimens, runs: list[Run], results: list[WorldResult],
              device: str, wall_s: float, wall_run: float) -> StudyResult:
    """The study's result from its per-run results."""
    records = [run_record(run, res) for run, res in zip(runs, results)]
    keep = spec.tests.keep_unconverged
    out: dict = {
        "spec": fully_set(spec),  # the spec as given, defaults filled in
        "specimens": [{"replicate": s.replicate, "elements": int(len(s.radius)), "bonds": int(len(s.bond_pairs)),
                       "volume_fraction": s.volume_fraction, "coordination": s.coordination,
                       "reattached_bonds": s.reattached, "fabric": s.fabric} for s in specimens],
        "warnings": study_warnings(spec, records),
        "in_axis": in_axis_summary(spec, records, keep),
        "runs": records,
    }
    if set(spec.tests.in_axis) == set(AXES):
        out["anisotropy"] = anisotropy_summary(out["in_axis"], records, keep)
    planes = spec.tests.planes()
    if planes:
        out["off_axis_planes"] = {}
        for plane in planes:
            a, b = (AXES["ijk".index(c)] for c in plane)
            nu = out["in_axis"].get(a, {}).get("poisson", {}).get(b)
            out["off_axis_planes"][plane] = off_axis_summary(spec, records, keep, plane, nu)
        if "ij" in planes:
            out["off_axis"] = out["off_axis_planes"]["ij"]
    if spec.tests.shear:
        out["shear"] = shear_summary(spec, records, keep)
    out["warnings"] += buckling_warnings(spec, records, out.get("shear", {}))
    out["warnings"] += scatter_warnings(out["in_axis"], out.get("shear", {}))
    small = spec.tests.small_strain
    level, strain = ("test", spec.tests.strain) if small is None else ("small", small)
    out.update(constants_summary(out, selected_runs(records, keep, level, test="in_axis"), strain))
    steps = max((r["steps"] for r in records), default=0)
    bond_steps = sum(r["steps"] * r["bonds"] for r in stepped_once(records, results))
    out["timing"] = {"wall_s": wall_s, "device": device, "steps": steps,
                     "bond_steps_per_s": bond_steps / wall_run if wall_run > 0 else 0.0}
    return StudyResult.model_validate(with_finite_numbers(out))

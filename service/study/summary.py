"""The contract's result dict of a study from its per-run results (method.md §7).

A figure the data leave undefined is ``null`` with a reason beside it
(``nrmse_reason``, ...); a converged run whose reading is not a modulus
(``readings.py``) has ``E: null``, ``converged: false`` and the reason as its
status. A last pass replaces any non-finite number by ``null`` and says where
in ``warnings``, so the result is always strict JSON.
"""

from __future__ import annotations

import numpy as np

from orthodem.kernels.types import Status, WorldResult
from orthodem.schemas.result import with_finite_numbers
from orthodem.schemas.spec import StudySpec

from .analysis import anisotropy, hankinson, mean_std, nrmse, nrmse_undefined, orthotropic_fit, relative_error
from .readings import reading_problem
from .specimens import AXES, Run


def summarize(spec: StudySpec, specimens, runs: list[Run], results: list[WorldResult],
              device: str, wall_s: float, wall_run: float) -> dict:
    """The contract's result dict from per-run results."""
    records = []
    for run, res in zip(runs, results):
        problem = reading_problem(run.world, res) if res.converged else None
        poisson = {AXES[(AXES.index(run.axis) + 1 + k) % 3]: None if problem else res.poisson[k] for k in range(2)}
        records.append({
            "test": run.test, "axis": run.axis, "angle_deg": run.angle_deg, "replicate": run.replicate,
            "E": None if problem else res.E, "force": res.force, "strain": res.strain, "steps": res.steps,
            "kinetic_to_elastic": res.kinetic_to_elastic, "converged": res.converged and problem is None,
            "status": problem or Status(res.status).label, "poisson": poisson,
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
    if spec.tests.off_axis_deg:
        nu = out["in_axis"].get("x", {}).get("poisson", {}).get("y") or 0.0
        out["off_axis"] = off_axis(spec.tests.off_axis_deg, records, len(specimens), nu)
    steps = max((r["steps"] for r in records), default=0)
    bond_steps = sum(r["steps"] * r["bonds"] for r in records)
    out["timing"] = {"wall_s": wall_s, "device": device, "steps": steps,
                     "bond_steps_per_s": bond_steps / wall_run if wall_run > 0 else 0.0}
    return with_finite_numbers(out, [f"runs.{k} ({_label(r)}): {r['status']}" for k, r in enumerate(records)
                                     if r["E"] is None])


def _label(record: dict) -> str:
    angle = "" if record["angle_deg"] is None else f" {record['angle_deg']:g} deg"
    return f"{record['test']} {record['axis']}{angle}"


def _defined(angles, values) -> tuple[list[float], list[float]]:
    """The angles [deg] and moduli [Pa] where a modulus was read."""
    pairs = [(a, e) for a, e in zip(angles, values) if e is not None]
    return [a for a, _ in pairs], [e for _, e in pairs]


def _hankinson_nrmse(angles, values) -> float | None:
    """Eq. (12) of one off-axis curve against its own Hankinson reference (None where undefined)."""
    a, e = _defined(angles, values)
    if 0 not in a or 90 not in a:
        return None
    return nrmse(a, e, hankinson(a, e[a.index(0)], e[a.index(90)]))


def off_axis(angles: list[float], records: list[dict], replicates: int, nu: float) -> dict:
    """The ``off_axis`` block: mean curve, Hankinson reference (eq. 11), relative error (eq. 13),
    NRMSE (eq. 12) and orthotropic fit, each null with a reason where the data leave it undefined."""
    runs = [r for r in records if r["test"] == "off_axis"]
    stats = [mean_std([r["E"] for r in runs if r["angle_deg"] == a]) for a in angles]
    e_mean = [m for m, _ in stats]
    off = {"angles_deg": list(angles), "E": e_mean, "E_std": [s for _, s in stats],
           "E_hankinson": None, "relative_error": None, "nrmse": None}
    a_d, e_d = _defined(angles, e_mean)
    if 0 not in a_d or 90 not in a_d:
        off["nrmse_reason"] = off["hankinson_reason"] = "needs a modulus at 0 and at 90 deg among the angles"
        return off
    th = hankinson(angles, e_d[a_d.index(0)], e_d[a_d.index(90)])
    th_d = hankinson(a_d, e_d[a_d.index(0)], e_d[a_d.index(90)])
    off["E_hankinson"] = th.tolist()
    off["relative_error"] = [None if e is None else float(relative_error([e], [t])[0]) for e, t in zip(e_mean, th)]
    off["nrmse"] = nrmse(a_d, e_d, th_d)
    if off["nrmse"] is None:
        off["nrmse_reason"] = nrmse_undefined(a_d, e_d)
    if replicates > 1:
        off["nrmse_replicates"] = [_hankinson_nrmse(angles, [next(r["E"] for r in runs if r["angle_deg"] == a
                                                                  and r["replicate"] == rep) for a in angles])
                                   for rep in range(replicates)]
    fit = orthotropic_fit(a_d, e_d, nu)
    if fit["G"] is None:
        fit["reason"] = ("needs inner angles strictly between 0 and 90 deg" if fit["E_fit"] is None
                         else "the fitted shear compliance is not positive")
    off["orthotropic_fit"] = fit
    off["hankinson_rmse"] = float(np.sqrt(np.mean((np.asarray(e_d) - th_d) ** 2)))
    return off

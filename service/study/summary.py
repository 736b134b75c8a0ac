"""The contract's result dict of a study from its per-run results (method.md §7)."""

from __future__ import annotations

import numpy as np

from orthodem.kernels.types import Status, WorldResult
from orthodem.schemas.spec import StudySpec

from .analysis import anisotropy, hankinson, mean_std, nrmse, orthotropic_fit, relative_error
from .specimens import AXES, Run


def summarize(spec: StudySpec, specimens, runs: list[Run], results: list[WorldResult],
              device: str, wall_s: float, wall_run: float) -> dict:
    """The contract's result dict from per-run results."""
    records = []
    for run, res in zip(runs, results):
        records.append({
            "test": run.test, "axis": run.axis, "angle_deg": run.angle_deg, "replicate": run.replicate,
            "E": res.E, "force": res.force, "strain": res.strain, "steps": res.steps,
            "kinetic_to_elastic": res.kinetic_to_elastic, "converged": res.converged,
            "status": Status(res.status).label,
            "poisson": {AXES[(AXES.index(run.axis) + 1 + k) % 3]: res.poisson[k] for k in range(2)},
            "dt": res.dt, "rotation_deg": res.rotation_deg, "elements": len(run.world.radius), "bonds": len(run.world.bonds.len0),
        })
    out: dict = {
        "spec": spec.model_dump(mode="json"),
        "specimens": [{"replicate": s.replicate, "elements": int(len(s.radius)), "bonds": int(len(s.bond_pairs)),
                       "volume_fraction": s.volume_fraction, "coordination": s.coordination,
                       "reattached_bonds": s.reattached, "fabric": s.fabric} for s in specimens],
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

"""The batched search: which specimen reaches the target quantities? (docs/guides/calibration.md#the-search)

CMA-ES (the ``cma`` package, ask/tell) in the unit cube: parameter ``p`` of range
``[lo, hi]`` (``SEARCH_PARAMETERS``, ``search.ranges``) is ``u = log(p / lo) / log(hi / lo)``.
Every generation's ``popsize`` candidates, each with the spec's replicates, are one set of
studies run together (``run_studies``: one batch of worlds, as many as fit the device), with
only the tests the targets are read from; the packings' compactions are computed once and
shared by every generation (a change of bonding bias re-bonds, it does not re-compact), and
every candidate is read on the same packings (common random numbers).

Objective of a candidate whose readings (means over replicates) are ``a``, for targets ``t``
of weights ``w``:

    f = sum_m w_m r_m^2,   r_m = log(c a_m / t_m)  for moduli E_a, G_ab [Pa],
                           r_m = log(a_m / t_m)    for ratios Ea_Eb,
                           r_m = (a_m - t_m) / t_m  for Poisson ratios nu_ab

(a Poisson ratio may read <= 0, so its residual is relative, not logarithmic; near the target
both are the same). ``c`` is the common factor of every bond modulus: in linear elasticity
every modulus of the specimen scales with it and ratios and Poisson ratios do not change, so
the best ``c`` is the closed form ``log c = sum_moduli w log(t / a) / sum_moduli w`` (1 without
modulus targets), clipped so that the bond moduli stay within [1, 1e13] Pa. The search stops
when every target is within ``tolerance`` (relative), when the budget is spent or when CMA-ES
stops; the best candidate then runs once more with its bond moduli times ``c`` and the spec's
own tests, and that run's readings are the answer (``achieved``, std over the replicates).
"""

from __future__ import annotations

import math
import time
import warnings
from collections import Counter
from dataclasses import dataclass

import numpy as np

from orthodem.schemas.result import StudyResult

from orthodem.schemas.spec import (
    MODULUS_BOUNDS,
    TARGET_MODULI,
    TARGET_POISSON,
    TARGET_RATIOS,
    TARGET_SHEAR_RATIOS,
    Bonds,
    CalibrationSpec,
    Specimen,
    StudySpec,
    Tests,
)

from .analysis import mean_std
from .driver import run_studies
from .specimens import AXES, keep_compactions, poll
from .summary import counts

PENALTY = 1e6
"""Objective of a candidate without a certified reading of every target (CMA-ES ranks it last)."""
AT_BOUND = 0.02
"""A parameter within this share of its log range from an end is reported at its bound."""
SEARCH_SHARE = 0.95
"""Share of the progress bar of the generations; the final run takes the rest."""
MATERIAL = "ijk"


@dataclass
class Space:
    """The searched parameters ``names`` and their ranges ``lo``, ``hi`` (n,) [1], on a log scale."""

    names: list[str]
    lo: np.ndarray
    hi: np.ndarray

    def values(self, u) -> dict[str, float]:
        """Parameter values at unit-cube point ``u`` (n,)."""
        return dict(zip(self.names, map(float, self.lo * (self.hi / self.lo) ** np.clip(u, 0.0, 1.0))))

    def unit(self, values: dict[str, float]) -> np.ndarray:
        """The unit-cube point of ``values`` (a start outside a range is clipped to it)."""
        v = np.array([values[n] for n in self.names])
        return np.clip(np.log(v / self.lo) / np.log(self.hi / self.lo), 0.0, 1.0)

    def at_bounds(self, u) -> list[str]:
        """``"name at its lower bound 0.1"`` for every parameter within ``AT_BOUND`` of an end."""
        out = []
        for name, x, lo, hi in zip(self.names, u, self.lo, self.hi):
            if x <= AT_BOUND:
                out.append(f"{name} at its lower bound {lo:g}")
            elif x >= 1 - AT_BOUND:
                out.append(f"{name} at its upper bound {hi:g}")
        return out


def space_of(cal: CalibrationSpec) -> Space:
    s = cal.search
    lo, hi = zip(*(s.range_of(n) for n in s.parameters))
    return Space(list(s.parameters), np.array(lo), np.array(hi))


@dataclass
class Candidate:
    """One evaluated candidate: unit point ``u``, its parameter ``values``, objective ``f``, scale ``c``
    of the bond moduli, the scaled bond moduli ``e_b`` [Pa], readings ``achieved`` and their ``std``
    (moduli scaled by ``c``) and the count of runs without a certified reading."""

    u: np.ndarray
    values: dict[str, float]
    f: float
    scale: float
    e_b: dict[str, float]
    achieved: dict[str, float | None]
    std: dict[str, float | None]
    unconverged: int


def candidate_spec(cal: CalibrationSpec, values: dict[str, float], tests: Tests, scale: float = 1.0,
                   name: str | None = None) -> StudySpec:
    """The study of one candidate: the spec's start values with ``values`` (parameter -> value), its
    bond moduli times ``scale``, run with ``tests``."""
    v = {**cal.start_values(), **values}
    bonds = cal.bonds.model_dump(exclude={"target", "young_modulus"})
    bonds["young_modulus"] = bond_moduli(cal, values, scale)
    if any(n.startswith("radius_ratio.") for n in values):
        bonds["radius_ratio"] = {a: v[f"radius_ratio.{a}"] for a in MATERIAL}
    specimen = cal.specimen.model_dump()
    w_k = cal.specimen.bonding_bias.k
    specimen["bonding_bias"] = {"i": v["bonding_bias.i"] * w_k, "j": v["bonding_bias.j"] * w_k, "k": w_k}
    return StudySpec(name=name or cal.name, specimen=Specimen.model_validate(specimen),
                     bonds=Bonds.model_validate(bonds), tests=tests, solver=cal.solver)


def _per_replicate(result: StudyResult, keep: bool) -> dict[int, dict[str, float]]:
    """Every quantity of every replicate from a study result's certified runs at the test strain:
    E_a (in-axis), nu_ab (in-axis, lateral b) and G_ab (direct shear) [Pa or 1]."""
    out: dict[int, dict[str, float]] = {}
    for r in result.runs:
        if r.strain_level != "test" or not counts(r.E, r.converged, keep):
            continue
        rep = out.setdefault(r.replicate, {})
        if r.test == "in_axis":
            a = MATERIAL[AXES.index(r.axis)]
            rep[f"E_{a}"] = r.E
            for lateral, nu in r.poisson.items():
                if nu is not None:
                    rep[f"nu_{a}{MATERIAL[AXES.index(lateral)]}"] = nu
        elif r.test == "shear":
            rep[f"G_{r.plane}"] = r.E
    return out


def ratio_parts(name: str) -> tuple[str, str] | None:
    """The two quantities a ratio target divides: Ea_Eb -> (E_a, E_b), Gab_Ei -> (G_ab, E_i); None else."""
    if name in TARGET_RATIOS:
        return f"E_{name[1]}", f"E_{name[4]}"
    if name in TARGET_SHEAR_RATIOS:
        return f"G_{name[1:3]}", "E_i"
    return None


def readings(result: StudyResult, names, keep: bool = False) -> tuple[dict, dict]:
    """Mean and std over replicates of every quantity in ``names`` (None where unread): a ratio
    Ea_Eb is the ratio of the mean moduli, its std that of the replicates' ratios."""
    per = _per_replicate(result, keep)
    column = lambda key: [rep[key] for rep in per.values() if key in rep]  # noqa: E731
    mean, std = {}, {}
    for name in names:
        if (parts := ratio_parts(name)) is not None:   # Ea_Eb, or Gab_Ei: G_ab over E_i
            a, b = parts
            ea, eb = mean_std(column(a))[0], mean_std(column(b))[0]
            mean[name] = ea / eb if ea is not None and eb is not None else None
            std[name] = mean_std([rep[a] / rep[b] for rep in per.values() if a in rep and b in rep])[1]
        else:
            mean[name], std[name] = mean_std(column(name))
    return mean, std


def residual(name: str, target: float, value: float) -> float:
    """The term r of the objective (module docstring): log for moduli and ratios, relative for nu."""
    return (value - target) / target if name in TARGET_POISSON else math.log(value / target)


def score(targets: dict, weights: dict, achieved: dict, scale_range=(0.0, math.inf)) -> tuple[float, float]:
    """The objective f [1] of readings ``achieved`` (unscaled) and the factor c of the bond moduli
    that minimises it, within ``scale_range``; ``(PENALTY, 1)`` when a target has no reading."""
    if any(achieved.get(n) is None or (n not in TARGET_POISSON and achieved[n] <= 0) for n in targets):
        return PENALTY, 1.0
    w = {n: weights.get(n, 1.0) for n in targets}
    moduli = [n for n in targets if n in TARGET_MODULI]
    log_c = sum(w[n] * math.log(targets[n] / achieved[n]) for n in moduli) / sum(w[n] for n in moduli) \
        if moduli else 0.0
    c = min(max(math.exp(log_c), scale_range[0]), scale_range[1])
    scaled = with_scale(achieved, c)
    return sum(w[n] * residual(n, targets[n], scaled[n]) ** 2 for n in targets), c


def with_scale(quantities: dict, c: float) -> dict:
    """``quantities`` with the moduli (E, G) times ``c``: the readings of the bond moduli times ``c``."""
    return {n: (v * c if n in TARGET_MODULI and v is not None else v) for n, v in quantities.items()}


def bond_moduli(cal: CalibrationSpec, values: dict[str, float], scale: float = 1.0) -> dict[str, float]:
    """Bond moduli E_bi, E_bj, E_bk [Pa] of a candidate: ``bonds.young_modulus.k`` (default the paper's)
    times ``scale``, and the ratios of ``values`` (else the spec's)."""
    e_k = cal.start_moduli().k * scale
    v = {**cal.start_values(), **values}
    return {"i": v["young_modulus.i"] * e_k, "j": v["young_modulus.j"] * e_k, "k": e_k}


def evaluate(cal: CalibrationSpec, u, values: dict[str, float], result: StudyResult) -> Candidate:
    """A candidate from its study result: readings, objective and the best scale of its bond moduli."""
    targets = cal.bonds.target.given()
    mean, std = readings(result, targets, cal.tests.keep_unconverged)
    e_b = bond_moduli(cal, values, 1.0)
    scale_range = (MODULUS_BOUNDS[0] / min(e_b.values()), MODULUS_BOUNDS[1] / max(e_b.values()))
    f, c = score(targets, cal.search.weights, mean, scale_range)
    return Candidate(np.asarray(u), values, f, c, bond_moduli(cal, values, c), with_scale(mean, c),
                     with_scale(std, c), sum(not r.converged for r in result.runs))


def _cma(cal: CalibrationSpec, space: Space):
    """CMA-ES in the unit cube from the spec's start values, with the search block's settings. cma is
    imported here, by the one function that uses it: its import (scipy.stats) is about 1.1 s, which
    every process start would pay (a study, a sweep, the server) for the searches alone."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "could not import matplotlib": cma's plots are not used
        import cma  # noqa: PLC0415 (see the docstring)
    s = cal.search
    options = {"bounds": [0.0, 1.0], "popsize": s.popsize, "seed": s.seed, "verbose": -9}
    if len(space.names) == 1:
        options["maxstd"] = math.inf  # cma 4 fails to cap the step of a 1-D search within bounds
    return cma.CMAEvolutionStrategy(space.unit(cal.start_values()), s.sigma, options)


def _generation(cal: CalibrationSpec, space: Space, us, tests: Tests, g: int, run) -> list[Candidate]:
    """Evaluate the candidates at unit points ``us``: their studies run as one set by ``run(specs)``."""
    values = [space.values(u) for u in us]
    specs = [candidate_spec(cal, v, tests, name=f"{cal.name}: generation {g}, candidate {n + 1}")
             for n, v in enumerate(values)]
    return [evaluate(cal, u, v, o.result) for u, v, o in zip(us, values, run(specs))]


def within(cal: CalibrationSpec, achieved: dict) -> bool:
    """Whether every target is read within its tolerance (relative): ``search.tolerances``, else the
    calibration's ``tolerance``."""
    tolerances = cal.search.tolerances if cal.search is not None else {}
    return all(achieved.get(n) is not None and abs(achieved[n] / t - 1) <= tolerances.get(n, cal.tolerance)
               for n, t in cal.bonds.target.given().items())


def _history_entry(g: int, evaluations: int, best: Candidate, generation: list[Candidate], wall_s: float) -> dict:
    """One generation of ``history``: the best objective so far, the generation's mean and best, its
    candidates without a reading (``failed``), its runs without a certified reading and its wall time [s]."""
    read = [c.f for c in generation if c.f < PENALTY]
    return {"generation": g, "evaluations": evaluations, "best": best.f,
            "mean": float(np.mean(read)) if read else None, "generation_best": min(c.f for c in generation),
            "failed": len(generation) - len(read), "unconverged_runs": sum(c.unconverged for c in generation),
            "wall_s": wall_s, "best_parameters": best.values}


def search(cal: CalibrationSpec, device: str, runner, progress, cancelled=None) -> dict:
    """The search's answer for calibration ``cal`` (module docstring): generations run by ``runner``
    (specimens packed on ``device``); ``progress(fraction, message)`` after each generation and along
    its batch; ``cancelled()`` polled between generations and within them (InterruptedError)."""
    t0 = time.perf_counter()
    s, space, targets = cal.search, space_of(cal), cal.bonds.target.given()
    tests, es, generations = s.tests(targets, cal.tests), _cma(cal, space), s.budget // s.popsize
    cache: dict = {}
    bests, history, stopped = [], [], "budget"
    for g in range(1, generations + 1):
        poll(cancelled)
        message = f"generation {g}: best {bests[-1].f:.4g}" if bests else f"generation {g}"
        report = lambda f, m, g=g, message=message: progress(SEARCH_SHARE * (g - 1 + f) / generations, message)  # noqa: E731
        t_g, us = time.perf_counter(), es.ask()
        found = _generation(cal, space, us, tests, g,
                            lambda specs: run_studies(specs, device, report, cancelled, runner, packings=cache))
        es.tell(us, [c.f for c in found])
        bests.append(min(bests[-1:] + found, key=lambda c: c.f))
        history.append(_history_entry(g, g * s.popsize, bests[-1], found, time.perf_counter() - t_g))
        progress(SEARCH_SHARE * g / generations, f"generation {g}: best {bests[-1].f:.4g}")
        if any(n.startswith("bonding_bias.") for n in space.names):
            keep_compactions(cache)  # each candidate bonds anew: keep only what every generation shares
        if within(cal, bests[-1].achieved):
            stopped = "tolerance"
            break
        if es.stop():
            stopped = "CMA-ES: " + ", ".join(es.stop())
            break
    best = bests[-1]
    final = run_studies([candidate_spec(cal, best.values, cal.tests, best.scale, f"{cal.name}: best")], device,
                        lambda f, m: progress(SEARCH_SHARE + (1 - SEARCH_SHARE) * f / 2, "final run of the best candidate"),
                        cancelled, runner, packings=cache)[0].result
    fresh = validation(cal, best, device, runner, cancelled,
                       lambda f, m: progress(SEARCH_SHARE + (1 - SEARCH_SHARE) * (0.5 + f / 2), "fresh packings"))
    answer = _answer(cal, space, bests, final, history, stopped, fresh)
    answer["timing"] = {"wall_s": time.perf_counter() - t0, "device": runner.device}
    progress(1.0, "done")
    return answer


def validation(cal: CalibrationSpec, best: Candidate, device: str, runner, cancelled, progress) -> dict | None:
    """The best candidate read on ``search.validation.replicates`` packings whose seeds the search never
    saw (``specimen.seed + seed_offset`` on): mean, std, std of the mean and residual of every target,
    and whether each is within its tolerance there. None for a regular lattice (one specimen, no seed)."""
    if cal.specimen.arrangement != "packed":
        return None
    v = cal.search.validation
    spec = candidate_spec(cal, best.values, cal.tests, best.scale, f"{cal.name}: best, fresh packings")
    seed = cal.specimen.seed + v.seed_offset
    spec = spec.model_copy(update={"specimen": spec.specimen.model_copy(update={"seed": seed,
                                                                               "replicates": v.replicates})})
    result = run_studies([spec], device, progress, cancelled, runner)[0].result
    targets = cal.bonds.target.given()
    mean, std = readings(result, targets, cal.tests.keep_unconverged)
    counted = {n: len(_per_replicate_values(result, n, cal.tests.keep_unconverged)) for n in targets}
    return {"seeds": list(range(seed, seed + v.replicates)), "achieved": mean, "std": std,
            "std_of_mean": {n: (std[n] / math.sqrt(counted[n]) if std[n] is not None and counted[n] else None)
                            for n in targets},
            "residuals": {n: (mean[n] / t - 1 if mean[n] is not None else None) for n, t in targets.items()},
            "within_tolerance": within(cal, mean),
            "unconverged_runs": sum(not r.converged for r in result.runs)}


def _per_replicate_values(result: StudyResult, name: str, keep: bool) -> list[float]:
    """The replicates that read target ``name`` (both moduli of a ratio)."""
    per = _per_replicate(result, keep)
    if (parts := ratio_parts(name)) is not None:
        a, b = parts
        return [rep[a] / rep[b] for rep in per.values() if a in rep and b in rep]
    return [rep[name] for rep in per.values() if name in rep]


def _answer(cal: CalibrationSpec, space: Space, bests: list[Candidate], final: StudyResult, history: list[dict],
            stopped: str, fresh: dict | None = None) -> dict:
    """The answer (docs/reference/result.md#calibrationresult): the best candidate as its final run read
    it (see the module docstring), judged on the fresh packings where there are some (``validation``)."""
    best, targets = bests[-1], cal.bonds.target.given()
    achieved, std = readings(final, targets, cal.tests.keep_unconverged)
    notes = []
    if any(achieved[n] is None for n in targets):
        notes.append("the final run of the best candidate did not read every target: the search's readings are "
                     "reported")
        achieved, std = best.achieved, best.std
    elif (drift := max(abs(achieved[n] / best.achieved[n] - 1) for n in targets)) > cal.tolerance:
        notes.append(f"the final run of the best candidate (bond moduli scaled by {best.scale:.4g}) reads up to "
                     f"{100 * drift:.2g} % from the search's reading: the runs are not read within the tolerance")
    residuals = {n: (achieved[n] / t - 1 if achieved[n] is not None else None) for n, t in targets.items()}
    reachable = within(cal, achieved) if fresh is None else fresh["within_tolerance"]
    if fresh is not None and within(cal, achieved) and not reachable:
        notes.append(f"the best candidate meets the targets on the searched packings but not on "
                     f"{len(fresh['seeds'])} fresh ones (validation): the answer does not hold beyond its sample")
    answer = {
        "reachable": reachable, "parameters": best.values, "bond_young_modulus": best.e_b, "scale": best.scale,
        "targets": targets, "achieved": achieved, "achieved_std": std, "residuals": residuals,
        "objective": best.f, "evaluations": history[-1]["evaluations"], "generations": len(history),
        "stopped": stopped, "history": history,
        "iterations": [{"bond_young_modulus": b.e_b, "achieved": b.achieved} for b in bests],
        "message": "" if reachable else limits(cal, space, best, achieved, residuals, stopped),
        "constants": final.constants, "constants_std": final.constants_std, "cauchy_ratios": final.cauchy_ratios,
        "search": cal.search.model_dump(mode="json"), "study": final,
        **({"validation": fresh} if fresh is not None else {}),
    }
    unconverged = sum(h["unconverged_runs"] for h in history) + sum(not r.converged for r in final.runs) + \
        (fresh["unconverged_runs"] if fresh is not None else 0)
    answer = certified(answer, unconverged)
    answer["warnings"] += notes
    return answer


def certified(answer: dict, unconverged: int, tally: Counter | None = None) -> dict:
    """The answer with its ``warnings``, the count of runs without a certified reading and, from
    ``tally`` (``_measure``), the runs by the precision they stepped in (``runs_by_precision``)."""
    answer["unconverged_runs"] = unconverged
    answer["warnings"] = [f"{unconverged} run(s) did not give a certified reading and were left out"] \
        if unconverged else []
    if tally is not None:
        answer["runs_by_precision"] = {name: tally[name] for name in ("float32", "float64") if tally[name]}
        if tally["re-run"]:
            answer["warnings"].append(f"{tally['re-run']} run(s) did not certify in float32 and were re-run in "
                                      f"float64 (solver.precision 'auto')")
    return answer


def limits(cal: CalibrationSpec, space: Space, best: Candidate, achieved: dict, residuals: dict, stopped: str) -> str:
    """Why the targets are not met: the worst target, and which parameters sit at their bounds."""
    read = {n: r for n, r in residuals.items() if r is not None}
    if not read:
        return "no candidate gave a certified reading of the targets: see the warnings"
    worst = max(read, key=lambda n: abs(read[n]))
    text = (f"{worst} = {cal.bonds.target.given()[worst]:.4g} is not met by the {cal.specimen.arrangement} "
            f"arrangement with the {cal.bonds.law} law: the best candidate reads {achieved[worst]:.4g} "
            f"({100 * read[worst]:+.1f} %)")
    if len(read) < len(residuals):
        text += f"; unread: {', '.join(n for n, r in residuals.items() if r is None)}"
    at = space.at_bounds(best.u)
    if at:
        return text + "; at their bounds: " + ", ".join(at) + " (search.ranges can widen a range up to the " \
                                                               "parameter's widest)"
    if stopped == "budget":
        return text + "; no parameter is at a bound and the budget ran out: a larger search.budget may get closer"
    return text + f"; no parameter is at a bound and the search stopped ({stopped}): the target may lie beyond " \
                  f"this family of specimens"

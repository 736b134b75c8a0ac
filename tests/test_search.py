"""The batched search (contract.md, "Wider specimens and search"; README, "The search").

Known answers: on a regular lattice eq. (2) gives ``E_a = E_ba pi rho_a^2 / 4``, so ratios of
in-axis moduli are ratios of bond moduli and an absolute modulus fixes their scale; on a small
packing the search must beat the objective of its own start point, computed here from a plain
study of that point. Tiny specimens and budgets of a few generations keep the cost low.
"""

import json
import math
import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from orthodem.paper import PAPER_RADIUS as R
from orthodem.schemas.result import CalibrationResult, RunRecord, StudyResult
from orthodem.schemas.spec import SEARCH_PARAMETERS, SpecError, parse_calibration
from orthodem.service.api.app import create_app
from orthodem.service.cli import main
from orthodem.service.jobs.worker import Worker
from orthodem.service.settings import Settings
from orthodem.service.study.calibrate import calibrate
from orthodem.service.study.driver import run_study
from orthodem.service.study.search import candidate_spec, readings, score

FEW_TESTS = {"in_axis": ["x", "y", "z"], "off_axis_deg": [], "small_strain": None}


def lattice_search(**search) -> dict:
    """A 4^3 regular lattice from isotropic-ish bond moduli to E_i/E_j = 20, E_i/E_k = 100, E_i = 50 MPa,
    read at 0.05 % strain: every candidate of the ranges (E_bi / E_bk up to 1e3) then stays below its
    microbuckling stress (E_i strain / G_ik <= 0.67), so the lattice is read on its stable straight path
    (at 5 % one candidate, E_bi / E_bk = 466, left it and never came to rest)."""
    return {"name": "lattice", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
            "bonds": {"target": {"Ei_Ej": 20.0, "Ei_Ek": 100.0, "E_i": 5.0e7},
                      "young_modulus": {"i": 1.0e7, "j": 1.0e7, "k": 1.0e6}},
            "tests": {**FEW_TESTS, "strain": 5e-4}, "solver": {"device": "cpu"}, "tolerance": 0.01,
            "search": {"parameters": ["young_modulus.i", "young_modulus.j"], "popsize": 6, "budget": 300,
                       "ranges": {"young_modulus.i": [1.0, 1.0e3], "young_modulus.j": [1.0, 1.0e3]}, **search}}


def packed_search(**search) -> dict:
    """A 92-element hankinson packing, 2 replicates, from isotropic bonds to E_i/E_j = E_i/E_k = 2."""
    return {"name": "packed", "specimen": {"size": 0.002, "replicates": 2},
            "bonds": {"law": "hankinson", "target": {"Ei_Ej": 2.0, "Ei_Ek": 2.0},
                      "young_modulus": {"i": 1.0e6, "j": 1.0e6, "k": 1.0e6}},
            "tests": FEW_TESTS, "solver": {"device": "cpu"}, "tolerance": 0.01,
            "search": {"parameters": ["young_modulus.i", "young_modulus.j", "bonding_bias.i"], "popsize": 6,
                       "budget": 18, "ranges": {"young_modulus.i": [0.5, 100.0], "young_modulus.j": [0.5, 100.0]},
                       **search}}


def test_the_search_finds_eq2_on_a_regular_lattice():
    answer = calibrate(lattice_search()).json_dict()
    tol = 0.01
    assert answer["reachable"] is True and answer["stopped"] == "tolerance" and answer["message"] == ""
    p = answer["parameters"]
    assert set(p) == {"young_modulus.i", "young_modulus.j"}
    assert p["young_modulus.i"] / p["young_modulus.j"] == pytest.approx(20.0, rel=tol)   # E_bi / E_bj
    assert p["young_modulus.i"] == pytest.approx(100.0, rel=tol)                         # E_bi / E_bk
    e_b = answer["bond_young_modulus"]
    assert e_b["i"] == pytest.approx(5.0e7 * 4 / math.pi, rel=tol)                      # eq. 2, rho = 1
    assert e_b["i"] / e_b["k"] == pytest.approx(p["young_modulus.i"], rel=1e-12)
    a = answer["achieved"]
    assert a["Ei_Ej"] == pytest.approx(e_b["i"] / e_b["j"], rel=1e-3)                   # ratios of E = ratios of E_b
    assert a["Ei_Ek"] == pytest.approx(e_b["i"] / e_b["k"], rel=1e-3)
    assert a["E_i"] == pytest.approx(e_b["i"] * math.pi / 4, rel=1e-3)
    for name, target in {"Ei_Ej": 20.0, "Ei_Ek": 100.0, "E_i": 5.0e7}.items():
        assert abs(answer["residuals"][name]) <= tol and a[name] == pytest.approx(target, rel=tol)
    assert answer["achieved_std"] == {"Ei_Ej": 0.0, "Ei_Ek": 0.0, "E_i": 0.0}            # one lattice
    assert answer["evaluations"] == 6 * answer["generations"] and answer["unconverged_runs"] == 0
    json.dumps(answer, allow_nan=False)
    CalibrationResult.model_validate(answer)


def test_a_packed_search_beats_its_start_point_and_its_history_is_well_formed():
    data = packed_search()
    cal = parse_calibration(data)
    targets = {"Ei_Ej": 2.0, "Ei_Ek": 2.0}
    start = run_study(candidate_spec(cal, {}, cal.tests)).result.json_dict()["anisotropy"]            # the start, as a study
    f_start = sum(math.log(start[n] / t) ** 2 for n, t in targets.items())
    answer = calibrate(data).json_dict()
    assert answer["objective"] < 0.5 * f_start
    got = answer["achieved"]                                                               # the final run's reading
    assert answer["objective"] == pytest.approx(sum(math.log(got[n] / t) ** 2 for n, t in targets.items()), rel=1e-9)
    assert answer["residuals"] == {n: pytest.approx(got[n] / t - 1, rel=1e-12) for n, t in targets.items()}
    assert answer["targets"] == targets and set(answer["achieved_std"]) == set(targets)
    history = answer["history"]
    assert [h["generation"] for h in history] == list(range(1, len(history) + 1)) and len(history) == 3
    assert [h["evaluations"] for h in history] == [6, 12, 18]
    bests = [h["best"] for h in history]
    assert all(b2 <= b1 for b1, b2 in zip(bests, bests[1:])) and bests[-1] == answer["objective"]
    for h in history:
        assert h["generation_best"] >= h["best"] and (h["mean"] is None or h["mean"] >= h["generation_best"])
        lo, hi = SEARCH_PARAMETERS["bonding_bias.i"].default_range
        assert lo <= h["best_parameters"]["bonding_bias.i"] <= hi
        assert 0.5 <= h["best_parameters"]["young_modulus.i"] <= 100.0
    assert answer["reachable"] is False or not answer["message"]
    if not answer["reachable"]:
        assert "is not met" in answer["message"]
    assert len(answer["iterations"]) == 3 and set(answer["iterations"][0]["achieved"]) == set(targets)
    CalibrationResult.model_validate(answer)


def test_score_scales_the_bond_moduli_in_closed_form():
    # moduli scale with c, ratios and Poisson ratios do not: c = exp(weighted mean of log(t / a)) over the moduli
    targets = {"E_i": 2.0e7, "G_ij": 1.0e6, "Ei_Ej": 10.0, "nu_ij": 0.3}
    achieved = {"E_i": 1.0e7, "G_ij": 1.0e6, "Ei_Ej": 5.0, "nu_ij": 0.2}
    f, c = score(targets, {"E_i": 3.0}, achieved)
    assert c == pytest.approx(2.0 ** 0.75)
    expected = 3 * math.log(2 / c) ** 2 + math.log(1 / c) ** 2 + math.log(0.5) ** 2 + (0.2 / 0.3 - 1) ** 2
    assert f == pytest.approx(expected)
    assert score(targets, {}, {**achieved, "G_ij": None}) == (pytest.approx(1e6), 1.0)
    assert score(targets, {}, achieved, scale_range=(0.5, 1.2))[1] == 1.2


def test_readings_are_means_over_replicates_and_ratios_of_means():
    runs = [{"test": "in_axis", "axis": a, "replicate": rep, "strain_level": "test", "E": e, "converged": True,
             "poisson": {"y": 0.25, "z": 0.3} if a == "x" else {"x": 0.1, "z": 0.2}, "plane": None}
            for rep, (ex, ey) in enumerate([(4.0, 2.0), (6.0, 2.0)]) for a, e in (("x", ex), ("y", ey))]
    runs.append({"test": "shear", "axis": "x", "replicate": 0, "strain_level": "test", "E": 1.5, "converged": True,
                 "poisson": {"y": None, "z": None}, "plane": "ij"})
    result = StudyResult.model_construct(runs=[RunRecord.model_construct(**r) for r in runs])  # the fields read
    mean, std = readings(result, ["E_i", "Ei_Ej", "nu_ij", "G_ij", "E_k"])
    assert mean == {"E_i": 5.0, "Ei_Ej": 2.5, "nu_ij": 0.25, "G_ij": 1.5, "E_k": None}
    assert std["E_i"] == pytest.approx(np.std([4.0, 6.0], ddof=1))
    assert std["Ei_Ej"] == pytest.approx(np.std([2.0, 3.0], ddof=1))                      # of the ratios 2 and 3


REFUSED = [
    ({"bonds": {"target": {"E_L": 1.0e9}}}, "bonds.target.E_L is not a known field"),
    ({"bonds": {"target": {"Ei_Ej": 0.0}}}, "bonds.target.Ei_Ej must be > 0"),
    ({"bonds": {"target": {"nu_ij": -0.1}}}, "bonds.target.nu_ij must be > 0"),
    ({"bonds": {"target": {}}}, "bonds.target must name at least one of"),
    ({"search": {"weights": {"E_k": 2.0}}}, "search.weights.E_k weighs no target"),
    ({"search": {"weights": {"Ei_Ej": 0.0}}}, "search.weights.Ei_Ej must be > 0"),
    ({"bonds": {"target": {"G_ij": 1.0e6}}}, "bonds.target.G_ij needs a direct shear test: tests.shear must include"),
    ({"tests": {"in_axis": ["x", "z"], "off_axis_deg": []}}, "bonds.target.Ei_Ej needs tests.in_axis to include 'y'"),
    ({"search": {"parameters": ["bonding_bias.i"]}}, "search.parameters: bonding_bias.i applies to packed specimens"),
    ({"search": {"parameters": ["young_modulus.k"]}}, "search.parameters young_modulus.k is the scale"),
    ({"search": {"parameters": ["density"]}}, "search.parameters 'density' is not a search parameter"),
    ({"search": {"parameters": []}}, "search.parameters must have at least 1 values"),
    ({"search": {"budget": 0}}, "search.budget must be >= 1"),
    ({"search": {"budget": 5, "popsize": 6}}, "search.budget (5) must be >= search.popsize (6)"),
    ({"search": {"popsize": 1}}, "search.popsize must be >= 2"),
    ({"search": {"popsize": 2000}}, "search.popsize must be <= 1024"),
    ({"search": {"ranges": {"radius_ratio.i": [0.05, 1.0]}}}, "search.ranges.radius_ratio.i must be [min, max] with"),
    ({"search": {"ranges": {"young_modulus.i": [10.0, 1.0]}}}, "search.ranges.young_modulus.i must be [min, max]"),
    ({"search": {"ranges": {"radius_ratio.k": [0.2, 1.0]}, "parameters": ["radius_ratio.i"]}},
     "search.ranges.radius_ratio.k: radius_ratio.k is not searched"),
    ({"search": {"ranges": {"young_modulus.i": [1e-3, 1e4]}}},
     "search.ranges: the bond moduli E_bi, E_bj and E_bk may then differ by more than 1e+06"),
]


def _merged(patch: dict) -> dict:
    data = {"specimen": {"arrangement": "regular", "size": 4 * 2 * R}, "bonds": {"target": {"Ei_Ej": 2.0}},
            "search": {}, "solver": {"device": "cpu"}}
    for key, value in patch.items():
        data[key] = {**data[key], **value} if key != "tests" else value
    if "target" in patch.get("bonds", {}):
        data["bonds"] = patch["bonds"]
    return data


@pytest.mark.parametrize("patch, message", REFUSED, ids=[m[:40] for _, m in REFUSED])
def test_a_bad_search_is_refused_naming_the_field(patch, message):
    with pytest.raises(SpecError) as err:
        parse_calibration(_merged(patch))
    assert any(m.startswith(message) for m in err.value.messages), err.value.messages


def test_targets_beyond_e_need_a_search_block_and_a_start_point_needs_one_too():
    with pytest.raises(SpecError, match='bonds.target.Ei_Ej needs a "search" block'):
        parse_calibration({"bonds": {"target": {"Ei_Ej": 11.1}}})
    with pytest.raises(SpecError, match="bonds.target.E_k is required without a \"search\" block"):
        parse_calibration({"bonds": {"target": {"E_i": 1e7, "E_j": 1e6}}})
    with pytest.raises(SpecError, match="bonds.young_modulus .the start point of a search. applies only"):
        parse_calibration({"bonds": {"target": {"E_i": 1e7, "E_j": 1e6, "E_k": 1e6},
                                     "young_modulus": {"i": 1e6, "j": 1e6, "k": 1e6}}})


def test_defaults_are_every_parameter_that_applies_and_cma_es_population():
    regular = parse_calibration(_merged({})).search
    assert regular.parameters == ["young_modulus.i", "young_modulus.j", "radius_ratio.i", "radius_ratio.j",
                                  "radius_ratio.k"]
    assert regular.popsize == 4 + int(3 * math.log(5))
    packed = parse_calibration({"bonds": {"target": {"Ei_Ej": 2.0}}, "search": {}}).search
    assert packed.parameters == list(SEARCH_PARAMETERS) and packed.popsize == 4 + int(3 * math.log(7))
    again = parse_calibration(parse_calibration(_merged({})).model_dump(mode="json"))   # as a job stores it
    assert again.search == regular


def test_a_bad_search_exits_2_on_the_cli(tmp_path, capsys):
    path = tmp_path / "t.json"
    path.write_text(json.dumps(_merged({"search": {"popsize": 1}})))
    assert main(["calibrate", str(path)]) == 2
    assert "search.popsize must be >= 2" in capsys.readouterr().err


def test_the_cli_runs_a_search_and_writes_its_answer(tmp_path, capsys):
    path, out = tmp_path / "t.json", tmp_path / "a.json"
    path.write_text(json.dumps(lattice_search(budget=12)))
    code = main(["calibrate", str(path), "--out", str(out)])
    answer = json.loads(out.read_text())
    assert code == 0 and answer["generations"] == 2 and len(answer["history"]) == 2
    printed = capsys.readouterr().out
    assert "12 candidates in 2 generation(s)" in printed and "Ei_Ek" in printed


def test_a_cancelled_search_stops_within_seconds():
    stop, started, outcome = threading.Event(), threading.Event(), {}

    def work():
        try:
            calibrate(lattice_search(budget=6000),
                      progress=lambda f, m: started.set() if f > 0 else None, cancelled=stop.is_set)
        except BaseException as exc:  # noqa: BLE001 - the test looks at what it was
            outcome["error"] = exc

    thread = threading.Thread(target=work)
    thread.start()
    assert started.wait(60)
    time.sleep(0.5)
    stop.set()
    t0 = time.monotonic()
    thread.join(30)
    assert not thread.is_alive() and time.monotonic() - t0 < 5.0
    assert isinstance(outcome.get("error"), InterruptedError)


@pytest.fixture
def client(tmp_path):
    settings = Settings(data_dir=tmp_path, max_elements=50_000)
    with TestClient(create_app(settings)) as c:
        yield c, settings


def test_a_search_job_over_http_succeeds_with_its_history(client):
    c, settings = client
    bad = c.post("/v1/jobs", json={"kind": "calibration", **_merged({"search": {"budget": 0}})})
    assert bad.status_code == 422 and "search.budget must be >= 1" in bad.json()["detail"]
    job = c.post("/v1/jobs", json={"kind": "calibration", **lattice_search(budget=12)}).json()
    assert job["kind"] == "calibration"
    assert Worker(settings).run_one()
    done = c.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "succeeded", done
    result = c.get(f"/v1/jobs/{job['id']}/result").json()
    assert len(result["history"]) == 2 and result["history"][-1]["evaluations"] == 12
    assert set(result["achieved"]) == {"Ei_Ej", "Ei_Ek", "E_i"} and "young_modulus.i" in result["parameters"]


def test_a_search_job_cancelled_in_the_worker_stops_and_is_cancelled(tmp_path):
    settings = Settings(data_dir=tmp_path, heartbeat_s=0.2, lease_s=5, poll_s=0.1)
    worker = Worker(settings)
    job, _ = worker.queue.submit(parse_calibration(lattice_search(budget=6000)).model_dump(mode="json"), "search",
                                 kind="calibration")
    thread = threading.Thread(target=worker.run_one)
    thread.start()
    t0 = time.monotonic()
    while not worker.queue.get(job.id).message.startswith("generation 2") and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    assert worker.queue.get(job.id).message.startswith("generation 2")     # progress: "generation g: best r"
    worker.queue.cancel(job.id)
    t0 = time.monotonic()
    thread.join(30)
    assert not thread.is_alive() and time.monotonic() - t0 < 5.0
    assert worker.queue.get(job.id).status == "cancelled"


def test_the_python_api_runs_a_search():
    import orthodem

    found = orthodem.calibrate(lattice_search(budget=6), progress=False)
    assert set(found.parameters) == {"young_modulus.i", "young_modulus.j"}
    table = found.history()
    assert list(table["generation"]) == [1] and table["evaluations"].iloc[0] == 6

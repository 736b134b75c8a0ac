"""Fuzz the spec end to end (issue 14): every spec the API accepts ends ``succeeded`` with a finite,
strict-JSON result, or ``failed`` with a reason; never a 500, never E = 0 (or any non-positive E)
reported as a converged modulus. Refused specs are 422 naming a field.

Specimens are kept tiny (2-6 elements per side, a low element limit) and every run has a small
step budget, so an example takes about a second on one CPU core. Each field is drawn from the
edges of its range and, one time in 30, from just beyond an edge, so that about half the specs
are accepted and run (``pytest --hypothesis-show-statistics`` shows the split).
"""

import json
import math

from fastapi.testclient import TestClient
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

from orthodem.paper import PAPER_RADIUS as R
from orthodem.service.api.app import create_app
from orthodem.service.jobs.worker import Worker
from orthodem.service.settings import Settings


def mostly(valid: list, invalid: list) -> st.SearchStrategy:
    """One of ``valid`` (the edges of a field's range among them) or, about one time in 40, one of
    ``invalid`` (just beyond an edge): a spec of 20 fields is then accepted about half the time."""
    return st.sampled_from(valid * (80 // len(valid)) + invalid)


specimen = st.fixed_dictionaries({
    "arrangement": st.sampled_from(["regular", "packed"]),
    "per_side": mostly([4, 4.6, 5, 6], [2, 3, 3.9]),
    "element_radius": mostly([1e-6, R, 0.01, 1.0], [1e-7, 2.0, -1.0]),
    "radius_spread": mostly([0.0, 0.05, 0.5, 0.8], [0.81, -0.1]),
    "volume_fraction": mostly([0.5, 0.654, 0.74], [0.49, 0.75, 0.0]),
    "coordination": mostly([2.5, 4.53, 12.0], [2.4, 12.1]),
    "density": mostly([1e-2, 1000.0, 1e9], [0.009, 1.1e9, 0.0]),
    "seed": mostly([0, 1, 2**32 - 1], [2**32, -1]),
    "replicates": mostly([1, 2], [0, 101]),
})
bonds = st.fixed_dictionaries({
    "young_modulus": st.fixed_dictionaries({"i": mostly([1e6, 1e8, 1e12], [0.5, 2e13]),
                                            "j": mostly([1e6, 5e6], [0.0]), "k": mostly([1e6, 1e7], [-1.0])}),
    "poisson_ratio": mostly([-0.999, 0.0, 0.3, 0.499], [0.5, -1.0]),
    "radius_ratio": mostly([0.1, 1.0, 2.0], [0.09, 2.1]),
    "law": st.sampled_from(["on_off", "hankinson", "linear", "spherical"]),
    "model": st.sampled_from(["euler_bernoulli", "timoshenko"]),
})
tests = st.fixed_dictionaries({
    "in_axis": st.lists(st.sampled_from(["x", "y", "z"]), min_size=1, max_size=3),
    "off_axis_deg": st.lists(mostly([0.0, 10.0, 45.0, 90.0], [90.5, -1.0]), max_size=3),
    "strain": mostly([1e-6, 1e-3, 0.05, 0.2], [1e-7, 0.21]),
})
solver = st.fixed_dictionaries({
    "damping": mostly([0.0, 0.2, 1.0], [1.1]),
    "precision": st.sampled_from(["float64", "float32"]),
    "safety": mostly([0.1, 0.9, 1.0], [0.09, 1.01]),
    "tolerance": mostly([1e-12, 1e-4, 1e-2], [1e-13, 0.011]),
    "load_periods": mostly([1e-3, 3.0, 100.0], [101.0, 0.0]),
    "mass_damping": mostly([0.0, 0.5, 1.0], [2.0, 11.0]),
    "local_damping": mostly([0.0, 0.5, 0.99], [1.0]),
    "time_step": st.sampled_from(["power", "power", "bound"]),
    "start": st.sampled_from(["affine", "affine", "ramp"]),
    "max_steps": st.sampled_from([50, 500, 3000]),         # every run ends quickly, converged or not
})


def spec_of(sp: dict, b: dict, t: dict, s: dict) -> dict:
    sp = dict(sp)
    sp["size"] = 2 * sp["element_radius"] * sp.pop("per_side")
    return {"name": "fuzz", "specimen": sp, "bonds": b, "tests": t, "solver": {**s, "device": "cpu"}}


SETTINGS = None


def _settings(tmp_path_factory) -> Settings:
    global SETTINGS
    if SETTINGS is None:
        SETTINGS = Settings(data_dir=tmp_path_factory.mktemp("fuzz"), max_elements=300, max_job_elements=3000)
    return SETTINGS


def strict(text: str):
    return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(AssertionError(f"{c} in a result")))


def check_result(result: dict) -> None:
    for run in result["runs"]:
        e = run["E"]
        assert e is None or math.isfinite(e)
        if run["converged"]:
            assert e is not None and e > 0, run            # never E = 0 (or below) as a converged answer
        if e is None:
            assert not run["converged"] and run["status"]
    for axis in result["in_axis"].values():
        assert axis["E"] is None or axis["E"] > 0 or not axis["converged"]


@settings(max_examples=120, deadline=None, suppress_health_check=list(HealthCheck))
@given(specimen, bonds, tests, solver)
def test_every_accepted_spec_ends_with_a_finite_result_or_a_reason(tmp_path_factory, sp, b, t, s):
    cfg = _settings(tmp_path_factory)
    with TestClient(create_app(cfg), raise_server_exceptions=False) as c:
        r = c.post("/v1/jobs", content=json.dumps(spec_of(sp, b, t, s)), headers={"content-type": "application/json"})
        assert r.status_code in (202, 422), r.text
        if r.status_code == 422:
            event("refused")
            assert r.json()["code"] == "invalid_request"
            assert all(isinstance(m, str) and " " in m for m in r.json()["detail"]) and r.json()["detail"]
            return
        assert Worker(cfg).run_one()
        job = c.get(f"/v1/jobs/{r.json()['id']}").json()
        event(job["status"])
        assert job["status"] in ("succeeded", "failed"), job
        if job["status"] == "failed":
            note(job["error"])
            assert job["error"] and "Traceback" not in job["error"] + job["message"], job
            return
        got = c.get(f"/v1/jobs/{job['id']}/result")
        assert got.status_code == 200, got.text
        check_result(strict(got.text))
        assert c.get(f"/v1/jobs/{job['id']}/result.h5").status_code == 200

"""``POST /v1/estimate``: runs and elements counted as the planner makes them, seconds growing with
the work, refused as ``POST /v1/jobs`` refuses."""

import pytest
from fastapi.testclient import TestClient

from orthodem.paper import PAPER_RADIUS as R
from orthodem.schemas.spec import parse_spec
from orthodem.service.api.app import create_app
from orthodem.service.settings import Settings
from orthodem.service.study import study_cost

LATTICE = {"specimen": {"arrangement": "regular", "size": 6 * 2 * R},
           "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [], "small_strain": None}, "solver": {"device": "cpu"}}


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, device="cpu"))) as c:
        yield c


def test_runs_and_elements_are_the_planners(client):
    e = client.post("/v1/estimate", json=LATTICE).json()
    assert e["runs"] == 3 and e["elements"] == 6**3 and e["device"] == "cpu"
    packed = client.post("/v1/estimate", json={"specimen": {"size": 0.003, "replicates": 4},
                                               "tests": {"in_axis": ["x"], "off_axis_deg": [30]}}).json()
    assert packed["runs"] == 4 * 2 * 2            # 4 replicates x (X, 30 deg) x (test and small strain)


def test_seconds_grow_with_the_work_and_tell_a_quick_study_from_the_papers():
    one = study_cost(parse_spec({**LATTICE}), "cpu")
    more = study_cost(parse_spec({**LATTICE, "tests": {**LATTICE["tests"], "off_axis_deg": [30, 60]}}), "cpu")
    assert more["expected_steps"] > one["expected_steps"] and more["seconds"] > one["seconds"]
    paper = study_cost(parse_spec({}), "cpu")    # the paper's packed study: 10 packings, 13 tests, twice
    assert one["seconds"] < 60 < 600 < paper["seconds"]
    assert study_cost(parse_spec({}), "cuda")["seconds"] < paper["seconds"] / 100


def test_a_calibration_and_a_bad_spec(client):
    regular = client.post("/v1/estimate", json={"kind": "calibration", **LATTICE,
                                                "bonds": {"target": {"E_i": 5e7, "E_j": 5e6, "E_k": 1e6}}}).json()
    assert regular["runs"] == 3                   # eq. (2) and one checking run of X, Y, Z
    r = client.post("/v1/estimate", json={"specimen": {"size": -1}})
    assert r.status_code == 422 and r.json()["detail"] == ["specimen.size must be > 0"]

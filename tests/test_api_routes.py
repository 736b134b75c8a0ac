"""The HTTP routes in process (FastAPI's TestClient): status codes, error bodies and response models."""

import pytest
from fastapi.testclient import TestClient

from orthodem.paper import PAPER_RADIUS as R
from orthodem.service.api.app import create_app
from orthodem.service.jobs.worker import Worker
from orthodem.service.settings import Settings

STUDY = {"name": "tiny", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
         "tests": {"in_axis": ["x"], "off_axis_deg": [], "strain": 0.01}, "solver": {"device": "cpu"}}


@pytest.fixture
def settings(tmp_path):
    return Settings(data_dir=tmp_path, max_elements=50_000)


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings)) as c:
        yield c


def test_unknown_jobs_answer_404_as_json(client):
    for method, path in [("GET", "/v1/jobs/nope"), ("GET", "/v1/jobs/nope/result"), ("GET", "/v1/jobs/nope/result.h5"),
                         ("GET", "/v1/jobs/nope/spec"), ("GET", "/v1/jobs/nope/events"), ("DELETE", "/v1/jobs/nope")]:
        r = client.request(method, path)
        assert r.status_code == 404, path
        assert r.json() == {"detail": "job not found"}, path


def test_results_of_a_queued_job_are_409(client):
    job = client.post("/v1/jobs", json=STUDY).json()
    for path in ("result", "result.h5", "specimen.vtu", "runs/0/elements"):
        r = client.get(f"/v1/jobs/{job['id']}/{path}")
        assert r.status_code == 409 and "queued" in r.json()["detail"], path


def test_invalid_input_is_422_naming_the_field(client):
    r = client.post("/v1/jobs", json={"specimen": {"size": -1}})
    assert r.status_code == 422 and r.json()["detail"] == ["specimen.size must be > 0"]
    r = client.get("/v1/jobs", params={"limit": 0})
    assert r.status_code == 422 and any(m.startswith("query.limit") for m in r.json()["detail"])
    assert client.get("/v1/jobs").json()["count"] == 0


def test_submit_spec_idempotency_and_the_result_model(client, settings):
    first = client.post("/v1/jobs", json=STUDY, headers={"Idempotency-Key": "k"})
    again = client.post("/v1/jobs", json=STUDY, headers={"Idempotency-Key": "k"})
    assert (first.status_code, again.status_code) == (202, 200) and first.json()["id"] == again.json()["id"]
    job_id = first.json()["id"]
    spec = client.get(f"/v1/jobs/{job_id}/spec").json()
    assert spec["specimen"]["size"] == STUDY["specimen"]["size"] and spec["bonds"]["law"] == "on_off"  # defaults
    assert Worker(settings).run_one()
    assert client.get(f"/v1/jobs/{job_id}").json()["status"] == "succeeded"
    result = client.get(f"/v1/jobs/{job_id}/result").json()
    assert set(result) >= {"spec", "specimens", "in_axis", "runs", "timing"}
    assert result["specimens"][0]["elements"] == 64
    elements = client.get(f"/v1/jobs/{job_id}/runs/0/elements").json()
    assert len(elements["position"]) == len(elements["displacement"]) == 64
    assert client.get(f"/v1/jobs/{job_id}/runs/5/elements").status_code == 404


def test_openapi_lists_the_error_answers(client):
    paths = client.get("/openapi.json").json()["paths"]
    result = paths["/v1/jobs/{job_id}/result"]["get"]["responses"]
    assert {"200", "404", "409", "422"} <= set(result)
    assert "ErrorBody" in result["404"]["content"]["application/json"]["schema"]["$ref"]

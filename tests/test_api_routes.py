"""The HTTP routes in process (FastAPI's TestClient): status codes, error bodies and response models."""

import pytest
from fastapi.testclient import TestClient

from orthodem.paper import PAPER_RADIUS as R
from orthodem.service.api.app import create_app
from orthodem.service.jobs.worker import Worker
from orthodem.service.settings import Settings

STUDY = {"name": "tiny", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
         "tests": {"in_axis": ["x"], "off_axis_deg": [], "strain": 0.005}, "solver": {"device": "cpu"}}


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
        assert r.json() == {"detail": "job not found", "code": "not_found"}, path


def test_results_of_a_queued_job_are_409(client):
    job = client.post("/v1/jobs", json=STUDY).json()
    for path in ("result", "result.h5", "specimen.vtu", "runs/0/elements"):
        r = client.get(f"/v1/jobs/{job['id']}/{path}")
        assert r.status_code == 409 and "queued" in r.json()["detail"] and r.json()["code"] == "not_ready", path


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
    assert result["specimens"][0]["elements"] == 64 and result["warnings"] == []
    elements = client.get(f"/v1/jobs/{job_id}/runs/0/elements").json()
    assert len(elements["position"]) == len(elements["displacement"]) == 64
    assert client.get(f"/v1/jobs/{job_id}/runs/5/elements").status_code == 404


def test_openapi_lists_the_error_answers(client):
    paths = client.get("/openapi.json").json()["paths"]
    result = paths["/v1/jobs/{job_id}/result"]["get"]["responses"]
    assert {"200", "404", "409", "422"} <= set(result)
    assert "ErrorBody" in result["404"]["content"]["application/json"]["schema"]["$ref"]


# ------------------------------------------------------------------ issue 14: hostile input, faults
import hmac  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sqlite3  # noqa: E402
import time  # noqa: E402

from orthodem.service.api.deps import known_token  # noqa: E402
from orthodem.service.jobs.results import checksum_path, result_paths  # noqa: E402
from tests.faults import fill, read_only, tmpfs  # noqa: E402


def test_a_body_over_the_limit_is_413_json_before_the_route_reads_it(tmp_path):
    with TestClient(create_app(Settings(data_dir=tmp_path, max_body_bytes=10_000))) as c:
        angles = {"tests": {"off_axis_deg": [45.0] * 4000}}
        r = c.post("/v1/jobs", json=angles)
        assert r.status_code == 413 and r.json()["code"] == "body_too_large" and "10000 bytes" in r.json()["detail"]

        def chunks():  # no Content-Length: the streamed size counts
            yield b'{"name": "'
            for _ in range(20):
                yield b"x" * 1000
            yield b'"}'
        r = c.post("/v1/jobs", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["code"] == "body_too_large"
        assert c.post("/v1/jobs", json=STUDY).status_code == 202       # a body under the limit still passes
        assert c.get("/v1/jobs").json()["count"] == 1


def test_an_idempotency_key_reused_with_another_spec_is_409(client):
    first = client.post("/v1/jobs", json=STUDY, headers={"Idempotency-Key": "k"}).json()
    other = dict(STUDY, name="another")
    r = client.post("/v1/jobs", json=other, headers={"Idempotency-Key": "k"})
    assert r.status_code == 409 and r.json()["code"] == "idempotency_key_reused"
    assert first["id"] in r.json()["detail"]
    assert client.get("/v1/jobs").json()["count"] == 1


def test_every_token_is_compared_in_constant_time(monkeypatch):
    calls = []
    monkeypatch.setattr(hmac, "compare_digest", lambda a, b: calls.append((a, b)) or a == b)
    assert known_token("alpha", ["alpha", "beta", "gamma"])            # a match on the first token...
    assert len(calls) == 3                                             # ...still compares all three
    calls.clear()
    assert not known_token("alph", ["alpha", "beta"]) and len(calls) == 2
    assert all(len(a) == len(b) == 32 for a, b in calls)              # digests: no length leak


def _succeeded(client, settings) -> str:
    job = client.post("/v1/jobs", json=STUDY).json()
    assert Worker(settings).run_one()
    return job["id"]


def test_corrupt_result_files_are_500_json_with_a_code_never_200(client, settings):
    job_id = _succeeded(client, settings)
    json_path, h5_path = result_paths(settings, job_id)
    h5_path.write_bytes(h5_path.read_bytes()[:200])                   # a truncated HDF5 file
    for path in ("result.h5", "specimen.vtu", "runs/0/elements"):
        r = client.get(f"/v1/jobs/{job_id}/{path}")
        assert r.status_code == 500 and r.json()["code"] == "result_corrupt", path
    json_path.write_text('{"spec": {}, "runs": [')                    # a truncated JSON file
    r = client.get(f"/v1/jobs/{job_id}/result")
    assert r.status_code == 500 and r.json()["code"] == "result_corrupt"
    json_path.unlink()
    assert client.get(f"/v1/jobs/{job_id}/result").json()["code"] == "result_corrupt"


def test_a_result_written_with_nan_before_the_fix_is_served_as_strict_json(client, settings):
    job_id = _succeeded(client, settings)
    json_path = result_paths(settings, job_id)[0]
    data = json.loads(json_path.read_text())
    data["off_axis"] = {"plane": "ij", "angles_deg": [0, 90], "E": [1.0, 2.0], "E_std": [0.0, 0.0],
                        "E_hankinson": [1.0, 2.0], "relative_error": [0.0, 0.0], "nrmse": float("nan")}
    json_path.write_text(json.dumps(data))                            # NaN, as the old summary wrote it
    checksum_path(settings, job_id).unlink()                          # ... before results had checksums
    with sqlite3.connect(settings.db_path) as db:
        db.execute("UPDATE jobs SET result_sha256=NULL")
    r = client.get(f"/v1/jobs/{job_id}/result")
    assert r.status_code == 200 and "NaN" not in r.text
    assert r.json()["off_axis"]["nrmse"] is None
    assert "off_axis.nrmse was not a finite number: reported as null" in r.json()["warnings"]


def test_a_failed_job_tells_the_reason_without_a_traceback(settings, caplog):
    class Broken:
        def study(self, spec, progress, cancelled):
            raise RuntimeError("matrix singular in /srv/orthodem/service/secret.py")

    with TestClient(create_app(settings)) as c:
        job = c.post("/v1/jobs", json=STUDY).json()
        with caplog.at_level(logging.ERROR, logger="orthodem.worker"):
            assert Worker(settings, executor=Broken()).run_one()
        done = c.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "failed"
    assert done["error"] == "RuntimeError: matrix singular in <path>"
    assert "Traceback" not in done["message"] + done["error"] and "/srv" not in done["message"] + done["error"]
    assert "Traceback" in caplog.text and "secret.py" in caplog.text   # the worker log keeps it


def test_the_api_reaps_expired_leases_without_any_worker(tmp_path):
    settings = Settings(data_dir=tmp_path, lease_s=0.5, reap_every_s=0.2)
    with TestClient(create_app(settings)) as c:
        job = c.post("/v1/jobs", json=STUDY).json()
        c.app.state.queue.claim("a worker killed with -9")            # claimed, never renewed
        deadline = time.time() + 10
        while c.get(f"/v1/jobs/{job['id']}").json()["status"] != "queued" and time.time() < deadline:
            time.sleep(0.1)
        back = c.get(f"/v1/jobs/{job['id']}").json()
    assert back["status"] == "queued" and back["message"] == "worker lost, queued again"


def test_openapi_lists_the_error_answers_with_their_shapes(client):
    spec = client.get("/openapi.json").json()
    post = spec["paths"]["/v1/jobs"]["post"]["responses"]
    assert {"202", "409", "413", "422"} <= set(post)
    assert post["422"]["content"]["application/json"]["schema"]["$ref"].endswith("/ValidationErrorBody")
    body = spec["components"]["schemas"]["ValidationErrorBody"]["properties"]
    assert body["detail"]["type"] == "array" and body["detail"]["items"]["type"] == "string"
    error = spec["components"]["schemas"]["ErrorBody"]
    assert set(error["required"]) == {"detail", "code"}
    for path in ("/v1/jobs/{job_id}", "/v1/jobs/{job_id}/result", "/v1/jobs/{job_id}/result.h5"):
        assert {"404", "422", "500", "503"} <= set(spec["paths"][path]["get"]["responses"]), path
    assert "503" in spec["paths"]["/healthz"]["get"]["responses"]
    # the 422 body is what the API answers
    r = client.post("/v1/jobs", json={"specimen": {"size": -1}})
    assert set(r.json()) == {"detail", "code"} and r.json()["code"] == "invalid_request"


def test_read_only_database_is_503_json_and_unhealthy(tmp_path):
    """A read-only file system under the data directory (tmpfs remounted ro: see tests/faults.py)."""
    with tmpfs(tmp_path / "data") as data:
        settings = Settings(data_dir=data, min_free_bytes=1)
        with TestClient(create_app(settings)) as c:
            assert c.get("/healthz").status_code == 200
            read_only(data)
            health = c.get("/healthz")
            assert health.status_code == 503 and health.json()["code"] == "database_read_only", health.text
            assert "read-only" in health.json()["detail"]
            r = c.post("/v1/jobs", json=STUDY)
            assert r.status_code == 503 and r.json()["code"] == "database_read_only"
            assert r.headers["retry-after"] == "30"
            read_only(data, False)
            assert c.get("/healthz").status_code == 200


def test_full_disk_is_503_json_and_unhealthy(tmp_path):
    with tmpfs(tmp_path / "data", size="4m") as data:
        settings = Settings(data_dir=data, min_free_bytes=1)
        with TestClient(create_app(settings)) as c:
            assert c.get("/healthz").status_code == 200
            filler = fill(data)
            health = c.get("/healthz")
            assert health.status_code == 503 and health.json()["code"] == "disk_full", health.text
            r = c.post("/v1/jobs", json=dict(STUDY, name="n" * 200))
            assert r.status_code == 503 and r.json()["code"] == "disk_full"
            filler.unlink()
            assert c.get("/healthz").status_code == 200
            assert c.post("/v1/jobs", json=STUDY).status_code == 202

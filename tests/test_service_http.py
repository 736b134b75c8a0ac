"""The service end to end over HTTP: a real ``orthodem serve`` (uvicorn + worker
processes) on a temporary data directory."""

import json
import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time

import h5py
import httpx
import numpy as np
import pytest

from orthodem.paper import PAPER_RADIUS

R = PAPER_RADIUS
RTOL = 5e-3


def small_study(name="small", n=4, axes=("x",)):
    return {"name": name, "specimen": {"arrangement": "regular", "size": n * 2 * R, "element_radius": R},
            "tests": {"in_axis": list(axes), "off_axis_deg": [], "small_strain": None}, "solver": {"device": "cpu"}}


def long_study(name="long"):
    """Several seconds of stepping on one CPU core (the paper's method: the Gershgorin step, read tight)."""
    s = small_study(name, n=7, axes=("x", "y", "z"))
    s["solver"].update(preset="paper", tolerance=1e-9)
    return s


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, data_dir, workers=1, **env):
        self.data_dir, self.workers, self.port = data_dir, workers, free_port()
        self.env = {**os.environ, "ORTHODEM_DATA_DIR": str(data_dir), "ORTHODEM_LEASE_S": "3",
                    "ORTHODEM_HEARTBEAT_S": "0.5", "ORTHODEM_POLL_S": "0.2", **env}
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc = None
        self.log = data_dir.parent / f"{data_dir.name}.log"   # beside the data directory, which may turn read-only

    def start(self):
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "orthodem.service.cli", "serve", "--port", str(self.port),
                 "--workers", str(self.workers)], env=self.env, start_new_session=True, stdout=log, stderr=log)
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.2)
        raise RuntimeError("server did not start")

    def kill(self):
        """kill -9 the server and its workers (the whole process group)."""
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stop(self):
        """SIGTERM to ``serve`` alone (it stops its workers); SIGKILL to the group if it does not."""
        if self.proc and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.kill()

    def worker_pid(self, job_id) -> int:
        db = sqlite3.connect(self.data_dir / "queue.sqlite3")
        worker = db.execute("SELECT worker FROM jobs WHERE id=?", (job_id,)).fetchone()[0]
        db.close()
        return int(worker.split(":")[1])


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("service")).start()
    yield s
    s.stop()


def wait_for(client, job_id, statuses, timeout=120.0, pred=None):
    deadline = time.time() + timeout
    while time.time() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in statuses and (pred is None or pred(job)):
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} stayed {job['status']}")


def test_submit_poll_fetch_result_and_h5(server, tmp_path):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        r = c.post("/v1/jobs", json=small_study())
        assert r.status_code == 202 and r.json()["status"] == "queued"
        job = wait_for(c, r.json()["id"], {"succeeded", "failed"})
        assert job["status"] == "succeeded" and job["progress"] == 1.0 and job["attempts"] == 1
        result = c.get(f"/v1/jobs/{job['id']}/result").json()
        assert result["in_axis"]["x"]["E"] == pytest.approx(1e8 * np.pi / 4, rel=RTOL)
        h5 = c.get(f"/v1/jobs/{job['id']}/result.h5")
        assert h5.status_code == 200
        path = tmp_path / "r.h5"
        path.write_bytes(h5.content)
        with h5py.File(path) as f:
            assert json.loads(f.attrs["result"])["in_axis"]["x"]["E"] == result["in_axis"]["x"]["E"]
            assert f["specimens/0/position"].shape == (64, 3)
        listed = c.get("/v1/jobs", params={"status": "succeeded"}).json()
        assert job["id"] in [j["id"] for j in listed["data"]]


def test_not_found_not_ready_and_idempotency(server):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        assert c.get("/v1/jobs/nope").status_code == 404
        assert c.get("/v1/jobs/nope").json() == {"detail": "job not found", "code": "not_found"}
        a = c.post("/v1/jobs", json=long_study("idem"), headers={"Idempotency-Key": "k-1"}).json()
        b = c.post("/v1/jobs", json=long_study("idem"), headers={"Idempotency-Key": "k-1"}).json()
        assert a["id"] == b["id"]
        assert c.get(f"/v1/jobs/{a['id']}/result").status_code == 409
        c.delete(f"/v1/jobs/{a['id']}")
        wait_for(c, a["id"], {"cancelled"}, timeout=30)


def test_cancel_running_stops_within_seconds(server):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        job = c.post("/v1/jobs", json=long_study("to cancel")).json()
        wait_for(c, job["id"], {"running"}, pred=lambda j: j["progress"] > 0.05)
        t0 = time.time()
        c.delete(f"/v1/jobs/{job['id']}")
        wait_for(c, job["id"], {"cancelled"}, timeout=10)
        assert time.time() - t0 < 5.0


def test_sse_stream_delivers_progress_and_the_end(server):
    with httpx.Client(base_url=server.url, timeout=60) as c:
        job = c.post("/v1/jobs", json=small_study("sse", n=5, axes=("x", "y"))).json()
        seen = []
        with c.stream("GET", f"/v1/jobs/{job['id']}/events") as stream:
            for line in stream.iter_lines():
                if line.startswith("data:"):
                    seen.append(json.loads(line[5:]))
        assert seen[-1]["status"] == "succeeded"
        assert {"queued", "running"} & {s["status"] for s in seen[:-1]}
        progress = [s["progress"] for s in seen]
        assert progress == sorted(progress)


@pytest.mark.parametrize("body, field", [
    ('{"specimen": {"element_radius": -0.001}}', "specimen.element_radius must be > 0"),
    ('{"bonds": {"young_modulus": {"i": NaN}}}', "bonds.young_modulus.i must be a finite number"),
    ('{"specimen": {"size": "big"}}', "specimen.size"),
    ('{"specimen": {"size": 1.0}}', "more than the limit"),
    ('{"tests": {"strain": 0.05, "colour": 1}}', "tests.colour is not a known field"),
    ('{"tests": {"in_axis": ["w"]}}', "tests.in_axis.0"),
    ('not json', "JSON"),
])
def test_bad_input_is_422_naming_the_field_and_queues_nothing(server, body, field):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        before = c.get("/v1/jobs").json()["count"]
        r = c.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
        assert r.status_code == 422
        assert any(field in m for m in r.json()["detail"])
        assert not any(m.startswith(("study.", "calibration.")) for m in r.json()["detail"])  # no union tags
        assert c.get("/v1/jobs").json()["count"] == before


def test_killed_worker_job_runs_again(tmp_path):
    s = Server(tmp_path / "crash").start()
    try:
        with httpx.Client(base_url=s.url, timeout=30) as c:
            job = c.post("/v1/jobs", json=long_study("crash")).json()
            wait_for(c, job["id"], {"running"}, pred=lambda j: j["progress"] > 0.05)
            os.kill(s.worker_pid(job["id"]), signal.SIGKILL)
            requeued = wait_for(c, job["id"], {"queued", "running"}, timeout=30, pred=lambda j: j["attempts"] == 2)
            assert requeued["attempts"] == 2
            done = wait_for(c, job["id"], {"succeeded", "failed"}, timeout=300)
            assert done["status"] == "succeeded" and done["attempts"] == 2
            assert c.get(f"/v1/jobs/{job['id']}/result").status_code == 200
        assert sorted(p.name for p in (tmp_path / "crash" / "results").iterdir()) == [
            f"{job['id']}.h5", f"{job['id']}.json", f"{job['id']}.sha256"]
    finally:
        s.stop()


def test_killed_server_loses_no_accepted_job(tmp_path):
    s = Server(tmp_path / "restart", workers=1).start()
    with httpx.Client(base_url=s.url, timeout=30) as c:
        ids = [c.post("/v1/jobs", json=long_study(f"j{k}")).json()["id"] for k in range(3)]
        wait_for(c, ids[0], {"running"})
    s.kill()
    s2 = Server(tmp_path / "restart", workers=1)
    s2.port, s2.url = s.port, s.url
    s2.start()
    try:
        with httpx.Client(base_url=s2.url, timeout=30) as c:
            listed = {j["id"]: j for j in c.get("/v1/jobs").json()["data"]}
            assert set(ids) <= set(listed)
            first = wait_for(c, ids[0], {"succeeded"}, timeout=300)
            assert first["attempts"] == 2
            for job_id in ids[1:]:
                c.delete(f"/v1/jobs/{job_id}")
    finally:
        s2.stop()


def test_bearer_tokens_isolate_owners(tmp_path):
    s = Server(tmp_path / "auth", workers=0, ORTHODEM_API_TOKENS="alpha,beta").start()
    try:
        with httpx.Client(base_url=s.url, timeout=30) as c:
            assert c.get("/v1/jobs").status_code == 401
            assert c.get("/healthz").status_code == 200
            a = {"Authorization": "Bearer alpha"}
            b = {"Authorization": "Bearer beta"}
            job = c.post("/v1/jobs", json=small_study(), headers=a).json()
            assert c.get(f"/v1/jobs/{job['id']}", headers=a).status_code == 200
            assert c.get(f"/v1/jobs/{job['id']}", headers=b).status_code == 404
            assert c.get("/v1/jobs", headers=b).json()["count"] == 0
            assert c.post("/v1/jobs", json=small_study(), headers={"Authorization": "Bearer gamma"}).status_code == 401
    finally:
        s.stop()


def test_calibration_job(server):
    body = {"kind": "calibration", "name": "calibrate", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
            "bonds": {"target": {"E_i": 5e7, "E_j": 5e6, "E_k": 1e6}}, "tolerance": 0.01, "solver": {"device": "cpu"}}
    with httpx.Client(base_url=server.url, timeout=30) as c:
        bad = c.post("/v1/jobs", json={**body, "bonds": {"target": {"E_i": -1}}})
        assert bad.status_code == 422 and any("bonds.target.E_i must be > 0" in m for m in bad.json()["detail"])
        job = c.post("/v1/jobs", json=body).json()
        assert job["kind"] == "calibration"
        done = wait_for(c, job["id"], {"succeeded", "failed"})
        assert done["status"] == "succeeded", done
        answer = c.get(f"/v1/jobs/{job['id']}/result").json()
        assert answer["reachable"] is True
        assert answer["bond_young_modulus"]["i"] == pytest.approx(5e7 * 4 / np.pi)
        assert answer["achieved"]["E_i"] == pytest.approx(5e7, rel=0.01)


# ------------------------------------------------------------------ issue 14: signals, faults, limits
from orthodem.service.jobs.queue import Queue  # noqa: E402
from tests.faults import read_only, tmpfs  # noqa: E402


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by its re-parented init) is gone too
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def test_sigterm_stops_the_workers_and_requeues_the_running_job(tmp_path):
    s = Server(tmp_path / "term").start()
    with httpx.Client(base_url=s.url, timeout=30) as c:
        job = c.post("/v1/jobs", json=long_study("term")).json()
        wait_for(c, job["id"], {"running"}, pred=lambda j: j["progress"] > 0.05)
    worker = s.worker_pid(job["id"])
    t0 = time.time()
    os.kill(s.proc.pid, signal.SIGTERM)               # serve alone, as docker/systemd/Kubernetes do
    assert s.proc.wait(30) == 0
    stopped = time.time() - t0
    assert not alive(worker), "a worker outlived serve"
    back = Queue(tmp_path / "term" / "queue.sqlite3").get(job["id"])
    assert (back.status, back.attempts) == ("queued", 0) and back.message == "queued again: worker stopped"
    assert stopped < 10, stopped
    s2 = Server(tmp_path / "term").start()            # the job is not lost: the next serve runs it
    try:
        with httpx.Client(base_url=s2.url, timeout=30) as c:
            done = wait_for(c, job["id"], {"succeeded", "failed"}, timeout=300)
            assert done["status"] == "succeeded" and done["attempts"] == 1
    finally:
        s2.stop()


def test_workers_stop_when_serve_is_killed(tmp_path):
    s = Server(tmp_path / "orphan").start()
    with httpx.Client(base_url=s.url, timeout=30) as c:
        job = c.post("/v1/jobs", json=long_study("orphan")).json()
        wait_for(c, job["id"], {"running"}, pred=lambda j: j["progress"] > 0.05)
    worker = s.worker_pid(job["id"])
    os.kill(s.proc.pid, signal.SIGKILL)               # serve only: its worker is re-parented
    s.proc.wait()
    deadline = time.time() + 10
    while alive(worker) and time.time() < deadline:
        time.sleep(0.1)
    assert not alive(worker), "the worker kept running without its serve"
    assert Queue(tmp_path / "orphan" / "queue.sqlite3").get(job["id"]).status == "queued"


def test_the_api_alone_reaps_the_job_of_a_killed_worker(tmp_path):
    """``serve --workers 0`` and a separate worker killed with -9: the API puts its job back."""
    s = Server(tmp_path / "reap", workers=0, ORTHODEM_REAP_EVERY_S="0.5").start()
    worker = subprocess.Popen([sys.executable, "-m", "orthodem.service.cli", "worker"], env=s.env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with httpx.Client(base_url=s.url, timeout=30) as c:
            job = c.post("/v1/jobs", json=long_study("reap")).json()
            wait_for(c, job["id"], {"running"}, pred=lambda j: j["progress"] > 0.05)
            worker.kill()
            worker.wait()
            back = wait_for(c, job["id"], {"queued"}, timeout=15)
            assert back["message"] == "worker lost, queued again" and back["attempts"] == 1
            c.delete(f"/v1/jobs/{job['id']}")
    finally:
        worker.kill()
        s.stop()


def test_a_large_body_is_413_json_over_http(server):
    big = json.dumps({"tests": {"off_axis_deg": [45.0] * 400_000}})       # 2.4 MB, the 42 MB in small
    with httpx.Client(base_url=server.url, timeout=30) as c:
        before = c.get("/v1/jobs").json()["count"]
        r = c.post("/v1/jobs", content=big, headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["code"] == "body_too_large"
        assert c.get("/v1/jobs").json()["count"] == before


def test_cancel_while_packing_stops_within_5_s_and_frees_the_worker(server):
    packed = {"name": "big packing", "specimen": {"arrangement": "packed", "size": 0.012, "replicates": 1},
              "tests": {"in_axis": ["x"], "off_axis_deg": []}, "solver": {"device": "cpu"}}
    with httpx.Client(base_url=server.url, timeout=30) as c:
        job = c.post("/v1/jobs", json=packed).json()            # about 20,000 elements: 15-30 s of packing
        wait_for(c, job["id"], {"running"}, pred=lambda j: j["message"] == "building specimens")
        time.sleep(1.0)
        t0 = time.time()
        c.delete(f"/v1/jobs/{job['id']}")
        wait_for(c, job["id"], {"cancelled"}, timeout=10)
        latency = time.time() - t0
        assert latency < 5.0, latency
        nxt = c.post("/v1/jobs", json=small_study("after the cancel")).json()   # the worker is free again
        done = wait_for(c, nxt["id"], {"succeeded", "failed"}, timeout=15)
        assert done["status"] == "succeeded"


def test_a_read_only_database_is_unhealthy_and_workers_back_off_without_crashing(tmp_path):
    with tmpfs(tmp_path / "ro") as data:
        s = Server(data, ORTHODEM_MIN_FREE_BYTES="1", ORTHODEM_POLL_S="0.2", ORTHODEM_BACKOFF_MAX_S="1.6").start()
        try:
            with httpx.Client(base_url=s.url, timeout=30) as c:
                read_only(data)
                health = c.get("/healthz")
                assert health.status_code == 503 and health.json()["code"] == "database_read_only"
                time.sleep(5)
                log = s.log.read_text()
                waits = [float(w) for w in re.findall(r"database_read_only\]; trying again in ([\d.]+) s", log)]
                assert waits[:4] == [0.2, 0.4, 0.8, 1.6] and "exited" not in log, log[-3000:]
                read_only(data, False)
                assert c.get("/healthz").status_code == 200
                job = c.post("/v1/jobs", json=small_study("after")).json()
                assert wait_for(c, job["id"], {"succeeded", "failed"}, timeout=30)["status"] == "succeeded"
        finally:
            s.stop()

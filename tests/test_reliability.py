"""Nothing lost when storage fails, a worker hangs or clients crowd in (docs/guides/service.md).

Each fault is injected in process: a queue method that raises what SQLite raises, a database
file deleted or overwritten, a result file changed, a worker whose beat stopped. The fault
script ``tests/fault_table.py`` reproduces the same faults against a real ``orthodem serve``."""

from __future__ import annotations

import asyncio
import json
import os
import sqlite3
import subprocess
import sys
import time

import pytest
from fastapi.testclient import TestClient

from orthodem.paper import PAPER_RADIUS as R
from orthodem.service.api.app import create_app
from orthodem.service.api.events import EventHub
from orthodem.service.cli import main
from orthodem.service.jobs.data_dir import check_at_start, journal_of, live_workers, open_queue, purge_expired
from orthodem.service.jobs.queue import DatabaseDamaged, Queue
from orthodem.service.jobs.results import checksum_path, result_paths
from orthodem.service.jobs.worker import Worker
from orthodem.service.server import EXIT_DATABASE_DAMAGED, Workers
from orthodem.service.settings import Settings

STUDY = {"name": "tiny", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
         "tests": {"in_axis": ["x"], "off_axis_deg": [], "strain": 0.005, "small_strain": None},
         "solver": {"device": "cpu"}}
READ_ONLY = sqlite3.OperationalError("attempt to write a readonly database")


@pytest.fixture
def settings(tmp_path):
    return Settings(data_dir=tmp_path, max_elements=50_000, poll_s=0.01, backoff_max_s=0.05, lease_s=5.0)


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings)) as c:
        yield c


def _status(settings, job_id):
    return Queue(settings.db_path).get(job_id).status


# ------------------------------------------------------------------ 1. a storage fault as a run ends
def test_a_finish_refused_for_a_while_is_tried_again_and_costs_no_attempt(client, settings, monkeypatch):
    job = client.post("/v1/jobs", json=STUDY).json()
    worker = Worker(settings)
    real, calls = worker.queue.finish, []

    def refusing(*args, **kwargs):
        calls.append(1)
        if len(calls) <= 3:
            raise READ_ONLY
        return real(*args, **kwargs)

    monkeypatch.setattr(worker.queue, "finish", refusing)
    assert worker.run_one()
    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert len(calls) == 4 and done["status"] == "succeeded" and done["attempts"] == 1
    assert client.get(f"/v1/jobs/{job['id']}/result").status_code == 200


def test_a_result_written_before_the_database_refused_is_adopted_not_run_again(client, settings, monkeypatch):
    """The finish never goes through; the lease runs out; three reaps later (the old way: three lost
    attempts, then failed) the job is succeeded with the result its worker wrote."""
    job = client.post("/v1/jobs", json=STUDY).json()
    worker = Worker(settings)
    monkeypatch.setattr(worker.queue, "finish", lambda *a, **k: (_ for _ in ()).throw(READ_ONLY))
    with pytest.raises(Exception, match="readonly"):
        worker.run_one()
    queue = open_queue(settings)
    queue.clock = lambda: time.time() + 3600  # every lease has run out
    for _ in range(3):
        queue.reap()
    done = client.get(f"/v1/jobs/{job['id']}").json()
    assert done["status"] == "succeeded" and done["attempts"] == 1 and "adopted" in done["message"]
    result = client.get(f"/v1/jobs/{job['id']}/result").json()
    assert result["in_axis"]["x"]["E"] > 0
    assert Worker(settings).run_one() is False  # nothing left to run


def test_a_queued_job_whose_result_is_complete_is_adopted_at_its_claim(client, settings):
    job = client.post("/v1/jobs", json=STUDY).json()
    assert Worker(settings).run_one()
    with sqlite3.connect(settings.db_path) as db:  # as a release after the files were written leaves it
        db.execute("UPDATE jobs SET status='queued', finished_at=NULL WHERE id=?", (job["id"],))
    assert Worker(settings).run_one() is False
    assert _status(settings, job["id"]) == "succeeded"


# ------------------------------------------------------------------ 2. the database lost or damaged
def test_a_deleted_database_is_reported_and_every_accepted_job_comes_back(settings):
    with TestClient(create_app(settings)) as client:
        ids = [client.post("/v1/jobs", json={**STUDY, "name": f"j{k}"}).json()["id"] for k in range(3)]
        assert Worker(settings).run_one()                      # the oldest succeeds
        client.delete(f"/v1/jobs/{ids[2]}")                    # the newest is cancelled
        settings.db_path.unlink()
        for suffix in ("-wal", "-shm"):
            settings.db_path.with_name(settings.db_path.name + suffix).unlink(missing_ok=True)
        r = client.get("/healthz")
        assert r.status_code == 503 and r.json()["code"] == "database_unavailable" and "missing" in r.json()["detail"]
        assert client.post("/v1/jobs", json=STUDY).status_code == 503
        assert not settings.db_path.exists()                   # not silently replaced by an empty one
    check_at_start(settings)                                   # a restart: rebuilt from the journal
    with TestClient(create_app(settings)) as client:
        jobs = {j["id"]: j for j in client.get("/v1/jobs").json()["data"]}
        assert {k: jobs[k]["status"] for k in ids} == {ids[0]: "succeeded", ids[1]: "queued", ids[2]: "cancelled"}
        assert client.get(f"/v1/jobs/{ids[0]}/result").status_code == 200
        assert client.get("/healthz").status_code == 200


def _damage(path, offset=4096, size=8192):
    with open(path, "r+b") as f:
        f.seek(offset)
        f.write(os.urandom(size))


def test_a_damaged_database_is_not_ok_refused_at_start_and_recovered(settings, capsys):
    with TestClient(create_app(settings)) as client:
        ids = [client.post("/v1/jobs", json={**STUDY, "name": f"job {k}"}).json()["id"] for k in range(40)]
        with sqlite3.connect(settings.db_path) as db:
            db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        _damage(settings.db_path)
        r = client.get("/healthz")
        assert r.status_code == 503 and r.json()["code"] in ("database_corrupt", "database_unavailable")
    with pytest.raises(DatabaseDamaged, match="orthodem recover"):
        check_at_start(settings)
    assert main(["serve", "--data-dir", str(settings.data_dir), "--workers", "0"]) == EXIT_DATABASE_DAMAGED
    assert "damaged" in capsys.readouterr().err
    assert main(["recover", "--data-dir", str(settings.data_dir)]) == 0
    out = capsys.readouterr().out
    assert "moved to" in out and "recovered 40 job(s)" in out
    queue = check_at_start(settings)
    assert sorted(j.id for j in queue.list(limit=100)[0]) == sorted(ids)


def test_a_garbage_header_exits_with_the_documented_code_not_a_traceback(settings, capsys):
    open_queue(settings)
    settings.db_path.write_bytes(os.urandom(4096))
    assert main(["worker", "--data-dir", str(settings.data_dir)]) == EXIT_DATABASE_DAMAGED
    assert "Traceback" not in capsys.readouterr().err


def test_a_connection_whose_setup_fails_is_closed(settings, monkeypatch):
    queue = open_queue(settings)
    closed = []
    real = sqlite3.connect

    class Failing:
        def __init__(self, *a, **k):
            self.db = real(*a, **k)

        def execute(self, *a):
            raise sqlite3.OperationalError("disk I/O error")

        def close(self):
            closed.append(1)
            self.db.close()

    monkeypatch.setattr(sqlite3, "connect", Failing)
    for _ in range(5):
        with pytest.raises(sqlite3.OperationalError):
            queue.get("x")
    assert len(closed) == 5


# ------------------------------------------------------------------ 3. workers that stop beating
def test_readyz_and_healthz_count_the_live_workers(client, settings):
    assert client.get("/healthz").json()["workers"] == 0
    r = client.get("/readyz")
    assert r.status_code == 503 and r.json()["code"] == "no_workers"
    worker = Worker(settings)
    worker.beat()
    assert client.get("/readyz").json() == {"status": "ready", "workers": 1}
    worker.beat_path.write_text(f"{os.getpid()} {time.time() - 2 * settings.worker_timeout_s}\n")
    assert live_workers(settings) == 0 and client.get("/readyz").status_code == 503


def test_serve_ends_a_worker_that_stopped_beating(settings):
    workers = Workers.__new__(Workers)
    workers.settings, workers.started = settings, [time.monotonic() - 1000, time.monotonic() - 1000]
    hung, alive = subprocess.Popen(["sleep", "60"]), subprocess.Popen(["sleep", "60"])
    workers.procs = [hung, alive]
    settings.workers_dir.mkdir(parents=True)
    (settings.workers_dir / "a.beat").write_text(f"{hung.pid} {time.time() - 10 * settings.worker_timeout_s}\n")
    (settings.workers_dir / "b.beat").write_text(f"{alive.pid} {time.time()}\n")
    try:
        workers.end_hung()
        assert hung.poll() is not None and alive.poll() is None
        assert not (settings.workers_dir / "a.beat").exists()
    finally:
        alive.kill()
        hung.kill()


# ------------------------------------------------------------------ 4. streams
def test_one_watcher_reads_the_queue_for_every_stream(settings):
    queue = open_queue(settings)
    job, _ = queue.submit(STUDY, "s")
    calls = []
    real = queue.get_many
    queue.get_many = lambda ids: calls.append(len(ids)) or real(ids)

    async def scenario():
        hub = EventHub(queue, 0.01)
        inboxes = [hub.subscribe(job.id, f"c{k % 5}") for k in range(200)]
        first = await asyncio.gather(*(asyncio.wait_for(i.get(), 2) for i in inboxes))
        queue.cancel(job.id)
        second = await asyncio.gather(*(asyncio.wait_for(i.get(), 2) for i in inboxes))
        for k, inbox in enumerate(inboxes):
            hub.unsubscribe(job.id, inbox, f"c{k % 5}")
        hub.close()
        return first, second

    first, second = asyncio.run(scenario())
    assert {j.status for j in first} == {"queued"} and {j.status for j in second} == {"cancelled"}
    assert 2 <= len(calls) <= 200 and set(calls) == {1}  # a query a tick, for the one job watched


def test_streams_per_client_are_capped(settings):
    settings.max_streams = 0
    with TestClient(create_app(settings)) as client:
        job = client.post("/v1/jobs", json=STUDY).json()
        r = client.get(f"/v1/jobs/{job['id']}/events")
        assert r.status_code == 429 and r.json()["code"] == "too_many_streams" and r.headers["retry-after"]


# ------------------------------------------------------------------ 5. quotas and retention
def test_a_client_with_too_many_active_jobs_gets_429(settings):
    settings.max_active_jobs = 2
    with TestClient(create_app(settings)) as client:
        assert [client.post("/v1/jobs", json=STUDY).status_code for _ in range(2)] == [202, 202]
        r = client.post("/v1/jobs", json=STUDY)
        assert r.status_code == 429 and r.json()["code"] == "too_many_jobs" and r.headers["retry-after"] == "30"
        Worker(settings).run_one()                                # one ends: room for one more
        assert client.post("/v1/jobs", json=STUDY).status_code == 202


def test_a_spec_larger_than_the_limit_is_422(settings):
    settings.max_spec_bytes = 2_000
    table = {"theta_deg": list(range(0, 91, 2)), "phi_deg": [0.0, 90.0],
             "young_modulus": [[1.0e8, 1.0e8] for _ in range(0, 91, 2)]}
    with TestClient(create_app(settings)) as client:
        r = client.post("/v1/jobs", json={"bonds": {"law": "table", "table": table}})
        assert r.status_code == 422 and r.json()["detail"][0].startswith("spec: ")
        assert "ORTHODEM_MAX_SPEC_BYTES" in r.json()["detail"][0]


def test_no_new_job_when_the_disk_is_nearly_full(settings):
    settings.min_free_bytes = 10**18
    with TestClient(create_app(settings)) as client:
        r = client.post("/v1/jobs", json=STUDY)
        assert r.status_code == 503 and r.json()["code"] == "disk_full"


def test_jobs_past_their_retention_are_removed_with_their_files_never_a_live_one(settings):
    queue = open_queue(settings)
    old, _ = queue.submit(STUDY, "old")
    live, _ = queue.submit(STUDY, "live")
    assert Worker(settings).run_one()                              # the old one succeeds
    assert result_paths(settings, old.id)[0].exists()
    settings.retention_s = 3600
    assert purge_expired(settings, queue) == 0                     # ended just now
    queue.clock = lambda: time.time() + 7200
    assert purge_expired(settings, queue) == 1
    assert queue.get(old.id) is None and queue.get(live.id).status == "queued"
    assert not result_paths(settings, old.id)[0].exists() and not checksum_path(settings, old.id).exists()
    assert set(journal_of(settings).jobs()) == {live.id}


# ------------------------------------------------------------------ 7. checksums
def test_a_result_changed_after_it_was_written_is_corrupt_not_served(client, settings):
    job = client.post("/v1/jobs", json=STUDY).json()
    assert Worker(settings).run_one()
    json_path, h5_path = result_paths(settings, job["id"])
    text = json_path.read_text()
    k = next(i for i, c in enumerate(text) if c.isdigit() and i > text.index('"E"'))
    json_path.write_text(text[:k] + str((int(text[k]) + 1) % 10) + text[k + 1:])   # one digit
    r = client.get(f"/v1/jobs/{job['id']}/result")
    assert r.status_code == 500 and r.json()["code"] == "result_corrupt" and "checksum" in r.json()["detail"]
    data = bytearray(h5_path.read_bytes())
    data[len(data) // 2: len(data) // 2 + 16384] = os.urandom(min(16384, len(data) // 2))
    h5_path.write_bytes(bytes(data))
    r = client.get(f"/v1/jobs/{job['id']}/result.h5")
    assert r.status_code == 500 and r.json()["code"] == "result_corrupt"


# ------------------------------------------------------------------ 9. tokens and duplicate keys
def test_short_tokens_are_refused_where_the_server_binds_beyond_localhost(settings, monkeypatch, capsys):
    monkeypatch.setenv("ORTHODEM_API_TOKENS", "x")
    assert main(["serve", "--host", "0.0.0.0", "--data-dir", str(settings.data_dir), "--workers", "0"]) == 2
    assert "at least 32 characters" in capsys.readouterr().err


def test_duplicate_json_keys_are_422_naming_the_key(client):
    body = b'{"name": "a", "specimen": {"size": -1, "size": 0.002}}'
    r = client.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"] == ["size: the key is given twice in one object"]
    assert client.get("/v1/jobs").json()["count"] == 0


def test_two_authorization_headers_are_refused(settings):
    settings.api_tokens = ["a" * 32, "b" * 32]
    with TestClient(create_app(settings)) as client:
        r = client.get("/v1/jobs", headers=[("Authorization", "Bearer " + "a" * 32),
                                            ("Authorization", "Bearer " + "b" * 32)])
        assert r.status_code == 400 and r.json()["code"] == "bad_request"
        assert client.get("/v1/jobs", headers={"Authorization": "Bearer " + "a" * 32}).status_code == 200


def test_the_journal_keeps_what_the_queue_accepted(settings):
    queue = open_queue(settings)
    job, _ = queue.submit(STUDY, "j")
    lines = [json.loads(line) for line in journal_of(settings).path.read_text().splitlines()]
    assert lines[0]["event"] == "accepted" and lines[0]["id"] == job.id and lines[0]["spec"] == STUDY
    with open(journal_of(settings).path, "a") as f:
        f.write('{"event": "accepted", "id": "cut sh')             # a line cut short by a crash
    assert list(journal_of(settings).jobs()) == [job.id]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


# ------------------------------------------------------------------ 6. every modulus bounded; diverged runs stored
@pytest.mark.parametrize("nodes, message", [
    ([[1e15, 1e8], [1e8, 1e8]], "bonds.table.young_modulus.0.0 must be <= 1e+13"),
    ([[1e300, 1e-300], [1e8, 1e8]], "bonds.table.young_modulus.0.1 must be >= 1"),
    ([[1e12, 1e5], [1e8, 1e8]], "bonds.table.young_modulus: the largest over the smallest must be <= 1e+06"),
])
def test_table_nodes_are_bounded_as_every_modulus(nodes, message):
    from orthodem.schemas.spec import SpecError, parse_spec

    with pytest.raises(SpecError) as exc:
        parse_spec({"bonds": {"law": "table", "table": {"theta_deg": [0, 90], "phi_deg": [0, 90],
                                                        "young_modulus": nodes}}})
    assert any(m.startswith(message) for m in exc.value.messages), exc.value.messages


def test_a_diverged_run_is_stored_like_any_unconverged_one_and_no_tmp_is_left(tmp_path):
    import h5py
    import numpy as np

    import orthodem
    from orthodem.service.study import write_json, write_study_h5

    study = orthodem.run(STUDY, progress=False)
    record = study.outcome.result.runs[0]
    record.E, record.rigid_rotation_deg, record.converged = None, [None, None, None], False  # as a diverged run's
    write_study_h5(tmp_path / "r.h5", study.outcome)
    with h5py.File(tmp_path / "r.h5") as f:
        assert np.isnan(f["runs/0"].attrs["rigid_rotation_deg"]).all() and f["runs/0"].attrs["E"] == "none"
    with pytest.raises(ValueError):
        write_json(tmp_path / "bad.json", {"E": float("nan")})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]


# ------------------------------------------------------------------ 8. a buckled branch is not a reading
def test_a_run_read_on_a_buckled_branch_is_not_certified(tmp_path):
    """A regular lattice of slender bonds (radius ratio 0.1) at the paper's 5 %: it leaves the straight
    path and read E_x = 0.0076 of eq. (2) as a certified answer; now the run is flagged buckled, left
    out of the means and the command exits 3. Along y (its own chains are soft) it reads eq. (2)."""
    spec = {**STUDY, "specimen": {"arrangement": "regular", "size": 6 * 2 * R}, "bonds": {"radius_ratio": 0.1},
            "tests": {"in_axis": ["x", "y"], "off_axis_deg": [], "strain": 0.05, "small_strain": None}}
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec))
    out = tmp_path / "r.json"
    assert main(["run", str(path), "--quiet", "--out", str(out)]) == 3
    result = json.loads(out.read_text())
    x, y = (r for r in result["runs"])
    assert x["status"] == "buckled" and x["certificate"]["reason"] == "buckled" and not x["converged"]
    assert result["in_axis"]["x"]["E"] is None and "buckled" in result["warnings"][0]
    assert y["converged"] and result["in_axis"]["y"]["E"] == pytest.approx(5e6 * 3.141592653589793 / 4 * 0.01,
                                                                            rel=1e-3)


def test_the_buckling_test_reads_the_mechanism_not_a_set_up_difference():
    """A straight lattice at 5 % and an off-axis cut that seats on the plates (its small-strain and
    test-strain reads differ) are not buckled; a collapsed force with a lateral mode is."""
    from types import SimpleNamespace

    import numpy as np

    from orthodem.service.study.stability import buckled

    x = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    world = SimpleNamespace(position=x, radius=np.full(len(x), 0.5), axis=0, strain=0.05)
    history = np.zeros((5, 10))
    history[:, 2] = [10.0, 9.8, 9.7, 9.7, 9.7]                      # relaxing from the affine start
    straight = x + np.c_[-0.05 * (x[:, 0] - 1.5), 0.01 * x[:, 1], 0.01 * x[:, 2]]
    assert not buckled(world, SimpleNamespace(history=history, force=9.7, position=straight))
    history[:, 2] = [10.0, 2.0, 0.5, 0.1, 0.06]                     # the force collapsed
    sideways = straight + np.c_[np.zeros(len(x)), 1.0 * np.sin(np.pi * x[:, 0] / 3), np.zeros(len(x))]
    assert buckled(world, SimpleNamespace(history=history, force=0.06, position=sideways))
    assert not buckled(world, SimpleNamespace(history=history, force=0.06, position=straight))  # no lateral mode


def test_replicates_that_scatter_widely_warn_that_the_specimen_is_too_small():
    from orthodem.service.study.stability import scatter_warnings

    wide = {"x": {"E": 10.0, "E_std": 5.0, "E_replicates": [5.0, 15.0]},
            "y": {"E": 10.0, "E_std": 0.3, "E_replicates": [9.7, 10.3]}}
    assert "E_x 50 %" in scatter_warnings(wide, {})[0] and "E_y" not in scatter_warnings(wide, {})[0]
    assert scatter_warnings({"y": wide["y"]}, {}) == []
    assert scatter_warnings({"x": {"E": 10.0, "E_std": None, "E_replicates": [10.0]}}, {}) == []


# ------------------------------------------------------------------ found in review
def test_appends_while_the_journal_is_compacted_are_never_lost(tmp_path):
    """Appends from one Journal and compactions from another (as the API's purge and a submit do)."""
    import threading

    from orthodem.service.jobs.journal import Journal

    path = tmp_path / "journal.jsonl"
    writer, compactor = Journal(path), Journal(path)
    done = threading.Event()

    def compact():
        while not done.is_set():
            compactor.compact({"nothing-to-remove"})

    t = threading.Thread(target=compact)
    t.start()
    for k in range(300):
        writer.append({"event": "accepted", "id": f"j{k}"})
    done.set()
    t.join()
    assert len(Journal(path).jobs()) == 300


def test_the_estimate_asks_for_the_token_as_every_v1_call(settings):
    settings.api_tokens = ["t" * 32]
    with TestClient(create_app(settings)) as client:
        assert client.post("/v1/estimate", json=STUDY).status_code == 401
        r = client.post("/v1/estimate", json=STUDY, headers={"Authorization": "Bearer " + "t" * 32})
        assert r.status_code == 200 and r.json()["runs"] == 1


def test_a_duplicate_key_is_found_in_any_encoding_json_reads(client):
    for body in ('\ufeff{"name": "a", "name": "b"}'.encode(), '{"name": "a", "name": "b"}'.encode("utf-16")):
        r = client.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
        assert r.status_code == 422 and r.json()["detail"] == ["name: the key is given twice in one object"]
    assert client.get("/v1/jobs").json()["count"] == 0


def test_the_fresh_packings_count_in_the_jobs_elements():
    from orthodem.schemas.spec import SpecError, check_element_limit, parse_calibration

    data = {"specimen": {"size": 0.003, "replicates": 1}, "bonds": {"target": {"Ei_Ej": 2.0}},
            "tests": {"in_axis": ["x", "y"], "off_axis_deg": [], "small_strain": None},
            "search": {"popsize": 2, "budget": 2, "validation": {"replicates": 200}}}
    cal = parse_calibration(data)
    assert cal.runs() == 200 * 2                      # the fresh packings' batch, larger than a generation's 4
    with pytest.raises(SpecError, match="ORTHODEM_MAX_JOB_ELEMENTS"):
        check_element_limit(cal, 10**6, cal.specimen.estimated_elements() * 100)


def test_an_idempotent_retry_gets_its_job_even_at_the_quota(settings):
    settings.max_active_jobs = 1
    with TestClient(create_app(settings)) as client:
        first = client.post("/v1/jobs", json=STUDY, headers={"Idempotency-Key": "k"})
        again = client.post("/v1/jobs", json=STUDY, headers={"Idempotency-Key": "k"})
        assert (first.status_code, again.status_code) == (202, 200) and again.json()["id"] == first.json()["id"]
        assert client.post("/v1/jobs", json=STUDY).status_code == 429


def test_run_groups_of_files_written_before_the_padding_still_read(tmp_path):
    import h5py
    import numpy as np

    from orthodem.service.study import StudyFile

    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as f:
        f.attrs["result"] = "{}"
        for k in range(12):
            f.create_dataset(f"runs/{k}/initial_position", data=np.full((2, 3), k, dtype=float))
            f.create_dataset(f"runs/{k}/final_position", data=np.full((2, 3), k + 0.5))
    with StudyFile(path) as f:
        assert f.has_run(3) and f.run_positions(3)[0][0, 0] == 3.0 and f.run_positions(11)[1][0, 0] == 11.5


def test_the_event_hub_serves_one_loop_after_another(settings):
    queue = open_queue(settings)
    job, _ = queue.submit(STUDY, "s")
    hub = EventHub(queue, 0.01)

    async def once():
        inbox = hub.subscribe(job.id, "c")
        got = await asyncio.wait_for(inbox.get(), 2)
        assert (await asyncio.wait_for(hub.lookup(job.id, None), 2)).id == job.id
        hub.unsubscribe(job.id, inbox, "c")
        return got.status

    assert asyncio.run(once()) == "queued" and asyncio.run(once()) == "queued"   # a second loop
    hub.close()


def test_a_stale_beat_of_a_dead_worker_does_not_end_a_live_one_with_its_pid(settings):
    workers = Workers.__new__(Workers)
    workers.settings, workers.started = settings, [time.monotonic() - 1000]
    alive = subprocess.Popen(["sleep", "60"])
    workers.procs = [alive]
    settings.workers_dir.mkdir(parents=True)
    (settings.workers_dir / "old.beat").write_text(f"{alive.pid} {time.time() - 1000}\n")   # a dead worker's
    (settings.workers_dir / "new.beat").write_text(f"{alive.pid} {time.time()}\n")
    try:
        workers.end_hung()
        assert alive.poll() is None
    finally:
        alive.kill()


def test_a_data_directory_with_uri_characters_in_its_name(tmp_path):
    settings = Settings(data_dir=tmp_path / "we#ird?dir%20")
    queue = open_queue(settings)
    job, _ = queue.submit(STUDY, "s")
    assert settings.db_path.exists() and queue.get(job.id).status == "queued"


def test_recovery_keeps_every_end_the_journal_recorded(settings):
    queue = open_queue(settings)
    ended, released = queue.submit(STUDY, "ended")[0], queue.submit(STUDY, "released")[0]
    assert Worker(settings).run_one()                              # the first succeeds
    claimed, _ = queue.claim("w")
    queue.cancel(claimed.id)                                       # cancel asked while running,
    queue.release(claimed.id, "w", claimed.attempts, "worker stopped")   # then its worker stops
    for name in ("queue.sqlite3", "queue.sqlite3-wal", "queue.sqlite3-shm"):
        (settings.data_dir / name).unlink(missing_ok=True)
    for path in settings.results_dir.iterdir():                   # the results lost too
        path.unlink()
    queue = check_at_start(settings)
    assert queue.get(ended.id).status == "succeeded" and queue.get(released.id).status == "cancelled"

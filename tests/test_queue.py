"""The durable queue's state machine, with a controllable clock."""

import threading

import pytest

from orthodem.service.jobs.queue import IdempotencyConflict, Queue


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def queue(tmp_path, clock):
    return Queue(tmp_path / "q.sqlite3", lease_s=10.0, max_attempts=2, clock=clock)


def test_submit_list_newest_first_and_idempotency(queue):
    a, created_a = queue.submit({"n": 1}, "a")
    b, _ = queue.submit({"n": 2, "m": [1, 2]}, "b", idempotency_key="k")
    again, created = queue.submit({"m": [1, 2], "n": 2}, "b", idempotency_key="k")   # the same spec, keys reordered
    assert created_a and not created and again.id == b.id
    with pytest.raises(IdempotencyConflict) as err:
        queue.submit({"n": 3}, "c", idempotency_key="k")                              # the key with another spec
    assert err.value.job.id == b.id
    assert queue.submit({"n": 3}, "c", idempotency_key="k", owner="other")[1]          # keys are per owner
    jobs, count = queue.list(owner="")
    assert count == 2 and [j.name for j in jobs] == ["b", "a"]
    assert queue.spec(b.id) == {"n": 2, "m": [1, 2]}


def test_claim_is_atomic_across_threads(queue):
    for k in range(20):
        queue.submit({}, f"job{k}")
    got, lock = [], threading.Lock()

    def work(w):
        while (c := queue.claim(f"w{w}")) is not None:
            with lock:
                got.append(c[0].id)

    threads = [threading.Thread(target=work, args=(w,)) for w in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 20 and len(set(got)) == 20


def test_lost_worker_job_is_requeued_then_failed_after_max_attempts(queue, clock):
    job, _ = queue.submit({}, "j")
    first, _ = queue.claim("w1")
    assert first.attempts == 1
    clock.t += 11.0                      # lease expired: w1 died
    second, _ = queue.claim("w2")        # the reaper requeued it, w2 takes it
    assert second.id == job.id and second.attempts == 2
    assert not queue.heartbeat(job.id, "w1", 1)                 # the dead worker's late heartbeat is refused
    assert not queue.finish(job.id, "w1", 1, "succeeded")       # and so is its late result
    clock.t += 11.0
    queue.reap()
    j = queue.get(job.id)
    assert j.status == "failed" and "attempts exhausted" in j.error


def test_heartbeat_keeps_the_lease_and_reports_cancel(queue, clock):
    job, _ = queue.submit({}, "j")
    queue.claim("w")
    for _ in range(5):
        clock.t += 8.0
        assert queue.heartbeat(job.id, "w", 1, progress=0.5)
        queue.reap()
    assert queue.get(job.id).status == "running" and queue.get(job.id).progress == 0.5
    queue.cancel(job.id)
    assert not queue.heartbeat(job.id, "w", 1)
    assert queue.finish(job.id, "w", 1, "cancelled")
    assert queue.get(job.id).status == "cancelled"


def test_cancel_queued_never_starts(queue):
    job, _ = queue.submit({}, "j")
    assert queue.cancel(job.id).status == "cancelled"
    assert queue.claim("w") is None


def test_terminal_jobs_never_run_again(queue, clock):
    job, _ = queue.submit({}, "j")
    queue.claim("w")
    assert queue.finish(job.id, "w", 1, "succeeded")
    clock.t += 100.0
    queue.reap()
    assert queue.claim("w2") is None
    assert queue.get(job.id).status == "succeeded"
    assert not queue.finish(job.id, "w", 1, "failed")


def test_owners_see_only_their_jobs(queue):
    mine, _ = queue.submit({}, "mine", owner="a")
    queue.submit({}, "theirs", owner="b")
    assert queue.get(mine.id, owner="b") is None
    assert [j.name for j in queue.list(owner="a")[0]] == ["mine"]
    assert queue.cancel(mine.id, owner="b") is None


def test_release_puts_a_running_job_back_without_counting_the_attempt(queue):
    job, _ = queue.submit({}, "j")
    queue.claim("w")
    assert not queue.release(job.id, "other", 1, "not mine")
    assert queue.release(job.id, "w", 1, "queued again: worker stopped")
    j = queue.get(job.id)
    assert (j.status, j.attempts, j.message) == ("queued", 0, "queued again: worker stopped")
    again, _ = queue.claim("w2")
    assert again.id == job.id and again.attempts == 1


def test_release_of_a_job_whose_cancel_was_asked_cancels_it(queue):
    job, _ = queue.submit({}, "j")
    queue.claim("w")
    queue.cancel(job.id)
    assert queue.release(job.id, "w", 1, "queued again: worker stopped")
    assert queue.get(job.id).status == "cancelled" and queue.claim("w2") is None


def test_an_older_database_gains_the_new_columns(tmp_path):
    import sqlite3

    path = tmp_path / "old.sqlite3"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE jobs (id TEXT PRIMARY KEY, owner TEXT NOT NULL DEFAULT '', idempotency_key TEXT,"
               " name TEXT NOT NULL, kind TEXT NOT NULL DEFAULT 'study', spec TEXT NOT NULL, status TEXT NOT NULL,"
               " progress REAL NOT NULL DEFAULT 0, message TEXT NOT NULL DEFAULT '', created_at TEXT NOT NULL,"
               " created_ns INTEGER NOT NULL, started_at TEXT, finished_at TEXT, error TEXT,"
               " attempts INTEGER NOT NULL DEFAULT 0, worker TEXT, lease_until REAL,"
               " cancel_requested INTEGER NOT NULL DEFAULT 0)")
    db.execute("INSERT INTO jobs (id, idempotency_key, name, spec, status, created_at, created_ns)"
               " VALUES ('old', 'k', 'o', '{\"n\": 1}', 'queued', 'now', 1)")
    db.commit()
    db.close()
    q = Queue(path)
    assert q.submit({"n": 1}, "o", idempotency_key="k")[0].id == "old"       # the digest of the stored spec
    with pytest.raises(IdempotencyConflict):
        q.submit({"n": 2}, "o", idempotency_key="k")
    q.check_writable()

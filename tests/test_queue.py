"""The durable queue's state machine, with a controllable clock."""

import threading

import pytest

from orthodem.service.jobs.queue import Queue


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
    b, _ = queue.submit({"n": 2}, "b", idempotency_key="k")
    again, created = queue.submit({"n": 3}, "c", idempotency_key="k")
    assert created_a and not created and again.id == b.id
    jobs, count = queue.list()
    assert count == 2 and [j.name for j in jobs] == ["b", "a"]
    assert queue.spec(b.id) == {"n": 2}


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

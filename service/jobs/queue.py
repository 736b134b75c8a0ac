"""The embedded durable job queue: one SQLite file (WAL), no server.

Every state change is one short ``BEGIN IMMEDIATE`` transaction, so any number
of API and worker processes share the file safely. A worker claims the oldest
queued job atomically and holds it under a lease it renews by heartbeat; the
reaper (run by every worker and by the API) puts a running job whose lease
expired back to ``queued``, or to ``failed`` once it has used ``max_attempts``
runs. Transitions are guarded by the current status (and, for a running job,
by the claiming worker and attempt), so a late worker can never overwrite a
job that was reaped, cancelled or finished meanwhile:

    queued  -> running (claim) | cancelled (cancel)
    running -> succeeded | failed | cancelled (its worker) | queued (its worker, shutting down: release)
             | queued | failed (reaper)

An ``Idempotency-Key`` is stored with the SHA-256 of the normalised spec it
came with; the same key with another spec is refused (``IdempotencyConflict``).
``check_writable`` commits a write to a one-row ``health`` table and
``integrity`` runs SQLite's ``quick_check``: what ``/healthz`` asks before it
answers that the queue works. The database file is opened, never created,
after the queue's start: a database deleted under a running service is
reported unavailable, not silently replaced by an empty one.

With a ``journal`` (``journal.py``) every accepted job and every end is also
appended to an append-only file beside the results, before the transaction
commits, so ``recover`` can rebuild the queue from it. With ``adopt``, a job
whose complete result is already on disk (a worker wrote it, then the
database refused the finish) is marked succeeded wherever the queue meets it:
at a claim and at a reap, never run again nor counted as a lost attempt.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sqlite3
import time
import urllib.parse
import uuid
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from orthodem.schemas.job import TERMINAL, Job

from .journal import Journal
from .storage import DATABASE_CORRUPT, classify

log = logging.getLogger("orthodem.queue")

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    owner TEXT NOT NULL DEFAULT '',
    idempotency_key TEXT,
    name TEXT NOT NULL,
    kind TEXT NOT NULL DEFAULT 'study',
    spec TEXT NOT NULL,
    status TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    message TEXT NOT NULL DEFAULT '',
    created_at TEXT NOT NULL,
    created_ns INTEGER NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    error TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    worker TEXT,
    lease_until REAL,
    cancel_requested INTEGER NOT NULL DEFAULT 0
);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idem ON jobs(owner, idempotency_key) WHERE idempotency_key IS NOT NULL;
CREATE INDEX IF NOT EXISTS jobs_status ON jobs(status, created_ns);
CREATE TABLE IF NOT EXISTS health (id INTEGER PRIMARY KEY CHECK (id = 1), checked_at TEXT NOT NULL);
"""
MIGRATIONS = {"spec_sha256": "ALTER TABLE jobs ADD COLUMN spec_sha256 TEXT",
              "result_sha256": "ALTER TABLE jobs ADD COLUMN result_sha256 TEXT",
              "client": "ALTER TABLE jobs ADD COLUMN client TEXT NOT NULL DEFAULT ''"}
"""Columns added since the first schema, added to an older database when it is opened."""


class IdempotencyConflict(Exception):
    """An ``Idempotency-Key`` reused with a different spec; ``job`` is the key's job."""

    def __init__(self, job: Job):
        super().__init__(f"the Idempotency-Key was first used for job {job.id} with another spec")
        self.job = job


def spec_digest(spec: dict) -> str:
    """SHA-256 of a normalised spec (keys sorted), what an idempotency key is bound to."""
    return hashlib.sha256(json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


class DatabaseDamaged(Exception):
    """The queue's database file fails SQLite's integrity check, or is not a database."""


class Queue:
    """Jobs in the SQLite file ``path``; ``clock`` is time.time (tests may replace it).

    journal: where accepted jobs and their ends are also recorded (None: nowhere);
    adopt: ``adopt(job_id)`` -> the SHA-256 of the job's complete result on disk, or None."""

    def __init__(self, path: str | Path, lease_s: float = 30.0, max_attempts: int = 3, clock=time.time,
                 journal: Journal | None = None, adopt: Callable[[str], str | None] | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.lease_s, self.max_attempts, self.clock = lease_s, max_attempts, clock
        self.journal, self.adopt = journal, adopt
        try:
            self._create()
        except sqlite3.DatabaseError as exc:  # read-only, full, unreachable or damaged storage: every call
            log.warning("queue %s: %s", self.path, exc)  # says so (a 503, a worker's backoff), not a crash loop

    def _create(self) -> None:
        """The schema, and the columns of MIGRATIONS an older database lacks."""
        with self._connect(create=True) as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(SCHEMA)
            columns = {row["name"] for row in db.execute("PRAGMA table_info(jobs)")}
            for column, statement in MIGRATIONS.items():
                if column not in columns:
                    db.execute(statement)

    @contextmanager
    def _connect(self, create: bool = False):
        """A connection to the database file (created only with ``create``), closed on every path."""
        db = None
        try:
            uri = f"file:{urllib.parse.quote(str(self.path.resolve()))}?mode={'rwc' if create else 'rw'}"
            db = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None)
            db.row_factory = sqlite3.Row
            db.execute("PRAGMA busy_timeout=30000")
            db.execute("PRAGMA synchronous=NORMAL")
        except sqlite3.Error as exc:
            if db is not None:
                db.close()
            if not create and not self.path.exists():
                raise sqlite3.OperationalError(f"the job database {self.path.name} is missing "
                                               f"(run `orthodem recover`)") from exc
            raise self._explained(exc) if isinstance(exc, sqlite3.OperationalError) else exc from exc
        try:
            yield db
        finally:
            db.close()

    def _explained(self, exc: sqlite3.OperationalError) -> sqlite3.OperationalError:
        """SQLite says "unable to open database file" when a WAL database's directory is read-only
        (it cannot create the shared-memory file): say that instead."""
        try:
            read_only = bool(os.statvfs(self.path.parent).f_flag & os.ST_RDONLY)
        except OSError:
            return exc
        if read_only:
            return sqlite3.OperationalError(f"attempt to write a readonly database ({exc}: the data "
                                            f"directory's file system is read-only)")
        return exc

    @contextmanager
    def _write(self):
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise

    @staticmethod
    def _job(row) -> Job:
        return Job(id=row["id"], name=row["name"], kind=row["kind"], status=row["status"],
                   progress=row["progress"], message=row["message"], created_at=row["created_at"],
                   started_at=row["started_at"], finished_at=row["finished_at"], error=row["error"],
                   attempts=row["attempts"])

    # ------------------------------------------------------------------ API side
    def submit(self, spec: dict, name: str, owner: str = "", idempotency_key: str | None = None,
               kind: str = "study", client: str = "") -> tuple[Job, bool]:
        """Queue a job; returns (job, created). A known idempotency key returns its job if it came
        with the same spec, and raises IdempotencyConflict if not. ``client``: who sent it (the
        token's owner, else the address), for the per-client quota (``active_count``)."""
        digest = spec_digest(spec)
        with self._write() as db:
            if idempotency_key is not None:
                row = db.execute("SELECT * FROM jobs WHERE owner=? AND idempotency_key=?",
                                 (owner, idempotency_key)).fetchone()
                if row is not None:
                    if (row["spec_sha256"] or spec_digest(json.loads(row["spec"]))) != digest:
                        raise IdempotencyConflict(self._job(row))
                    return self._job(row), False
            job_id, created_at, created_ns = uuid.uuid4().hex, now_iso(), time.time_ns()
            db.execute(
                "INSERT INTO jobs (id, owner, client, idempotency_key, name, kind, spec, spec_sha256, status,"
                " created_at, created_ns) VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'queued', ?, ?)",
                (job_id, owner, client, idempotency_key, name, kind, json.dumps(spec), digest, created_at,
                 created_ns))
            row = db.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
            if self.journal is not None:  # before the commit: a job answered 202 is in the journal
                self.journal.append({"event": "accepted", "id": job_id, "owner": owner, "client": client,
                                     "idempotency_key": idempotency_key, "name": name, "kind": kind,
                                     "spec": spec, "created_at": created_at, "created_ns": created_ns})
        return self._job(row), True

    def has_key(self, owner: str, idempotency_key: str) -> bool:
        """Whether a job was submitted by ``owner`` with ``idempotency_key``."""
        with self._connect() as db:
            return db.execute("SELECT 1 FROM jobs WHERE owner=? AND idempotency_key=?",
                              (owner, idempotency_key)).fetchone() is not None

    def active_count(self, client: str) -> int:
        """Jobs of ``client`` queued or running."""
        with self._connect() as db:
            return db.execute("SELECT COUNT(*) FROM jobs WHERE client=? AND status IN ('queued', 'running')",
                              (client,)).fetchone()[0]

    def _ended(self, job_id: str, status: str) -> None:
        if self.journal is not None:
            self.journal.append({"event": "ended", "id": job_id, "status": status, "finished_at": now_iso()})

    def get(self, job_id: str, owner: str | None = None) -> Job | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return self._job(row)

    def get_many(self, ids: list[str]) -> dict[str, tuple[Job, str]]:
        """The jobs of ``ids`` that exist, by id, each with its owner (one query per 500 ids)."""
        out = {}
        with self._connect() as db:
            for k in range(0, len(ids), 500):
                chunk = ids[k:k + 500]
                rows = db.execute(f"SELECT * FROM jobs WHERE id IN ({','.join('?' * len(chunk))})", chunk).fetchall()
                out.update({r["id"]: (self._job(r), r["owner"]) for r in rows})
        return out

    def spec(self, job_id: str) -> dict:
        with self._connect() as db:
            return json.loads(db.execute("SELECT spec FROM jobs WHERE id=?", (job_id,)).fetchone()["spec"])

    def list(self, owner: str | None = None, status: str | None = None, limit: int = 50,
             offset: int = 0) -> tuple[list[Job], int]:
        where, args = [], []
        if owner is not None:
            where.append("owner=?")
            args.append(owner)
        if status:
            where.append("status=?")
            args.append(status)
        clause = ("WHERE " + " AND ".join(where)) if where else ""
        with self._connect() as db:
            count = db.execute(f"SELECT COUNT(*) FROM jobs {clause}", args).fetchone()[0]
            rows = db.execute(f"SELECT * FROM jobs {clause} ORDER BY created_ns DESC LIMIT ? OFFSET ?",
                              [*args, limit, offset]).fetchall()
        return [self._job(r) for r in rows], count

    def cancel(self, job_id: str, owner: str | None = None) -> Job | None:
        """A queued job is cancelled at once; a running one is asked to stop."""
        with self._write() as db:
            row = db.execute("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
            if row is None or (owner is not None and row["owner"] != owner):
                return None
            if row["status"] == "queued":
                db.execute("UPDATE jobs SET status='cancelled', finished_at=?, message='cancelled before start'"
                           " WHERE id=? AND status='queued'", (now_iso(), job_id))
                self._ended(job_id, "cancelled")
            elif row["status"] == "running":
                db.execute("UPDATE jobs SET cancel_requested=1 WHERE id=? AND status='running'", (job_id,))
        return self.get(job_id)

    def integrity(self) -> str | None:
        """None when SQLite's ``quick_check`` finds the database whole, else what it found (a database
        that cannot be read for a storage fault, read-only or missing, is not called damaged: the
        write check reports those)."""
        try:
            with self._connect() as db:
                rows = [r[0] for r in db.execute("PRAGMA quick_check").fetchall()]
        except sqlite3.DatabaseError as exc:  # damaged, or a storage fault that other checks report
            fault = classify(exc)
            return f"the job database does not read: {exc}" if fault is None or fault.code == DATABASE_CORRUPT \
                else None
        return None if rows == ["ok"] else "; ".join(rows[:3])

    def ping(self) -> bool:
        with self._connect() as db:
            return db.execute("SELECT 1").fetchone()[0] == 1

    def check_writable(self) -> None:
        """Commit one small write (the ``health`` row); raises what the database raises when it cannot."""
        with self._write() as db:
            db.execute("INSERT OR REPLACE INTO health (id, checked_at) VALUES (1, ?)", (now_iso(),))

    # --------------------------------------------------------------- worker side
    def claim(self, worker: str) -> tuple[Job, dict] | None:
        """Atomically take the oldest queued job: (job, spec), or None. A queued job whose complete
        result is on disk already (``adopt``) is marked succeeded instead of run again."""
        self.reap()
        with self._write() as db:
            while True:
                row = db.execute("SELECT * FROM jobs WHERE status='queued' ORDER BY created_ns LIMIT 1").fetchone()
                if row is None:
                    return None
                if not self._adopted(db, row["id"], "status='queued'"):
                    break
            db.execute(
                "UPDATE jobs SET status='running', worker=?, attempts=attempts+1, lease_until=?,"
                " started_at=?, progress=0, message='started', error=NULL WHERE id=? AND status='queued'",
                (worker, self.clock() + self.lease_s, now_iso(), row["id"]))
            row = db.execute("SELECT * FROM jobs WHERE id=?", (row["id"],)).fetchone()
        return self._job(row), json.loads(row["spec"])

    def heartbeat(self, job_id: str, worker: str, attempt: int, progress: float | None = None,
                  message: str | None = None) -> bool:
        """Renew the lease (and progress); returns False when the worker must stop
        (cancel requested, or the job is no longer this worker's)."""
        with self._write() as db:
            row = db.execute("SELECT status, worker, attempts, cancel_requested FROM jobs WHERE id=?",
                             (job_id,)).fetchone()
            if row is None or row["status"] != "running" or row["worker"] != worker or row["attempts"] != attempt:
                return False
            sets, args = ["lease_until=?"], [self.clock() + self.lease_s]
            if progress is not None:
                sets.append("progress=?")
                args.append(min(max(progress, 0.0), 1.0))
            if message is not None:
                sets.append("message=?")
                args.append(message)
            db.execute(f"UPDATE jobs SET {', '.join(sets)} WHERE id=?", [*args, job_id])
            return not row["cancel_requested"]

    def finish(self, job_id: str, worker: str, attempt: int, status: str, error: str | None = None,
               message: str = "", result_sha256: str | None = None) -> bool:
        """Move this worker's running job to a terminal status (with the SHA-256 of its result file);
        False if it was not its job any more."""
        assert status in TERMINAL
        with self._write() as db:
            cur = db.execute(
                "UPDATE jobs SET status=?, error=?, message=?, finished_at=?, lease_until=NULL, result_sha256=?,"
                " progress=CASE WHEN ?='succeeded' THEN 1.0 ELSE progress END"
                " WHERE id=? AND status='running' AND worker=? AND attempts=?",
                (status, error, message, now_iso(), result_sha256, status, job_id, worker, attempt))
            if cur.rowcount == 1:
                self._ended(job_id, status)
            return cur.rowcount == 1

    def _adopted(self, db, job_id: str, where: str) -> bool:
        """Mark ``job_id`` (in the state ``where``) succeeded if its complete result is on disk."""
        digest = self.adopt(job_id) if self.adopt is not None else None
        if digest is None:
            return False
        cur = db.execute(f"UPDATE jobs SET status='succeeded', finished_at=?, lease_until=NULL, progress=1.0,"
                         f" result_sha256=?, message='done (its result, written before a storage fault, adopted)'"
                         f" WHERE id=? AND {where}", (now_iso(), digest, job_id))
        if cur.rowcount == 1:
            log.warning("job %s: adopted the result it wrote before a storage fault", job_id)
            self._ended(job_id, "succeeded")
        return cur.rowcount == 1

    def result_sha256(self, job_id: str) -> str | None:
        """The SHA-256 of a succeeded job's result file, as its worker stored it."""
        with self._connect() as db:
            row = db.execute("SELECT result_sha256 FROM jobs WHERE id=?", (job_id,)).fetchone()
        return None if row is None else row["result_sha256"]

    def release(self, job_id: str, worker: str, attempt: int, message: str) -> bool:
        """Put this worker's running job back to ``queued`` (the worker is stopping, or its storage
        failed): the run does not count as an attempt; a job whose cancel was asked meanwhile is
        cancelled instead. False if it was not its job any more."""
        with self._write() as db:
            row = db.execute("SELECT cancel_requested FROM jobs WHERE id=?", (job_id,)).fetchone()
            cur = db.execute(
                "UPDATE jobs SET worker=NULL, lease_until=NULL, attempts=attempts-1, progress=0,"
                " status=CASE WHEN cancel_requested=1 THEN 'cancelled' ELSE 'queued' END,"
                " finished_at=CASE WHEN cancel_requested=1 THEN ? ELSE NULL END,"
                " message=CASE WHEN cancel_requested=1 THEN 'cancelled' ELSE ? END"
                " WHERE id=? AND status='running' AND worker=? AND attempts=?",
                (now_iso(), message, job_id, worker, attempt))
            if cur.rowcount == 1 and row is not None and row["cancel_requested"]:
                self._ended(job_id, "cancelled")
            return cur.rowcount == 1

    def reap(self) -> int:
        """Settle running jobs whose lease expired: adopted where their result is complete on disk,
        cancelled where a cancel was asked, failed past ``max_attempts``, else queued again."""
        t = self.clock()
        done = 0
        with self._write() as db:
            expired = db.execute("SELECT id, attempts, cancel_requested FROM jobs WHERE status='running'"
                                 " AND lease_until < ?", (t,)).fetchall()
            for row in expired:
                job_id, where = row["id"], "status='running' AND lease_until < ?"
                if self._adopted(db, job_id, f"status='running' AND lease_until < {t!r}"):
                    done += 1
                elif row["cancel_requested"]:
                    done += db.execute("UPDATE jobs SET status='cancelled', finished_at=?, lease_until=NULL,"
                                       f" message='cancelled' WHERE id=? AND {where}", (now_iso(), job_id, t)).rowcount
                    self._ended(job_id, "cancelled")
                elif row["attempts"] >= self.max_attempts:
                    done += db.execute("UPDATE jobs SET status='failed', finished_at=?, lease_until=NULL,"
                                       " error='worker lost ' || attempts || ' time(s): attempts exhausted'"
                                       f" WHERE id=? AND {where}", (now_iso(), job_id, t)).rowcount
                    self._ended(job_id, "failed")
                else:
                    done += db.execute("UPDATE jobs SET status='queued', worker=NULL, lease_until=NULL,"
                                       f" message='worker lost, queued again' WHERE id=? AND {where}",
                                       (job_id, t)).rowcount
        return done

    # ------------------------------------------------------------ retention, recovery
    def purge(self, older_than_s: float) -> list[str]:
        """Remove the jobs that ended (succeeded, failed, cancelled) more than ``older_than_s`` ago;
        a queued or running job is never removed. Returns their ids (the caller removes their files)."""
        cutoff = datetime.fromtimestamp(self.clock() - older_than_s, timezone.utc).isoformat(timespec="milliseconds")
        with self._write() as db:
            ids = [r["id"] for r in db.execute(
                "SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') AND finished_at < ?",
                (cutoff,)).fetchall()]
            db.executemany("DELETE FROM jobs WHERE id=?", [(i,) for i in ids])
        return ids

    def recover(self, journal: Journal) -> dict[str, int]:
        """Add to the queue every job of ``journal`` it lacks: ended ones as they ended, ones with a
        complete result on disk succeeded, the others queued. Returns the count by status added."""
        added: dict[str, int] = {}
        with self._write() as db:
            known = {r["id"] for r in db.execute("SELECT id FROM jobs").fetchall()}
            for job_id, r in journal.jobs().items():
                if job_id in known:
                    continue
                digest = self.adopt(job_id) if self.adopt is not None else None
                status = r["status"] if r["status"] in TERMINAL else "succeeded" if digest else "queued"
                spec = r.get("spec") or {}
                cur = db.execute(  # OR IGNORE: a job whose commit failed (no 202) may share its key with a retry
                    "INSERT OR IGNORE INTO jobs (id, owner, client, idempotency_key, name, kind, spec, spec_sha256, status,"
                    " created_at, created_ns, finished_at, result_sha256, message, progress)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (job_id, r.get("owner", ""), r.get("client", ""), r.get("idempotency_key"), r.get("name", ""),
                     r.get("kind", "study"), json.dumps(spec), spec_digest(spec), status, r.get("created_at", now_iso()),
                     r.get("created_ns", 0), r.get("finished_at") if status != "queued" else None, digest,
                     f"recovered from the journal ({status})", 1.0 if status == "succeeded" else 0.0))
                if cur.rowcount:
                    added[status] = added.get(status, 0) + 1
        return added

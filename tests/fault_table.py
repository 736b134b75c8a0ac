"""The service under faults, against a real ``orthodem serve``: each row of the reliability table
injected and measured (docs/guides/service.md, "Faults measured").

    .venv/bin/python tests/fault_table.py            # the full figures (500 streams, 2,400 jobs)
    .venv/bin/python tests/fault_table.py --quick    # smaller counts (what make test runs)

Every server listens on 127.0.0.1 only, every loop is bounded in count and time, and every process
it starts is ended before it returns. Prints one line per fault: what was done, what happened, and
whether that is what the service promises (``held``); exits 1 if a row did not hold.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

PY = sys.executable
R = 2.381e-4
QUICK = {"name": "quick", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
         "tests": {"in_axis": ["x"], "off_axis_deg": [], "strain": 0.005, "small_strain": None},
         "solver": {"device": "cpu"}}
SLOW = {**QUICK, "name": "slow", "specimen": {"arrangement": "regular", "size": 14 * 2 * R},
        "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [10, 20, 30, 40, 50, 60, 70, 80], "strain": 0.005,
                  "small_strain": None}}


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``orthodem serve`` on a free loopback port over ``data``; ended on exit."""

    def __init__(self, data: Path, workers: int = 1, **env):
        self.data, self.port = data, _port()
        self.env = {**os.environ, "ORTHODEM_DATA_DIR": str(data), "ORTHODEM_LEASE_S": "4",
                    "ORTHODEM_REAP_EVERY_S": "1", "ORTHODEM_WORKER_TIMEOUT_S": "6", **{k.upper(): str(v)
                                                                                        for k, v in env.items()}}
        self.proc = subprocess.Popen([PY, "-m", "orthodem.service.cli", "serve", "--port", str(self.port),
                                      "--workers", str(workers)], env=self.env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        self.url = f"http://127.0.0.1:{self.port}"

    def __enter__(self):
        deadline = time.time() + 60
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"serve exited {self.proc.returncode}: {self.proc.stderr.read()[-500:]}")
            try:
                self.get("/healthz")
                return self
            except (OSError, urllib.error.URLError):
                time.sleep(0.2)
        raise RuntimeError("serve did not answer in 60 s")

    def __exit__(self, *exc):
        self.stop()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def request(self, method: str, path: str, body=None, headers=None, raw: bytes | None = None):
        data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
        req = urllib.request.Request(self.url + path, data=data, method=method,
                                     headers={"content-type": "application/json", **(headers or {})})
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()

    def get(self, path: str):
        return self.request("GET", path)

    def post(self, spec):
        status, body = self.request("POST", "/v1/jobs", spec)
        return status, json.loads(body)

    def job(self, job_id: str) -> dict:
        return json.loads(self.get(f"/v1/jobs/{job_id}")[1])

    def wait(self, job_id: str, timeout: float = 120.0, status=("succeeded", "failed", "cancelled")) -> dict:
        deadline = time.time() + timeout
        while time.time() < deadline:
            job = self.job(job_id)
            if job.get("status") in status:
                return job
            time.sleep(0.2)
        return self.job(job_id)


ROWS: list[tuple[str, str, bool]] = []


def row(fault: str, figures: str, held: bool) -> None:
    ROWS.append((fault, figures, held))
    print(f"{'held' if held else 'BROKE':5s}  {fault}: {figures}", flush=True)


def fault_finish_refused(base: Path) -> None:
    """The database refuses writes as a run ends: another process holds it locked past SQLite's
    30 s busy timeout, so the worker's finish, its heartbeats and the reaper are all refused
    ("database is locked") and the job's lease runs out meanwhile."""
    data = base / "finish"
    with Server(data) as s:
        _, job = s.post(SLOW)
        s.wait(job["id"], 60, ("running",))
        lock = sqlite3.connect(data / "queue.sqlite3", isolation_level=None, timeout=60)
        while s.job(job["id"])["progress"] < 0.9:
            time.sleep(0.05)
        lock.execute("BEGIN EXCLUSIVE")  # every write waits: SQLite's busy timeout, then "database is locked"
        time.sleep(35.0)
        lock.execute("ROLLBACK")
        lock.close()
        done = s.wait(job["id"], 120)
        code = s.get(f"/v1/jobs/{job['id']}/result")[0]
    row("the database refuses writes for 35 s as a run ends", f"{done['status']}, attempts {done['attempts']}, "
        f"result {code}", done["status"] == "succeeded" and code == 200)


def fault_database_deleted(base: Path) -> None:
    data = base / "deleted"
    with Server(data, workers=0) as s:
        ids = [s.post({**QUICK, "name": f"j{k}"})[1]["id"] for k in range(37)]
        for name in ("queue.sqlite3", "queue.sqlite3-wal", "queue.sqlite3-shm"):
            (data / name).unlink(missing_ok=True)
        health = s.get("/healthz")[0]
        post = s.post(QUICK)[0]
    with Server(data, workers=0) as s:
        listed = json.loads(s.get("/v1/jobs?limit=500")[1])
        back = sum(1 for j in listed["data"] if j["id"] in ids)
    row("the database file deleted while running", f"/healthz {health}, POST {post}; after a restart {back} of "
        f"37 accepted jobs back", health == 503 and post == 503 and back == 37)


def fault_database_damaged(base: Path) -> None:
    data = base / "damaged"
    with Server(data, workers=0) as s:
        for k in range(35):
            s.post({**QUICK, "name": f"j{k}"})
    db = sqlite3.connect(data / "queue.sqlite3")
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.close()
    with open(data / "queue.sqlite3", "r+b") as f:
        f.seek(4096)
        f.write(os.urandom(8192))
    start = subprocess.run([PY, "-m", "orthodem.service.cli", "serve", "--workers", "0", "--port", str(_port())],
                           env={**os.environ, "ORTHODEM_DATA_DIR": str(data)}, capture_output=True, text=True,
                           timeout=60)
    with open(data / "queue.sqlite3", "r+b") as f:
        f.write(os.urandom(100))     # a garbage header too
    header = subprocess.run([PY, "-m", "orthodem.service.cli", "worker"], env={**os.environ,
                            "ORTHODEM_DATA_DIR": str(data)}, capture_output=True, text=True, timeout=60)
    recover = subprocess.run([PY, "-m", "orthodem.service.cli", "recover"], env={**os.environ,
                             "ORTHODEM_DATA_DIR": str(data)}, capture_output=True, text=True, timeout=60)
    with Server(data, workers=0) as s:
        count = json.loads(s.get("/v1/jobs?limit=500")[1])["count"]
        health = s.get("/healthz")[0]
    held = start.returncode == 4 and header.returncode == 4 and "Traceback" not in start.stderr + header.stderr
    row("two garbage pages in the database, then a garbage header", f"serve exit {start.returncode}, worker exit "
        f"{header.returncode}, no traceback; `orthodem recover`: {recover.stdout.strip().splitlines()[-1]}; "
        f"{count} of 35 jobs, /healthz {health}", held and count == 35 and health == 200)


def fault_worker_hung(base: Path) -> None:
    data = base / "hung"
    with Server(data) as s:
        _, job = s.post(SLOW)
        s.wait(job["id"], 60, ("running",))
        beat = next((data / "workers").glob("*.beat"))
        pid = int(beat.read_text().split()[0])
        os.kill(pid, signal.SIGSTOP)
        t0 = time.time()
        done = s.wait(job["id"], 180)
        took = time.time() - t0
        workers = json.loads(s.get("/healthz")[1])["workers"]
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
    row("a worker hung (SIGSTOP) mid-job", f"ended and replaced; the job {done['status']} {took:.0f} s after "
        f"the stop (attempts {done['attempts']}); /healthz workers {workers}",
        done["status"] == "succeeded" and workers == 1)


async def _streams(port: int, job_id: str, n: int) -> list:
    conns = []
    for _ in range(n):
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        writer.write(f"GET /v1/jobs/{job_id}/events HTTP/1.1\r\nHost: x\r\n\r\n".encode())
        conns.append((reader, writer))
    await asyncio.gather(*(w.drain() for _, w in conns))
    return conns


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def fault_streams(base: Path, n: int, timed: bool = True) -> None:
    data = base / "streams"
    with Server(data, workers=0, orthodem_max_streams=n + 10) as s:
        _, job = s.post(QUICK)

        async def scenario():
            async def probe(into):
                for _ in range(20):
                    t = time.perf_counter()
                    await asyncio.to_thread(s.get, "/healthz")
                    into.append(time.perf_counter() - t)
                    await asyncio.sleep(0.05)

            connecting, open_ = [], []
            opening = asyncio.create_task(_streams(s.port, job["id"], n))
            await probe(connecting)
            conns = await opening
            await asyncio.sleep(1.0)
            c0, t0 = _cpu_s(s.proc.pid), time.time()
            await asyncio.sleep(5.0)
            cpu = (_cpu_s(s.proc.pid) - c0) / (time.time() - t0)
            await probe(open_)
            for _, w in conns:
                w.close()
            return connecting, open_, cpu

        connecting, timings, cpu = asyncio.run(scenario())
    with Server(base / "streams-cap", workers=0) as s:
        _, job = s.post(QUICK)

        async def capped():
            conns = await _streams(s.port, job["id"], 20)
            await asyncio.sleep(0.5)
            code = await asyncio.to_thread(s.get, f"/v1/jobs/{job['id']}/events")
            for _, w in conns:
                w.close()
            return code[0]

        over = asyncio.run(capped())
    worst = max(timings)
    row(f"{n} clients open /v1/jobs/{{id}}/events", f"/healthz with them open: median "
        f"{1e3 * statistics.median(timings):.0f} ms, worst {1e3 * worst:.0f} ms (while they connect: median "
        f"{1e3 * statistics.median(connecting):.0f} ms, worst {1e3 * max(connecting):.0f} ms); the idle streams "
        f"{cpu:.2f} of a core; the 21st stream of one client {over}",
        (worst < 0.1 or not timed) and worst < 5.0 and over == 429)


def fault_flood(base: Path, n: int) -> None:
    data = base / "flood"
    nodes = [k / 2 for k in range(181)]  # every half degree
    table = {"theta_deg": nodes, "phi_deg": nodes[:90], "young_modulus": [[1.234567e8] * 90 for _ in range(181)]}
    size = len(json.dumps({"bonds": {"law": "table", "table": table}}))
    with Server(data, workers=0) as s:
        big = s.post({"bonds": {"law": "table", "table": table}})
        codes = [s.post({**QUICK, "name": f"j{k}"})[0] for k in range(n)]
    row(f"one client posts {n} jobs, and a {size / 1e3:.0f} KB table spec",
        f"{codes.count(202)} accepted, {codes.count(429)} refused 429 (ORTHODEM_MAX_ACTIVE_JOBS 100); the table "
        f"spec {big[0]}", codes.count(202) == 100 and codes.count(429) == n - 100 and big[0] == 422)


def fault_extreme_tables(base: Path) -> None:
    with Server(base / "tables", workers=0) as s:
        codes = [s.post({"bonds": {"law": "table", "table": {"theta_deg": [0, 90], "phi_deg": [0, 90],
                                                               "young_modulus": nodes}}})[0]
                 for nodes in ([[1e15, 1e8], [1e8, 1e8]], [[1e300, 1e-300], [1e8, 1e8]])]
    row("a table law with nodes 1e15 Pa, or 1e300 and 1e-300", f"POST {codes[0]} / {codes[1]}", codes == [422, 422])


def fault_tampered(base: Path) -> None:
    data = base / "tampered"
    with Server(data) as s:
        _, job = s.post(QUICK)
        s.wait(job["id"], 120)
        j = data / "results" / f"{job['id']}.json"
        text = j.read_text()
        k = text.index('"E": ') + 5
        j.write_text(text[:k] + str((int(text[k]) + 1) % 10) + text[k + 1:])
        h = data / "results" / f"{job['id']}.h5"
        raw = bytearray(h.read_bytes())
        raw[len(raw) // 2: len(raw) // 2 + 16384] = os.urandom(min(16384, len(raw) // 2))
        h.write_bytes(bytes(raw))
        codes = s.get(f"/v1/jobs/{job['id']}/result")[0], s.get(f"/v1/jobs/{job['id']}/result.h5")[0]
    row("16 KB of garbage in a stored .h5, one digit changed in a result JSON", f"served {codes[1]} / {codes[0]} "
        f"result_corrupt", codes == (500, 500))


def fault_buckled(base: Path) -> None:
    spec = base / "buckled.json"
    spec.write_text(json.dumps({**QUICK, "specimen": {"arrangement": "regular", "size": 6 * 2 * R},
                                "bonds": {"radius_ratio": 0.1},
                                "tests": {"in_axis": ["x"], "off_axis_deg": [], "strain": 0.05}}))
    run = subprocess.run([PY, "-m", "orthodem.service.cli", "run", str(spec), "--quiet"], capture_output=True,
                         text=True, timeout=300)
    row("radius ratio 0.1 at 5 %", f"exit {run.returncode}, " + ("flagged buckled" if "buckled" in run.stderr
                                                                  else "not flagged"),
        run.returncode == 3 and "buckled" in run.stderr)


def fault_tokens(base: Path) -> None:
    short = subprocess.run([PY, "-m", "orthodem.service.cli", "serve", "--host", "0.0.0.0", "--workers", "0"],
                           env={**os.environ, "ORTHODEM_DATA_DIR": str(base / "tokens"), "ORTHODEM_API_TOKENS": "x"},
                           capture_output=True, text=True, timeout=60)
    with Server(base / "dup", workers=0) as s:
        dup = s.request("POST", "/v1/jobs", raw=b'{"specimen": {"size": -1, "size": 0.002}}')
    row("a one-character token beyond localhost; a body with a duplicate key",
        f"serve exit {short.returncode}; POST {dup[0]} {json.loads(dup[1])['detail'][0]!r}",
        short.returncode == 2 and dup[0] == 422)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller counts (100 streams, 150 jobs), and the "
                        "/healthz latency reported, not judged (a loaded test machine)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        for fault in (fault_finish_refused, fault_database_deleted, fault_database_damaged, fault_worker_hung,
                      lambda b: fault_streams(b, 100 if args.quick else 500, timed=not args.quick),
                      lambda b: fault_flood(b, 150 if args.quick else 2400),
                      fault_extreme_tables, fault_tampered, fault_buckled, fault_tokens):
            fault(base)
    broke = [r for r in ROWS if not r[2]]
    print(f"{len(ROWS) - len(broke)} held, {len(broke)} broke")
    return 1 if broke else 0


if __name__ == "__main__":
    sys.exit(main())

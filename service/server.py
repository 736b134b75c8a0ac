"""``orthodem serve`` and ``orthodem worker``.

``serve`` runs the API (uvicorn) in this process and ``--workers`` worker
processes beside it (each ``orthodem worker`` on the same data directory),
restarting any worker that dies, after a pause that doubles while workers keep
dying young (up to ``backoff_max_s``); the queue's lease and reaper put the
job of a dead worker back to ``queued``. Warp's CPU backend runs one thread
per process, so on a 2-core machine two workers double throughput.

Stopping: SIGTERM or SIGINT to ``serve`` stops uvicorn, then sends SIGTERM to
every worker, which stops its running job and puts it back to ``queued``, and
waits for them (``STOP_WAIT_S``, then SIGKILL). uvicorn re-raises the signal
it caught once it has shut down; with the default SIGTERM disposition that
killed ``serve`` before it could stop its workers, so ``serve`` handles
SIGTERM itself. A worker started by ``serve`` also stops when ``serve`` is
gone (killed with -9), instead of running on re-parented.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
import threading
import time

import uvicorn

from orthodem.service.api.app import create_app
from orthodem.service.jobs.data_dir import beats, check_at_start, recover
from orthodem.service.jobs.queue import DatabaseDamaged
from orthodem.service.jobs.storage import probe_directory
from orthodem.service.jobs.worker import Worker
from orthodem.service.settings import Settings

EXIT_BAD_SETTINGS = 2
"""``serve`` refused its settings (a short token while binding beyond localhost, no token)."""
EXIT_DATABASE_DAMAGED = 4
"""``serve`` or ``worker`` found the job database damaged: ``orthodem recover`` rebuilds it."""
MIN_TOKEN_CHARS = 32
"""Characters a token needs where the server binds beyond localhost: 32 hex characters hold 128 bits."""
STOP_WAIT_S = 15.0
"""How long ``serve`` waits for its workers to put their jobs back before it kills them."""
YOUNG_S = 10.0
"""A worker that exits sooner than this after its start counts as a crash loop (restart backs off)."""

log = logging.getLogger("orthodem.server")


def _settings(args) -> Settings:
    overrides = {}
    if getattr(args, "data_dir", None):
        overrides["data_dir"] = args.data_dir
    return Settings(**overrides)


def _logging() -> None:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s")


def _watch_parent(pid: int, stop: threading.Event) -> None:
    """Set ``stop`` once the process ``pid`` (this worker's ``serve``) is gone."""
    while not stop.wait(1.0):
        if os.getppid() != pid:
            log.warning("serve (pid %d) is gone: stopping", pid)
            stop.set()


def _damaged(exc: DatabaseDamaged) -> int:
    print(f"error: {exc}", file=sys.stderr)
    return EXIT_DATABASE_DAMAGED


def cmd_worker(args) -> int:
    _logging()
    settings = _settings(args)
    try:
        check_at_start(settings)
    except DatabaseDamaged as exc:
        return _damaged(exc)
    worker = Worker(settings)
    signal.signal(signal.SIGTERM, lambda *_: worker.shutdown.set())
    if getattr(args, "parent", None):
        threading.Thread(target=_watch_parent, args=(args.parent, worker.shutdown), daemon=True).start()
    log.info("orthodem worker %s on %s", worker.id, settings.data_dir)
    try:
        worker.serve_forever()
    except KeyboardInterrupt:
        pass
    log.info("orthodem worker %s stopped", worker.id)
    return 0


class Workers:
    """The worker processes of ``serve``: started, restarted with backoff, stopped."""

    def __init__(self, settings: Settings, n: int):
        self.settings, self.stopping = settings, threading.Event()
        self.procs: list[subprocess.Popen] = []
        self.started: list[float] = []
        self.delay = settings.poll_s
        for _ in range(n):
            self.procs.append(self._spawn())
            self.started.append(time.monotonic())

    def _spawn(self) -> subprocess.Popen:
        env = dict(os.environ, ORTHODEM_DATA_DIR=str(self.settings.data_dir))
        return subprocess.Popen([sys.executable, "-m", "orthodem.service.cli", "worker", "--parent", str(os.getpid())],
                                env=env)

    def end_hung(self) -> None:
        """SIGKILL every worker alive whose beat is older than ``worker_timeout_s`` (stopped, or hung):
        its job's lease runs out and another worker runs it; ``supervise`` starts a new worker."""
        last, now = beats(self.settings), time.time()
        if probe_directory(self.settings.workers_dir, self.settings.min_free_bytes) is not None:
            return  # the storage refuses the beats: a storage fault, which the workers back off on
        for k, proc in enumerate(self.procs):
            if proc.poll() is not None:
                continue
            stamp = last.get(proc.pid, now - (time.monotonic() - self.started[k]))  # no beat yet: since its start
            if now - stamp > self.settings.worker_timeout_s:
                log.warning("worker %d has not beaten for %.0f s: ended, another starts", proc.pid, now - stamp)
                proc.kill()
                proc.wait()
                for path in self.settings.workers_dir.glob("*.beat"):
                    try:
                        if path.read_text().split()[:1] == [str(proc.pid)]:
                            path.unlink(missing_ok=True)
                    except OSError:
                        continue

    def supervise(self) -> None:
        """Restart dead workers, end hung ones; a crash loop (workers dying young) doubles the pause
        between restarts."""
        while not self.stopping.wait(1.0):
            self.end_hung()
            for k, proc in enumerate(self.procs):
                if proc.poll() is None or self.stopping.is_set():
                    continue
                young = time.monotonic() - self.started[k] < YOUNG_S
                self.delay = min(self.settings.backoff_max_s, 2 * self.delay) if young else self.settings.poll_s
                log.warning("worker %d exited (%s)%s; starting another in %.1f s", proc.pid, proc.returncode,
                            " soon after its start" if young else "", self.delay)
                if self.stopping.wait(self.delay):
                    return
                self.procs[k], self.started[k] = self._spawn(), time.monotonic()

    def stop(self) -> None:
        """SIGTERM to every worker (each puts its job back to the queue), SIGKILL after STOP_WAIT_S."""
        self.stopping.set()
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + STOP_WAIT_S
        for proc in self.procs:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("worker %d did not stop in %.0f s: killed", proc.pid, STOP_WAIT_S)
                proc.kill()
                proc.wait()


def _terminated(signum, frame):
    raise SystemExit(0)


def cmd_serve(args) -> int:
    _logging()
    settings = _settings(args)
    host = args.host or settings.host
    if host not in ("127.0.0.1", "localhost", "::1"):
        if not settings.api_tokens:
            print("error: binding beyond localhost needs ORTHODEM_API_TOKENS", file=sys.stderr)
            return EXIT_BAD_SETTINGS
        short = [k for k, t in enumerate(settings.api_tokens) if len(t) < MIN_TOKEN_CHARS]
        if short:
            print(f"error: binding beyond localhost needs tokens of at least {MIN_TOKEN_CHARS} characters "
                  f"(128 bits as hex: `python -c 'import secrets; print(secrets.token_hex(16))'`); token(s) "
                  f"{', '.join(str(k + 1) for k in short)} of ORTHODEM_API_TOKENS are shorter", file=sys.stderr)
            return EXIT_BAD_SETTINGS
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    try:
        check_at_start(settings)
    except DatabaseDamaged as exc:
        return _damaged(exc)
    signal.signal(signal.SIGTERM, _terminated)    # before any worker exists: see the module docstring
    workers = Workers(settings, settings.workers if args.workers is None else args.workers)
    try:
        threading.Thread(target=workers.supervise, daemon=True).start()
        uvicorn.run(create_app(settings), host=host, port=args.port or settings.port, log_level="warning",
                    timeout_graceful_shutdown=5)
    except KeyboardInterrupt:
        pass
    finally:
        workers.stop()
        log.info("orthodem serve stopped")
    return 0


def cmd_recover(args) -> int:
    """Rebuild the queue from the journal (a damaged database moved aside first)."""
    _logging()
    settings = _settings(args)
    moved, added = recover(settings)
    if moved is not None:
        print(f"the damaged database was moved to {moved}")
    total = sum(added.values())
    print(f"recovered {total} job(s) from the journal" + (f": {', '.join(f'{n} {s}' for s, n in sorted(added.items()))}"
                                                          if total else ""))
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("serve", help="API, durable queue, workers and dashboard in one command")
    p.add_argument("--host", help="address to listen on (default ORTHODEM_HOST, 127.0.0.1)")
    p.add_argument("--port", type=int, help="port to listen on (default ORTHODEM_PORT, 8000)")
    p.add_argument("--workers", type=int, help="worker processes (default ORTHODEM_WORKERS or 1)")
    p.add_argument("--data-dir", help="overrides ORTHODEM_DATA_DIR")
    p.set_defaults(func=cmd_serve)
    p = sub.add_parser("worker", help="a worker alone, against the same data directory")
    p.add_argument("--data-dir", help="overrides ORTHODEM_DATA_DIR")
    p.add_argument("--parent", type=int, help=argparse.SUPPRESS)   # serve's pid: stop when it is gone
    p.set_defaults(func=cmd_worker)
    p = sub.add_parser("recover", help="rebuild the job queue from its journal (a damaged database is moved aside)")
    p.add_argument("--data-dir", help="overrides ORTHODEM_DATA_DIR")
    p.set_defaults(func=cmd_recover)

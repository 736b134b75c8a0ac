"""``orthodem serve`` and ``orthodem worker``.

``serve`` runs the API (uvicorn) in this process and ``--workers`` worker
processes beside it (each ``orthodem worker`` on the same data directory),
restarting any worker that dies; the queue's lease and reaper put the job of a
dead worker back to ``queued``. Warp's CPU backend runs one thread per
process, so on a 2-core machine two workers double throughput.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

from orthodem.service.settings import Settings


def _settings(args) -> Settings:
    overrides = {}
    if getattr(args, "data_dir", None):
        overrides["data_dir"] = args.data_dir
    return Settings(**overrides)


def cmd_worker(args) -> int:
    from orthodem.service.jobs.worker import Worker

    settings = _settings(args)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    worker = Worker(settings)
    print(f"orthodem worker {worker.id} on {settings.data_dir}", flush=True)
    try:
        worker.serve_forever(stop)
    except KeyboardInterrupt:
        pass
    return 0


def _spawn_worker(settings: Settings) -> subprocess.Popen:
    env = dict(os.environ, ORTHODEM_DATA_DIR=str(settings.data_dir))
    return subprocess.Popen([sys.executable, "-m", "orthodem.service.cli", "worker"], env=env)


def cmd_serve(args) -> int:
    import uvicorn

    from orthodem.service.api.app import create_app

    settings = _settings(args)
    host = args.host or settings.host
    if host not in ("127.0.0.1", "localhost", "::1") and not settings.api_tokens:
        print("error: binding beyond localhost needs ORTHODEM_API_TOKENS", file=sys.stderr)
        return 2
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    n_workers = settings.workers if args.workers is None else args.workers
    workers = [_spawn_worker(settings) for _ in range(n_workers)]
    stopping = threading.Event()

    def supervise():
        while not stopping.wait(1.0):
            for k, proc in enumerate(workers):
                if proc.poll() is not None and not stopping.is_set():
                    print(f"worker {proc.pid} exited ({proc.returncode}); starting another", flush=True)
                    workers[k] = _spawn_worker(settings)

    threading.Thread(target=supervise, daemon=True).start()
    try:
        uvicorn.run(create_app(settings), host=host, port=args.port or settings.port, log_level="warning")
    finally:
        stopping.set()
        for proc in workers:
            proc.terminate()
        deadline = time.time() + 10
        for proc in workers:
            try:
                proc.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                proc.kill()
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("serve", help="API, durable queue, workers and dashboard in one command")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--workers", type=int, help="worker processes (default ORTHODEM_WORKERS or 1)")
    p.add_argument("--data-dir", help="overrides ORTHODEM_DATA_DIR")
    p.set_defaults(func=cmd_serve)
    p = sub.add_parser("worker", help="a worker alone, against the same data directory")
    p.add_argument("--data-dir", help="overrides ORTHODEM_DATA_DIR")
    p.set_defaults(func=cmd_worker)

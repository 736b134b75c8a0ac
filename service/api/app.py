"""The FastAPI application (docs/reference/http.md).

Errors are JSON with a stable code (``errors.py``); bodies are limited to
``max_body_bytes`` (``limits.py``); a background task reaps the jobs of lost
workers every ``reap_every_s``, so a job whose worker died goes back to the
queue even when no worker runs beside the API (``serve --workers 0``).
"""

from __future__ import annotations

import asyncio
import logging
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

import orthodem
from orthodem.service.api import errors
from orthodem.service.api.limits import BodyLimit
from orthodem.service.api.events import EventHub
from orthodem.service.api.routes import dashboard, estimate, health, jobs
from orthodem.service.jobs.data_dir import open_queue, purge_expired
from orthodem.service.jobs.queue import Queue
from orthodem.service.settings import Settings

log = logging.getLogger("orthodem.api")


async def reap_forever(queue: Queue, settings: Settings) -> None:
    """Every ``reap_every_s``: put the running jobs whose lease expired back to the queue, and
    remove the jobs that ended more than ``retention_s`` ago with their files."""
    while True:
        try:
            reaped = await asyncio.to_thread(queue.reap)
            if reaped:
                log.warning("reaped %d job(s) of lost workers", reaped)
            purged = await asyncio.to_thread(purge_expired, settings, queue)
            if purged:
                log.info("removed %d job(s) past their retention", purged)
        except Exception as exc:  # the database may refuse writes for a while: /healthz says so
            log.warning("reaper: %s", exc)
        await asyncio.sleep(settings.reap_every_s)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    queue = open_queue(settings)
    hub = EventHub(queue, settings.poll_s)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        reaper = asyncio.create_task(reap_forever(queue, settings))
        try:
            yield
        finally:
            reaper.cancel()
            hub.close()

    app = FastAPIOffline(title="orthodem", version=orthodem.__version__, lifespan=lifespan,  # /docs, /redoc offline
                  description="Orthotropic elastic solids with beam-bonded discrete elements: "
                              "submit studies, follow them, fetch effective-modulus curves.")
    app.state.settings = settings
    app.state.queue = queue
    app.state.events = hub
    errors.install(app)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.include_router(health.router)
    app.include_router(jobs.router)
    app.include_router(estimate.router)
    app.include_router(dashboard.router)
    return app

"""The FastAPI application (contract.md, HTTP API)."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from orthodem.schemas.spec import error_messages
from orthodem.service.api.routes import dashboard, health, jobs
from orthodem.service.jobs.queue import Queue
from orthodem.service.settings import Settings


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    app = FastAPI(title="orthodem", version="0.1.0",
                  description="Orthotropic elastic solids with beam-bonded discrete elements: "
                              "submit studies, follow them, fetch effective-modulus curves.")
    app.state.settings = settings
    app.state.queue = Queue(settings.db_path, settings.lease_s, settings.max_attempts)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": error_messages(exc)}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=getattr(exc, "headers", None))

    app.include_router(health.router)
    app.include_router(jobs.router)
    app.include_router(dashboard.router)
    return app

"""Every error of the API is JSON ``{"detail": ..., "code": ...}`` (``schemas.http.ErrorBody``).

``code`` is stable (clients switch on it; ``detail`` is for people):
``bad_request`` 400, ``unauthorized`` 401, ``not_found`` 404,
``method_not_allowed`` 405, ``not_ready`` 409 (no result yet),
``idempotency_key_reused`` 409, ``too_many_elements`` 409 (the 3D view), ``body_too_large`` 413, ``invalid_request``
422, ``result_corrupt`` 500 (a result file that does not read back),
``internal_error`` 500, and the storage faults of ``jobs/storage.py`` as 503
(``database_read_only``, ``disk_full``, ``storage_read_only``,
``database_unavailable``; ``database_corrupt`` 500). No traceback reaches a
client; unexpected errors are logged.
"""

from __future__ import annotations

import logging
import sqlite3

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from orthodem.schemas.spec import error_messages
from orthodem.service.jobs.storage import DATABASE_CORRUPT, classify

log = logging.getLogger("orthodem.api")
CODES = {400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found", 405: "method_not_allowed",
         409: "conflict", 413: "body_too_large", 415: "unsupported_media_type", 422: "invalid_request",
         500: "internal_error", 503: "unavailable"}
"""The code of an HTTP error raised without one of its own."""


class ApiError(HTTPException):
    """An HTTP error with its stable ``code``."""

    def __init__(self, status_code: int, detail, code: str | None = None, headers: dict | None = None):
        super().__init__(status_code, detail, headers)
        self.code = code or CODES.get(status_code, "error")


class ResultCorrupt(Exception):
    """A stored result file that does not read back (truncated, not JSON, not HDF5)."""


def error(status_code: int, detail, code: str, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"detail": detail, "code": code}, status_code=status_code, headers=headers)


def install(app: FastAPI) -> None:
    """Register the JSON error handlers on ``app``."""

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError):
        return error(422, error_messages(exc), "invalid_request")

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        code = getattr(exc, "code", None) or CODES.get(exc.status_code, "error")
        return error(exc.status_code, exc.detail, code, getattr(exc, "headers", None))

    @app.exception_handler(ResultCorrupt)
    async def corrupt(request: Request, exc: ResultCorrupt):
        log.error("%s %s: %s", request.method, request.url.path, exc)
        return error(500, str(exc), "result_corrupt")

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception):
        log.exception("%s %s failed", request.method, request.url.path)
        return error(500, "internal error (logged on the server)", "internal_error")

    async def storage(request: Request, exc: Exception):
        fault = classify(exc)
        if fault is None:
            return await unexpected(request, exc)
        log.error("%s %s: %s", request.method, request.url.path, fault.detail)
        status = 500 if fault.code == DATABASE_CORRUPT else 503
        return error(status, fault.detail, fault.code, {"Retry-After": "30"} if status == 503 else None)

    app.add_exception_handler(sqlite3.Error, storage)
    app.add_exception_handler(OSError, storage)

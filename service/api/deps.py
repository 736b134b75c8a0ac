"""FastAPI dependencies: settings, queue and the caller's identity."""

from __future__ import annotations

import hashlib
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status

from orthodem.service.jobs.queue import Queue
from orthodem.service.settings import Settings


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_queue(request: Request) -> Queue:
    return request.app.state.queue


def get_owner(request: Request, settings: Annotated[Settings, Depends(get_settings)]) -> str | None:
    """The caller: None without auth (everyone sees every job), else a hash of the bearer
    token, from the ``Authorization`` header or, for EventSource and links, ``?access_token=``."""
    if not settings.api_tokens:
        return None
    auth = request.headers.get("authorization", "")
    scheme, _, token = auth.partition(" ")
    if not auth:  # EventSource and download links cannot send headers
        scheme, token = "bearer", request.query_params.get("access_token", "")
    if scheme.lower() != "bearer" or token not in settings.api_tokens:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a valid bearer token is required",
                            headers={"WWW-Authenticate": "Bearer"})
    return hashlib.sha256(token.encode()).hexdigest()[:16]


SettingsDep = Annotated[Settings, Depends(get_settings)]
QueueDep = Annotated[Queue, Depends(get_queue)]
OwnerDep = Annotated[str | None, Depends(get_owner)]

"""FastAPI dependencies: settings, queue and the caller's identity."""

from __future__ import annotations

import hashlib
import hmac
from typing import Annotated

from fastapi import Depends, Request, status

from orthodem.service.api.errors import ApiError
from orthodem.service.jobs.queue import Queue
from orthodem.service.settings import Settings


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_queue(request: Request) -> Queue:
    return request.app.state.queue


def known_token(token: str, tokens: list[str]) -> bool:
    """Whether ``token`` is one of ``tokens``, in time independent of where (or whether) it matches:
    ``hmac.compare_digest`` of SHA-256 digests (equal lengths: no length leak either) against
    every configured token, without an early exit."""
    given = hashlib.sha256(token.encode()).digest()
    found = False
    for candidate in tokens:
        found |= hmac.compare_digest(given, hashlib.sha256(candidate.encode()).digest())
    return found


def get_owner(request: Request, settings: Annotated[Settings, Depends(get_settings)]) -> str | None:
    """The caller: None without auth (everyone sees every job), else a hash of the bearer
    token, from the ``Authorization`` header or, for EventSource and links, ``?access_token=``."""
    if not settings.api_tokens:
        return None
    auth = request.headers.get("authorization", "")
    scheme, _, token = auth.partition(" ")
    if not auth:  # EventSource and download links cannot send headers
        scheme, token = "bearer", request.query_params.get("access_token", "")
    if not known_token(token, settings.api_tokens) or scheme.lower() != "bearer":
        raise ApiError(status.HTTP_401_UNAUTHORIZED, "a valid bearer token is required", "unauthorized",
                       headers={"WWW-Authenticate": "Bearer"})
    return hashlib.sha256(token.encode()).hexdigest()[:16]


def get_client(request: Request, owner: Annotated[str | None, Depends(get_owner)]) -> str:
    """Who a quota counts against: the token's owner, else the client's address."""
    if owner is not None:
        return owner
    return f"address:{request.client.host if request.client else 'unknown'}"


SettingsDep = Annotated[Settings, Depends(get_settings)]
QueueDep = Annotated[Queue, Depends(get_queue)]
OwnerDep = Annotated[str | None, Depends(get_owner)]
ClientDep = Annotated[str, Depends(get_client)]

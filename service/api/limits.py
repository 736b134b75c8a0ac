"""What every request must meet before a route reads it: a body within ``max_body_bytes`` (413),
JSON without a key given twice (422 naming the key: the later value would silently win), and at
most one ``Authorization`` header (400: which one counts would be the server's guess)."""

from __future__ import annotations

import json

from starlette.types import ASGIApp, Message, Receive, Scope, Send


class DuplicateKey(ValueError):
    """A JSON object that names a key twice."""


def _no_duplicates(pairs: list[tuple[str, object]]) -> dict:
    seen = set()
    for key, _ in pairs:
        if key in seen:
            raise DuplicateKey(key)
        seen.add(key)
    return dict(pairs)


def duplicate_key(body: bytes) -> str | None:
    """The first key a JSON body names twice in one object, or None (also for a body that is not
    JSON: the route answers that)."""
    try:
        json.loads(body, object_pairs_hook=_no_duplicates)
    except DuplicateKey as exc:
        return str(exc)
    except (ValueError, RecursionError):
        return None
    return None


async def _answer(send: Send, status: int, detail, code: str) -> None:
    body = json.dumps({"detail": detail, "code": code}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    """ASGI middleware (module docstring): 413 ``{"detail", "code": "body_too_large"}`` for a request
    whose ``Content-Length`` or streamed body passes ``limit`` bytes, 422 ``invalid_request`` for a
    JSON body with a duplicate key, 400 ``bad_request`` for two ``Authorization`` headers; the
    body is read at most once to the limit and replayed to the app."""

    def __init__(self, app: ASGIApp, limit: int):
        self.app, self.limit = app, limit

    async def _refuse(self, send: Send) -> None:
        await _answer(send, 413, f"the request body is larger than {self.limit} bytes (ORTHODEM_MAX_BODY_BYTES)",
                      "body_too_large")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        if sum(name == b"authorization" for name, _ in scope["headers"]) > 1:
            return await _answer(send, 400, "more than one Authorization header: send one", "bad_request")
        length = dict(scope["headers"]).get(b"content-length", b"")
        if length.isdigit() and int(length) > self.limit:
            return await self._refuse(send)
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":       # the client went away
                return
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.limit:
                return await self._refuse(send)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        if body:  # any encoding json.loads reads (a BOM, UTF-16, UTF-32): as FastAPI will read it
            key = duplicate_key(body)
            if key is not None:
                return await _answer(send, 422, [f"{key}: the key is given twice in one object"], "invalid_request")
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if replayed:
                return await receive()
            replayed = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)

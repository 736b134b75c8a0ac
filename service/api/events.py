"""Progress events without a poll per client: one watcher reads the queue for every job that has
an open stream (one query a tick, in a thread, off the event loop) and fans each change out to
the streams of that job. An idle stream costs a waiting coroutine, not a query."""

from __future__ import annotations

import asyncio
import logging
from collections import Counter

from orthodem.schemas.job import Job
from orthodem.service.jobs.queue import Queue

log = logging.getLogger("orthodem.api")


class EventHub:
    """The job changes of every open stream (``subscribe``), read by one watcher every ``poll_s``."""

    def __init__(self, queue: Queue, poll_s: float):
        self.queue, self.poll_s = queue, poll_s
        self.streams: dict[str, set[asyncio.Queue]] = {}
        self.last: dict[str, Job] = {}
        self.last_json: dict[str, str] = {}
        self.per_client: Counter = Counter()
        self.task: asyncio.Task | None = None

    def open_streams(self, client: str) -> int:
        return self.per_client[client]

    def subscribe(self, job_id: str, client: str) -> asyncio.Queue:
        """A queue that receives the job each time it changes (the last known state first)."""
        inbox: asyncio.Queue = asyncio.Queue()
        self.streams.setdefault(job_id, set()).add(inbox)
        self.per_client[client] += 1
        if job_id in self.last:
            inbox.put_nowait(self.last[job_id])
        if self.task is None or self.task.done():
            self.task = asyncio.get_running_loop().create_task(self._watch())
        return inbox

    def unsubscribe(self, job_id: str, inbox: asyncio.Queue, client: str) -> None:
        subscribers = self.streams.get(job_id, set())
        subscribers.discard(inbox)
        if not subscribers:
            self.streams.pop(job_id, None)
            self.last.pop(job_id, None)
            self.last_json.pop(job_id, None)
        self.per_client[client] -= 1
        if self.per_client[client] <= 0:
            del self.per_client[client]

    async def _watch(self) -> None:
        while self.streams:
            ids = list(self.streams)
            try:
                jobs = await asyncio.to_thread(self.queue.get_many, ids)
            except Exception as exc:  # storage faults: /healthz reports them; streams wait
                log.warning("event watcher: %s", exc)
                jobs = {}
            for job_id in ids:
                job = jobs.get(job_id)
                payload = job.model_dump_json() if job is not None else None
                if payload is None or payload == self.last_json.get(job_id) or job_id not in self.streams:
                    continue
                self.last[job_id], self.last_json[job_id] = job, payload
                for inbox in self.streams.get(job_id, ()):
                    inbox.put_nowait(job)
            await asyncio.sleep(self.poll_s)

    def close(self) -> None:
        if self.task is not None:
            self.task.cancel()

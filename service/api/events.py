"""Progress events without a poll per client: one watcher reads the queue for every job that has
an open stream, or a stream opening, in one query a tick (in a thread, off the event loop) and
fans each change out to that job's streams. An idle stream costs a waiting coroutine, not a
query; 500 streams opening at once cost one query a tick, not 500."""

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
        self.pending: dict[str, list[asyncio.Future]] = {}
        self.last: dict[str, Job] = {}
        self.last_json: dict[str, str] = {}
        self.per_client: Counter = Counter()
        self.task: asyncio.Task | None = None
        self.wake: asyncio.Event | None = None

    def open_streams(self, client: str) -> int:
        return self.per_client[client]

    def _watching(self) -> None:
        """Start the watcher in the running loop where none runs (its wake event belongs to that loop)."""
        if self.task is None or self.task.done():
            self.wake = asyncio.Event()
            self.task = asyncio.get_running_loop().create_task(self._watch())
        self.wake.set()

    async def lookup(self, job_id: str, owner: str | None) -> Job | None:
        """The job (None where it does not exist or is another owner's), read in the watcher's next
        query with every other lookup and stream."""
        future = asyncio.get_running_loop().create_future()
        self.pending.setdefault(job_id, []).append((future, owner))
        self._watching()
        return await future

    def subscribe(self, job_id: str, client: str) -> asyncio.Queue:
        """A queue that receives the job each time it changes (the last known state first)."""
        inbox: asyncio.Queue = asyncio.Queue()
        self.streams.setdefault(job_id, set()).add(inbox)
        self.per_client[client] += 1
        if job_id in self.last:
            inbox.put_nowait(self.last[job_id])
        self._watching()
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
        while self.streams or self.pending:
            pending, self.pending = self.pending, {}
            ids = list(dict.fromkeys([*self.streams, *pending]))
            try:
                jobs = await asyncio.to_thread(self.queue.get_many, ids)
            except Exception as exc:  # storage faults: /healthz reports them; lookups fail, streams wait
                log.warning("event watcher: %s", exc)
                for waiting in pending.values():
                    for future, _ in waiting:
                        if not future.done():
                            future.set_exception(exc)
                jobs, pending = {}, {}
            for job_id, waiting in pending.items():
                job, owner = jobs.get(job_id, (None, None))
                for future, asked in waiting:
                    if not future.done():
                        future.set_result(job if job is not None and (asked is None or asked == owner) else None)
            for job_id in list(self.streams):
                job = jobs.get(job_id, (None, None))[0]
                payload = job.model_dump_json() if job is not None else None
                if payload is None or payload == self.last_json.get(job_id):
                    continue
                self.last[job_id], self.last_json[job_id] = job, payload
                for inbox in self.streams.get(job_id, ()):
                    inbox.put_nowait(job)
            if not self.pending:  # a lookup that came during the query is served at once
                self.wake.clear()
            try:  # the next tick, or sooner for a lookup (a stream opening waits one query, not a tick)
                await asyncio.wait_for(self.wake.wait(), self.poll_s)
                await asyncio.sleep(0.01)  # let the other openings of a burst join this query
            except TimeoutError:
                pass

    def close(self) -> None:
        if self.task is not None:
            self.task.cancel()

"""Faults of the machine's storage, told apart from a job's own failures.

A read-only database, a full disk or an unreadable database file are not the
job's fault and not the user's: the API answers them as JSON with a stable
``code`` (503, retry later), ``/healthz`` reports them, and a worker backs off
and puts its job back to the queue instead of failing it.
"""

from __future__ import annotations

import errno
import os
import sqlite3
import uuid
from dataclasses import dataclass
from pathlib import Path

DATABASE_READ_ONLY = "database_read_only"
DISK_FULL = "disk_full"
STORAGE_READ_ONLY = "storage_read_only"
DATABASE_UNAVAILABLE = "database_unavailable"
DATABASE_CORRUPT = "database_corrupt"


@dataclass(frozen=True)
class StorageFault:
    """What the storage refused: a stable ``code`` and a sentence for people."""

    code: str
    detail: str


def classify(exc: BaseException) -> StorageFault | None:
    """The storage fault behind ``exc``, or None when it is not one."""
    if isinstance(exc, sqlite3.Error):
        text = str(exc).lower()
        if "readonly" in text or "read-only" in text:
            return StorageFault(DATABASE_READ_ONLY, f"the job database refuses writes: {exc}")
        if "disk is full" in text or "disk i/o" in text:
            return StorageFault(DISK_FULL, f"the job database cannot grow: {exc}")
        if "malformed" in text or "not a database" in text:
            return StorageFault(DATABASE_CORRUPT, f"the job database is damaged: {exc}")
        if isinstance(exc, sqlite3.OperationalError):
            return StorageFault(DATABASE_UNAVAILABLE, f"the job database is unavailable: {exc}")
        return None
    if isinstance(exc, OSError):
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return StorageFault(DISK_FULL, "the data directory's disk is full")
        if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
            return StorageFault(STORAGE_READ_ONLY, "the data directory refuses writes (read-only or no permission)")
    return None


def free_bytes(directory: Path) -> int | None:
    """Bytes free to a user under ``directory`` (None where it cannot be read)."""
    try:
        st = os.statvfs(directory)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def probe_directory(directory: Path, min_free_bytes: int) -> StorageFault | None:
    """Whether results can be written under ``directory``: a small file written, synced and
    removed, and at least ``min_free_bytes`` free."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".probe-{uuid.uuid4().hex}"
        try:
            with open(probe, "wb") as f:
                f.write(b"orthodem health probe\n")
                f.flush()
                os.fsync(f.fileno())
        finally:
            probe.unlink(missing_ok=True)
    except OSError as exc:
        fault = classify(exc)
        if fault is None:
            raise
        return fault
    free = free_bytes(directory)
    if free is not None and free < min_free_bytes:
        return StorageFault(DISK_FULL, f"the data directory's disk has {free} bytes free, less than "
                                       f"{min_free_bytes} (ORTHODEM_MIN_FREE_BYTES)")
    return None

"""A small tmpfs to make storage faults real: mounted read-only, or filled to the last byte.

Running as root, ``chmod`` does not stop a write (root overrides file modes),
so a read-only file proves nothing here. A tmpfs remounted ``ro`` refuses every
write to it at the kernel, as a volume mounted read-only or a file system
remounted read-only after an I/O error does; filled up, it answers ENOSPC, as a
full disk does. Mounting needs root and CAP_SYS_ADMIN: tests using it are
skipped where the machine cannot.
"""

import os
import subprocess
from contextlib import contextmanager
from pathlib import Path

import pytest


def _mount(*args) -> subprocess.CompletedProcess:
    return subprocess.run(["mount", *args], capture_output=True, text=True)


@contextmanager
def tmpfs(path: Path, size: str = "16m"):
    """A tmpfs of ``size`` at ``path`` for the block; skips the test where mounting is not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or _mount("-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)).returncode != 0:
        pytest.skip("needs root and CAP_SYS_ADMIN to mount a tmpfs")
    try:
        yield path
    finally:
        _mount("-o", "remount,rw", str(path))
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def read_only(path: Path, on: bool = True) -> None:
    """Remount the tmpfs at ``path`` read-only (or back read-write)."""
    result = _mount("-o", f"remount,{'ro' if on else 'rw'}", str(path))
    assert result.returncode == 0, result.stderr


def fill(path: Path) -> Path:
    """Fill the tmpfs at ``path`` to ENOSPC; returns the filler file (remove it to free the disk)."""
    filler = path / "filler"
    with open(filler, "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * (1 << 16))
        except OSError:
            pass
    return filler

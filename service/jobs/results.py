"""Where a job's result lives: ``results/<job id>.json`` and ``.h5`` under the data directory,
each written atomically (temporary file + rename), and ``<job id>.sha256`` beside them: the
SHA-256 of each file (``sha256sum`` format), written last, so its presence marks a complete
result. The JSON's digest is also stored with the job in the database; both are checked before a
result is served (``verified``), and a complete result is what the queue adopts after a storage
fault (``complete_result``)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from orthodem.schemas.result import CalibrationResult
from orthodem.service import study
from orthodem.service.settings import Settings


def result_paths(settings: Settings, job_id: str) -> tuple[Path, Path]:
    """The JSON and HDF5 result files of job ``job_id``."""
    return settings.results_dir / f"{job_id}.json", settings.results_dir / f"{job_id}.h5"


def checksum_path(settings: Settings, job_id: str) -> Path:
    return settings.results_dir / f"{job_id}.sha256"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_checksums(settings: Settings, job_id: str, paths: list[Path]) -> str:
    """Write ``<job id>.sha256`` for ``paths`` (atomically); returns the first file's digest."""
    digests = [(file_sha256(p), p.name) for p in paths]
    final = checksum_path(settings, job_id)
    tmp = final.with_name(final.name + ".tmp")
    with open(tmp, "w") as f:
        f.write("".join(f"{d}  {name}\n" for d, name in digests))
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(final)
    return digests[0][0]


def write_result(settings: Settings, job_id: str, outcome: study.StudyOutcome) -> str:
    """A study's HDF5 file, its JSON, then their checksums; returns the JSON's SHA-256."""
    settings.results_dir.mkdir(parents=True, exist_ok=True)
    json_path, h5_path = result_paths(settings, job_id)
    study.write_study_h5(h5_path, outcome)
    study.write_json(json_path, outcome.result)
    return _write_checksums(settings, job_id, [json_path, h5_path])


def write_calibration(settings: Settings, job_id: str, answer: CalibrationResult) -> str:
    """A calibration's answer as JSON, then its checksum; returns the JSON's SHA-256."""
    settings.results_dir.mkdir(parents=True, exist_ok=True)
    json_path = result_paths(settings, job_id)[0]
    study.write_json(json_path, answer)
    return _write_checksums(settings, job_id, [json_path])


def stored_checksums(settings: Settings, job_id: str) -> dict[str, str]:
    """File name -> SHA-256 from ``<job id>.sha256`` ({} where it is missing or unreadable)."""
    try:
        lines = checksum_path(settings, job_id).read_text().splitlines()
    except (OSError, UnicodeDecodeError):
        return {}
    out = {}
    for line in lines:
        digest, _, name = line.partition("  ")
        if len(digest) == 64 and name:
            out[name] = digest
    return out


def verified(settings: Settings, job_id: str, path: Path, expected: str | None = None) -> str | None:
    """Why ``path`` (a result file of the job) is not the file its worker wrote, or None when its
    SHA-256 matches the one beside it (and ``expected``, the database's, where given). A result
    written before results carried checksums (none beside it, none in the database) is not checked."""
    digests = stored_checksums(settings, job_id)
    if path.name not in digests:
        return None if expected is None else f"the result {path.name} has no checksum beside it"
    try:
        actual = file_sha256(path)
    except OSError as exc:
        return f"the result {path.name} does not read: {exc}"
    if actual != digests[path.name] or (expected is not None and path.suffix == ".json" and actual != expected):
        return f"the result {path.name} does not match its checksum: it changed after it was written"
    return None


def complete_result(settings: Settings, job_id: str) -> str | None:
    """The JSON's SHA-256 where the job's result is complete on disk (every file written and
    matching its checksum), else None: what the queue adopts."""
    digests = stored_checksums(settings, job_id)
    json_path, h5_path = result_paths(settings, job_id)
    if json_path.name not in digests:
        return None
    for path in (json_path, h5_path):
        if path.name in digests and verified(settings, job_id, path) is not None:
            return None
    return digests[json_path.name]


def remove_result(settings: Settings, job_id: str) -> None:
    """Every file of the job's result (retention)."""
    for path in (*result_paths(settings, job_id), checksum_path(settings, job_id)):
        path.unlink(missing_ok=True)

"""Where a job's result lives: ``results/<job id>.json`` and ``.h5`` under the data directory,
written atomically (temporary file + rename)."""

from __future__ import annotations

from pathlib import Path

from orthodem.service.settings import Settings


def result_paths(settings: Settings, job_id: str) -> tuple[Path, Path]:
    """The JSON and HDF5 result files of job ``job_id``."""
    return settings.results_dir / f"{job_id}.json", settings.results_dir / f"{job_id}.h5"


def write_result(settings: Settings, job_id: str, outcome) -> None:
    """A study's HDF5 file, then its JSON (the JSON's presence marks a complete result)."""
    from orthodem.service.study.files import write_json, write_study_h5

    settings.results_dir.mkdir(parents=True, exist_ok=True)
    json_path, h5_path = result_paths(settings, job_id)
    write_study_h5(h5_path, outcome)
    write_json(json_path, outcome.result)


def write_calibration(settings: Settings, job_id: str, answer: dict) -> None:
    """A calibration's answer as JSON."""
    from orthodem.service.study.files import write_json

    write_json(result_paths(settings, job_id)[0], answer)

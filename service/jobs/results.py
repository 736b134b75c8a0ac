"""Where a job's result lives: ``results/<job id>.json`` and ``.h5`` under the data directory,
written atomically (temporary file + rename)."""

from __future__ import annotations

from pathlib import Path

from orthodem.schemas.result import CalibrationResult
from orthodem.service import study
from orthodem.service.settings import Settings


def result_paths(settings: Settings, job_id: str) -> tuple[Path, Path]:
    """The JSON and HDF5 result files of job ``job_id``."""
    return settings.results_dir / f"{job_id}.json", settings.results_dir / f"{job_id}.h5"


def write_result(settings: Settings, job_id: str, outcome: study.StudyOutcome) -> None:
    """A study's HDF5 file, then its JSON (the JSON's presence marks a complete result)."""
    settings.results_dir.mkdir(parents=True, exist_ok=True)
    json_path, h5_path = result_paths(settings, job_id)
    study.write_study_h5(h5_path, outcome)
    study.write_json(json_path, outcome.result)


def write_calibration(settings: Settings, job_id: str, answer: CalibrationResult) -> None:
    """A calibration's answer as JSON."""
    study.write_json(result_paths(settings, job_id)[0], answer)

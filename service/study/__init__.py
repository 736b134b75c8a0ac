"""The study code's one front door: what the Python API, the job worker and the CLI use.

A validated spec in, a typed result out (``orthodem.schemas.result``): ``run_studies`` runs a
set of studies as one batch of worlds, ``calibrate`` answers a calibration target or a search,
``build_specimen`` builds one specimen. What steps the worlds is a ``Runner`` (this process,
several processes, Ray tasks). The files of a study are written by the ``write_*`` functions and
read back by ``StudyFile``. Nothing here knows of HTTP or the queue.
"""

from .bench import main as bench
from .calibrate import calibrate
from .driver import StudyOutcome, run_studies, run_study
from .estimate import calibration_cost, study_cost
from .files import write_json, write_specimen_h5, write_specimen_vtk, write_study_h5, write_study_vtk
from .runners import LocalRunner, ProcessRunner, RayRunner, Runner, ray_connect, ray_device
from .solver import resolve_device, run_precision
from .specimens import SpecimenData, build_specimen
from .store import StudyFile, StudyFileError
from .sweep import paper_sweep, parse_set

__all__ = [
    "LocalRunner", "ProcessRunner", "RayRunner", "Runner", "SpecimenData", "StudyFile", "StudyFileError",
    "StudyOutcome", "bench", "build_specimen", "calibrate", "calibration_cost", "study_cost", "paper_sweep", "parse_set", "ray_connect",
    "ray_device", "resolve_device", "run_precision", "run_studies", "run_study", "write_json",
    "write_specimen_h5", "write_specimen_vtk", "write_study_h5", "write_study_vtk",
]

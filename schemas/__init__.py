"""Pydantic models of the study spec, the result and the job (docs/reference/). Imports neither kernels nor
service."""

from .result import StudyResult
from .spec import SpecError, StudySpec, parse_spec

__all__ = ["SpecError", "StudySpec", "StudyResult", "parse_spec"]

"""A study set (``orthodem sweep SET.json``): studies run as one."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from .spec import StudySpec


class StudySetSpec(BaseModel):
    """A study set: every study's runs are worlds of the same batches, packings shared between
    studies of equal specimen geometry; each study's result is the one it gets alone."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field("set", description="The set's name")
    studies: list[StudySpec] = Field(min_length=1, description="The study specs")

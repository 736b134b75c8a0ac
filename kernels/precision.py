"""Floating-point precision of the simulation state.

Every kernel is built by a factory for one scalar type, so the same code runs
in float32 or float64. ``Precision`` bundles the Warp types of one choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp


@dataclass(frozen=True)
class Precision:
    """Warp scalar, vector and quaternion types of one precision."""

    name: str
    scalar: type
    vec2: type
    vec3: type
    vec4: type
    quat: type
    np_dtype: type


FLOAT32 = Precision("float32", wp.float32, wp.vec2f, wp.vec3f, wp.vec4f, wp.quatf, np.float32)
FLOAT64 = Precision("float64", wp.float64, wp.vec2d, wp.vec3d, wp.vec4d, wp.quatd, np.float64)


def precision(name: str) -> Precision:
    """Return the ``Precision`` named ``"float32"`` or ``"float64"``."""
    try:
        return {"float32": FLOAT32, "float64": FLOAT64}[name]
    except KeyError:
        raise ValueError(f"precision must be 'float32' or 'float64', not {name!r}") from None

"""Warp kernels and their thin host launchers for beam-bonded DEM.

Nothing here knows about pydantic, HTTP or the job queue: plain numpy arrays
and small dataclasses go in, arrays come out. SI units throughout.
"""

import logging

import warp as wp

wp.config.log_level = logging.WARNING  # no per-module load messages
if hasattr(wp.config, "quiet"):
    wp.config.quiet = True

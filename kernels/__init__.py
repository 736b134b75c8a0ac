"""Warp kernels and their thin host launchers for beam-bonded DEM.

Nothing here knows about pydantic, HTTP or the job queue: plain numpy arrays
and small dataclasses go in, arrays come out. SI units throughout.
"""

import warp as wp

wp.config.quiet = True

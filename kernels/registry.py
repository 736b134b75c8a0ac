"""Every Warp kernel orthodem launches, by name and precision: for a compile check of all of
them on an architecture (``tests/test_cuda_compile.py`` compiles each for a GPU through NVRTC on
a machine without one)."""

from .beam import beam_kernels
from .expand import expand_kernels
from .measure import measure_kernels
from .packing import packing_kernels
from .precision import FLOAT32, FLOAT64
from .spectrum import spectrum_kernels
from .step import step_kernels

FACTORIES = (beam_kernels, expand_kernels, measure_kernels, spectrum_kernels, step_kernels)
"""The kernel factories that take a precision; each returns a named tuple of kernels."""


def all_kernels() -> dict[str, object]:
    """Every kernel (``wp.Kernel``) by a name ``factory.kernel[precision]``, both precisions, and
    the packing kernels (float32 only)."""
    out = {}
    for p in (FLOAT64, FLOAT32):
        for factory in FACTORIES:
            kernels = factory(p)
            out.update({f"{factory.__name__}.{name}[{p.name}]": k for name, k in zip(kernels._fields, kernels)})
    kernels = packing_kernels()
    out.update({f"packing_kernels.{name}": k for name, k in zip(kernels._fields, kernels)})
    return out

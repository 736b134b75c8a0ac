"""Every Warp kernel orthodem launches, by name and precision: for a compile check of all of
them on an architecture (``tests/test_cuda_compile.py`` compiles each for a GPU through NVRTC on
a machine without one), and to load a batch's modules in parallel before it runs (``preload``)."""

import os
from concurrent.futures import Future, ThreadPoolExecutor

import warp as wp

from .beam import beam_kernels
from .expand import expand_kernels
from .measure import measure_kernels
from .packing import packing_kernels
from .precision import FLOAT32, FLOAT64, Precision
from .spectrum import spectrum_kernels
from .step import step_kernels
from .tuning import bond_exchange, element_block, sums_block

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


BLOCKED = {"elem_correct": "element", "bond_energy": "element", "elem_sums": "sums", "power_apply": "sums"}
"""The kernels launched in blocks (``blocks.launch_blocked``) and whose block size they use:
``tuning.element_block`` or ``tuning.sums_block``; every other kernel launches with Warp's default."""


UNUSED = {"atomics": ("gather_bond_loads",), "gather": ()}
"""The bond kernels a batch does not launch, by its ``tuning.bond_exchange``."""


def batch_kernels(p: Precision, exchange: str | None = None) -> dict[str, object]:
    """Every kernel of a batch of precision ``p`` by name: what ``Batch`` and ``build_batch`` launch (with
    ``exchange``, a ``tuning.bond_exchange``, those of its bond kernels alone)."""
    unused = UNUSED[exchange] if exchange else ()
    return {name: k for kernels in (factory(p) for factory in FACTORIES) for name, k in zip(kernels._fields, kernels)
            if name not in unused}


def module_loads(device, p: Precision | None, packing: bool = False) -> list[tuple[object, int | None]]:
    """``(module, block size)`` of every module a batch of precision ``p`` launches on ``device``
    (none for ``p`` None), and of the packing kernels' if ``packing``, first; a block size of
    ``None`` is Warp's default (every kernel not in ``BLOCKED``)."""
    device = wp.get_device(device)
    blocks = {"element": element_block(device), "sums": sums_block(device)}
    loads = [(k.module, None) for k in packing_kernels()] if packing else []
    for name, kernel in (batch_kernels(p, bond_exchange(device)) if p is not None else {}).items():
        loads.append((kernel.module, blocks[BLOCKED[name]] if name in BLOCKED else None))
    return list(dict.fromkeys(loads))


def submit_loads(pool: ThreadPoolExecutor, device, loads: list[tuple[object, int | None]]) -> list[Future]:
    """Compile (or read from the kernel cache) and load each ``(module, block size)`` of ``loads``
    on ``device`` in ``pool``'s threads, one module a task; returns their futures."""
    return [pool.submit(wp.force_load, device, modules=[module], block_dim=dim, max_workers=0)
            for module, dim in loads]


def preload(device, p: Precision | None, packing: bool = False, workers: int | None = None) -> None:
    """Load every module of ``module_loads(device, p, packing)`` in ``workers`` parallel threads
    (default one a core), each in the block size it is launched with. Every kernel is its own
    module, so a cold kernel cache costs about the slowest module's compile, not the sum of all;
    a warm one reads them from disk. Without it each module is compiled when first launched, one
    after another, some in the middle of the stepping."""
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        for load in submit_loads(pool, device, module_loads(device, p, packing)):
            load.result()

"""Device launch settings: CUDA compile options (``launch_bounds``) per kernel and precision, block
sizes, the bond-load exchange and the rows of the per-world sums, by kind of device.

``launch_bounds = (threads, blocks)`` tells the compiler that a block has at
most ``threads`` threads and that ``blocks`` of them should fit an SM at once,
so it caps the registers a thread may use (65,536 / (threads x blocks)). The
three step kernels use 84 to 124 registers a thread, so only two blocks of 256
fit an SM and their memory latency is poorly hidden; three blocks (85 registers)
hide it better where the spills that the cap forces cost less than the latency
they hide. Only the (kernel, precision) pairs measured faster on a GPU are
listed (figures in docs/internals/kernels.md#launch-bounds); the CPU ignores them.
"""

import warp as wp

LAUNCH_BOUNDS: dict[tuple[str, str], tuple[int, int]] = {
    ("elem_predict", "float64"): (256, 3),
    ("bond_forces", "float64"): (256, 3),
    ("elem_correct", "float32"): (256, 3),
}
"""(kernel name, precision name) -> (most threads per block, blocks per SM to fit)."""


def kernel_options(name: str, precision: str) -> dict:
    """The ``wp.kernel`` keyword options of kernel ``name`` in ``precision`` ("float32" or "float64")."""
    bounds = LAUNCH_BOUNDS.get((name, precision))
    return {"launch_bounds": bounds} if bounds else {}


CUDA_MOMENTUM_SLOTS = 32
"""Rows per world of the rotation constraint's sums on a GPU whose elements each add their own
(``step.py``): one per lane of a warp."""
CUDA_BLOCK_MOMENTUM_SLOTS = 4
"""Rows per world of the same sums on a GPU whose blocks of one world add once per block (``BLOCK_SUMS``):
a paper-size world's 45 blocks add about 11 times to a row, and only its two blocks that straddle a
neighbour add per element. ``world_begin`` reads and clears every row of a world in one thread, so
fewer rows shorten that serial loop (docs/internals/kernels.md#block-sums)."""


CUDA_ELEMENT_BLOCK = 256
"""Threads per block of ``elem_correct`` on a GPU: a block of one world's elements adds its plate
reactions and constraint sums once per block (``step.py``)."""
CUDA_SUMS_BLOCK = 128
"""Threads per block of a check's ``elem_sums`` on a GPU (``measure.py``): its 27 float64 columns per
thread are reduced in shared memory, 27.6 kB for 128 threads (256 would pass the 48 kB a block has)."""
BLOCK_SUMS = True
"""Whether ``elem_correct``, ``elem_sums`` and ``bond_energy`` sum within a block of one world's elements
(bonds) on a GPU (False: every element adds its own; kept for the benchmark's A/B). Never on a CPU,
whose one-lane blocks gain nothing from it: the block path measured slower there
(docs/internals/kernels.md#block-sums)."""


BOND_EXCHANGE = {"cpu": "atomics", "cuda": "gather"}
"""How the bond loads reach the elements' sums on each kind of device (``beam.py``): ``"atomics"`` (added
at both ends by the bond kernel) or ``"gather"`` (written in bond order, gathered through the CSR list).
Each kind of device gets the one measured faster on it, both reading the same moduli: the atomics on a
CPU, the gather on a GPU (figures in docs/internals/kernels.md#bond-exchange)."""


def bond_exchange(device) -> str:
    """``BOND_EXCHANGE`` of ``device``'s kind."""
    return BOND_EXCHANGE["cuda" if wp.get_device(device).is_cuda else "cpu"]


def element_block(device) -> int:
    """Threads per block of ``elem_correct``: ``CUDA_ELEMENT_BLOCK`` on a GPU, 1 on a CPU (a CPU
    thread runs one lane per block: every element adds its own sums, in element order)."""
    return CUDA_ELEMENT_BLOCK if wp.get_device(device).is_cuda else 1


def sums_block(device) -> int:
    """Threads per block of ``elem_sums``: ``CUDA_SUMS_BLOCK`` on a GPU, 1 on a CPU."""
    return CUDA_SUMS_BLOCK if wp.get_device(device).is_cuda else 1


def block_sums(device) -> bool:
    """Whether the per-world sums are reduced within blocks on ``device`` (``BLOCK_SUMS``, on a GPU only)."""
    return BLOCK_SUMS and wp.get_device(device).is_cuda


def momentum_slots(device) -> int:
    """Rows per world of ``world_momentum``: on a GPU, whose atomics to one address serialise,
    ``CUDA_BLOCK_MOMENTUM_SLOTS`` with block sums, else ``CUDA_MOMENTUM_SLOTS``; 1 on a CPU, whose
    thread adds in element order anyway."""
    if not wp.get_device(device).is_cuda:
        return 1
    return CUDA_BLOCK_MOMENTUM_SLOTS if block_sums(device) else CUDA_MOMENTUM_SLOTS

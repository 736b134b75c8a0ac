"""Graphs of launches: captured once, replayed from C++ (CUDA graphs on a GPU, Warp's CPU graphs on
a CPU) instead of Python launching every kernel each time."""

from typing import Callable

import warp as wp

CPU_GRAPHS_FROM = (1, 14)
"""The Warp release whose CPU graphs replay launches in blocks (``elem_correct``'s tiles)."""


def graphs_replay_on(device) -> bool:
    """Whether graphs replay on ``device``: on CUDA, CUDA graphs; on a CPU, Warp's CPU graphs (Warp >=
    ``CPU_GRAPHS_FROM``), which replay the recorded launches in C++ instead of Python launching each,
    the same launches in the same order (bit for bit, ``tests/test_chunk_graph.py``). Measured on a
    2-core CPU, two worlds a batch: 0.09–0.10 against 0.40–0.48 ms a step for 343-sphere lattices,
    1.43–1.48 against 1.77–2.01 ms for 3,375 spheres; a paper-size packing's step is its kernels'
    time either way."""
    if device.is_cuda:
        return True
    return tuple(int(x) for x in wp.config.version.split(".")[:2]) >= CPU_GRAPHS_FROM


def capture(device, launches: Callable[[], None]) -> wp.Graph:
    """The graph of what ``launches()`` issues on ``device`` (nothing runs until it is launched)."""
    with wp.ScopedCapture(device=device) as scoped:
        launches()
    return scoped.graph

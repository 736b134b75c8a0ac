"""Graphs of launches: captured once, replayed from C++ (CUDA graphs on a GPU, Warp's CPU graphs on
a CPU) instead of Python launching every kernel each time."""

from typing import Callable

import warp as wp

CPU_GRAPHS_FROM = (1, 14)
"""The Warp release whose CPU graphs replay launches in blocks (``elem_correct``'s tiles)."""


def graphs_replay_on(device) -> bool:
    """Whether graphs replay on ``device``: on CUDA, CUDA graphs; on a CPU, Warp's CPU graphs (Warp >=
    ``CPU_GRAPHS_FROM``), which replay the recorded launches in C++ instead of Python launching each,
    the same launches in the same order (bit for bit, ``tests/test_chunk_graph.py``). They take
    Python's launch overhead off the step, which matters for small specimens; a paper-size
    packing's step is its kernels' time either way (docs/internals/kernels.md#cpu-graphs)."""
    if device.is_cuda:
        return True
    return tuple(int(x) for x in wp.config.version.split(".")[:2]) >= CPU_GRAPHS_FROM


def capture(device, launches: Callable[[], None]) -> wp.Graph:
    """The graph of what ``launches()`` issues on ``device`` (nothing runs until it is launched)."""
    with wp.ScopedCapture(device=device) as scoped:
        launches()
    return scoped.graph

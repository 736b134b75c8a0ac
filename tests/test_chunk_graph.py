"""The chunk's graphs (``batch._ChunkGraph``: a step's graph replayed ``check_every`` times, then the
check's) step a batch as the chunk's launches do (``stages.chunk``). On a CPU Warp replays its CPU
graphs, on CUDA its CUDA graphs (``pytest --device cuda``)."""

import numpy as np
import pytest
import warp as wp

from orthodem.kernels import stages
from orthodem.kernels.batch import Batch, _ChunkGraph
from orthodem.kernels.graphs import graphs_replay_on
from orthodem.kernels.types import SolverOptions
from tests.helpers import lattice_world

CUDA_RTOL = 1e-9
"""On CUDA the constraint's block sums add in no fixed order (``step.py``), so two runs differ in
their last digits; a CPU replays the same launches in the same order, bit for bit."""


def _stepped(device: str, graph: bool, chunks: int = 3) -> dict:
    worlds = [lattice_world(4, axis=0), lattice_world(4, axis=2, strain=0.02)]
    b = Batch(worlds, SolverOptions(), device=device)
    m, d = b.model, b.data
    stages.affine_start(m, d)  # the lattices' equilibrium: random velocities to make them move
    b.set_state(velocity=np.random.default_rng(7).normal(scale=1e-3, size=(m.n_elem, 3)))
    g = _ChunkGraph(m, d)
    for _ in range(chunks):
        g.launch() if graph else stages.chunk(m, d)
    return {name: getattr(d, name).numpy().copy()
            for name in ("elem_disp", "elem_vel", "elem_quat", "world_step", "world_nrec", "world_history")}


def test_graphs_of_a_step_and_a_check_step_as_the_chunk(device):
    if not graphs_replay_on(wp.get_device(device)):
        pytest.skip(f"Warp {wp.config.version}'s CPU graphs do not replay launches in blocks")
    direct, graphs = _stepped(device, False), _stepped(device, True)
    assert graphs["world_step"].tolist() == [3 * SolverOptions().check_every] * 2
    assert graphs["world_nrec"].tolist() == [3, 3]  # a check after every check_every steps, not one per step
    for name, want in direct.items():
        if device == "cpu":
            np.testing.assert_array_equal(graphs[name], want, err_msg=name)
        else:
            np.testing.assert_allclose(graphs[name], want, rtol=CUDA_RTOL, atol=CUDA_RTOL * np.abs(want).max(),
                                       err_msg=name)

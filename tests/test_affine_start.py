"""The affine start of a compression test (``SolverOptions.start``, ``kernels/step.py``, "Loading").

The start state against its closed form on a jagged 30 deg cut (every element at
``u_a = -U s`` between its gaps to the plates, the extreme ones on the plates,
none past one, nothing lateral), left alone where the plate ramps or the world
has stepped; and the in-axis lattice, whose affine compression is its
equilibrium, read at eq. (2) ``E_b pi / 4`` at the first check the certificate
and the hold allow, before the ramp's read. That the start does not change a reading is
a case of ``tests/test_relaxation.py`` (the ramp against the tight reference).
"""

import numpy as np
import pytest

from orthodem.kernels import stages
from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import rotated_cut_lattice
from orthodem.kernels.types import SolverOptions, World
from tests.helpers import E_PAPER, R, lattice_world

STRAIN = 0.01
EXACT = 1e-9        # the start state: affine to round-off (float64)
EQ2_RTOL = 1e-6     # eq. (2) on the lattice, read at rest


def cut_world(strain: float = STRAIN) -> World:
    cut = rotated_cut_lattice(12 * R, R, 30.0, "centre")
    bonds = build_bonds(cut.position, cut.radius, cut.bond_pairs, E_PAPER[cut.bond_axis])
    return World(cut.position, cut.radius, bonds, axis=0, strain=strain, frame=cut.frame)


def start_state(world: World, options: SolverOptions, device: str) -> tuple[np.ndarray, Batch]:
    batch = Batch([world], options, device=device)
    stages.affine_start(batch.model, batch.data)
    return batch.data.elem_disp.numpy().astype(np.float64), batch


def test_affine_start_is_the_affine_compression_between_the_plates(device):
    world = cut_world()
    u, batch = start_state(world, SolverOptions(), device)
    x, r = world.position[:, 0], world.radius
    lo, hi = (x - r).min(), (x + r).max()
    travel = STRAIN * (hi - lo)
    gap_lo, gap_hi = x - r - lo, hi - x - r
    np.testing.assert_allclose(u[:, 0], -travel * gap_lo / (gap_lo + gap_hi), rtol=0, atol=EXACT * travel)
    assert np.all(u[:, 1:] == 0.0)
    on_fixed, on_moving = gap_lo == 0.0, gap_hi == 0.0
    assert on_fixed.sum() >= 1 and on_moving.sum() >= 1   # a jagged face: a few asperities
    assert np.all(u[on_fixed, 0] == 0.0)
    np.testing.assert_allclose(gap_hi[on_moving] - u[on_moving, 0] - travel, 0.0, atol=EXACT * travel)
    assert np.all(gap_lo + u[:, 0] >= -EXACT * travel) and np.all(gap_hi - u[:, 0] - travel >= -EXACT * travel)
    batch.steps(1)
    assert batch.data.world_plate.numpy()[0] == pytest.approx(travel, rel=EXACT)  # at its travel at once


def test_a_ramp_or_a_started_world_is_left_alone(device):
    u, _ = start_state(cut_world(), SolverOptions(start="ramp"), device)
    assert np.all(u == 0.0)
    batch = Batch([cut_world()], SolverOptions(), device=device)
    batch.steps(1)
    before = batch.data.elem_disp.numpy().copy()
    stages.affine_start(batch.model, batch.data)
    assert np.array_equal(batch.data.elem_disp.numpy(), before)


def test_the_lattice_reads_eq_2_at_once(device):
    """The in-axis lattice's affine compression is its equilibrium: read at the first check the
    certificate allows (a window, one first-mode period, of history, and the hold of the ramp's
    length), where the ramp needs its three periods and a relaxation."""
    worlds = [lattice_world(5, axis=a, strain=0.002) for a in range(3)]
    affine_batch = Batch(worlds, SolverOptions(), device=device)
    window = affine_batch.model.world_window.numpy()
    affine = affine_batch.run()
    ramp_batch = Batch(worlds, SolverOptions(start="ramp"), device=device)
    ramp = ramp_batch.run()
    every = SolverOptions().check_every
    for a, (f, g) in enumerate(zip(affine, ramp)):
        assert f.converged and g.converged
        assert f.E == pytest.approx(E_PAPER[a] * np.pi / 4, rel=EQ2_RTOL)
        first = every * max(window[a] + 1, -(-affine_batch.model.n_load[a] // every))
        print(f"{'xyz'[a]}: affine {f.steps} steps, ramp {g.steps}")
        assert f.steps == first < g.steps

"""Regular lattice specimens and their in-axis moduli (method.md §4.1, §6, eq. 2)."""

import numpy as np
import pytest

from orthodem.kernels.build import duration_key
from orthodem.kernels.lattice import cubic_lattice, rotated_cut_lattice
from orthodem.kernels.laws import in_axis_bond_moduli
from orthodem.kernels.types import Status
from tests.helpers import E_PAPER, Batch, R, SolverOptions, lattice_world

MODULUS_RTOL = 5e-3        # issue: E_x = E_bi pi / 4 within 0.5 %
BATCH_RTOL = 1e-6
PRECISION_RTOL = 1e-3
POSITION_ATOL = 1e-6       # of the plate travel (the affine start is this equilibrium; float32 reads 5e-8)


def test_paper_lattice_counts():
    lat = cubic_lattice(21, R)
    assert len(lat.radius) == 9261
    assert len(lat.bond_pairs) == 3 * 21 * 21 * 20 == 26460
    assert np.bincount(lat.bond_axis).tolist() == [8820] * 3
    d = lat.position[lat.bond_pairs[:, 1]] - lat.position[lat.bond_pairs[:, 0]]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 2 * R)
    # every bond lies along its lattice axis
    np.testing.assert_allclose(np.abs(d[np.arange(len(d)), lat.bond_axis]), 2 * R)


@pytest.mark.parametrize("alpha", [0.0, 90.0])
def test_rotated_cut_at_right_angles_is_the_lattice(alpha):
    lat = rotated_cut_lattice(21 * 2 * R, R, alpha)
    assert len(lat.radius) == 9261 and len(lat.bond_pairs) == 26460


def test_rotated_cut_off_axis_keeps_box_and_lattice_directions():
    size = 21 * 2 * R
    for alpha in (10.0, 40.0, 80.0):
        lat = rotated_cut_lattice(size, R, alpha)
        assert 9100 <= len(lat.radius) <= 9400            # method.md: about 9,180–9,330
        assert np.all(np.abs(lat.position) <= size / 2 + 1e-12)
        d = lat.position[lat.bond_pairs[:, 1]] - lat.position[lat.bond_pairs[:, 0]]
        local = d @ lat.frame                             # material frame
        np.testing.assert_allclose(np.abs(local[np.arange(len(d)), lat.bond_axis]), 2 * R, rtol=1e-12)
        inside = rotated_cut_lattice(size, R, alpha, cut="inside")
        assert len(inside.radius) < len(lat.radius)
        assert np.all(np.abs(inside.position) + R <= size / 2 + 1e-12)


def test_eq2_bond_moduli():
    e_b = in_axis_bond_moduli((1e8 * np.pi / 4, 2.0, 3.0))
    np.testing.assert_allclose(e_b, (1e8, 8 / np.pi, 12 / np.pi))


def _in_axis(n, device, precision="float32", e_b=E_PAPER):
    worlds = [lattice_world(n, e_b=e_b, axis=a) for a in range(3)]
    return Batch(worlds, SolverOptions(precision=precision), device=device).run()


def test_in_axis_moduli_and_paper_anisotropy(device):
    res = _in_axis(6, device)
    assert all(r.converged for r in res)
    e = np.array([r.E for r in res])
    np.testing.assert_allclose(e, E_PAPER * np.pi / 4, rtol=MODULUS_RTOL)
    assert e[0] / e[1] == pytest.approx(20.0, rel=MODULUS_RTOL)
    assert e[0] / e[2] == pytest.approx(100.0, rel=MODULUS_RTOL)
    # no diagonal bonds: the lattice has no Poisson effect
    assert np.abs([r.poisson for r in res]).max() < 1e-6


@pytest.mark.slow
def test_paper_size_in_axis_moduli(device):
    res = _in_axis(21, device)
    e = np.array([r.E for r in res])
    np.testing.assert_allclose(e, E_PAPER * np.pi / 4, rtol=MODULUS_RTOL)
    assert e[0] / e[1] == pytest.approx(20.0, rel=MODULUS_RTOL)
    assert e[0] / e[2] == pytest.approx(100.0, rel=MODULUS_RTOL)


def test_batched_worlds_match_each_alone(device):
    worlds = [lattice_world(4, axis=0), lattice_world(5, e_b=[3e7, 2e7, 1e7], axis=1),
              lattice_world(4, e_b=[1e6, 1e6, 4e6], axis=2, strain=0.02)]
    together = Batch(worlds, SolverOptions(), device=device).run()
    for w, t in zip(worlds, together):
        alone = Batch([w], SolverOptions(), device=device).run()[0]
        assert alone.steps == t.steps
        assert t.E == pytest.approx(alone.E, rel=BATCH_RTOL)


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_final_positions_are_the_affine_compression(device, precision):
    """The regular lattice's equilibrium between the plates is affine (chains along the load, no
    Poisson effect): a sphere's final position is its rest position moved along the load by the
    plate travel times its place between the plates, and not at all across it; for each world of a
    batch of two sizes, two axes and two strains (each world's own rest positions and its slice)."""
    worlds = [lattice_world(4, axis=0, strain=0.05), lattice_world(5, axis=1, strain=0.02)]
    for w, res in zip(worlds, Batch(worlds, SolverOptions(precision=precision), device=device).run()):
        x = w.position[:, w.axis]
        place = (x - x.min()) / (x.max() - x.min())  # 0 on the fixed plate, 1 on the moving one
        travel = w.strain * (x.max() - x.min() + 2 * R)  # the specimen's length between the plates
        want = w.position.copy()
        want[:, w.axis] -= travel * place
        np.testing.assert_allclose(res.position, want, rtol=0, atol=POSITION_ATOL * travel)


def test_float32_matches_float64(device):
    e32 = [r.E for r in _in_axis(5, device, "float32")]
    e64 = [r.E for r in _in_axis(5, device, "float64")]
    np.testing.assert_allclose(e32, e64, rtol=PRECISION_RTOL)


def test_plate_contact_is_unilateral(device):
    """A specimen pulled away from the plates feels no plate force (no glue)."""
    w = lattice_world(3, axis=0, strain=-0.05)   # the moving plate moves away
    res = Batch([w], SolverOptions(max_steps=400), device=device).run()[0]
    assert res.force == 0.0
    assert np.all(res.history[:, 2] == 0.0)


def test_budget_and_blow_up_end_as_clear_failures(device, rng):
    short = Batch([lattice_world(4, axis=0)], SolverOptions(max_steps=50), device=device).run()[0]
    assert short.status == Status.STEP_BUDGET and not short.converged and short.steps == 50
    w = lattice_world(4, axis=0)
    stable = Batch([w], SolverOptions(), device=device).dt[0]
    unstable = Batch([w], SolverOptions(max_steps=5000), device=device, dt=100 * stable)
    unstable.set_state(angular_velocity=rng.normal(scale=1e-3, size=(64, 3)))  # seed the unstable modes
    blown = unstable.run()[0]
    assert blown.status == Status.DIVERGED and not blown.converged and blown.steps < 5000


def test_finished_tail_drops_off_the_launches(device):
    """Longest first (duration_key), the launches narrow to the running worlds
    once the finished ones hold a quarter of the elements, at the end or at the
    front; every world still gives its answer alone; ``launches`` counts the
    bond-steps launched and those of running worlds. The plate ramps (an affine start reads every in-axis lattice
    at once: its affine compression is its equilibrium)."""
    ramp = SolverOptions(start="ramp")
    worlds = [lattice_world(4, axis=2), lattice_world(4, axis=1)] + [lattice_world(4, axis=0) for _ in range(4)]
    keys = [duration_key(w) for w in worlds]
    assert keys[0] > keys[1] > keys[2] == keys[-1]  # Z (softest) > Y > X
    batch = Batch(worlds, ramp, device=device)
    sizes = []
    together = batch.run(progress=lambda f: sizes.append(batch.data.live.elems))
    assert min(sizes) == 64 < max(sizes) == 6 * 64  # only the Z world left at the end
    assert together[0].steps > together[1].steps > together[2].steps
    # the bond-steps counted: every running world's steps; every launched world's, finished ones included
    per_world = len(worlds[0].bonds.len0)
    every = SolverOptions().check_every
    assert batch.launches["running_bond_steps"] == per_world * sum(t.steps for t in together)
    assert batch.launches["launched_bond_steps"] == per_world * every * sum(sizes) // 64
    assert 0.0 < batch.launches["tail_s"] < batch.timing["stepping"]  # only the Z world runs at the end
    short_first = Batch([worlds[2], worlds[0]], ramp, device=device)  # X done first: off the launches too
    x, z = short_first.run()
    assert x.steps < z.steps
    assert short_first.launches["launched_bond_steps"] == per_world * (x.steps + z.steps)
    assert short_first.launches["running_bond_steps"] == per_world * (x.steps + z.steps)
    for w, t in zip(worlds[:3], together):
        alone = Batch([w], ramp, device=device).run()[0]
        assert alone.steps == t.steps
        assert t.E == pytest.approx(alone.E, rel=BATCH_RTOL)


def test_progress_rises_to_the_end_of_a_long_run(device):
    """A world's progress is step / expected up to 0.9, then still rises (below 0.99) past its
    expected length, and is 1 once done; a batch's progress never falls and ends at 1."""
    from orthodem.kernels.batch import run_fraction

    expected = np.array([1000.0, 1000.0, 1000.0, 1000.0, 1000.0])
    step = np.array([450, 900, 1800, 90_000, 90_000])
    f = run_fraction(step, expected, np.array([1, 1, 1, 1, 0]))
    np.testing.assert_allclose(f, [0.45, 0.9, 0.9 + 0.09 * 0.5, 0.9 + 0.09 * 0.99, 1.0], rtol=1e-12)
    later = run_fraction(step + 10, expected, np.ones(5))
    assert np.all(later[:4] > f[:4]) and np.all(later < 0.99)
    seen = []
    Batch([lattice_world(4, axis=2), lattice_world(4, axis=0)], SolverOptions(), device=device).run(
        progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0


def test_running_segments_cover_the_running_worlds_in_few_launches():
    """The running worlds' element and bond ranges: one per run of consecutive running worlds, the
    runs with the fewest finished elements between them merged down to ``max_segments``; against a
    reference built world by world (the runs found by a scan, merged one smallest gap at a time)."""
    from orthodem.kernels.batch import running_segments

    def launched_reference(n_elem, active, cap):
        runs = []  # [first, last + 1) world ranges
        for w in range(len(active)):
            if active[w]:
                if runs and runs[-1][1] == w:
                    runs[-1][1] = w + 1
                else:
                    runs.append([w, w + 1])
        while len(runs) > cap:
            gaps = [sum(n_elem[runs[k][1]:runs[k + 1][0]]) for k in range(len(runs) - 1)]
            k = gaps.index(min(gaps))
            runs[k][1] = runs.pop(k + 1)[1]
        return sum(sum(n_elem[a:b]) for a, b in runs)

    rng = np.random.default_rng(4)
    n_elem, n_bond = rng.integers(1, 50, 40), rng.integers(0, 90, 40)
    e_off, b_off = np.concatenate([[0], np.cumsum(n_elem)]), np.concatenate([[0], np.cumsum(n_bond)])
    for trial in range(50):
        active = (rng.random(40) < rng.uniform(0.05, 0.95)).astype(np.int32)
        active[rng.integers(40)] = 1
        for cap in (1, 2, 4, 40):
            segs = running_segments(e_off, b_off, active, cap)
            runs = sum(1 for w in range(40) if active[w] and (w == 0 or not active[w - 1]))
            assert len(segs) == min(cap, runs)
            covered = np.zeros(40, bool)
            for e_lo, e_hi, b_lo, b_hi in segs:
                first, last = np.searchsorted(e_off, e_lo), np.searchsorted(e_off, e_hi)
                assert (e_off[first], e_off[last], b_off[first], b_off[last]) == (e_lo, e_hi, b_lo, b_hi)
                assert active[first] and active[last - 1]  # a segment starts and ends on running worlds
                covered[first:last] = True
            assert np.all(covered[active != 0])  # every running world is launched
            if cap >= runs:  # nothing merged: finished worlds are all left out
                assert not np.any(covered[active == 0])
            assert sum(hi - lo for lo, hi, _, _ in segs) == launched_reference(n_elem, active, cap)
    # merging keeps the smallest gaps: runs 0-1, 3 (gap 1 world of 10 elements) and 9 (gap 5 worlds)
    ten = np.arange(0, 110, 10)
    assert running_segments(ten, ten, np.array([1, 1, 0, 1, 0, 0, 0, 0, 0, 1]), 2) == ((0, 40, 0, 40), (90, 100, 90, 100))

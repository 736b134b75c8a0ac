"""Random packed specimens (method.md §4.2)."""

import numpy as np
import pytest
import warp as wp
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from orthodem.kernels.packing import (
    candidate_pairs,
    compact_specimen,
    compact_specimens,
    draw_radii,
    island_links,
    pack_specimen,
    packing_kernels,
    slot_shifts,
    unique_pairs,
)
from orthodem.paper import PAPER_RADIUS

R = PAPER_RADIUS
SIZE = 0.003          # a small cube, ~300 spheres
VF_TOL = 0.005        # issue: within +-0.005


@pytest.fixture(scope="module")
def packing():
    return pack_specimen(SIZE, R, 0.05, 0.654, 4.53, seed=7)


def test_volume_fraction_radii_and_box(packing):
    assert abs(packing.volume_fraction - 0.654) <= VF_TOL
    assert packing.radius.min() >= R * 0.95 * 0.99 and packing.radius.max() <= R * 1.05 * 1.01
    assert np.all(np.abs(packing.position) + packing.radius[:, None] <= SIZE / 2 + 1e-9)
    # the walls make flat faces: every face has spheres touching it
    for a in range(3):
        assert np.sum(packing.position[:, a] + packing.radius >= SIZE / 2 - 1e-3 * R) > 10
        assert np.sum(packing.position[:, a] - packing.radius <= -SIZE / 2 + 1e-3 * R) > 10


def test_compaction_leaves_small_overlaps(packing):
    tree = cKDTree(packing.position)
    pairs = tree.query_pairs(3 * R, output_type="ndarray")
    d = np.linalg.norm(packing.position[pairs[:, 0]] - packing.position[pairs[:, 1]], axis=1)
    over = (packing.radius[pairs[:, 0]] + packing.radius[pairs[:, 1]] - d) / R
    # 0.654 is above random close packing (~0.64): a jammed packing must overlap a
    # little, more so in a small box whose wall layers are looser than the bulk
    assert over.max() < 0.3
    assert over[over > 0].mean() < 0.07


def test_coordination_and_single_cluster(packing):
    n, b = len(packing.radius), len(packing.bond_pairs)
    assert 2 * b / n == pytest.approx(4.53, abs=2 / n)
    assert packing.reattached < 0.05 * n
    assert np.all(packing.bond_pairs[:, 0] < packing.bond_pairs[:, 1])
    assert len({tuple(p) for p in packing.bond_pairs}) == b
    g = coo_matrix((np.ones(b), tuple(packing.bond_pairs.T)), shape=(n, n))
    assert connected_components(g, directed=False)[0] == 1


def test_bonds_take_the_smallest_gaps_first(packing):
    """Apart from the bonds that reattach islands, no unbonded pair is closer than a bond."""
    p, r = packing.position, packing.radius
    i, j = packing.bond_pairs.T
    bonded = np.sort(np.linalg.norm(p[j] - p[i], axis=1) - r[i] - r[j])
    widest_closest_gap_bond = bonded[len(bonded) - packing.reattached - 1]
    near = cKDTree(p).query_pairs(2.6 * R, output_type="ndarray")
    gaps = np.linalg.norm(p[near[:, 1]] - p[near[:, 0]], axis=1) - r[near[:, 0]] - r[near[:, 1]]
    bonded_set = {tuple(x) for x in packing.bond_pairs}
    free = np.array([g for (a, b_), g in zip(near, gaps) if (min(a, b_), max(a, b_)) not in bonded_set])
    assert free.min() >= widest_closest_gap_bond - 1e-12


def test_hash_grid_pairs_match_brute_force(packing):
    gap_max = 0.3 * R
    pairs, gaps = candidate_pairs(packing.position, packing.radius, gap_max)
    p, r = packing.position, packing.radius
    i, j = np.triu_indices(len(r), 1)
    g = np.linalg.norm(p[j] - p[i], axis=1) - r[i] - r[j]
    ref = {(a, b) for a, b in zip(i[g < gap_max], j[g < gap_max])}
    got = {tuple(x) for x in np.sort(pairs, axis=1)}
    assert got == ref


def test_reproducible_from_seed():
    a = pack_specimen(0.0025, R, 0.05, 0.654, 4.53, seed=3)
    b = pack_specimen(0.0025, R, 0.05, 0.654, 4.53, seed=3)
    c = pack_specimen(0.0025, R, 0.05, 0.654, 4.53, seed=4)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.bond_pairs, b.bond_pairs)
    assert not np.array_equal(a.radius, c.radius)


def test_radii_fill_the_requested_fraction(rng):
    r = draw_radii(0.01, R, 0.05, 0.6, rng)
    assert np.sum(4 / 3 * np.pi * r**3) / 0.01**3 == pytest.approx(0.6, rel=1e-12)
    spread = (r.max() - r.min()) / (r.max() + r.min())
    assert 0.049 < spread <= 0.05 + 1e-12


def test_packing_can_be_cancelled():
    calls = []

    def cancelled():
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(InterruptedError):
        pack_specimen(0.003, R, 0.05, 0.654, 4.53, seed=1, cancelled=cancelled)
    assert len(calls) == 4


def test_a_replicate_compacts_the_same_alone_or_in_a_batch(device):
    """Batched compaction (issue 17): every replicate of a batch, in any slot, is bit for bit the
    packing it is alone (the fixed-point sums make the order of neighbours irrelevant)."""
    seeds = [3, 5, 8, 13]
    batch = compact_specimens(0.0015, R, 0.05, 0.654, seeds, device=device)
    reversed_batch = compact_specimens(0.0015, R, 0.05, 0.654, seeds[::-1], device=device)
    for k, seed in enumerate(seeds):
        alone, radius = compact_specimen(0.0015, R, 0.05, 0.654, seed, device=device)
        np.testing.assert_array_equal(batch[k][0], alone)
        np.testing.assert_array_equal(reversed_batch[len(seeds) - 1 - k][0], alone)
        np.testing.assert_array_equal(batch[k][1], radius)


def test_one_relaxation_step_matches_a_float64_reference(device):
    """One launch of the compaction kernel on a batch of two overlapping packings against numpy in
    float64 (all pairs by brute force): the Jacobi correction, the momentum and the walls."""
    rng = np.random.default_rng(4)
    size, momentum = 0.0012, 0.9
    half = size / 2
    radii = [draw_radii(size, R, 0.05, 0.654, rng) * 1.05 for _ in range(2)]   # grown: many overlaps
    pos = [rng.uniform(-half, half, (len(r), 3)) * 0.9 for r in radii]
    prev = [p + rng.normal(0.0, 1e-3 * R, p.shape) for p in pos]
    n = [len(r) for r in radii]
    shift = slot_shifts(2, size + 4 * max(r.max() for r in radii))
    world = np.repeat([0, 1], n)
    r_all, p_all, q_all = (np.concatenate(x) for x in (radii, pos, prev))
    f32 = lambda x, t=wp.vec3: wp.array(np.asarray(x, np.float32), dtype=t, device=device)  # noqa: E731
    grid = wp.HashGrid(16, 16, 16, device=device)
    g_in = f32(p_all + shift[world])
    r_max = float(r_all.max())
    grid.build(g_in, 2 * r_max)
    out, g_out = f32(q_all), f32(np.zeros_like(p_all))
    wp.launch(packing_kernels().relax_overlaps, len(r_all),
              inputs=[grid.id, f32(r_all, float), r_max, half, momentum, wp.array(world.astype(np.int32), dtype=int,
                      device=device), f32(shift), f32(p_all), g_in], outputs=[out, g_out], device=device)
    got = out.numpy()
    for w in range(2):
        x, r, xp = pos[w].astype(np.float32).astype(np.float64), radii[w], prev[w].astype(np.float32)
        d = x[:, None, :] - x[None, :, :]
        dist = np.linalg.norm(d, axis=2)
        np.fill_diagonal(dist, np.inf)
        over = np.maximum(r[:, None] + r[None, :] - dist, 0.0)
        dx = np.sum(d * (0.5 * over / dist)[:, :, None], axis=1)
        want = np.clip(x + dx + momentum * (x - xp), -half + r[:, None], half - r[:, None])
        mine = got[world == w]
        assert np.abs(mine - want).max() < 1e-5 * R
        assert over.max() > 0.1 * R            # the case has real overlaps to correct
    np.testing.assert_allclose(g_out.numpy(), got + shift[world], atol=1e-6 * R)


def test_packing_is_numbered_in_spatial_order():
    """The bonded packing renumbers the compacted spheres along a Z-order curve: the same spheres
    and bonds, neighbours close in memory (measured at 3 mm, 312 spheres: the median index span of
    a bond is 0.29 N as compacted, 0.022 N renumbered)."""
    from orthodem.kernels.bonds import canonical_pairs
    from orthodem.kernels.packing import bond_closest_gaps, bond_packing, morton_order

    position, radius = compact_specimen(SIZE, R, 0.05, 0.654, seed=7)
    pk = bond_packing(position, radius, SIZE, R, 4.53)
    order = morton_order(position)
    np.testing.assert_array_equal(np.sort(order), np.arange(len(radius)))
    np.testing.assert_array_equal(pk.position, position[order])
    np.testing.assert_array_equal(pk.radius, radius[order])
    as_compacted, _ = bond_closest_gaps(position, radius, 4.53)
    same = canonical_pairs(order[pk.bond_pairs])
    assert {tuple(b) for b in same} == {tuple(b) for b in canonical_pairs(as_compacted)}
    i, j = pk.bond_pairs.T
    assert np.all(i < j) and np.all(np.diff(i) >= 0)               # sorted by (i, j)
    n = len(radius)
    assert np.median(np.abs(np.diff(as_compacted, axis=1))) > 0.2 * n   # drawn in random order
    assert np.median(j - i) < 0.05 * n


def test_a_study_bonds_its_replicates_as_each_alone(device):
    """A packed study's replicates are compacted in one batch and bonded in threads
    (``specimens.bond_replicates``): each replicate's spheres and bonds are bit for bit the packing
    of its seed alone."""
    from orthodem.schemas.spec import parse_spec
    from orthodem.service.study.specimens import plan_packed

    spec = parse_spec({"name": "replicates", "specimen": {"arrangement": "packed", "size": 0.0015, "replicates": 4},
                       "tests": {"in_axis": ["x"], "off_axis_deg": []}, "solver": {"device": device}})
    specimens, _ = plan_packed(spec, device)
    sp = spec.specimen
    for k, s in enumerate(specimens):
        alone = pack_specimen(sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction, sp.coordination,
                              sp.seed + k, device=device)
        np.testing.assert_array_equal(s.position, alone.position)
        np.testing.assert_array_equal(s.bond_pairs, alone.bond_pairs)


def _links_cluster_by_cluster(label, cand, gaps):
    """The reference: for each cluster c > 0 in turn, the pair touching it of smallest (gap, i, j)."""
    new = []
    for c in range(1, label.max() + 1):
        k = np.flatnonzero((label[cand[:, 0]] == c) | (label[cand[:, 1]] == c))
        if len(k):
            new.append(cand[k[np.lexsort((cand[k, 1], cand[k, 0], gaps[k]))[0]]])
    return np.array(new).reshape(-1, 2)


def test_island_links_pick_each_clusters_closest_pair(rng):
    """One sort for all clusters against a pass per cluster: the same pairs in the same order, with
    ties in the gap (broken by i, then j), pairs between two islands, and islands no pair touches."""
    for trial in range(20):
        n = 60
        label = rng.integers(0, 8, n)
        label[0] = 0
        cand = np.sort(rng.integers(0, n, (200, 2)), axis=1)
        cand = cand[(cand[:, 0] != cand[:, 1]) & (label[cand[:, 0]] != label[cand[:, 1]])]
        gaps = rng.integers(0, 5, len(cand)) * 1e-6  # many ties
        np.testing.assert_array_equal(island_links(label, cand, gaps), _links_cluster_by_cluster(label, cand, gaps))


def test_unique_pairs_match_numpy_row_unique(rng):
    pairs = rng.integers(0, 50, (300, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    np.testing.assert_array_equal(unique_pairs(pairs, 50), np.unique(np.sort(pairs, axis=1), axis=0))

"""Random packed specimens (docs/method.md §4.2).

Packing: ``N`` spheres with radii uniform in ``r_mean (1 +- spread)`` are
drawn from ``seed``, then all radii are scaled by one factor (a fraction of a
percent) so that their volume is exactly ``volume_fraction`` of the cube: the
nominal volume fraction is met by construction, and the compaction's job is
to place the spheres so that they barely overlap. Compaction by radius growth:
spheres start at random centres with radii ``start_scale`` of their final size
and grow in ``stages`` steps to full size; after each growth step overlaps
with other spheres and with the six walls of the cube are relaxed by Jacobi
position corrections (each sphere moves by half of every overlap it has, along
the centre line; a wall pushes a sphere fully back inside) with heavy-ball
momentum (``x += dx + momentum (x - x_prev)``, which spreads corrections
through the packing far faster than plain Jacobi), neighbours from a
``wp.HashGrid``. A last ``final_iterations`` relaxation at full size
leaves the residual overlaps of a jammed packing (reported as mean and max
overlap over the mean radius). The walls make the six faces flat, as the
paper's compaction against box walls does.

Batched: the replicates of a set (one geometry, several seeds) are
compacted together, one launch set for all: each keeps its centres in its own
cube's coordinates, and the hash grid is built on copies shifted to disjoint
cubes (``world_shift``); a neighbour counts only within its own replicate. The
corrections of a sphere are summed in fixed point (int64 in units of
``FIXED_POINT``): an exact sum, so a replicate's compaction does not depend on
the order the grid lists its neighbours in, hence not on which other
replicates share its batch or its slot there -- replicate ``s`` compacted
alone or among ten is the same to the last bit (tested), and a packing stays
a function of its geometry and seed.

Bonds: every pair with surface gap ``d - r_i - r_j`` below ``0.25 r_mean``
is a candidate (hash-grid query); candidates are taken smallest gap first
(ties by element index, so the choice is deterministic) until
``2 B / N = coordination``. Closest-gap-first bonding leaves small islands
cut off from the main body, single spheres it leaves unbonded (rattlers)
among them; each is bonded to the main body by its smallest-gap pair
with it (``reattach_islands``) rather than dropped, so that the volume
fraction stays the requested one even in small specimens (how many, and what
dropping them would cost: docs/internals/kernels.md#island-reattachment); the
closest-gap selection is then redone with fewer bonds so that the total still
meets the coordination. The bonds added are reported (``reattached``).

Fabric-biased bonding: direction weights ``w = (w_i, w_j, w_k) > 0``
rank the same candidates by an effective gap
``gap_eff = gap - 0.25 r_mean (u_i^2 ln w_i + u_j^2 ln w_j + u_k^2 ln w_k)``,
``u`` the direction cosines of the pair in the material frame (the world frame
of the packing): a pair along axis ``a`` is treated as ``0.25 r_mean ln w_a``
closer than it is, a pair in between by the quadratic form of its direction
(smooth in the direction and in the weights). A shift rather than a ratio
because gaps are negative in a jammed packing (small overlaps), where dividing
by a weight would reverse the preference; the scale ``0.25 r_mean`` is the
width of the candidate window, so ``w_a = e`` moves a pair across all of it and
the response is graded over weights 0.1-10 (beyond, it saturates: every
candidate near the favoured axis is taken). Only ratios of the weights matter
(a common factor shifts every pair alike), and equal weights, ``(1, 1, 1)`` the
default, are the paper's rule exactly (no shift is computed). The candidates
are the unbiased ones (gap below ``0.25 r_mean``), so the bias only chooses
among near neighbours and never bonds across a sphere; the number of bonds,
hence the coordination, is the same, and islands are reattached by their
smallest true gap as without bias.

Numbering: the bonded packing renumbers its spheres along a Z-order curve and
sorts its bonds by (i, j) (``in_spatial_order``), so that a bond's two elements
and consecutive bonds' elements sit close in memory: as compacted, the spheres
keep the random order they were drawn in, and a bond's two elements lie far
apart (index spans and step times: docs/internals/kernels.md#spatial-order-of-packings).
"""

import functools
import threading
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import warp as wp
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .bonds import canonical_pairs

WARP_LOCK = threading.Lock()
"""Held by ``candidate_pairs`` around its Warp work: packings may be bonded in threads (their numpy and
scipy work releases the interpreter), but hash grids built from several threads at once can give
wrong results (NVIDIA/warp#1491), so their Warp calls take turns, each inside ``wp.ScopedDevice`` so that
the device's CUDA context is current in the calling thread. (The compaction's grid is built before any
bonding starts, in the caller's thread.)"""

CANDIDATE_GAP = 0.25
"""Surface gap below which a pair is a bond candidate, over the mean radius; also the
scale of the bonding bias's shift."""

FIXED_POINT = wp.constant(2.0**-60)
"""Unit [m] of the compaction's fixed-point sums: a power of two, so a float32 correction of
2^-37 m or more converts to it exactly, and sums up to 8 m stay within int64."""
TO_FIXED = wp.constant(2.0**60)
QUERY_MARGIN = wp.constant(1.01)
"""Factor on the grid query's reach: the grid holds shifted copies of the centres (one cube per
slot), whose float32 rounding (1e-8 m at 0.1 m) must not hide a neighbour."""


@dataclass
class Packing:
    """position (N, 3) [m] in a cube centred on the origin; radius (N,) [m];
    bond_pairs (B, 2), i < j; volume_fraction (nominal: sphere volumes over the
    cube); reattached: bonds added to join islands to the main body;
    overlap_mean / overlap_max: residual overlap of bonded pairs over r_mean."""

    position: np.ndarray
    radius: np.ndarray
    bond_pairs: np.ndarray
    volume_fraction: float
    reattached: int
    overlap_mean: float
    overlap_max: float


class PackingKernels(NamedTuple):
    relax_overlaps: wp.Kernel
    close_pairs: wp.Kernel


@functools.cache
def packing_kernels() -> PackingKernels:
    """The compaction and neighbour-pair kernels (float32 positions)."""

    @wp.kernel
    def relax_overlaps(
        # Model:
        grid: wp.uint64,
        radius: wp.array(dtype=float),
        r_max: float,
        half: float,
        momentum: float,
        elem_world: wp.array(dtype=int),
        world_shift: wp.array(dtype=wp.vec3),
        # Data in: the local centres and their shifted copies the grid was built from
        pos_in: wp.array(dtype=wp.vec3),
        grid_pos_in: wp.array(dtype=wp.vec3),
        # Data in/out: the previous iterate in, the next one out
        pos_out: wp.array(dtype=wp.vec3),
        # Data out:
        grid_pos_out: wp.array(dtype=wp.vec3),
    ):
        i = wp.tid()
        w = elem_world[i]
        x = pos_in[i]
        r = radius[i]
        # the sum of the corrections in fixed point (units of FIXED_POINT m): exact, so
        # independent of the order the grid lists neighbours in (module docstring)
        qx = wp.int64(0)
        qy = wp.int64(0)
        qz = wp.int64(0)
        query = wp.hash_grid_query(grid, grid_pos_in[i], (r + r_max) * QUERY_MARGIN)
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            if j != i and elem_world[j] == w:
                d = x - pos_in[j]
                dist = wp.length(d)
                over = r + radius[j] - dist
                if over > 0.0 and dist > 0.0:
                    c = d * (0.5 * over / dist)
                    qx += wp.int64(c[0] * TO_FIXED)
                    qy += wp.int64(c[1] * TO_FIXED)
                    qz += wp.int64(c[2] * TO_FIXED)
        dx = wp.vec3(float(qx) * FIXED_POINT, float(qy) * FIXED_POINT, float(qz) * FIXED_POINT)
        y = x + dx + (x - pos_out[i]) * momentum
        for a in range(3):  # walls of the cube [-half, half]^3
            lo = -half + r
            hi = half - r
            if y[a] < lo:
                y[a] = lo
            if y[a] > hi:
                y[a] = hi
        pos_out[i] = y
        grid_pos_out[i] = y + world_shift[w]

    @wp.kernel
    def close_pairs(
        # Model:
        grid: wp.uint64,
        radius: wp.array(dtype=float),
        r_max: float,
        gap_max: float,
        # Data in:
        pos_in: wp.array(dtype=wp.vec3),
        # Data out:
        count_out: wp.array(dtype=int),
        pairs_out: wp.array(dtype=wp.vec2i),
        gaps_out: wp.array(dtype=float),
    ):
        i = wp.tid()
        x = pos_in[i]
        r = radius[i]
        query = wp.hash_grid_query(grid, x, r + r_max + gap_max)
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            if j > i:
                gap = wp.length(x - pos_in[j]) - r - radius[j]
                if gap < gap_max:
                    slot = wp.atomic_add(count_out, 0, 1)
                    if slot < pairs_out.shape[0]:
                        pairs_out[slot] = wp.vec2i(i, j)
                        gaps_out[slot] = gap

    return PackingKernels(relax_overlaps, close_pairs)


def draw_radii(size: float, r_mean: float, spread: float, volume_fraction: float, rng) -> np.ndarray:
    """Radii uniform in r_mean (1 +- spread), scaled to fill exactly ``volume_fraction`` of the cube."""
    mean_volume = 4.0 / 3.0 * np.pi * r_mean**3 * (1.0 + spread**2)
    n = max(2, int(round(volume_fraction * size**3 / mean_volume)))
    radius = r_mean * (1.0 + spread * rng.uniform(-1.0, 1.0, n))
    scale = (volume_fraction * size**3 / np.sum(4.0 / 3.0 * np.pi * radius**3)) ** (1.0 / 3.0)
    return radius * scale


def _grid(size: float, cell: float, device) -> wp.HashGrid:
    dim = int(min(128, max(4, np.ceil(size / cell))))
    return wp.HashGrid(dim, dim, dim, device=device)


def slot_shifts(count: int, pitch: float) -> np.ndarray:
    """Offsets (count, 3) [m] of ``count`` cubes of side ``pitch`` in a compact block (slot s at
    (s mod m, (s div m) mod m, s div m^2) pitches, m the block's side in cubes)."""
    m = max(1, int(np.ceil(count ** (1.0 / 3.0) - 1e-9)))
    s = np.arange(count)
    return pitch * np.stack([s % m, (s // m) % m, s // (m * m)], axis=1).astype(np.float64)


def compact_batch(size: float, radii: list[np.ndarray], rngs: list, device="cpu", start_scale: float = 0.6,
                  stages: int = 40, iterations: int = 10, final_iterations: int = 1000, momentum: float = 0.9,
                  cancelled=None) -> list[np.ndarray]:
    """Centres [(N_s, 3)] [m] of compacted packings of spheres ``radii[s]`` (N_s,) [m] in cubes of
    side ``size`` [m], all compacted in one launch set (module docstring); ``rngs[s]`` draws the
    start of packing ``s``. Each result is the one that packing gets compacted alone.

    cancelled: optional callable polled between growth stages (and every 100
    final iterations); when it returns True the compaction stops with
    ``InterruptedError``.
    """
    relax = packing_kernels().relax_overlaps
    half = size / 2.0
    counts = [len(r) for r in radii]
    r_all = np.concatenate(radii)
    pos0 = np.concatenate([rng.uniform(-half, half, size=(len(r), 3)) * (1.0 - r.max() / half)
                           for r, rng in zip(radii, rngs)]).astype(np.float32)
    world = np.repeat(np.arange(len(radii), dtype=np.int32), counts)
    shift = slot_shifts(len(radii), size + 4.0 * float(r_all.max())).astype(np.float32)
    n = len(r_all)
    a = wp.array(pos0, dtype=wp.vec3, device=device)
    b = wp.clone(a)
    ga = wp.array(pos0 + shift[world], dtype=wp.vec3, device=device)
    gb = wp.clone(ga)
    elem_world = wp.array(world, dtype=int, device=device)
    world_shift = wp.array(shift, dtype=wp.vec3, device=device)
    grid = _grid(float(np.max(shift)) + size, 2.0 * r_all.max(), device)
    r_full = r_all.astype(np.float32)
    scales = list(np.linspace(start_scale, 1.0, stages)) + [1.0]
    r_dev = wp.array(r_full * scales[0], dtype=float, device=device)
    for k, s in enumerate(scales):
        r_dev.assign(r_full * np.float32(s))
        r_max = float(r_full.max() * s)
        for it in range(final_iterations if k == len(scales) - 1 else iterations):
            if cancelled is not None and it % 100 == 0 and cancelled():
                raise InterruptedError("packing cancelled")
            grid.build(ga, 2.0 * r_max)
            wp.launch(relax, n, inputs=[grid.id, r_dev, r_max, half, momentum, elem_world, world_shift, a, ga],
                      outputs=[b, gb], device=device)
            a, b = b, a
            ga, gb = gb, ga
    return np.split(a.numpy().astype(np.float64), np.cumsum(counts)[:-1])


def candidate_pairs(position, radius, gap_max: float, device="cpu") -> tuple[np.ndarray, np.ndarray]:
    """Pairs (P, 2), i < j, with surface gap below ``gap_max`` [m], and their gaps (P,)."""
    close = packing_kernels().close_pairs
    n = len(radius)
    size = float(np.ptp(position, axis=0).max() + 2 * radius.max())
    r_max = float(radius.max())
    pos32, r32 = position.astype(np.float32), radius.astype(np.float32)
    with WARP_LOCK, wp.ScopedDevice(device):  # turns between threads; the device's context current in this one
        pos = wp.array(pos32, dtype=wp.vec3, device=device)
        r_dev = wp.array(r32, dtype=float, device=device)
        grid = _grid(size, 2.0 * r_max + gap_max, device)
        grid.build(pos, 2.0 * r_max + gap_max)
        cap = 16 * n
        while True:
            count = wp.zeros(1, dtype=int, device=device)
            pairs = wp.empty(cap, dtype=wp.vec2i, device=device)
            gaps = wp.empty(cap, dtype=float, device=device)
            wp.launch(close, n, inputs=[grid.id, r_dev, r_max, gap_max, pos], outputs=[count, pairs, gaps],
                      device=device)
            m = int(count.numpy()[0])
            if m <= cap:
                break
            cap = m
        p = pairs.numpy()[:m].astype(np.int64)
    # gaps recomputed in float64 for the ordering
    g = np.linalg.norm(position[p[:, 1]] - position[p[:, 0]], axis=1) - radius[p[:, 0]] - radius[p[:, 1]]
    return p, g


def clusters(n: int, pairs: np.ndarray) -> np.ndarray:
    """Cluster label (n,) of every element in the bond graph; label 0 is the largest."""
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    order = np.argsort(-np.bincount(label), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[label]


def island_links(label: np.ndarray, cand: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """For every cluster but the main one (label > 0) that a candidate pair touches, that pair of
    smallest gap (equal gaps: the smaller first index, then the smaller second), in cluster order (C, 2).

    label: (n,) cluster of each element; cand: (P, 2) pairs linking two clusters, gaps: (P,) [m].
    One sort over both ends of every pair instead of a pass over the pairs per cluster."""
    end_label = np.concatenate([label[cand[:, 0]], label[cand[:, 1]]])
    both = np.concatenate([np.arange(len(cand))] * 2)
    keep = end_label > 0
    end_label, both = end_label[keep], both[keep]
    order = np.lexsort((cand[both, 1], cand[both, 0], gaps[both], end_label))
    first = np.flatnonzero(np.diff(end_label[order], prepend=-1))  # the best pair of each cluster
    return cand[both[order[first]]]


def unique_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    """Pairs (B, 2) with each row sorted (``canonical_pairs``), without repeats, in (i, j) order;
    ``n`` elements (a pair's key ``i n + j``)."""
    pairs = canonical_pairs(pairs)
    key = np.unique(pairs[:, 0] * n + pairs[:, 1])
    return np.stack([key // n, key % n], axis=1)


def reattach_islands(position, radius, pairs: np.ndarray, device="cpu",
                     candidates: dict | None = None) -> tuple[np.ndarray, int]:
    """Bond every cluster cut off from the main body to it, by the smallest-gap pair
    between the two, until one cluster remains. Returns the new pairs and the
    number of bonds added. candidates: ``{gap_max: candidate_pairs(...)}`` of these
    spheres, filled and re-used (the same spheres give the same candidates)."""
    candidates = {} if candidates is None else candidates
    added = 0
    while True:
        label = clusters(len(radius), pairs)
        if label.max() == 0:
            return pairs, added
        gap_max = CANDIDATE_GAP * float(radius.mean())
        while True:
            if gap_max not in candidates:
                candidates[gap_max] = candidate_pairs(position, radius, gap_max, device)
            cand, gaps = candidates[gap_max]
            link = label[cand[:, 0]] != label[cand[:, 1]]
            if link.any():
                break
            gap_max *= 2.0
        new = island_links(label, cand[link], gaps[link])
        pairs = unique_pairs(np.concatenate([pairs, new]), len(radius))
        added += len(new)


def biased_gaps(position, pairs: np.ndarray, gaps: np.ndarray, r_mean: float, bias) -> np.ndarray:
    """Effective gaps [m] (P,) of pairs (P, 2) with surface ``gaps`` (P,) [m] under the
    direction weights ``bias`` (w_i, w_j, w_k) > 0 (module docstring); the gaps
    themselves when the weights are equal."""
    w = np.asarray(bias, dtype=np.float64)
    if w.shape != (3,) or np.any(w <= 0.0):
        raise ValueError("the bonding bias must be three weights > 0")
    if np.all(w == w[0]):
        return gaps
    d = position[pairs[:, 1]] - position[pairs[:, 0]]
    u2 = d**2 / np.sum(d**2, axis=1, keepdims=True)
    return gaps - CANDIDATE_GAP * r_mean * (u2 @ np.log(w))


def bond_closest_gaps(position, radius, coordination: float, device="cpu", iterations: int = 6,
                      bias=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, int]:
    """Bond pairs (B, 2), smallest (effective) surface gap first, islands reattached, with
    ``2 B / N`` as close to ``coordination`` as the rule allows.

    position: (N, 3) [m]; radius: (N,) [m]; bias: direction weights (w_i, w_j, w_k)
    of the ranking (``biased_gaps``; equal weights: the paper's closest gaps).
    The closest-gap selection takes ``B0`` bonds and ``reattach_islands`` adds
    ``k`` more; ``B0`` is lowered by the excess and the selection redone (a few
    passes) so that the total meets the target. Returns the pairs and ``k``.
    """
    n = len(radius)
    r_mean = float(radius.mean())
    want = int(round(coordination * n / 2.0))
    gap_max = CANDIDATE_GAP * r_mean
    while True:
        pairs, gaps = candidate_pairs(position, radius, gap_max, device)
        if len(pairs) >= want or gap_max > 4 * r_mean:
            break
        gap_max *= 2.0
    if len(pairs) < want:
        raise ValueError(f"only {len(pairs)} neighbour pairs for {want} bonds: coordination too high")
    candidates = {gap_max: (pairs, gaps)}  # the islands' links re-use the search
    order = pairs[np.lexsort((pairs[:, 1], pairs[:, 0], biased_gaps(position, pairs, gaps, r_mean, bias)))]
    best = None
    take = want
    for _ in range(iterations):
        bonds, added = reattach_islands(position, radius, canonical_pairs(order[:take]), device, candidates)
        if best is None or abs(len(bonds) - want) < abs(len(best[0]) - want):
            best = (bonds, added)
        if len(bonds) == want:
            break
        take = max(1, take - (len(bonds) - want))
    return best


def compact_specimens(size: float, r_mean: float, spread: float, volume_fraction: float, seeds, device="cpu",
                      cancelled=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Centres (N, 3) [m] and radii (N,) [m] of the compacted, unbonded packing of each of ``seeds``
    in the cube of side ``size`` [m], compacted together (module docstring)."""
    rngs = [np.random.default_rng(seed) for seed in seeds]
    radii = [draw_radii(size, r_mean, spread, volume_fraction, rng) for rng in rngs]
    return list(zip(compact_batch(size, radii, rngs, device=device, cancelled=cancelled), radii))


def compact_specimen(size: float, r_mean: float, spread: float, volume_fraction: float, seed: int, device="cpu",
                     cancelled=None) -> tuple[np.ndarray, np.ndarray]:
    """Centres (N, 3) [m] and radii (N,) [m] of the compacted, unbonded packing of ``seed``
    in the cube of side ``size`` [m] (module docstring)."""
    return compact_specimens(size, r_mean, spread, volume_fraction, [seed], device, cancelled)[0]


def _spread_bits(q: np.ndarray) -> np.ndarray:
    """The 10 low bits of each ``q`` (uint64) spread to every third bit (a Morton code's axis)."""
    q = q & np.uint64(0x3FF)
    for shift, mask in ((16, 0x030000FF), (8, 0x0300F00F), (4, 0x030C30C3), (2, 0x09249249)):
        q = (q | (q << np.uint64(shift))) & np.uint64(mask)
    return q


def morton_order(position: np.ndarray) -> np.ndarray:
    """The permutation (N,) that sorts centres ``position`` (N, 3) [m] along a Z-order curve of a
    1024^3 grid over their bounding cube (ties by index)."""
    lo = position.min(axis=0)
    extent = float((position.max(axis=0) - lo).max()) or 1.0
    q = np.floor((position - lo) / extent * 1023.999).astype(np.uint64)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable")


def in_spatial_order(position: np.ndarray, radius: np.ndarray, pairs: np.ndarray):
    """The packing renumbered along a Z-order curve (``morton_order``), its bonds (B, 2), i < j,
    sorted by (i, j): neighbours then sit close in memory, and so do the two elements of
    consecutive bonds, which the step reads. Compaction leaves the spheres in the random order
    they were drawn in, so without it every bond of a packed specimen reads two far-apart elements.
    Only the numbering changes (the same spheres and bonds)."""
    order = morton_order(position)
    new = np.empty(len(order), dtype=np.int64)
    new[order] = np.arange(len(order))
    pairs = canonical_pairs(new[pairs])
    return position[order], radius[order], pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def bond_packing(position, radius, size: float, r_mean: float, coordination: float, device="cpu",
                 bonding_bias=(1.0, 1.0, 1.0)) -> Packing:
    """The bonded packing of spheres at ``position`` (N, 3) [m] of ``radius`` (N,) [m] in the
    cube of side ``size`` [m]: closest-gap bonds (``bond_closest_gaps``) and their overlaps
    over the nominal mean radius ``r_mean`` [m]."""
    pairs, reattached = bond_closest_gaps(position, radius, coordination, device, bias=bonding_bias)
    position, radius, pairs = in_spatial_order(position, radius, pairs)
    d = np.linalg.norm(position[pairs[:, 1]] - position[pairs[:, 0]], axis=1)
    over = np.maximum(radius[pairs[:, 0]] + radius[pairs[:, 1]] - d, 0.0) / r_mean
    vf = float(np.sum(4.0 / 3.0 * np.pi * radius**3) / size**3)
    return Packing(position, radius, pairs, vf, reattached, float(over.mean()), float(over.max()))


def pack_specimen(size: float, r_mean: float, spread: float, volume_fraction: float, coordination: float,
                  seed: int, device="cpu", cancelled=None, bonding_bias=(1.0, 1.0, 1.0)) -> Packing:
    """A bonded random packing, reproducible from ``seed`` on a given device (see module docstring);
    bonding_bias: direction weights (w_i, w_j, w_k) of the closest-gap bonding."""
    position, radius = compact_specimen(size, r_mean, spread, volume_fraction, seed, device, cancelled)
    return bond_packing(position, radius, size, r_mean, coordination, device, bonding_bias)

"""A batch's per-element and per-bond arrays built on the device from each distinct specimen once.

The worlds of one specimen share its arrays (by identity): its spheres
(positions, radii, masses), its bond geometry (pairs, rest lengths,
directions, torsion references, sections, reduced masses) and its CSR list;
the worlds that differ only by their load axis (in-axis X, Y, Z, their
small-strain reads) share the bond moduli too, so a sweep's distinct rows are
far fewer than its batch's (counts in docs/internals/kernels.md#expansion-on-the-device).
The host keeps each distinct array once, and for every world the first row of
its array in their concatenation
(``shared_elements`` concatenates the spheres and CSR templates;
``shared_bonds`` keeps the bond arrays as they are, copied into slices of
one device array by ``upload_parts``); the kernels here write the batch's
arrays from them, each world's rows shifted to the batch's element and bond
numbers, its world index found by a binary search of the offsets. The batch
arrays are those of a concatenation over the worlds on the host, bit for
bit (the element arrays are kept in float64 and rounded on the device as
numpy rounds them), which would copy and upload every world's rows: the
host's part of the build (``build.prepare_batch``) measured many times shorter
this way. On a CPU the expansion kernels run on one thread (timings in
docs/internals/kernels.md#expansion-on-the-device).

Per element (``expand_elements``): world, position, radius, mass, inverse
mass and inertia, CSR row start, the gaps to the plates (``gap0``: ``x - r -
lo`` and ``hi - x - r`` along the load axis, in float64, ``NO_PLATE`` in a
world without plates) and a shear test's role and drive. Per CSR entry
(``expand_csr``): bond ``b`` of the world's own list becomes ``b`` plus the
world's first bond (``-(b + 1)`` for an i end likewise). Per bond
(``expand_bonds``): world, pairs, geometry, and the beam constants from the
modulus and the geometry (``beam_row``: the host's ``bonds.beam_constants``, bit for bit).
"""

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import warp as wp

from .precision import Precision

NO_PLATE = 1.0e30
"""Plate gap [m] of a world without plates (never reached)."""


@dataclass
class SharedBonds:
    """The distinct bond arrays of a batch's worlds, each a list of parts (one per distinct array, by
    identity), uploaded into one device array each without a host concatenation (``upload_parts``):
    the geometry, pairs (G, 2) (each world's own element numbers), len0 (G,) [m], direction and
    reference (G, 3), area (G,) [m^2], inertia (G,) [m^4], m_red (G,) [kg], i_red (G,) [kg m^2]; the
    moduli young (C,) [Pa] (``bonds.BondModel``); geometry_source and constant_source (W,) int32: the
    first row of each world's arrays in their concatenation; and each world's beam parameters (W,)
    float64: ``2 (1 + nu)``, ``2 eta`` and kappa (``bonds.beam_constants``)."""

    pairs: list
    len0: list
    direction: list
    reference: list
    area: list
    inertia: list
    m_red: list
    i_red: list
    young: list
    geometry_source: np.ndarray
    constant_source: np.ndarray
    shear_div: np.ndarray
    damp2: np.ndarray
    kappa: np.ndarray


GEOMETRY = ("pairs", "len0", "direction", "reference", "area", "inertia", "m_red", "i_red")
"""The ``BondModel`` arrays of a bond geometry (shared by every world of a specimen and section)."""


def upload_parts(parts: list, np_dtype, dtype, device) -> wp.array:
    """One device array of the concatenation of ``parts`` (arrays of rows), each part copied into its
    slice (cast to ``np_dtype`` part by part): no host copy of the whole."""
    rows = sum(len(a) for a in parts)
    out = wp.empty(rows, dtype=dtype, device=device)
    first = 0
    for a in parts:
        if len(a):
            out[first: first + len(a)].assign(np.ascontiguousarray(a, dtype=np_dtype))
        first += len(a)
    return out


@dataclass
class SharedElements:
    """The distinct element arrays of a batch's worlds, concatenated, float64: position (E, 3) [m],
    radius (E,) [m], mass (E,) [kg], inv_mass (E,) [1/kg], inv_inertia (E,) [1/(kg m^2)] and their
    source (W,); the CSR templates of the distinct bond lists (``csr_template``): entries (2 G,) and
    local row starts (S,) int32 with entry_source and start_source (W,); a shear test's roles (R,)
    int32 and drives (R, 3) [m] with shear_source (W,), -1 for a world without."""

    position: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inv_mass: np.ndarray
    inv_inertia: np.ndarray
    source: np.ndarray
    entries: np.ndarray
    starts: np.ndarray
    entry_source: np.ndarray
    start_source: np.ndarray
    role: np.ndarray
    drive: np.ndarray
    shear_source: np.ndarray


def _distinct(keys: list, rows: list[int]) -> tuple[list[int], np.ndarray]:
    """The first world of each distinct key, and for every world the first row of its key's arrays in
    the concatenation of those firsts' arrays."""
    first, firsts, source, total = {}, [], [], 0
    for w, key in enumerate(keys):
        if key not in first:
            first[key] = total
            firsts.append(w)
            total += rows[w]
        source.append(first[key])
    return firsts, np.asarray(source, dtype=np.int32)


def shared_bonds(worlds: list) -> SharedBonds:
    """Each distinct bond array of ``worlds`` once (by identity)."""
    rows = [len(w.bonds.len0) for w in worlds]
    geometry, g_source = _distinct([tuple(id(getattr(w.bonds, n)) for n in GEOMETRY) for w in worlds], rows)
    constants, c_source = _distinct([id(w.bonds.young) for w in worlds], rows)
    parts = lambda name, chosen: [getattr(worlds[w].bonds, name) for w in chosen]  # noqa: E731
    scalar = lambda f: np.array([f(w.bonds) for w in worlds], dtype=np.float64)  # noqa: E731
    return SharedBonds(*(parts(name, geometry) for name in GEOMETRY), parts("young", constants), g_source, c_source,
                       shear_div=scalar(lambda b: 2.0 * (1.0 + b.poisson)), damp2=scalar(lambda b: 2.0 * b.damping),
                       kappa=scalar(lambda b: b.kappa))


def csr_template(pairs: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """One world's CSR list of its ``n`` elements' bonds ``pairs`` (B, 2): entries (2 B,) int32,
    ``b`` where the element is the bond's j end, ``-(b + 1)`` where it is its i end, each element's
    j ends first, and the row starts (n,) int32 (the world's own numbers)."""
    ends = np.concatenate([pairs[:, 1], pairs[:, 0]])
    b = np.arange(len(pairs), dtype=np.int32)
    entries = np.concatenate([b, -b - 1])[np.argsort(ends, kind="stable")].astype(np.int32)
    starts = np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=n))[:-1]]).astype(np.int32)
    return entries, starts


def shared_elements(worlds: list, masses, shear: dict) -> SharedElements:
    """Each distinct element array of ``worlds`` once (by identity of positions, radii and density),
    each distinct CSR template once (by identity of the bond pairs), and the shear tests' roles and
    drives; ``masses(world)``: the masses [kg] and moments of inertia [kg m^2] (N,) of a world's
    elements; ``shear``: ``{w: (role (N,), drive (N, 3) [m])}``."""
    rows = [len(w.radius) for w in worlds]
    spheres, e_source = _distinct([(id(w.position), id(w.radius), float(w.density)) for w in worlds], rows)
    lists = [(id(w.bonds.pairs), len(w.radius)) for w in worlds]
    firsts, start_source = _distinct(lists, rows)
    _, entry_source = _distinct(lists, [2 * len(w.bonds.pairs) for w in worlds])
    templates = [csr_template(worlds[w].bonds.pairs, rows[w]) for w in firsts]
    mass = np.concatenate([masses(worlds[w])[0] for w in spheres])
    inertia = np.concatenate([masses(worlds[w])[1] for w in spheres])
    shear_source, total = np.full(len(worlds), -1, dtype=np.int32), 0
    for w in sorted(shear):
        shear_source[w], total = total, total + rows[w]
    empty_i, empty_r = np.zeros(0, np.int32), np.zeros((0, 3))
    return SharedElements(
        position=np.concatenate([worlds[w].position for w in spheres], dtype=np.float64),
        radius=np.concatenate([worlds[w].radius for w in spheres], dtype=np.float64),
        mass=mass, inv_mass=1.0 / mass, inv_inertia=1.0 / inertia, source=e_source,
        entries=np.concatenate([t[0] for t in templates], dtype=np.int32),
        starts=np.concatenate([t[1] for t in templates], dtype=np.int32),
        entry_source=entry_source, start_source=start_source,
        role=np.concatenate([shear[w][0] for w in sorted(shear)], dtype=np.int32) if shear else empty_i,
        drive=np.concatenate([shear[w][1] for w in sorted(shear)], dtype=np.float64) if shear else empty_r,
        shear_source=shear_source,
    )


class ExpandKernels(NamedTuple):
    """``expand_elements``, ``expand_csr``, ``expand_bonds`` (see the module docstring)."""

    expand_elements: wp.Kernel
    expand_csr: wp.Kernel
    expand_bonds: wp.Kernel


@functools.cache
def expand_kernels(p: Precision) -> ExpandKernels:
    """The expansion kernels for precision ``p``."""
    return ExpandKernels(_expand_elements(p), _expand_csr(p), _expand_bonds(p))


@wp.func
def world_of_item(offset: wp.array(dtype=wp.int32), n_world: int, i: int, scale: int):
    """The world ``w`` whose items ``scale offset[w] <= i < scale offset[w + 1]`` hold item ``i``
    (``offset`` (W + 1,) ascending; a world without items is never the answer)."""
    lo = int(0)
    hi = n_world
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if scale * offset[mid] <= i:
            lo = mid
        else:
            hi = mid
    return lo


@functools.cache
def _expand_elements(p: Precision):
    S, vec2, vec3 = p.scalar, p.vec2, p.vec3

    @wp.kernel(module="unique")
    def expand_elements(
        # Model:
        n_world: int,
        n_elem: int,
        elem_offset: wp.array(dtype=wp.int32),
        bond_offset: wp.array(dtype=wp.int32),
        elem_source: wp.array(dtype=wp.int32),
        start_source: wp.array(dtype=wp.int32),
        shear_source: wp.array(dtype=wp.int32),
        world_axis: wp.array(dtype=wp.int32),
        world_plated: wp.array(dtype=wp.int32),
        world_lo: wp.array(dtype=wp.float64),
        world_hi: wp.array(dtype=wp.float64),
        position_in: wp.array(dtype=wp.vec3d),
        radius_in: wp.array(dtype=wp.float64),
        mass_in: wp.array(dtype=wp.float64),
        inv_mass_in: wp.array(dtype=wp.float64),
        inv_inertia_in: wp.array(dtype=wp.float64),
        starts_in: wp.array(dtype=wp.int32),
        role_in: wp.array(dtype=wp.int32),
        drive_in: wp.array(dtype=wp.vec3d),
        # Data out:
        elem_world_out: wp.array(dtype=wp.int32),
        pos0_out: wp.array(dtype=vec3),
        radius_out: wp.array(dtype=S),
        mass_out: wp.array(dtype=S),
        inv_mass_out: wp.array(dtype=S),
        inv_inertia_out: wp.array(dtype=S),
        bond_start_out: wp.array(dtype=wp.int32),
        gap0_out: wp.array(dtype=vec2),
        role_out: wp.array(dtype=wp.int32),
        drive_out: wp.array(dtype=vec3),
    ):
        """Element ``i`` of the batch: row ``k`` of its world's sphere arrays and CSR starts (the
        starts shifted by twice the world's first bond); its gaps to the plates; its shear role."""
        i = wp.tid()
        w = world_of_item(elem_offset, n_world, i, 1)
        k = i - elem_offset[w]
        e = elem_source[w] + k
        x = position_in[e]
        r = radius_in[e]
        elem_world_out[i] = w
        pos0_out[i] = vec3(S(x[0]), S(x[1]), S(x[2]))
        radius_out[i] = S(r)
        mass_out[i] = S(mass_in[e])
        inv_mass_out[i] = S(inv_mass_in[e])
        inv_inertia_out[i] = S(inv_inertia_in[e])
        bond_start_out[i] = starts_in[start_source[w] + k] + 2 * bond_offset[w]
        if i == n_elem - 1:
            bond_start_out[n_elem] = 2 * bond_offset[n_world]
        gap = wp.vec2d(wp.float64(NO_PLATE), wp.float64(NO_PLATE))
        if world_plated[w] != 0:
            a = world_axis[w]
            gap = wp.vec2d(x[a] - r - world_lo[w], world_hi[w] - x[a] - r)
        gap0_out[i] = vec2(S(gap[0]), S(gap[1]))
        s = shear_source[w]
        if s >= 0:
            d = drive_in[s + k]
            role_out[i] = role_in[s + k]
            drive_out[i] = vec3(S(d[0]), S(d[1]), S(d[2]))
        else:
            role_out[i] = 0
            drive_out[i] = vec3(S(0.0), S(0.0), S(0.0))

    return expand_elements


@functools.cache
def _expand_csr(p: Precision):
    @wp.kernel(module="unique")
    def expand_csr(
        # Model:
        n_world: int,
        bond_offset: wp.array(dtype=wp.int32),
        entry_source: wp.array(dtype=wp.int32),
        entries_in: wp.array(dtype=wp.int32),
        # Data out:
        bond_list_out: wp.array(dtype=wp.int32),
    ):
        """CSR entry ``j`` of the batch: entry ``k`` of its world's list, its bond shifted by the
        world's first bond (``b + first`` for a j end, ``-(b + 1) - first`` for an i end)."""
        j = wp.tid()
        w = world_of_item(bond_offset, n_world, j, 2)
        t = entries_in[entry_source[w] + j - 2 * bond_offset[w]]
        if t >= 0:
            bond_list_out[j] = t + bond_offset[w]
        else:
            bond_list_out[j] = t - bond_offset[w]

    return expand_csr


@wp.func
def beam_row(young: wp.float64, area: wp.float64, inertia: wp.float64, len0: wp.float64, m_red: wp.float64,
             i_red: wp.float64, shear_div: wp.float64, damp2: wp.float64, kappa: wp.float64):
    """One bond's ``stiff`` (4,) and ``damp`` (3,) in float64: ``bonds.beam_constants``, operation by
    operation in numpy's order (products and quotients only, so no fused multiply-add can round
    otherwise), hence bit for bit; ``shear_div = 2 (1 + nu)``, ``damp2 = 2 eta``."""
    shear = young / shear_div
    k_ax = young * area / len0
    k_b = young * inertia / len0
    k_tor = shear * wp.float64(2.0) * inertia / len0
    phi = wp.float64(0.0)
    if kappa > wp.float64(0.0):
        phi = wp.float64(12.0) * young * inertia / (kappa * shear * area * (len0 * len0))
    c_ax = damp2 * wp.sqrt(k_ax * m_red)
    beta_b = damp2 / wp.sqrt(wp.float64(6.0) * k_b / i_red)
    c_tor = damp2 * wp.sqrt(k_tor * i_red)
    return wp.vec4d(k_ax, k_b, k_tor, phi), wp.vec3d(c_ax, beta_b, c_tor)


@functools.cache
def _expand_bonds(p: Precision):
    S, vec3, vec4 = p.scalar, p.vec3, p.vec4

    @wp.kernel(module="unique")
    def expand_bonds(
        # Model:
        n_world: int,
        bond_offset: wp.array(dtype=wp.int32),
        elem_offset: wp.array(dtype=wp.int32),
        geometry_source: wp.array(dtype=wp.int32),
        constant_source: wp.array(dtype=wp.int32),
        world_shear_div: wp.array(dtype=wp.float64),
        world_damp2: wp.array(dtype=wp.float64),
        world_kappa: wp.array(dtype=wp.float64),
        pairs_in: wp.array(dtype=wp.vec2i),
        len0_in: wp.array(dtype=wp.float64),
        direction_in: wp.array(dtype=vec3),
        reference_in: wp.array(dtype=vec3),
        area_in: wp.array(dtype=wp.float64),
        inertia_in: wp.array(dtype=wp.float64),
        m_red_in: wp.array(dtype=wp.float64),
        i_red_in: wp.array(dtype=wp.float64),
        young_in: wp.array(dtype=wp.float64),
        # Data out:
        bond_world_out: wp.array(dtype=wp.int32),
        pairs_out: wp.array(dtype=wp.vec2i),
        len0_out: wp.array(dtype=S),
        direction_out: wp.array(dtype=vec3),
        reference_out: wp.array(dtype=vec3),
        stiff_out: wp.array(dtype=vec4),
        damp_out: wp.array(dtype=vec3),
    ):
        """Bond ``i`` of the batch: row ``k`` of its world's arrays, its pairs shifted by the world's first
        element, its beam constants from its modulus and geometry (``beam_row``, rounded to ``S`` as
        numpy rounds them)."""
        i = wp.tid()
        w = world_of_item(bond_offset, n_world, i, 1)
        k = i - bond_offset[w]
        g = geometry_source[w] + k
        e = elem_offset[w]
        len0 = len0_in[g]
        bond_world_out[i] = w
        pairs_out[i] = pairs_in[g] + wp.vec2i(e, e)
        len0_out[i] = S(len0)
        direction_out[i] = direction_in[g]
        reference_out[i] = reference_in[g]
        stiff, damp = beam_row(young_in[constant_source[w] + k], area_in[g], inertia_in[g], len0, m_red_in[g],
                               i_red_in[g], world_shear_div[w], world_damp2[w], world_kappa[w])
        stiff_out[i] = vec4(S(stiff[0]), S(stiff[1]), S(stiff[2]), S(stiff[3]))
        damp_out[i] = vec3(S(damp[0]), S(damp[1]), S(damp[2]))

    return expand_bonds

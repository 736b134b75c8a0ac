"""A batch's bond arrays built on the device from each distinct bond set once.

The worlds of one specimen share its bond geometry (pairs, rest lengths,
directions, torsion references: one array each, by identity), and the
worlds that differ only by their load axis (in-axis X, Y, Z, their
small-strain reads) share the beam constants too: measured on the paper's
sweep with one replicate (137 worlds, 3.58 M bonds), 0.31 M distinct
geometry rows and 2.06 M distinct constant rows. ``shared_bonds`` keeps each distinct array once
on the host (their concatenation, and for every world the first row of its
array in it); ``expand_bonds`` writes the batch's per-bond arrays from them
on the device, the pairs shifted to the batch's element numbers. The batch
arrays are the same as a concatenation over the worlds on the host, which
copies and uploads every world's rows (the whole sweep's 32.7 M bonds: 3.7 GB
in float64; this copies and uploads about half of it).
"""

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import warp as wp

from .precision import Precision


@dataclass
class SharedBonds:
    """The distinct bond arrays of a batch's worlds, concatenated: pairs (G, 2) int32 (each world's
    own element numbers), len0 (G,) [m], direction and reference (G, 3), stiff (C, 4), damp (C, 3)
    (``bonds.BondModel``), in the state's precision; geometry_source and constant_source (W,) int32:
    the first row of each world's arrays in them."""

    pairs: np.ndarray
    len0: np.ndarray
    direction: np.ndarray
    reference: np.ndarray
    stiff: np.ndarray
    damp: np.ndarray
    geometry_source: np.ndarray
    constant_source: np.ndarray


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


def shared_bonds(worlds: list, dtype) -> SharedBonds:
    """Each distinct bond array of ``worlds`` once (by identity), ``dtype`` the state's numpy type."""
    rows = [len(w.bonds.len0) for w in worlds]
    geometry, g_source = _distinct([tuple(id(getattr(w.bonds, n)) for n in ("pairs", "len0", "direction",
                                                                             "reference")) for w in worlds], rows)
    constants, c_source = _distinct([(id(w.bonds.stiff), id(w.bonds.damp)) for w in worlds], rows)
    cat = lambda name, chosen, dt=dtype: np.concatenate(  # noqa: E731
        [getattr(worlds[w].bonds, name) for w in chosen], dtype=dt)
    return SharedBonds(cat("pairs", geometry, np.int32), cat("len0", geometry), cat("direction", geometry),
                       cat("reference", geometry), cat("stiff", constants), cat("damp", constants), g_source,
                       c_source)


class ExpandKernels(NamedTuple):
    """``expand_bonds`` (see the module docstring)."""

    expand_bonds: wp.Kernel


@functools.cache
def expand_kernels(p: Precision) -> ExpandKernels:
    """The expansion kernel for precision ``p``."""
    return ExpandKernels(_expand_bonds(p))


@functools.cache
def _expand_bonds(p: Precision):
    S, vec3, vec4 = p.scalar, p.vec3, p.vec4

    @wp.kernel(module="unique")
    def expand_bonds(
        # Model:
        bond_world: wp.array(dtype=wp.int32),
        world_first_bond: wp.array(dtype=wp.int32),
        world_first_elem: wp.array(dtype=wp.int32),
        geometry_source: wp.array(dtype=wp.int32),
        constant_source: wp.array(dtype=wp.int32),
        pairs_in: wp.array(dtype=wp.vec2i),
        len0_in: wp.array(dtype=S),
        direction_in: wp.array(dtype=vec3),
        reference_in: wp.array(dtype=vec3),
        stiff_in: wp.array(dtype=vec4),
        damp_in: wp.array(dtype=vec3),
        # Data out:
        pairs_out: wp.array(dtype=wp.vec2i),
        len0_out: wp.array(dtype=S),
        direction_out: wp.array(dtype=vec3),
        reference_out: wp.array(dtype=vec3),
        stiff_out: wp.array(dtype=vec4),
        damp_out: wp.array(dtype=vec3),
    ):
        """Bond ``i`` of the batch: row ``k`` of its world's arrays, its pairs shifted by the world's first element."""
        i = wp.tid()
        w = bond_world[i]
        k = i - world_first_bond[w]
        g = geometry_source[w] + k
        c = constant_source[w] + k
        e = world_first_elem[w]
        pairs_out[i] = pairs_in[g] + wp.vec2i(e, e)
        len0_out[i] = len0_in[g]
        direction_out[i] = direction_in[g]
        reference_out[i] = reference_in[g]
        stiff_out[i] = stiff_in[c]
        damp_out[i] = damp_in[c]

    return expand_bonds

"""Specimens of a study and the runs (worlds) of its tests.

Runs of a regular study: the ``n^3`` lattice loaded along X, Y, Z (in-axis),
and for each off-axis angle the rotated-and-cut lattice loaded along X.
Runs of a packed study: each replicate's packing loaded along X, Y, Z, and
the same packing with its material frame rotated by each angle about Z.

Bond values by direction (docs/guides/constants.md#beyond-the-papers-specimens):
a bond's modulus and, with sections by direction, its radius ratio come from
its direction cosines in the material frame of its run, so both are
recomputed for every rotated frame; a regular
lattice takes both by lattice axis (its bonds lie along the axes). Packings
are cached in two levels: the compaction (geometry and seed) and the bonds
(coordination and bonding bias), so studies that differ in bonding only
share one compaction; a study's replicates are compacted in one batch.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from orthodem.kernels.bonds import BondGeometry, BondModel, bond_geometry, bond_radius, bonds_from_geometry
from orthodem.kernels.fabric import fabric
from orthodem.kernels.lattice import PLANES, cubic_lattice, plane_rotation, rotated_cut_lattice
from orthodem.kernels.laws import FoldedCosines, direction_cosines, law_modulus, table_value
from orthodem.kernels.packing import bond_packing, compact_specimens
from orthodem.kernels.types import World
from orthodem.paper import TABLE_LAW
from orthodem.schemas.spec import SpecError, StudySpec

AXES = "xyz"


@dataclass
class SpecimenData:
    """One built specimen: position (N, 3) [m], radius (N,) [m], bond_pairs (B, 2),
    bond_radius (B,) [m], bond_young_modulus (B,) [Pa] (material frame at 0 deg),
    frame (3, 3) its material axes."""

    replicate: int
    position: np.ndarray
    radius: np.ndarray
    bond_pairs: np.ndarray
    bond_radius: np.ndarray
    bond_young_modulus: np.ndarray
    volume_fraction: float
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    reattached: int = 0

    @property
    def coordination(self) -> float:
        return 2.0 * len(self.bond_pairs) / len(self.radius)

    @cached_property
    def fabric(self) -> dict:
        """``{"tensor": <n (x) n> 3x3, "axis_share": [i, j, k]}`` of the bonds in the material frame."""
        return fabric(self.position, self.bond_pairs, self.frame)


@dataclass
class Run:
    """One test of a study: ``test`` "in_axis" | "off_axis" | "shear", load ``axis`` (a shear test:
    its plane's first axis), ``angle_deg`` of the material frame (off-axis), ``replicate``, the
    ``world`` it runs as, ``level``: "test" (the spec's plate strain) or "small" (the same test at
    ``tests.small_strain``), and the material ``plane`` of an off-axis or shear test."""

    test: str
    axis: str
    angle_deg: float | None
    replicate: int
    world: World
    level: str = "test"
    plane: str | None = None


def with_small_strain(spec: StudySpec, runs: list[Run]) -> list[Run]:
    """``runs`` and, when ``tests.small_strain`` is set, the same tests at that plate strain."""
    small = spec.tests.small_strain
    if small is None:
        return runs
    return runs + [replace(r, level="small", world=replace(r.world, strain=small)) for r in runs if r.test != "shear"]


def shear_world(spec: StudySpec, position, radius, bonds: BondModel, plane: str) -> World:
    """The direct shear test (``kernels/shear.py``) of ``plane`` at ``tests.shear_strain``."""
    a, b = PLANES[plane]
    return World(position, radius, bonds, density=spec.specimen.density, axis=a, shear_axis=b,
                 strain=spec.tests.shear_strain, damping=spec.solver.damping, test="shear")


def regular_bond_moduli(spec: StudySpec, bond_axis: np.ndarray) -> np.ndarray:
    """Bond moduli [Pa] (B,) of a lattice: E_bi, E_bj or E_bk by each bond's lattice axis."""
    y = spec.bonds.young_modulus
    return np.array([y.i, y.j, y.k])[bond_axis]


def bond_cosines(position, pairs, frame) -> np.ndarray:
    """Folded direction cosines (B, 3) of bonds ``pairs`` (B, 2) in the material ``frame`` (3, 3)."""
    return direction_cosines(position[pairs[:, 1]] - position[pairs[:, 0]], frame)


def law_moduli(spec: StudySpec, u: np.ndarray | FoldedCosines) -> np.ndarray:
    """Bond moduli [Pa] (B,) of the spec's law at folded direction cosines ``u`` (B, 3), or a
    ``FoldedCosines`` of them shared with other studies."""
    b = spec.bonds
    if b.law == TABLE_LAW:
        u = u.u if isinstance(u, FoldedCosines) else u
        return table_value(u, b.table.theta_deg, b.table.phi_deg, b.table.young_modulus)
    return law_modulus(u, (b.young_modulus.i, b.young_modulus.j, b.young_modulus.k), b.law)


def section_ratios(spec: StudySpec, u_of) -> float | np.ndarray:
    """Radius ratio of the bonds: the spec's one ratio (a float, today's rule), or one per bond
    (B,) [1] from the folded direction cosines ``u_of()`` (B, 3), computed only then: the
    table's, or the per-axis ratios interpolated by the radius law (by closest axis, i.e.
    lattice axis, for a regular lattice)."""
    b = spec.bonds
    source = b.section_source()
    if source == "uniform":
        return b.radius_ratio
    if source == TABLE_LAW:
        return table_value(u_of(), b.table.theta_deg, b.table.phi_deg, b.table.radius_ratio)
    law = "on_off" if spec.specimen.arrangement == "regular" else b.section_law()
    return law_modulus(u_of(), b.axis_radius_ratios(), law)


def specimen_record(spec: StudySpec, replicate: int, position, radius, pairs, young, frame) -> SpecimenData:
    """The record of a built specimen; its volume fraction from the sphere bounds."""
    rb = bond_radius(radius, pairs, section_ratios(spec, lambda: bond_cosines(position, pairs, frame)))
    volume = np.prod((position + radius[:, None]).max(0) - (position - radius[:, None]).min(0))
    vf = float(np.sum(4.0 / 3.0 * np.pi * radius**3) / volume)
    return SpecimenData(replicate, position, radius, pairs, rb, young, vf, frame)


def bond_model(spec: StudySpec, geometry: BondGeometry, young) -> BondModel:
    """Beam constants of the spec's bonds of ``geometry`` with moduli ``young`` (B,) [Pa]."""
    b = spec.bonds
    return bonds_from_geometry(geometry, young, poisson=b.poisson_ratio, damping=spec.solver.damping, model=b.model,
                               shear_coefficient=b.shear_coefficient)


def geometry_of(spec: StudySpec, position, radius, pairs, frame=None) -> BondGeometry:
    """The bond geometry of ``pairs`` with the spec's density and sections (``section_ratios``)
    in the material ``frame`` (3, 3), default identity."""
    frame = np.eye(3) if frame is None else frame
    ratio = section_ratios(spec, lambda: bond_cosines(position, pairs, frame))
    return bond_geometry(position, radius, pairs, ratio, spec.specimen.density)


def world_of(spec: StudySpec, position, radius, bonds: BondModel, axis: int, frame) -> World:
    """One compression test of the spec: load ``axis`` (0, 1, 2), material ``frame`` (3, 3)."""
    return World(position, radius, bonds, density=spec.specimen.density, axis=axis,
                 strain=spec.tests.strain, damping=spec.solver.damping, frame=frame)


def memo(cache: dict, key: tuple, compute):
    """``cache[key]``, computed by ``compute()`` on first use (a packing cache's fabrics, bond
    geometries and direction cosines). The folded direction cosines of a
    packing's bonds in a frame are one entry for every study of a set (their laws and moduli
    differ, the bonds do not): the paper sweep's 28 packed studies share one packing per replicate,
    so its in-axis cosines are computed 10 times instead of 280, and each off-axis frame's once for
    its four laws; the plans are the same arrays bit for bit as without the cache, sooner
    (docs/internals/study.md#shared-direction-cosines). Threads may compute an entry twice, the same
    value."""
    if key not in cache:
        cache[key] = compute()
    return cache[key]


def poll(cancelled) -> None:
    """Stop building (InterruptedError) once ``cancelled()`` says so."""
    if cancelled is not None and cancelled():
        raise InterruptedError("cancelled while building specimens")


def same_lattice(cut, lat) -> bool:
    """Whether a rotated cut is the lattice itself (the cut at 0 deg): the same spheres, bonds and
    bond axes, in the lattice's frame."""
    return (np.array_equal(cut.frame, lat.frame) and np.array_equal(cut.position, lat.position)
            and np.array_equal(cut.radius, lat.radius) and np.array_equal(cut.bond_pairs, lat.bond_pairs)
            and np.array_equal(cut.bond_axis, lat.bond_axis))


def plan_regular(spec: StudySpec, cancelled=None) -> tuple[list[SpecimenData], list[Run]]:
    """The lattice of a regular spec and its runs: in-axis on the n^3 lattice, off-axis on rotated cuts;
    ``cancelled()`` is polled after each specimen built."""
    sp = spec.specimen
    lat = cubic_lattice(sp.lattice_n(), sp.element_radius)
    young = regular_bond_moduli(spec, lat.bond_axis)
    specimens = [specimen_record(spec, 0, lat.position, lat.radius, lat.bond_pairs, young, lat.frame)]
    bonds = bond_model(spec, geometry_of(spec, lat.position, lat.radius, lat.bond_pairs, lat.frame), young)
    runs = [Run("in_axis", a, None, 0, world_of(spec, lat.position, lat.radius, bonds, AXES.index(a), lat.frame))
            for a in spec.tests.in_axis]
    runs += [Run("shear", AXES[PLANES[p][0]], None, 0, shear_world(spec, lat.position, lat.radius, bonds, p), plane=p)
             for p in spec.tests.shear]
    for plane, angles in spec.tests.planes().items():
        for angle in angles:
            poll(cancelled)
            cut = rotated_cut_lattice(sp.size, sp.element_radius, angle, sp.cut, plane=PLANES[plane])
            a = PLANES[plane][0]
            if same_lattice(cut, lat):  # 0 deg: the in-axis world (driver.distinct_worlds)
                world = world_of(spec, lat.position, lat.radius, bonds, a, lat.frame)
            else:
                cut_bonds = bond_model(spec, geometry_of(spec, cut.position, cut.radius, cut.bond_pairs, cut.frame),
                                       regular_bond_moduli(spec, cut.bond_axis))
                world = world_of(spec, cut.position, cut.radius, cut_bonds, a, cut.frame)
            runs.append(Run("off_axis", AXES[a], float(angle), 0, world, plane=plane))
    return specimens, with_small_strain(spec, runs)


def packing_key(spec: StudySpec, replicate: int) -> tuple:
    """What a packing depends on: the specimen geometry, the bonding rule and the seed (last)."""
    sp = spec.specimen
    bias = (sp.bonding_bias.i, sp.bonding_bias.j, sp.bonding_bias.k)
    return (sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction, sp.coordination, bias,
            sp.seed + replicate)


def packed_specimen(spec: StudySpec, replicate: int, device: str = "cpu", cancelled=None,
                    packings: dict | None = None) -> SpecimenData:
    """Replicate ``replicate`` of a packed spec: packing from ``seed + replicate``, bond moduli at 0 deg.

    packings: optional cache of packings shared by the studies of a set (the
    packing depends on the geometry, bonding and seed only, not on the bonds'
    values; its compaction on the geometry and seed only)."""
    cache = packings if packings is not None else {}
    key = packing_key(spec, replicate)
    if key not in cache:
        compact_replicates(spec, [replicate], device, cancelled, cache)
        bond_replicates(spec, [replicate], device, cache)
        poll(cancelled)  # the bonding after the compaction does not poll
    pk = cache[key]
    cosines = memo(cache, ("cosines", *key), lambda: FoldedCosines(bond_cosines(pk.position, pk.bond_pairs, np.eye(3))))
    ratio = section_ratios(spec, lambda: cosines.u)
    radius = (memo(cache, ("bond_radius", *key, ratio), lambda: bond_radius(pk.radius, pk.bond_pairs, ratio))
              if np.ndim(ratio) == 0 else bond_radius(pk.radius, pk.bond_pairs, ratio))
    rec = SpecimenData(replicate, pk.position, pk.radius, pk.bond_pairs, radius, law_moduli(spec, cosines),
                       pk.volume_fraction, np.eye(3), pk.reattached)
    rec.fabric = memo(cache, ("fabric", *key), lambda: rec.fabric)  # one per packing, whichever study asks
    return rec


def compaction_key(spec: StudySpec, replicate: int) -> tuple:
    """What a compaction depends on: the geometry and the seed (not the bonding)."""
    sp = spec.specimen
    return ("compaction", sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction, sp.seed + replicate)


def compact_replicates(spec: StudySpec, replicates, device: str, cancelled, cache: dict) -> None:
    """Compact every one of ``replicates`` not yet in ``cache``, all in one batch on ``device``
    (``compact_specimens``: each the same as alone), into ``cache`` under ``compaction_key``."""
    sp = spec.specimen
    missing = [r for r in replicates if compaction_key(spec, r) not in cache]
    if missing:
        done = compact_specimens(sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction,
                                 [sp.seed + r for r in missing], device=device, cancelled=cancelled)
        cache.update({compaction_key(spec, r): c for r, c in zip(missing, done)})


def bond_replicates(spec: StudySpec, replicates, device: str, cache: dict) -> None:
    """Bond every compacted one of ``replicates`` not yet in ``cache`` (``bond_packing``) into ``cache``
    under ``packing_key``: the first here, the others in threads. A bonding is numpy, scipy and Warp
    work that releases the interpreter (docs/internals/study.md#bonding-in-threads) and depends on its
    own compaction alone, so each packing is the one it gets bonded alone; the first, alone, loads the
    kernels once. The Warp part (the candidate search's hash grid) takes turns between threads
    (``packing.WARP_LOCK``)."""
    sp = spec.specimen
    missing = [r for r in replicates if packing_key(spec, r) not in cache]

    def bond(replicate: int):
        position, radius = cache[compaction_key(spec, replicate)]
        return bond_packing(position, radius, sp.size, sp.element_radius, sp.coordination, device,
                            packing_key(spec, replicate)[-2])

    if not missing:
        return
    cache[packing_key(spec, missing[0])] = bond(missing[0])
    rest = missing[1:]
    if len(rest) < 2:
        packings = map(bond, rest)
    else:
        with ThreadPoolExecutor(max_workers=min(len(rest), os.cpu_count() or 1)) as pool:
            packings = list(pool.map(bond, rest))
    for replicate, packing in zip(rest, packings):
        cache[packing_key(spec, replicate)] = packing


def prepare_packings(spec: StudySpec, device: str, cancelled, cache: dict) -> None:
    """Compact and bond every replicate of a packed spec into ``cache``, with the fabric of each
    packing: what ``plan_packed`` reads (``driver.plan_studies`` runs it in threads after this)."""
    compact_replicates(spec, range(spec.specimen.replicates), device, cancelled, cache)
    bond_replicates(spec, range(spec.specimen.replicates), device, cache)
    for replicate in range(spec.specimen.replicates):
        key = packing_key(spec, replicate)
        pk = cache[key]
        memo(cache, ("fabric", *key), lambda: fabric(pk.position, pk.bond_pairs, np.eye(3)))


def keep_compactions(packings: dict) -> None:
    """Drop every entry of a packing cache but the compactions (``packed_specimen``): what a
    caller that re-bonds many times (a search over the bonding bias) keeps between calls."""
    for key in [k for k in packings if k[0] != "compaction"]:
        del packings[key]


def packed_bond_moduli(spec: StudySpec, position, pairs, frame: np.ndarray | None = None) -> np.ndarray:
    """Bond moduli [Pa] of the spec's law in the material ``frame`` (3, 3), default the world axes."""
    return law_moduli(spec, bond_cosines(position, pairs, np.eye(3) if frame is None else frame))


def packed_geometry(spec: StudySpec, s: SpecimenData, frame: np.ndarray, cache: dict) -> BondGeometry:
    """The bond geometry of packed specimen ``s`` in the material ``frame`` (3, 3): with uniform
    sections one per packing, ratio and density, cached in ``cache`` (it does not depend on the
    frame); with sections by direction computed for the frame."""
    if spec.bonds.section_source() != "uniform":
        return geometry_of(spec, s.position, s.radius, s.bond_pairs, frame)
    key = ("geometry", *packing_key(spec, s.replicate), spec.bonds.radius_ratio, spec.specimen.density)
    return memo(cache, key, lambda: geometry_of(spec, s.position, s.radius, s.bond_pairs, frame))


def plan_packed(spec: StudySpec, device: str = "cpu", progress=None, cancelled=None,
                packings: dict | None = None) -> tuple[list[SpecimenData], list[Run]]:
    """Packings of every replicate and their runs; progress(fraction) after each packing.

    packings: optional cache shared by the studies of a set (packings, and the
    bond geometry of each, are computed once)."""
    cache = packings if packings is not None else {}
    prepare_packings(spec, device, cancelled, cache)
    specimens, runs = [], []
    for rep in range(spec.specimen.replicates):
        poll(cancelled)
        s = packed_specimen(spec, rep, device, cancelled, cache)
        if progress is not None:
            progress((rep + 1) / spec.specimen.replicates)
        specimens.append(s)
        bonds = bond_model(spec, packed_geometry(spec, s, np.eye(3), cache), s.bond_young_modulus)
        for a in spec.tests.in_axis:
            world = world_of(spec, s.position, s.radius, bonds, AXES.index(a), np.eye(3))
            runs.append(Run("in_axis", a, None, rep, world))
        runs += [Run("shear", AXES[PLANES[p][0]], None, rep, shear_world(spec, s.position, s.radius, bonds, p),
                     plane=p) for p in spec.tests.shear]
        for plane, angles in spec.tests.planes().items():
            a, b = PLANES[plane]
            for angle in angles:
                poll(cancelled)
                frame = plane_rotation(a, b, angle)
                if np.array_equal(frame, np.eye(3)):  # 0 deg: the in-axis world (driver.distinct_worlds)
                    bonds_at = bonds
                else:
                    geometry = packed_geometry(spec, s, frame, cache)  # its chords are the bonds' (same order)
                    cosines = memo(cache, ("cosines", *packing_key(spec, rep), frame.tobytes()),
                                   lambda: FoldedCosines(direction_cosines(geometry.direction, frame)))
                    bonds_at = bond_model(spec, geometry, law_moduli(spec, cosines))
                runs.append(Run("off_axis", AXES[a], float(angle), rep,
                                world_of(spec, s.position, s.radius, bonds_at, a, frame), plane=plane))
    return specimens, with_small_strain(spec, runs)


def build_specimen(spec: StudySpec, replicate: int = 0, device: str = "cpu") -> SpecimenData:
    """One specimen of ``spec``, no test run: replicate ``replicate`` of a packed one (packed on
    ``device``), the lattice of a regular one (its only replicate, 0)."""
    if spec.specimen.arrangement == "packed":
        if not 0 <= replicate < spec.specimen.replicates:
            raise SpecError([f"replicate must be in 0..{spec.specimen.replicates - 1}"])
        return packed_specimen(spec, replicate, device)
    if replicate != 0:
        raise SpecError(["replicate: a regular specimen has only replicate 0"])
    return plan_regular(spec)[0][0]

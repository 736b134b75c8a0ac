"""Specimens of a study and the runs (worlds) of its tests.

Runs of a regular study: the ``n^3`` lattice loaded along X, Y, Z (in-axis),
and for each off-axis angle the rotated-and-cut lattice loaded along X.
Runs of a packed study: each replicate's packing loaded along X, Y, Z, and
the same packing with its material frame rotated by each angle about Z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from orthodem.kernels.bonds import BondGeometry, BondModel, bond_geometry, bonds_from_geometry
from orthodem.kernels.lattice import cubic_lattice, rotated_cut_lattice, rotation_z
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import World
from orthodem.schemas.spec import StudySpec

AXES = "xyz"


@dataclass
class SpecimenData:
    """One built specimen: position (N, 3) [m], radius (N,) [m], bond_pairs (B, 2),
    bond_radius (B,) [m], bond_young_modulus (B,) [Pa] (material frame at 0 deg)."""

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


@dataclass
class Run:
    test: str            # "in_axis" | "off_axis"
    axis: str            # load axis
    angle_deg: float | None
    replicate: int
    world: World


def regular_bond_moduli(spec: StudySpec, bond_axis: np.ndarray) -> np.ndarray:
    """Bond moduli [Pa] (B,) of a lattice: E_bi, E_bj or E_bk by each bond's lattice axis."""
    y = spec.bonds.young_modulus
    return np.array([y.i, y.j, y.k])[bond_axis]


def specimen_record(spec: StudySpec, replicate: int, position, radius, pairs, young, frame) -> SpecimenData:
    """The record of a built specimen; its volume fraction from the sphere bounds."""
    rb = spec.bonds.radius_ratio * 0.5 * (radius[pairs[:, 0]] + radius[pairs[:, 1]])
    volume = np.prod((position + radius[:, None]).max(0) - (position - radius[:, None]).min(0))
    vf = float(np.sum(4.0 / 3.0 * np.pi * radius**3) / volume)
    return SpecimenData(replicate, position, radius, pairs, rb, young, vf, frame)


def bond_model(spec: StudySpec, geometry: BondGeometry, young) -> BondModel:
    """Beam constants of the spec's bonds of ``geometry`` with moduli ``young`` (B,) [Pa]."""
    b = spec.bonds
    return bonds_from_geometry(geometry, young, poisson=b.poisson_ratio, damping=spec.solver.damping, model=b.model,
                               shear_coefficient=b.shear_coefficient)


def geometry_of(spec: StudySpec, position, radius, pairs) -> BondGeometry:
    """The bond geometry of ``pairs`` with the spec's radius ratio and density."""
    return bond_geometry(position, radius, pairs, spec.bonds.radius_ratio, spec.specimen.density)


def world_of(spec: StudySpec, position, radius, bonds: BondModel, axis: int, frame) -> World:
    """One compression test of the spec: load ``axis`` (0, 1, 2), material ``frame`` (3, 3)."""
    return World(position, radius, bonds, density=spec.specimen.density, axis=axis,
                 strain=spec.tests.strain, damping=spec.solver.damping, frame=frame)


def poll(cancelled) -> None:
    """Stop building (InterruptedError) once ``cancelled()`` says so."""
    if cancelled is not None and cancelled():
        raise InterruptedError("cancelled while building specimens")


def plan_regular(spec: StudySpec, cancelled=None) -> tuple[list[SpecimenData], list[Run]]:
    """The lattice of a regular spec and its runs: in-axis on the n^3 lattice, off-axis on rotated cuts;
    ``cancelled()`` is polled after each specimen built."""
    sp = spec.specimen
    lat = cubic_lattice(sp.lattice_n(), sp.element_radius)
    young = regular_bond_moduli(spec, lat.bond_axis)
    specimens = [specimen_record(spec, 0, lat.position, lat.radius, lat.bond_pairs, young, lat.frame)]
    bonds = bond_model(spec, geometry_of(spec, lat.position, lat.radius, lat.bond_pairs), young)
    runs = [Run("in_axis", a, None, 0, world_of(spec, lat.position, lat.radius, bonds, AXES.index(a), lat.frame))
            for a in spec.tests.in_axis]
    for angle in spec.tests.off_axis_deg:
        poll(cancelled)
        cut = rotated_cut_lattice(sp.size, sp.element_radius, angle, sp.cut)
        cut_bonds = bond_model(spec, geometry_of(spec, cut.position, cut.radius, cut.bond_pairs),
                           regular_bond_moduli(spec, cut.bond_axis))
        runs.append(Run("off_axis", "x", float(angle), 0, world_of(spec, cut.position, cut.radius, cut_bonds, 0, cut.frame)))
    return specimens, runs


def packing_key(spec: StudySpec, replicate: int) -> tuple:
    """What a packing depends on: the specimen geometry and the seed."""
    sp = spec.specimen
    return (sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction, sp.coordination, sp.seed + replicate)


def packed_specimen(spec: StudySpec, replicate: int, device: str = "cpu", cancelled=None,
                    packings: dict | None = None) -> SpecimenData:
    """Replicate ``replicate`` of a packed spec: packing from ``seed + replicate``, bond moduli at 0 deg.

    packings: optional cache of packings shared by the studies of a set (the
    packing depends on the geometry and seed only, not on the bonds)."""
    sp = spec.specimen
    key = packing_key(spec, replicate)
    pk = packings.get(key) if packings is not None else None
    if pk is None:
        pk = pack_specimen(sp.size, sp.element_radius, sp.radius_spread, sp.volume_fraction,
                           sp.coordination, sp.seed + replicate, device=device, cancelled=cancelled)
        poll(cancelled)   # the bonding after the compaction does not poll
        if packings is not None:
            packings[key] = pk
    rec = specimen_record(spec, replicate, pk.position, pk.radius, pk.bond_pairs,
                           packed_bond_moduli(spec, pk.position, pk.bond_pairs, 0.0), np.eye(3))
    rec.volume_fraction, rec.reattached = pk.volume_fraction, pk.reattached
    return rec


def packed_bond_moduli(spec: StudySpec, position, pairs, angle_deg: float) -> np.ndarray:
    """Bond moduli [Pa] of the spec's law with the material frame rotated by ``angle_deg`` about Z."""
    b = spec.bonds
    branch = position[pairs[:, 1]] - position[pairs[:, 0]]
    e_b = (b.young_modulus.i, b.young_modulus.j, b.young_modulus.k)
    return law_modulus(direction_cosines(branch, rotation_z(angle_deg)), e_b, b.law)


def plan_packed(spec: StudySpec, device: str = "cpu", progress=None, cancelled=None,
                packings: dict | None = None) -> tuple[list[SpecimenData], list[Run]]:
    """Packings of every replicate and their runs; progress(fraction) after each packing.

    packings: optional cache shared by the studies of a set (packings, and the
    bond geometry of each, are computed once)."""
    cache = packings if packings is not None else {}
    specimens, runs = [], []
    for rep in range(spec.specimen.replicates):
        poll(cancelled)
        s = packed_specimen(spec, rep, device, cancelled, cache)
        if progress is not None:
            progress((rep + 1) / spec.specimen.replicates)
        specimens.append(s)
        key = ("geometry", *packing_key(spec, rep), spec.bonds.radius_ratio, spec.specimen.density)
        if key not in cache:
            cache[key] = geometry_of(spec, s.position, s.radius, s.bond_pairs)
        geometry = cache[key]
        bonds = bond_model(spec, geometry, s.bond_young_modulus)
        for a in spec.tests.in_axis:
            runs.append(Run("in_axis", a, None, rep, world_of(spec, s.position, s.radius, bonds, AXES.index(a), np.eye(3))))
        for angle in spec.tests.off_axis_deg:
            poll(cancelled)
            young = packed_bond_moduli(spec, s.position, s.bond_pairs, angle)
            runs.append(Run("off_axis", "x", float(angle), rep,
                            world_of(spec, s.position, s.radius, bond_model(spec, geometry, young), 0, rotation_z(angle))))
    return specimens, runs

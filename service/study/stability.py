"""Whether a reading at the test strain is past the shear-microbuckling stress of its chains.

A lattice (or a fibre composite) compressed along its stiff chains carries an
axial stress ``sigma = E eps``; once it exceeds the shear modulus G of a plane
along the load (Rosen's microbuckling of fibre composites: critical stress
about G) the straight, fundamental path is an unstable equilibrium. Held long
enough, a lattice at the paper's 5 % leaves it and shears sideways between
the frictionless plates, reading a fraction of the fundamental path's modulus
(docs/guides/warnings.md#buckling). The default's certified reading is the
fundamental path's, as the paper's; which one a run reads depends on how long
it holds, so a study warns where ``sigma / G > 1``. The finite specimen and
the chains' own bending raise the critical stress above G, and a perfect
lattice leaves the straight path only once round-off has grown into a mode,
so a tight read past G may still stay straight. Straight there is not
stable, and the threshold is Rosen's G: the warning says "may" (figures:
docs/internals/study.md#microbuckling).

G of a plane: measured by the study's direct shear tests (``tests.shear``),
else for a regular lattice of Euler-Bernoulli beams with a law other than a
table the closed form ``kernels.lattice.lattice_shear_modulus`` from the
bonds' moduli and radius ratios along the axes; no warning where neither is
known (a packing without shear tests).

Off-axis runs (our reading; the method is silent): a cut at angle theta in
the material plane ab, loaded along a, carries ``sigma cos^2 theta`` along its
a-chains and ``sigma sin^2 theta`` along its b-chains (the normal stress
resolved on the material axes). Each is compared with the smallest known G of
a plane containing that axis, as an in-axis run's whole stress is (theta = 0
is the in-axis test). Past it a cut can have several certified equilibria
that round-off, the relaxation and the start (``kernels/step.py``, "Loading")
choose between (docs/internals/study.md#microbuckling); the small-strain read
is unique.
"""

from __future__ import annotations

import math

import numpy as np

from orthodem.kernels.lattice import PLANES, lattice_shear_modulus
from orthodem.kernels.types import HISTORY_FIELDS
from orthodem.schemas.spec import StudySpec

HIST_FORCE_COLUMN = HISTORY_FIELDS.index("force")

PLANES_ALONG = {"x": ("ij", "ik"), "y": ("ij", "jk"), "z": ("ik", "jk")}
"""The material planes that contain each load axis (a shear of them tilts the load's chains)."""


def known_shear_moduli(spec: StudySpec, shear: dict) -> dict[str, tuple[float, str]]:
    """G [Pa] of each plane the study knows, with where it comes from ("measured" or "closed form")."""
    out = {plane: (entry["G"], "measured") for plane, entry in shear.items() if entry.get("G")}
    b = spec.bonds
    if spec.specimen.arrangement == "regular" and b.model == "euler_bernoulli" and b.law != "table":
        e = {a: getattr(b.young_modulus, a) for a in "ijk"}
        ratio = {a: b.radius_ratio if isinstance(b.radius_ratio, float) else getattr(b.radius_ratio, a)
                 for a in "ijk"}
        for plane in ("ij", "ik", "jk"):
            p, q = plane
            out.setdefault(plane, (lattice_shear_modulus(e[p], e[q], ratio[p], ratio[q]), "closed form"))
    return out


def chain_stresses(r: dict) -> list[tuple[str, float]]:
    """The normal stress [Pa] along each material axis ("x", "y", "z" for i, j, k) of a run's chains:
    ``E x plate strain`` along an in-axis run's load, resolved by ``cos^2`` and ``sin^2`` of the cut
    angle on the two axes of an off-axis run's plane (module docstring)."""
    stress = r["E"] * r["plate_strain"]
    if r["test"] == "in_axis":
        return [(r["axis"], stress)]
    a, b = PLANES[r["plane"]]
    t = math.radians(r["angle_deg"])
    return [("xyz"[a], stress * math.cos(t) ** 2), ("xyz"[b], stress * math.sin(t) ** 2)]


def buckling_warnings(spec: StudySpec, records: list[dict], shear: dict) -> list[str]:
    """One warning per kind of test (in-axis, off-axis) when a run at the test strain carries a stress
    along its chains above the shear modulus of a plane along them (module docstring); [] otherwise."""
    g = known_shear_moduli(spec, shear)
    past = {"in_axis": [], "off_axis": []}
    for r in records:
        if r["test"] not in past or r["strain_level"] != "test" or not r["E"]:
            continue
        worst = []
        for axis, stress in chain_stresses(r):
            planes = [p for p in PLANES_ALONG[axis] if p in g]
            if planes:
                plane = min(planes, key=lambda p: g[p][0])
                worst.append((stress / g[plane][0], r, axis, stress, plane))
        if worst:
            past[r["test"]].append(max(worst, key=lambda x: x[0]))
    out = []
    for test, found in past.items():
        found = [x for x in found if x[0] > 1.0]
        if not found:
            continue
        ratio, r, axis, stress, plane = max(found, key=lambda x: x[0])
        modulus, source = g[plane]
        material_axis = "ijk"["xyz".index(axis)]
        where = r["axis"] if test == "in_axis" else f"{r['angle_deg']:g} deg in {r['plane']}, along {material_axis}"
        out.append(
            f"{len(found)} {test.replace('_', '-')} run(s) may be past microbuckling: stress along the chains up to "
            f"{ratio:.3g} x ({where}: {stress / 1e6:.3g} MPa at {r['plate_strain']:g} strain against "
            f"G_{plane} = {modulus / 1e6:.3g} MPa, {source}); the small-strain read is the material's modulus")
    return out


BUCKLED_FORCE_SHARE = 0.5
"""A compression whose plate force at the reading is below this share of the largest force of its run
has collapsed: at a plate strain that never decreases, the force fell (a negative tangent stiffness).
The converged default starts from the affine compression, whose non-affine relaxation lowered the
force by at most 5.3 % in packings of 1.5 to 3 mm (docs/internals/study.md#buckled-runs); a lattice
that buckled sideways kept 0.6 %."""
BUCKLED_NONAFFINE = 1.0
"""... and whose displacements, less their best affine fit, exceed (RMS) the displacement the plates
impose (strain x length): the lateral mode of a buckled specimen. Packings of 1.5 to 3 mm reached
0.41 of it, a buckled lattice 1.52."""


def nonaffine_share(world, position) -> float:
    """RMS of the displacements [m] less their best affine fit, over strain x length along the load [1]."""
    x0 = np.asarray(world.position)
    u = np.asarray(position) - x0
    basis = np.c_[x0 - x0.mean(axis=0), np.ones(len(x0))]
    coef, *_ = np.linalg.lstsq(basis, u, rcond=None)
    rest = u - basis @ coef
    length = np.ptp(x0[:, world.axis]) + 2.0 * float(np.mean(world.radius))
    return float(np.sqrt(np.mean(np.sum(rest**2, axis=1))) / (abs(world.strain) * length))


def buckled(world, res) -> bool:
    """Whether a compression run was read on a buckled branch: its plate force collapsed along the
    run (``BUCKLED_FORCE_SHARE``) and its displacements carry a lateral mode (``BUCKLED_NONAFFINE``;
    the force alone where the run kept no positions). For compressions between plates."""
    if res.history is None or len(res.history) < 2:
        return False
    force = np.abs(res.history[:, HIST_FORCE_COLUMN])
    peak = float(np.max(force)) if np.all(np.isfinite(force)) else 0.0
    if peak <= 0.0 or not math.isfinite(res.force) or abs(res.force) >= BUCKLED_FORCE_SHARE * peak:
        return False
    return res.position is None or nonaffine_share(world, res.position) > BUCKLED_NONAFFINE


SCATTER_WARN = 0.2
"""Coefficient of variation (std / mean) of a modulus over replicates above which a study warns that
its specimen is too small to be representative: at the paper's 10 mm the packings' moduli scatter by
about 3 % (E_i 11.62 ± 0.33 MPa, docs/measurements/paper.md), so 20 % is a specimen far below a
representative volume."""


def scatter_warnings(in_axis: dict, shear: dict) -> list[str]:
    """One warning naming every modulus whose replicates scatter beyond ``SCATTER_WARN``."""
    wide = []
    for name, entry, key in [*((f"E_{a}", e, "E") for a, e in in_axis.items()),
                             *((f"G_{p}", g, "G") for p, g in shear.items())]:
        mean, std, n = entry.get(key), entry.get(f"{key}_std"), len(entry.get(f"{key}_replicates") or [])
        if mean and std is not None and n > 1 and std / abs(mean) > SCATTER_WARN:
            wide.append(f"{name} {100 * std / abs(mean):.0f} %")
    if not wide:
        return []
    return [f"the replicates scatter widely ({', '.join(wide)} std/mean; about 3 % at the paper's 10 mm): the "
            f"specimen is too small to be representative: a larger specimen.size gives the material's moduli "
            f"(docs/guides/warnings.md)"]

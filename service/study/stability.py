"""Whether an in-axis reading at the test strain is past the shear-microbuckling stress.

A lattice (or a fibre composite) compressed along its stiff chains carries an
axial stress ``sigma = E eps``; once it exceeds the shear modulus G of a plane
along the load (Rosen's microbuckling of fibre composites: critical stress
about G) the straight, fundamental path is an unstable equilibrium. Held long
enough, the 10 mm lattice at the paper's 5 % leaves it and shears sideways
between the frictionless plates: E_x = 18 MPa after 9,150 steps instead of
78.54 MPa on the fundamental path (README, "Buckling past the shear
modulus"). The default's certified reading is the fundamental path's, as the
paper's; which one a run reads depends on how long it holds, so a study warns
where ``sigma / G > 1``. The finite specimen and the chains' own bending
raise the critical stress above G, and a perfect lattice leaves the straight
path only once round-off has grown into a mode: read tightly (KE/E < 1e-9,
residual 1e-6, e_change 1e-7; 4 mm lattice along X) it stayed straight at
1.25, 1.5, 2 and 3 % (sigma / G = 1.7 to 4.0, 400-450 steps) and buckled at
5 % (6.7: 29.3 MPa after 4,350 steps). Straight there is not stable, and the
threshold is Rosen's G: the warning says "may".

G of a plane: measured by the study's direct shear tests (``tests.shear``),
else for a regular lattice of Euler-Bernoulli beams with a law other than a
table the closed form ``kernels.lattice.lattice_shear_modulus`` from the
bonds' moduli and radius ratios along the axes; no warning where neither is
known (a packing without shear tests).
"""

from __future__ import annotations

from orthodem.kernels.lattice import lattice_shear_modulus
from orthodem.schemas.spec import StudySpec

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


def buckling_warnings(spec: StudySpec, records: list[dict], shear: dict) -> list[str]:
    """One warning when an in-axis run at the test strain carries ``E x plate strain`` above the
    shear modulus of a plane along its load (module docstring); [] otherwise."""
    g = known_shear_moduli(spec, shear)
    past = []
    for r in records:
        if r["test"] != "in_axis" or r["strain_level"] != "test" or not r["E"]:
            continue
        planes = [p for p in PLANES_ALONG[r["axis"]] if p in g]
        if planes:
            plane = min(planes, key=lambda p: g[p][0])
            past.append((r["E"] * r["plate_strain"] / g[plane][0], r, plane))
    past = [x for x in past if x[0] > 1.0]
    if not past:
        return []
    ratio, r, plane = max(past, key=lambda x: x[0])
    stress, (modulus, source) = r["E"] * r["plate_strain"], g[plane]
    return [f"{len(past)} in-axis run(s) carry an axial stress E x strain above the shear modulus of a plane "
            f"along their load, up to {ratio:.3g} x ({r['axis']}: {stress / 1e6:.3g} MPa at {r['plate_strain']:g} "
            f"strain against G_{plane} = {modulus / 1e6:.3g} MPa, {source}): past the microbuckling stress the "
            f"straight path read here may be unstable, and a longer hold can read a buckled branch (README, "
            f"'Buckling past the shear modulus'); the small-strain read is the material's modulus"]

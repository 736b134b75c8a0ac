"""The nine orthotropic constants of a specimen, its compliance and two consistency figures (docs/method.md §7).

From the in-axis tests (E_a and the Poisson ratios ``nu_ab = -eps_b / eps_a``
under a load along ``a``, the material axes i, j, k being the world X, Y, Z at
0 deg) and the direct shear tests (``G_ab``, ``kernels/shear.py``).

The constants are those of the linear elastic solid, so they are read at small
strain: where a study also reads its compressions at ``tests.small_strain``
(the default, 0.1 %), E and nu come from those reads, at the strain level of
the shear tests (``tests.shear_strain``, 0.1 %), and the compliance, the
reciprocity and the definiteness are those of one strain level. Without a
small-strain read they come from the test's plate strain. ``constants_strain``
says which plate strain they were read at. (At the paper's 5 % the in-axis E
of a packing differs from its 0.1 % read by ``in_axis.<axis>.nonlinearity``;
mixing 5 % E with 0.1 % G would put the test's nonlinearity into S.)

- ``constants``: E_i, E_j, E_k, G_ij, G_ik, G_jk, nu_ij, nu_ik, nu_jk and the
  reverse ratios nu_ji, nu_ki, nu_kj [Pa or 1], with ``constants_std`` (over
  replicates);
- ``compliance``: the 6 x 6 compliance S [1/Pa] in Voigt order (i, j, k, jk, ik,
  ij) as measured, column a the strains per unit stress along a:
  ``S_aa = 1 / E_a``, ``S_ba = -nu_ab / E_a``, ``S_44 = 1 / G_jk``,
  ``S_55 = 1 / G_ik``, ``S_66 = 1 / G_ij``. It is not symmetric unless the
  tests are exact;
- ``reciprocity``: ``|nu_ab / E_a - nu_ba / E_b| / mean`` per plane:
  Maxwell-Betti makes it zero for a linear elastic body, so at small strain it
  measures the tests' error (plates, finite specimen, relaxation). Null, with
  ``reciprocity_reason``, for a plane without lateral coupling: when the mean
  of the two is below ``COUPLING_MIN`` of their natural scale
  ``1 / sqrt(E_a E_b)`` (|nu| below about 1e-3, as in a cubic lattice of beams
  whose Poisson ratios are 0), the asymmetry is a ratio of two reading errors;
- ``positive_definite``: whether the symmetric part of S is, as the
  compliance of a stable elastic solid must be.
"""

from __future__ import annotations

import numpy as np

from .analysis import mean_std

MATERIAL = "ijk"
AXIS_OF = {"i": "x", "j": "y", "k": "z"}
VOIGT_SHEAR = ("jk", "ik", "ij")
NU_KEYS = ("ij", "ik", "jk", "ji", "ki", "kj")


def compliance_matrix(e: dict, nu: dict, g: dict) -> np.ndarray:
    """S (6, 6) [1/Pa] from moduli ``e`` {"i", "j", "k"}, ratios ``nu`` {"ab"} and shear moduli ``g`` {"ab"}."""
    s = np.zeros((6, 6))
    for col, a in enumerate(MATERIAL):
        for row, b in enumerate(MATERIAL):
            s[row, col] = 1.0 / e[a] if a == b else -nu[a + b] / e[a]
    for k, plane in enumerate(VOIGT_SHEAR):
        s[3 + k, 3 + k] = 1.0 / g[plane]
    return s


COUPLING_MIN = 1e-3
"""Mean |nu_ab / E_a|, |nu_ba / E_b| over ``1 / sqrt(E_a E_b)`` below which a plane has no lateral
coupling to compare (``reciprocity`` is null)."""


def reciprocity(e: dict, nu: dict) -> tuple[dict, dict]:
    """Relative asymmetry ``|nu_ab / E_a - nu_ba / E_b| / mean`` of each plane ab, and the reason
    of each plane where it is null (module docstring)."""
    out, reasons = {}, {}
    for plane in ("ij", "ik", "jk"):
        a, b = plane
        x, y = nu[a + b] / e[a], nu[b + a] / e[b]
        mean = 0.5 * (abs(x) + abs(y))
        if mean * np.sqrt(e[a] * e[b]) < COUPLING_MIN:
            out[plane] = None
            reasons[plane] = (f"no lateral coupling in plane {plane} (nu_{a}{b} = {nu[a + b]:.2g}, "
                              f"nu_{b}{a} = {nu[b + a]:.2g}): nothing to compare")
        else:
            out[plane] = abs(x - y) / mean
    return out, reasons


def cauchy_ratios(s: np.ndarray) -> dict[str, float]:
    """C_jk / C_44, C_ik / C_55 and C_ij / C_66 of the stiffness C = S^-1 (Voigt order i, j, k, jk,
    ik, ij), by plane [1]: each is 1 in a network of central forces deformed affinely (the Cauchy
    relations, docs/method.md §10); bond bending raises the shear terms, non-affine relaxation lowers
    the lateral ones."""
    c = np.linalg.inv(s)
    return {"jk": float(c[1, 2] / c[3, 3]), "ik": float(c[0, 2] / c[4, 4]), "ij": float(c[0, 1] / c[5, 5])}


def positive_definite(s: np.ndarray) -> bool:
    """Whether the symmetric part of ``s`` has only positive eigenvalues."""
    return bool(np.all(np.linalg.eigvalsh(0.5 * (s + s.T)) > 0.0))


def _ratio_values(in_axis_runs: list[dict], a: str, b: str) -> list[float]:
    """nu_ab of every in-axis run along a (material axes) among ``in_axis_runs`` (the runs that count)."""
    axis, lateral = AXIS_OF[a], AXIS_OF[b]
    return [r["poisson"][lateral] for r in in_axis_runs if r["axis"] == axis and r["poisson"][lateral] is not None]


def constants_summary(result: dict, in_axis_runs: list[dict], strain: float) -> dict:
    """``constants``, ``constants_std``, ``constants_strain`` and, once all nine are measured,
    ``compliance``, ``reciprocity`` and ``positive_definite`` (module docstring); {} without the three
    in-axis tests. in_axis_runs: the in-axis run records that count (``summary.selected_runs``) at one
    strain level, ``strain`` [1] their plate strain."""
    in_axis, shear = result.get("in_axis", {}), result.get("shear", {})
    if not all(AXIS_OF[a] in in_axis for a in MATERIAL):
        return {}
    c, sd = {}, {}
    for a in MATERIAL:
        values = [r["E"] for r in in_axis_runs if r["axis"] == AXIS_OF[a]]
        c[f"E_{a}"], sd[f"E_{a}"] = mean_std(values)
    for plane in ("ij", "ik", "jk"):
        entry = shear.get(plane, {})
        c[f"G_{plane}"], sd[f"G_{plane}"] = entry.get("G"), entry.get("G_std")
    for key in NU_KEYS:
        values = _ratio_values(in_axis_runs, key[0], key[1])
        c[f"nu_{key}"], sd[f"nu_{key}"] = mean_std(values)
    out = {"constants": c, "constants_std": sd, "constants_strain": strain}
    if any(v is None for v in c.values()):
        out["compliance_reason"] = "the compliance needs all nine constants: in-axis x, y, z and shear ij, ik, jk"
        return out
    e = {a: c[f"E_{a}"] for a in MATERIAL}
    nu = {k: c[f"nu_{k}"] for k in NU_KEYS}
    g = {p: c[f"G_{p}"] for p in ("ij", "ik", "jk")}
    s = compliance_matrix(e, nu, g)
    asymmetry, reasons = reciprocity(e, nu)
    out.update(compliance=s.tolist(), reciprocity=asymmetry, positive_definite=positive_definite(s))
    try:
        out["cauchy_ratios"] = cauchy_ratios(s)
    except np.linalg.LinAlgError:
        out["cauchy_ratios_reason"] = "the compliance is singular: it has no stiffness to compare"
    if reasons:
        out["reciprocity_reason"] = reasons
    return out

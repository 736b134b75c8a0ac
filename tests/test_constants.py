"""All nine orthotropic constants (issue 15): the direct shear test, off-axis tests in three
planes, the compliance matrix and its consistency figures.

References: the regular lattice's closed forms (eq. 2 for E, G_ab = (3 pi / 16)
E_ba E_bb / (E_ba + E_bb) derived in tests/test_shear_modulus.py, nu = 0: its
chains carry the load alone), the off-axis fit of a packing whose curve the
orthotropic law fits, and the static reference (tests/reference_static.py) for
the reciprocity of a packing's in-axis tests.
"""

import numpy as np
import pytest

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import PLANES, lattice_shear_modulus, rotated_cut_lattice
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import SolverOptions, World
from orthodem.schemas.spec import StudySpec
from orthodem.service.python_api import run
from orthodem.service.study.stability import buckling_warnings
from orthodem.service.study.constants import compliance_matrix, reciprocity
from tests.helpers import E_PAPER, R
from tests.reference_static import static_modulus
from tests.test_shear_modulus import closed_form_shear_modulus

G_RTOL = 0.02            # issue 15: G_ij of a lattice large enough within 2 % of the closed form
FIT_RTOL = 0.05          # direct G against the off-axis fit where the orthotropic law fits (Hankinson)
RECIPROCITY_ATOL = 0.02  # the DEM's asymmetry is the static reference's: the test's, not the solver's


@pytest.mark.parametrize("plane", ["ij", "ik", "jk"])
def test_direct_shear_of_a_lattice_is_the_closed_form(device, plane):
    """A 21-sphere slab in the plane (a slab is the cube per layer there): measured G / closed form
    1.0027 (11 spheres: 1.012, 41: 1.0005)."""
    a, b = PLANES[plane]
    lat = rotated_cut_lattice(21 * 2 * R, R, 0.0, layers=1, plane=(a, b))
    bonds = build_bonds(lat.position, lat.radius, lat.bond_pairs, E_PAPER[lat.bond_axis])
    world = World(lat.position, lat.radius, bonds, axis=a, shear_axis=b, test="shear", strain=1e-3)
    res = Batch([world], SolverOptions(), device=device).run()[0]
    assert res.converged
    assert res.E == pytest.approx(closed_form_shear_modulus(E_PAPER[a], E_PAPER[b]), rel=G_RTOL)


def test_direct_shear_of_a_lattice_of_thinner_beams():
    """Beam radius ratios 0.8 (i) and 0.6 (j): G_ij follows the closed form with k = E_b ratio^4
    (``kernels.lattice.lattice_shear_modulus``), 21-sphere slab (measured 1.0092 of it; ratio 1: 1.0027)."""
    ratio = np.array([0.8, 0.6, 1.0])
    lat = rotated_cut_lattice(21 * 2 * R, R, 0.0, layers=1, plane=(0, 1))
    bonds = build_bonds(lat.position, lat.radius, lat.bond_pairs, E_PAPER[lat.bond_axis],
                        radius_ratio=ratio[lat.bond_axis])
    world = World(lat.position, lat.radius, bonds, axis=0, shear_axis=1, test="shear", strain=1e-3)
    res = Batch([world], SolverOptions(), device="cpu").run()[0]
    g = lattice_shear_modulus(E_PAPER[0], E_PAPER[1], 0.8, 0.6)
    print(f"G_ij / closed form = {res.E / g:.4f}")
    assert res.converged and res.E == pytest.approx(g, rel=G_RTOL)
    assert lattice_shear_modulus(E_PAPER[0], E_PAPER[1]) == pytest.approx(
        closed_form_shear_modulus(E_PAPER[0], E_PAPER[1]), rel=1e-12)


@pytest.mark.parametrize("strain, warned", [(0.05, True), (0.005, False)])
def test_a_lattice_past_its_microbuckling_stress_is_flagged(strain, warned):
    """A 5^3 lattice along X carries E_x strain = 3.9 MPa at 5 %, 6.7 x its G_ik = 0.58 MPa (closed
    form): a warning names the run and both stresses; at 0.5 % (0.39 MPa) none. Y and Z stay below
    the G of their planes (0.20 against 0.49 MPa at 5 %)."""
    spec = {"specimen": {"arrangement": "regular", "size": 5 * 2 * R},
            "tests": {"off_axis_deg": [], "strain": strain, "small_strain": None}, "solver": {"device": "cpu"}}
    result = run(spec, progress=False).result
    found = [w for w in result["warnings"] if "microbuckling" in w]
    assert bool(found) == warned
    if warned:
        g = closed_form_shear_modulus(E_PAPER[0], E_PAPER[2])
        assert found[0].startswith("1 in-axis run(s)") and f"G_ik = {g / 1e6:.3g} MPa" in found[0]
        stress = result["in_axis"]["x"]["E"] * strain
        assert f"{stress / g:.3g} x (x: {stress / 1e6:.3g} MPa" in found[0]


def test_an_off_axis_cut_past_the_microbuckling_stress_of_its_chains_is_flagged():
    """An off-axis run in ij carries sigma cos^2 theta along its i-chains and sigma sin^2 theta along
    its j-chains (``stability.chain_stresses``), each against the smallest closed-form G of a plane
    containing that axis (i: G_ik = 0.58 MPa, j: G_jk). Hand-set readings of the regular lattice:
    34.6 MPa at 10 deg at 5 % (2.88 x G_ik: warned), 8 MPa at 45 deg (0.34 x: not), and the same
    10 deg cut at 0.1 % (0.06 x: not)."""
    spec = StudySpec.model_validate({"specimen": {"arrangement": "regular", "size": 5 * 2 * R},
                                     "tests": {"off_axis_deg": [10, 45], "strain": 0.05}})
    run_at = lambda angle, e, strain: {"test": "off_axis", "axis": "x", "plane": "ij", "angle_deg": angle,  # noqa: E731
                                       "strain_level": "test", "plate_strain": strain, "E": e}
    g_ik = closed_form_shear_modulus(E_PAPER[0], E_PAPER[2])
    records = [run_at(10.0, 34.6e6, 0.05), run_at(45.0, 8.0e6, 0.05)]
    found = buckling_warnings(spec, records, {})
    ratio = 34.6e6 * 0.05 * np.cos(np.radians(10.0)) ** 2 / g_ik
    assert ratio == pytest.approx(2.88, abs=0.01)
    assert len(found) == 1 and found[0].startswith("1 off-axis run(s)")
    assert f"up to {ratio:.3g} x (10 deg in ij, along i:" in found[0] and f"G_ik = {g_ik / 1e6:.3g} MPa" in found[0]
    assert buckling_warnings(spec, [run_at(10.0, 34.6e6, 0.001), run_at(45.0, 8.0e6, 0.05)], {}) == []


def test_constants_study_of_a_lattice():
    """``tests.constants`` on a 7-sphere cube: every constant against its closed form; the compliance
    is the diagonal of the closed forms and positive definite."""
    spec = {"specimen": {"arrangement": "regular", "size": 7 * 2 * R},
            "tests": {"constants": True, "strain": 0.002, "small_strain": None}, "solver": {"device": "cpu"}}
    result = run(spec, progress=False).result
    assert result["warnings"] == [] and "off_axis" not in result
    assert sorted({(r["test"], r["plane"]) for r in result["runs"]}, key=str) == sorted(
        {("in_axis", None), ("shear", "ij"), ("shear", "ik"), ("shear", "jk")}, key=str)
    c = result["constants"]
    assert result["constants_strain"] == 0.002
    for a, e_b in zip("ijk", E_PAPER):
        assert c[f"E_{a}"] == pytest.approx(e_b * np.pi / 4, rel=1e-4)          # eq. 2, rigid plates
    for plane in ("ij", "ik", "jk"):  # a 7-sphere cube: its driven layers' missing neighbours stiffen it
        a, b = PLANES[plane]        # (measured +1 % to +7 %; 21-sphere slabs within 0.3 %, test above)
        g = closed_form_shear_modulus(E_PAPER[a], E_PAPER[b])
        print(f"G_{plane} / closed form = {c[f'G_{plane}'] / g:.4f}")
        assert g < c[f"G_{plane}"] < 1.1 * g
    for key in ("nu_ij", "nu_ik", "nu_jk", "nu_ji", "nu_ki", "nu_kj"):
        assert abs(c[key]) < 1e-6
    s = np.array(result["compliance"])
    np.testing.assert_allclose(np.diag(s)[:3], 1.0 / (E_PAPER * np.pi / 4), rtol=1e-4)
    np.testing.assert_allclose(np.diag(s)[3:], [1 / c["G_jk"], 1 / c["G_ik"], 1 / c["G_ij"]], rtol=1e-12)
    assert np.abs(s - np.diag(np.diag(s))).max() < 1e-6 * np.abs(s).max()
    assert result["positive_definite"] is True


def test_constants_are_read_at_small_strain():
    """With the default small-strain reads the nine constants are the 0.1 % ones, the strain of the
    shear tests: a 2 mm packing at 5 % plate strain has an in-axis nonlinearity (measured -1.5 %,
    -0.10 %, +0.58 % along x, y, z), which S must not mix with G read at 0.1 %."""
    spec = {"specimen": {"size": 0.002, "seed": 5}, "bonds": {"law": "hankinson"},
            "tests": {"constants": True}, "solver": {"device": "cpu"}}
    result = run(spec, progress=False).result
    assert result["constants_strain"] == 0.001
    small = [r for r in result["runs"] if r["test"] == "in_axis" and r["strain_level"] == "small"]
    for a, axis in zip("ijk", "xyz"):
        entry = result["in_axis"][axis]
        assert result["constants"][f"E_{a}"] == pytest.approx(entry["E_small_strain"], rel=1e-12)
        assert result["constants"][f"E_{a}"] != pytest.approx(entry["E"], rel=1e-5)
    nu_ij = [r["poisson"]["y"] for r in small if r["axis"] == "x"]
    assert result["constants"]["nu_ij"] == pytest.approx(np.mean(nu_ij), rel=1e-12)


def test_off_axis_planes_of_a_lattice_end_at_the_axes_moduli():
    """Plane ab at 0 and 90 deg reads E_a and E_b (eq. 2): the cut and its load follow the plane."""
    spec = {"specimen": {"arrangement": "regular", "size": 6 * 2 * R},
            "tests": {"in_axis": [], "off_axis": {"planes": ["ik", "jk"], "angles_deg": [0, 90]},
                      "strain": 0.002, "small_strain": None}, "solver": {"device": "cpu"}}
    result = run(spec, progress=False).result
    assert set(result["off_axis_planes"]) == {"ik", "jk"} and "off_axis" not in result
    for plane, curve in result["off_axis_planes"].items():
        a, b = PLANES[plane]
        np.testing.assert_allclose(curve["E"], [E_PAPER[a] * np.pi / 4, E_PAPER[b] * np.pi / 4], rtol=1e-4)
        assert curve["nrmse"] is None and curve["nrmse_reason"]


def test_direct_shear_of_a_packing_against_the_off_axis_fit():
    """Hankinson, whose off-axis curve the orthotropic law fits (rmse 2.1 % of E(90)): the direct G
    within 5 % of the fitted one on the mean of 3 packings of 3 mm (measured +1.5 %; seeds 14-16 and
    17-19: -4.3, -3.9 %; one packing alone scatters by -8...+10 %, the fit more than the direct G).
    On-off's curve is not an orthotropic law's (fit rmse 18 %), its fit no measure of G."""
    spec = {"specimen": {"size": 0.003, "replicates": 3, "seed": 11}, "bonds": {"law": "hankinson"},
            "tests": {"in_axis": ["x", "y"], "shear": ["ij"], "off_axis_deg": [0, 15, 30, 45, 60, 75, 90],
                      "small_strain": None, "strain": 0.002}, "solver": {"device": "cpu"}}
    result = run(spec, progress=False).result
    fit = result["off_axis"]["orthotropic_fit"]
    assert fit["rmse"] < 0.03 * result["off_axis"]["E"][-1]
    assert result["shear"]["ij"]["G"] == pytest.approx(fit["G"], rel=FIT_RTOL)


def test_reciprocity_of_a_packing_is_the_tests_own():
    """Maxwell-Betti holds for the bond network, not for three compressions between plates read in the
    interior: the static reference of the same tests shows the same asymmetry (3 mm: up to 29 %, 6 mm:
    up to 6 %, measured), and the DEM's figures match it within 0.02."""
    pk = pack_specimen(0.003, R, 0.05, 0.654, 4.53, seed=11)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    bonds = build_bonds(pk.position, pk.radius, pk.bond_pairs,
                        law_modulus(direction_cosines(branch, np.eye(3)), E_PAPER, "hankinson"))
    worlds = [World(pk.position, pk.radius, bonds, axis=a, strain=1e-4) for a in range(3)]
    dem = Batch(worlds, SolverOptions(tolerance=1e-8, residual_tol=1e-5), device="cpu").run()
    ref = [static_modulus(w) for w in worlds]

    def figures(e, nu):
        return reciprocity(dict(zip("ijk", e)), {"ij": nu[0][0], "ik": nu[0][1], "jk": nu[1][1],
                                                 "ji": nu[1][0], "ki": nu[2][0], "kj": nu[2][1]})[0]
    # in-axis a: poisson to (a + 1) % 3, (a + 2) % 3
    ordered = lambda p: [[p[0][0], p[0][1]], [p[1][1], p[1][0]], [p[2][0], p[2][1]]]  # noqa: E731
    dem_nu = ordered([r.poisson for r in dem])
    ref_nu = ordered([[ref[a]["poisson"][(a + 1) % 3], ref[a]["poisson"][(a + 2) % 3]] for a in range(3)])
    d = figures([r.E for r in dem], dem_nu)
    s = figures([r["E"] for r in ref], ref_nu)
    print("reciprocity dem", d, "static", s)
    for plane in ("ij", "ik", "jk"):
        assert d[plane] == pytest.approx(s[plane], abs=RECIPROCITY_ATOL)


def test_compliance_by_hand():
    e = {"i": 10.0, "j": 4.0, "k": 2.0}
    nu = {"ij": 0.3, "ik": 0.2, "jk": 0.1, "ji": 0.12, "ki": 0.04, "kj": 0.05}
    g = {"ij": 3.0, "ik": 2.0, "jk": 1.0}
    s = compliance_matrix(e, nu, g)
    assert s[0, 0] == 0.1 and s[1, 0] == -0.03 and s[0, 1] == -0.03 and s[2, 1] == -0.025
    assert s[3, 3] == 1.0 and s[4, 4] == 0.5 and s[5, 5] == pytest.approx(1 / 3)
    r, reasons = reciprocity(e, nu)
    assert r["ij"] == pytest.approx(0.0) and r["ik"] == pytest.approx(0.0) and r["jk"] == pytest.approx(0.0)
    assert reasons == {}
    nu.update(ij=0.3 + 0.03, ji=0.12)                     # nu_ij/E_i 0.033 against nu_ji/E_j 0.03
    assert reciprocity(e, nu)[0]["ij"] == pytest.approx(0.003 / 0.0315)


def test_a_plane_without_lateral_coupling_has_no_reciprocity():
    """A cubic lattice of beams reads nu = 0 (to 1e-16): the asymmetry of two zeros is not a figure."""
    e = {"i": 78.5e6, "j": 3.93e6, "k": 0.785e6}
    nu = {"ij": -1e-17, "ik": 2e-17, "jk": 1e-16, "ji": 3e-17, "ki": -2e-17, "kj": 1e-4}
    r, reasons = reciprocity(e, nu)
    assert r == {"ij": None, "ik": None, "jk": None}
    assert set(reasons) == {"ij", "ik", "jk"} and "no lateral coupling in plane jk" in reasons["jk"]
    nu.update(ij=0.3, ji=0.3 * e["j"] / e["i"])              # coupled and reciprocal
    r, reasons = reciprocity(e, nu)
    assert r["ij"] == pytest.approx(0.0, abs=1e-12) and "ij" not in reasons

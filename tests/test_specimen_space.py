"""The wider specimen space of issue 16, item 1, on hand-computed bonds.

Sections by direction (``bonds.radius_ratio`` per axis, ``bonds.radius_law``),
the tabulated law (``bonds.law: "table"``), fabric-biased bonding
(``specimen.bonding_bias``) and the fabric of every specimen. Every expected
number is worked out by hand in the comments; the defaults must reproduce the
paper's rule exactly.
"""

import json

import h5py
import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.fabric import fabric
from orthodem.kernels.lattice import rotation_z
from orthodem.kernels.laws import direction_cosines, in_axis_bond_moduli, law_modulus, table_value
from orthodem.kernels.packing import bond_closest_gaps, bond_packing, compact_specimen
from orthodem.paper import PAPER_BOND_MODULI, PAPER_RADIUS
from orthodem.schemas.spec import SpecError, parse_calibration, parse_spec
from orthodem.service.cli import main
from orthodem.service.study.specimens import (
    bond_model,
    geometry_of,
    packed_bond_moduli,
    plan_packed,
    plan_regular,
    specimen_record,
)

R = PAPER_RADIUS
C45 = np.sqrt(0.5)
RATIOS = {"i": 1.2, "j": 0.8, "k": 0.5}


def direction(theta_deg: float, phi_deg: float) -> np.ndarray:
    """Unit vector at folded angles theta (from i) and phi (in the (j, k) plane from j)."""
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.cos(t), np.sin(t) * np.cos(p), np.sin(t) * np.sin(p)])


def star(directions, radii=(1.0e-4, 1.2e-4, 0.9e-4, 1.1e-4)):
    """Element 0 at the origin bonded to one element along each of ``directions``, at contact."""
    radius = np.asarray(radii[: len(directions) + 1], dtype=float)
    position = np.zeros((len(directions) + 1, 3))
    for m, d in enumerate(directions, start=1):
        position[m] = (radius[0] + radius[m]) * np.asarray(d)
    pairs = np.array([[0, m] for m in range(1, len(directions) + 1)])
    return position, radius, pairs


def packed(bonds=None, specimen=None):
    return parse_spec({"specimen": {"arrangement": "packed", **(specimen or {})}, "bonds": bonds or {},
                       "solver": {"device": "cpu"}})


# ---------------------------------------------------------------- sections by direction

# bonds along i, at theta = 45 deg in the (i, j) plane, and at phi = 45 deg in the (j, k) plane
STAR = [direction(0, 0), direction(45, 0), direction(90, 45)]
# radius ratios by hand with (r_i, r_j, r_k) = (1.2, 0.8, 0.5):
#   hankinson: along i 1.2; (45, 0): E_p = r_j = 0.8, 1.2 * 0.8 / (0.6 + 0.4) = 0.96;
#              (90, 45): E_p = 0.8 * 0.5 / (0.4 + 0.25) = 8/13, and at theta = 90 the ratio is E_p
#   linear:    1.2; 1.2 - 0.4 * 0.5 = 1.0; 1.2 - 0.4 * 1 + (0.5 - 0.8) * 1 * 0.5 = 0.65
#   spherical: 1.2; (1.2 + 0.8) * sqrt(1/2) = sqrt(2); (0.8 + 0.5) * sqrt(1/2)
#   on_off:    1.2; a tie at 45 deg is avoided by the law choice of the test
SECTIONS = {"hankinson": [1.2, 0.96, 8 / 13], "linear": [1.2, 1.0, 0.65], "spherical": [1.2, np.sqrt(2), 1.3 * C45]}


@pytest.mark.parametrize("law", sorted(SECTIONS))
def test_radius_ratio_by_direction_gives_the_hand_sections(law):
    position, radius, pairs = star(STAR)
    spec = packed({"radius_ratio": RATIOS, "law": law})
    g = geometry_of(spec, position, radius, pairs)
    rb = np.array(SECTIONS[law]) * 0.5 * (radius[0] + radius[1:])
    np.testing.assert_allclose(g.radius, rb, rtol=1e-13)
    np.testing.assert_allclose(g.inertia, np.pi * rb**4 / 4, rtol=1e-12)
    # the beam constants follow: k_ax = E S / L0 with the law's modulus
    young = packed_bond_moduli(spec, position, pairs)
    bonds = bond_model(spec, g, young)
    np.testing.assert_allclose(bonds.stiff[:, 0], young * np.pi * rb**2 / (radius[0] + radius[1:]), rtol=1e-12)
    rec = specimen_record(spec, 0, position, radius, pairs, young, np.eye(3))
    np.testing.assert_allclose(rec.bond_radius, rb, rtol=1e-13)


def test_radius_law_defaults_to_the_moduli_law_and_may_differ():
    position, radius, pairs = star(STAR)
    mean = 0.5 * (radius[0] + radius[1:])
    same = geometry_of(packed({"radius_ratio": RATIOS, "law": "linear"}), position, radius, pairs)
    other = geometry_of(packed({"radius_ratio": RATIOS, "law": "on_off", "radius_law": "linear"}),
                        position, radius, pairs)
    np.testing.assert_allclose(same.radius, other.radius, rtol=1e-15)
    np.testing.assert_allclose(other.radius, np.array(SECTIONS["linear"]) * mean, rtol=1e-13)


def test_sections_follow_the_rotated_material_frame():
    """Frame rotated by 90 deg about Z: a bond along world X lies along j, one along Y along i."""
    position, radius, pairs = star([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    spec = packed({"radius_ratio": RATIOS, "law": "linear"})
    g = geometry_of(spec, position, radius, pairs, rotation_z(90.0))
    np.testing.assert_allclose(g.radius / (0.5 * (radius[0] + radius[1:])), [0.8, 1.2, 0.5], rtol=1e-13)


def test_packed_study_recomputes_sections_for_every_frame():
    spec = parse_spec({"specimen": {"size": 0.0015, "replicates": 1},
                       "bonds": {"radius_ratio": RATIOS, "law": "linear"},
                       "tests": {"in_axis": ["x"], "off_axis_deg": [0, 90]}, "solver": {"device": "cpu"}})
    (s,), runs = plan_packed(spec)
    at = {run.angle_deg: run.world.bonds for run in runs}
    d = s.position[s.bond_pairs[:, 1]] - s.position[s.bond_pairs[:, 0]]
    u = np.abs(d) / np.linalg.norm(d, axis=1, keepdims=True)
    mean = 0.5 * (s.radius[s.bond_pairs[:, 0]] + s.radius[s.bond_pairs[:, 1]])
    for angle, cosines in ((None, u), (0.0, u), (90.0, u[:, [1, 0, 2]])):  # at 90 deg u_i, u_j swap
        expected = law_modulus(cosines, (1.2, 0.8, 0.5), "linear") * mean
        np.testing.assert_allclose(at[angle].radius, expected, rtol=1e-12)
    np.testing.assert_allclose(s.bond_radius, at[None].radius, rtol=1e-15)


def test_regular_lattice_sections_by_lattice_axis_and_eq2():
    spec = parse_spec({"specimen": {"arrangement": "regular", "size": 4 * 2 * R},
                       "bonds": {"radius_ratio": RATIOS, "law": "spherical"}, "tests": {"off_axis_deg": [30]}})
    (s,), runs = plan_regular(spec)
    d = np.abs(s.position[s.bond_pairs[:, 1]] - s.position[s.bond_pairs[:, 0]])
    axis = np.argmax(d, axis=1)
    np.testing.assert_allclose(s.bond_radius, np.array([1.2, 0.8, 0.5])[axis] * R, rtol=1e-15)
    cut = runs[-1].world.bonds  # the 30 deg cut: the lattice axes are rotated, the sections are not
    np.testing.assert_allclose(np.unique(np.round(cut.radius / R, 12)), [0.5, 0.8, 1.2])
    # eq. (2) by axis: E_a = E_ba pi rho_a^2 / 4
    e_b = in_axis_bond_moduli((1.0, 1.0, 1.0), (1.2, 0.8, 0.5))
    np.testing.assert_allclose(e_b, 4 / (np.pi * np.array([1.44, 0.64, 0.25])), rtol=1e-15)


# ---------------------------------------------------------------- tabulated law

GRID_T, GRID_P = [0.0, 30.0, 90.0], [0.0, 60.0, 90.0]
VALUES = [[100e6, 100e6, 100e6], [40e6, 30e6, 20e6], [5e6, 3e6, 1e6]]


def test_table_reproduces_the_linear_law_everywhere_and_any_law_at_nodes(rng):
    """Bilinear interpolation is exact for a + b theta + c phi + d theta phi, i.e. eq. (6)."""
    theta, phi = [0.0, 20.0, 55.0, 90.0], [0.0, 35.0, 90.0]
    nodes = np.array([[direction(t, p) for p in phi] for t in theta])
    for law in ("linear", "hankinson", "spherical"):
        grid = law_modulus(np.abs(nodes.reshape(-1, 3)), PAPER_BOND_MODULI, law).reshape(4, 3)
        at_nodes = table_value(np.abs(nodes.reshape(-1, 3)), theta, phi, grid)
        np.testing.assert_allclose(at_nodes, grid.ravel(), rtol=1e-12)
        if law == "linear":
            u = direction_cosines(rng.normal(size=(200, 3)), np.eye(3))
            np.testing.assert_allclose(table_value(u, theta, phi, grid), law_modulus(u, PAPER_BOND_MODULI, law),
                                       rtol=1e-12)


def test_table_value_off_the_grid_by_hand():
    # theta = 45 lies in [30, 90] at t = 1/4, phi = 75 in [60, 90] at s = 1/2:
    # 3/4 (30 + 20) / 2 + 1/4 (3 + 1) / 2 = 18.75 + 0.5 = 19.25 MPa
    spec = packed({"law": "table", "table": {"theta_deg": GRID_T, "phi_deg": GRID_P, "young_modulus": VALUES}})
    position, radius, pairs = star([direction(45, 75), direction(10, 30)])
    e = packed_bond_moduli(spec, position, pairs)
    # theta = 10 in [0, 30] at t = 1/3, phi = 30 in [0, 60] at s = 1/2:
    # 2/3 * 100 + 1/3 (40 + 30) / 2 = 66.667 + 11.667 = 78.333 MPa
    np.testing.assert_allclose(e, [19.25e6, (200 + 35) / 3 * 1e6], rtol=1e-12)


def test_table_clamps_outside_its_grid():
    grid = np.array([[7.0, 9.0], [3.0, 1.0]])  # theta 20 and 70, phi 10 and 80
    u = np.abs(np.array([direction(0, 0), direction(90, 90), direction(5, 45), direction(45, 85)]))
    # (0, 0) -> node (20, 10) = 7; (90, 90) -> node (70, 80) = 1; theta 5 -> 20, phi 45 at s = 1/2: 8;
    # theta 45 at t = 1/2, phi 85 -> 80: (9 + 1) / 2 = 5
    np.testing.assert_allclose(table_value(u, [20.0, 70.0], [10.0, 80.0], grid), [7.0, 1.0, 8.0, 5.0], rtol=1e-12)


def test_a_non_monotonic_table_gives_a_non_monotonic_modulus():
    """E(theta) = 10, 50, 10 MPa at 0, 45, 90 deg (one phi node: no phi dependence)."""
    spec = packed({"law": "table", "table": {"theta_deg": [0, 45, 90], "phi_deg": [0],
                                             "young_modulus": [[10e6], [50e6], [10e6]]}})
    angles = [0, 22.5, 45, 67.5, 90]
    position, radius, pairs = star([direction(a, 30) for a in angles], radii=[1e-4] * 6)
    e = packed_bond_moduli(spec, position, pairs)
    np.testing.assert_allclose(e, [10e6, 30e6, 50e6, 30e6, 10e6], rtol=1e-12)
    assert np.all(np.diff(e[:3]) > 0) and np.all(np.diff(e[2:]) < 0)


def test_table_radius_ratio_gives_the_sections():
    table = {"theta_deg": [0, 90], "phi_deg": [0, 90], "young_modulus": [[1e8, 1e8], [5e6, 1e6]],
             "radius_ratio": [[1.5, 1.5], [0.5, 0.3]]}
    position, radius, pairs = star([direction(30, 45)])
    g = geometry_of(packed({"law": "table", "table": table}), position, radius, pairs)
    # t = 1/3, s = 1/2: 2/3 * 1.5 + 1/3 * 0.4 = 1.1333
    np.testing.assert_allclose(g.radius, (1.0 + 0.4 / 3) * 0.5 * (radius[0] + radius[1]), rtol=1e-13)


TABLE = {"theta_deg": [0, 45, 90], "phi_deg": [0, 90], "young_modulus": [[1e8, 1e8], [2e7, 1e7], [5e6, 1e6]]}


@pytest.mark.parametrize("bonds, message", [
    ({"law": "table", "table": dict(TABLE, theta_deg=[0, 50, 45])}, "bonds.table.theta_deg must increase"),
    ({"law": "table", "table": dict(TABLE, phi_deg=[90, 0])}, "bonds.table.phi_deg must increase"),
    ({"law": "table", "table": dict(TABLE, theta_deg=[0, 45, 95])}, "bonds.table.theta_deg.2 must be <= 90"),
    ({"law": "table", "table": dict(TABLE, phi_deg=[])}, "bonds.table.phi_deg must have at least 1 values"),
    ({"law": "table", "table": dict(TABLE, young_modulus=[[1e8, 1e8], [2e7, 1e7]])},
     "bonds.table.young_modulus must have 3 rows (one per theta_deg) of 2 values (one per phi_deg)"),
    ({"law": "table", "table": dict(TABLE, young_modulus=[[1e8, 1e8], [2e7], [5e6, 1e6]])},
     "bonds.table.young_modulus must have 3 rows"),
    ({"law": "table", "table": dict(TABLE, young_modulus=[[1e8, 1e8], [2e7, -1.0], [5e6, 1e6]])},
     "bonds.table.young_modulus.1.1 must be > 0"),
    ({"law": "table", "table": dict(TABLE, radius_ratio=[[1, 1], [1, 3], [1, 1]])},
     "bonds.table.radius_ratio.1.1 must be <= 2"),
    ({"law": "table", "table": dict(TABLE, radius_ratio=[[1, 1]])}, "bonds.table.radius_ratio must have 3 rows"),
    ({"law": "table"}, "bonds.table is required when bonds.law is 'table'"),
    ({"table": TABLE}, "bonds.table applies only to bonds.law 'table'"),
    ({"law": "table", "table": dict(TABLE, radius_ratio=[[1, 1]] * 3), "radius_ratio": 0.9},
     "bonds.radius_ratio and bonds.radius_law must be left at their defaults"),
    ({"law": "table", "table": TABLE, "radius_ratio": {"i": 0.5}}, "bonds.radius_law is required"),
    ({"radius_ratio": {"i": 2.5}}, "bonds.radius_ratio.i must be <= 2"),
    ({"radius_ratio": {"i": 1.0, "l": 1.0}}, "bonds.radius_ratio.l is not a known field"),
    ({"radius_ratio": 0.0}, "bonds.radius_ratio must be > 0"),
])
def test_bad_tables_and_ranges_are_refused_naming_the_field(bonds, message):
    with pytest.raises(SpecError) as err:
        packed(bonds)
    assert message in str(err.value)


@pytest.mark.parametrize("data, message", [
    ({"specimen": {"arrangement": "regular"}, "bonds": {"law": "table", "table": TABLE}},
     "bonds.law 'table' applies to packed specimens only"),
    ({"specimen": {"bonding_bias": {"i": 0.0}}}, "specimen.bonding_bias.i must be > 0"),
    ({"specimen": {"bonding_bias": {"k": 1000}}}, "specimen.bonding_bias.k must be <= 100"),
])
def test_bad_specimens_are_refused_naming_the_field(data, message):
    with pytest.raises(SpecError) as err:
        parse_spec(data)
    assert message in str(err.value)


def test_a_table_law_cannot_be_calibrated_but_its_sections_can():
    with pytest.raises(SpecError, match="bonds.law 'table' cannot be calibrated"):
        parse_calibration({"bonds": {"law": "table", "table": TABLE}})
    cal = parse_calibration({"bonds": {"radius_ratio": RATIOS, "radius_law": "linear"}})
    assert cal.study().bonds.axis_radius_ratios() == (1.2, 0.8, 0.5)


def test_new_fields_round_trip_through_the_normalised_spec():
    spec = packed({"law": "table", "table": dict(TABLE, radius_ratio=[[1, 1], [0.8, 0.7], [0.6, 0.5]])},
                  {"bonding_bias": {"i": 3.0}})
    again = parse_spec(json.loads(json.dumps(spec.model_dump(mode="json"))))
    assert again == spec and again.bonds.section_source() == "table"


# ---------------------------------------------------------------- fabric-biased bonding

def square(gap_x=0.10, gap_y=0.05):
    """Four spheres of radius R at the corners of a rectangle in the (x, y) plane: two pairs
    along x with surface gap ``gap_x R`` and two along y with ``gap_y R``; the diagonals are
    far beyond the candidate window."""
    a, b = (2 + gap_x) * R, (2 + gap_y) * R
    return np.array([[0, 0, 0], [a, 0, 0], [0, b, 0], [a, b, 0]], float), np.full(4, R)


@pytest.mark.parametrize("bias, expected", [
    # 3 bonds (coordination 1.5): the two y pairs (gap 0.05 R) and the first x pair (0, 1)
    ((1.0, 1.0, 1.0), {(0, 2), (1, 3), (0, 1)}),
    # x pairs shifted by 0.25 R ln 1.2 = 0.0456 R: 0.0544 R, still behind the y pairs
    ((1.2, 1.0, 1.0), {(0, 2), (1, 3), (0, 1)}),
    # 0.25 R ln 1.25 = 0.0558 R: 0.0442 R, ahead; the threshold is exp(0.2) = 1.2214
    ((1.25, 1.0, 1.0), {(0, 1), (2, 3), (0, 2)}),
    # only ratios matter: lowering j by 1/1.25 is the same preference
    ((1.0, 0.8, 1.0), {(0, 1), (2, 3), (0, 2)}),
    ((7.0, 7.0, 7.0), {(0, 2), (1, 3), (0, 1)}),
])
def test_bonding_bias_by_hand_on_four_spheres(bias, expected):
    position, radius = square()
    pairs, added = bond_closest_gaps(position, radius, 1.5, bias=bias)
    assert {tuple(p) for p in pairs} == expected and added == 0
    share_x = fabric(position, pairs)["axis_share"][0]
    assert share_x == pytest.approx(2 / 3 if (0, 1) in expected and (2, 3) in expected else 1 / 3)


@pytest.fixture(scope="module")
def compaction():
    return compact_specimen(0.003, R, 0.05, 0.654, seed=7)


def test_bias_makes_the_network_anisotropic_at_the_same_coordination(compaction):
    position, radius = compaction
    plain = bond_packing(position, radius, 0.003, R, 4.53)
    biased = bond_packing(position, radius, 0.003, R, 4.53, bonding_bias=(4.0, 1.0, 1.0))
    position, radius = plain.position, plain.radius   # renumbered by position alone: shared by both
    np.testing.assert_array_equal(biased.position, position)
    assert len(biased.bond_pairs) == len(plain.bond_pairs)   # same coordination
    f0, f1 = fabric(position, plain.bond_pairs), fabric(position, biased.bond_pairs)
    t0, t1 = np.array(f0["tensor"]), np.array(f1["tensor"])
    assert np.trace(t0) == pytest.approx(1.0) and np.trace(t1) == pytest.approx(1.0)
    assert abs(t0[0, 0] - 1 / 3) < 0.05                       # the paper's rule: near isotropic
    assert t1[0, 0] > t0[0, 0] + 0.1 and t1[1, 1] < t0[1, 1] and t1[2, 2] < t0[2, 2]
    assert f1["axis_share"][0] > 1.5 * f0["axis_share"][0]
    n = len(radius)
    g = coo_matrix((np.ones(len(biased.bond_pairs)), tuple(biased.bond_pairs.T)), shape=(n, n))
    assert connected_components(g, directed=False)[0] == 1   # islands still reattached
    # the bias only reorders near neighbours: only reattaching bonds may lie beyond the candidate window
    i, j = biased.bond_pairs.T
    gaps = np.linalg.norm(position[j] - position[i], axis=1) - radius[i] - radius[j]
    assert np.count_nonzero(gaps >= 0.25 * radius.mean()) <= biased.reattached


# ---------------------------------------------------------------- the defaults are today's rule

def test_defaults_reproduce_the_papers_bonds_exactly(compaction):
    position, radius = compaction
    plain = bond_packing(position, radius, 0.003, R, 4.53)
    for bias in ((1.0, 1.0, 1.0), (2.5, 2.5, 2.5)):   # equal weights: no shift at all
        np.testing.assert_array_equal(bond_packing(position, radius, 0.003, R, 4.53, bonding_bias=bias).bond_pairs,
                                      plain.bond_pairs)
    spec = packed(specimen={"size": 0.003, "seed": 7})
    position, radius, pairs = plain.position, plain.radius, plain.bond_pairs
    young = packed_bond_moduli(spec, position, pairs)
    # on-off by hand: the modulus of the axis of the largest direction cosine
    d = np.abs(position[pairs[:, 1]] - position[pairs[:, 0]])
    np.testing.assert_array_equal(young, np.array(PAPER_BOND_MODULI)[np.argmax(d, axis=1)])
    rec = specimen_record(spec, 0, position, radius, pairs, young, np.eye(3))
    np.testing.assert_array_equal(rec.bond_radius, 1.0 * 0.5 * (radius[pairs[:, 0]] + radius[pairs[:, 1]]))
    ref = build_bonds(position, radius, pairs, young, damping=0.2)   # the kernel's own defaults
    got = bond_model(spec, geometry_of(spec, position, radius, pairs), young)
    for name in ("len0", "radius", "young", "stiff", "damp"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))


@pytest.mark.parametrize("law", ["on_off", "linear"])
def test_equal_per_axis_ratios_are_the_single_ratio(law):
    """On-off and linear interpolate equal axis values to that value exactly."""
    position, radius, pairs = star(STAR)
    one = geometry_of(packed({"radius_ratio": 0.7, "law": law}), position, radius, pairs)
    axes = geometry_of(packed({"radius_ratio": {"i": 0.7, "j": 0.7, "k": 0.7}, "law": law}), position, radius, pairs)
    np.testing.assert_array_equal(axes.radius, one.radius)


# ---------------------------------------------------------------- fabric

def test_fabric_of_three_bonds_by_hand():
    """n = (1, 0, 0), (1, 1, 0)/sqrt 2, (0, 1, 1)/sqrt 2: <n n> = [[1.5, .5, 0], [.5, 1, .5], [0, .5, .5]] / 3;
    only the first lies within 10 deg of an axis. A bond 9.9 deg from k counts, 10.1 deg does not."""
    position, radius, pairs = star(STAR)
    f = fabric(position, pairs)
    np.testing.assert_allclose(f["tensor"], np.array([[1.5, 0.5, 0], [0.5, 1.0, 0.5], [0, 0.5, 0.5]]) / 3, atol=1e-15)
    assert f["axis_share"] == [1 / 3, 0.0, 0.0]
    position, radius, pairs = star([direction(80.1, 90), direction(79.9, 90)])  # 9.9 and 10.1 deg from k
    assert fabric(position, pairs)["axis_share"] == [0.0, 0.0, 0.5]


def test_fabric_of_the_regular_lattice_is_exactly_isotropic():
    """n^2 (n - 1) bonds along each axis: <n n> = I / 3 and a third of the bonds on each axis."""
    spec = {"specimen": {"arrangement": "regular", "size": 5 * 2 * R}, "tests": {"in_axis": ["x"], "off_axis_deg": []}}
    (s,), _ = plan_regular(parse_spec(spec))
    np.testing.assert_array_equal(s.fabric["tensor"], np.eye(3) / 3)
    assert s.fabric["axis_share"] == [1 / 3] * 3


def test_fabric_is_in_the_specimen_file(tmp_path):
    spec = {"specimen": {"size": 0.002, "seed": 4, "replicates": 1, "bonding_bias": {"i": 4.0}}}
    path, out = tmp_path / "spec.json", tmp_path / "s.h5"
    path.write_text(json.dumps(spec))
    assert main(["specimen", str(path), "--out", str(out)]) == 0
    with h5py.File(out) as f:
        expected = fabric(f["position"][:], f["bond_pairs"][:])
        np.testing.assert_allclose(f.attrs["fabric_tensor"], expected["tensor"], rtol=1e-15)
        np.testing.assert_allclose(f.attrs["fabric_axis_share"], expected["axis_share"], rtol=1e-15)
        assert f.attrs["fabric_tensor"][0, 0] > 0.4   # the bias along i shows


def test_studies_that_differ_in_bias_share_one_compaction(monkeypatch):
    import orthodem.service.study.specimens as specimens

    calls = []
    real = specimens.compact_specimens
    monkeypatch.setattr(specimens, "compact_specimens", lambda *a, **k: calls.append(a[4]) or real(*a, **k))
    cache: dict = {}
    plain = parse_spec({"specimen": {"size": 0.0015, "replicates": 2}, "tests": {"in_axis": ["x"], "off_axis_deg": []}})
    biased = parse_spec({"specimen": {"size": 0.0015, "replicates": 2, "bonding_bias": {"j": 3.0}},
                         "tests": {"in_axis": ["x"], "off_axis_deg": []}})
    a, _ = plan_packed(plain, packings=cache)
    b, _ = plan_packed(biased, packings=cache)
    assert calls == [[1, 2]]                                 # one batch of both replicates, shared
    for sa, sb in zip(a, b):
        np.testing.assert_array_equal(sa.position, sb.position)
        assert len(sa.bond_pairs) == len(sb.bond_pairs)
        assert sb.fabric["tensor"][1][1] > sa.fabric["tensor"][1][1]

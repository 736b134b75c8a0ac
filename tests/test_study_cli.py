"""The study driver and CLI end to end: contract names, files, exit codes."""

import json

import h5py
import numpy as np
import pytest

from orthodem.paper import PAPER_RADIUS
from orthodem.schemas.spec import SpecError, StudySpec, parse_spec
from orthodem.service.cli import main
from orthodem.service.study.analysis import hankinson, nrmse, relative_error

R = PAPER_RADIUS
RTOL = 5e-3
EXACT_RTOL = 1e-4   # rigid plates on a lattice: eq. 2 exactly, up to the certificate's tolerance
SMALL_REGULAR = {
    "name": "small regular",
    "specimen": {"arrangement": "regular", "size": 6 * 2 * R, "element_radius": R},
    "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [], "strain": 0.05},
    "solver": {"device": "cpu"},
}


def _write(tmp_path, spec, name="spec.json"):
    p = tmp_path / name
    p.write_text(json.dumps(spec))
    return str(p)


def test_run_regular_in_axis_writes_result_and_h5(tmp_path, capsys):
    out, h5 = tmp_path / "result.json", tmp_path / "result.h5"
    assert main(["run", _write(tmp_path, SMALL_REGULAR), "--out", str(out), "--h5", str(h5), "--quiet"]) == 0
    result = json.loads(out.read_text())
    e = {a: result["in_axis"][a]["E"] for a in "xyz"}
    # rigid plates: the lattice's closed form (eq. 2) exactly, at the test strain and at the small strain
    np.testing.assert_allclose([e["x"], e["y"], e["z"]], np.array([1e8, 5e6, 1e6]) * np.pi / 4, rtol=EXACT_RTOL)
    small = [result["in_axis"][a]["E_small_strain"] for a in "xyz"]
    np.testing.assert_allclose(small, np.array([1e8, 5e6, 1e6]) * np.pi / 4, rtol=EXACT_RTOL)
    # along X at 5 % the lattice carries 6.7 x its G_ik: past the microbuckling stress, said once
    assert len(result["warnings"]) == 1 and "microbuckling" in result["warnings"][0]
    printed = capsys.readouterr()
    assert printed.err.count("warning: ") == 1 and "warning: " not in printed.out   # once, on stderr
    assert result["anisotropy"]["Ei_Ej"] == pytest.approx(20, rel=RTOL)
    assert result["anisotropy"]["Ei_Ek"] == pytest.approx(100, rel=RTOL)
    assert "off_axis" not in result or result["off_axis"] is None
    lattice_fabric = {"tensor": (np.eye(3) / 3).tolist(), "axis_share": [1 / 3] * 3}  # a third of the bonds per axis
    assert result["specimens"] == [{"replicate": 0, "elements": 216, "bonds": 540, "volume_fraction": pytest.approx(np.pi / 6),
                                    "coordination": 5.0, "reattached_bonds": 0, "fabric": lattice_fabric}]
    run = result["runs"][0]
    for key in ("test", "axis", "angle_deg", "replicate", "E", "force", "strain", "steps", "kinetic_to_elastic", "converged"):
        assert key in run
    assert [r["strain_level"] for r in result["runs"]] == ["test"] * 3 + ["small"] * 3
    cert = run["certificate"]
    assert cert["converged"] and cert["reason"] is None
    assert cert["kinetic_to_elastic"] <= 1e-6 and cert["residual"] <= 1e-3 and cert["e_change"] <= 1e-4
    assert result["timing"]["device"] == "cpu" and result["timing"]["bond_steps_per_s"] > 0
    with h5py.File(h5) as f:
        assert json.loads(f.attrs["result"])["in_axis"]["x"]["E"] == result["in_axis"]["x"]["E"]
        g = f["specimens/0"]
        assert g["position"].shape == (216, 3) and g["bond_pairs"].shape == (540, 2)
        assert set(g) == {"position", "radius", "bond_pairs", "bond_radius", "bond_young_modulus"}
        assert sorted(f["runs"]) == [str(k) for k in range(6)]     # one run group each, in run order
        assert f["runs/0/force"].shape == f["runs/0/strain"].shape
    assert "E_x" in printed.out


def test_regular_off_axis_study_reports_hankinson_and_nrmse(tmp_path):
    spec = dict(SMALL_REGULAR, tests={"in_axis": [], "off_axis_deg": [0, 45, 90], "strain": 0.05},
                solver={"device": "cpu"})
    out = tmp_path / "r.json"
    assert main(["run", _write(tmp_path, spec), "--out", str(out), "--quiet"]) == 0
    off = json.loads(out.read_text())["off_axis"]
    assert off["angles_deg"] == [0, 45, 90]
    e0, e90 = off["E"][0], off["E"][2]
    assert e0 == pytest.approx(1e8 * np.pi / 4, rel=RTOL) and e90 == pytest.approx(5e6 * np.pi / 4, rel=RTOL)
    assert off["E_hankinson"][1] == pytest.approx(2 * e0 * e90 / (e0 + e90))
    assert off["relative_error"][1] == pytest.approx(off["E"][1] / off["E_hankinson"][1] - 1)
    assert off["nrmse"] == pytest.approx(abs(off["E"][1] - off["E_hankinson"][1]) / (e0 - min(off["E"])))


def test_specimen_command_writes_the_contract_layout(tmp_path):
    out = tmp_path / "s.h5"
    assert main(["specimen", _write(tmp_path, SMALL_REGULAR), "--out", str(out)]) == 0
    with h5py.File(out) as f:
        assert f["position"].shape == (216, 3)
        np.testing.assert_allclose(np.unique(f["bond_young_modulus"][:]), [1e6, 5e6, 1e8])
        np.testing.assert_allclose(f["bond_radius"][:], R)
        for key in ("arrangement", "seed", "volume_fraction", "coordination", "spec"):
            assert key in f.attrs
        np.testing.assert_array_equal(f.attrs["fabric_tensor"], np.eye(3) / 3)
        np.testing.assert_array_equal(f.attrs["fabric_axis_share"], [1 / 3] * 3)
        assert StudySpec.model_validate_json(f.attrs["spec"]).specimen.arrangement == "regular"


@pytest.mark.parametrize("patch, field", [
    ({"specimen": {"element_radius": -1.0}}, "specimen.element_radius must be > 0"),
    ({"specimen": {"radius_spread": 0.9}}, "specimen.radius_spread must be <= 0.8"),
    ({"specimen": {"volume_fraction": 0.8}}, "specimen.volume_fraction must be <= 0.74"),
    ({"specimen": {"volume_fraction": 0.0}}, "specimen.volume_fraction must be > 0"),
    ({"bonds": {"law": "cubic"}}, "bonds.law"),
    ({"tests": {"in_axis": [], "off_axis_deg": []}}, "tests.in_axis and tests.off_axis_deg must not both be empty"),
    ({"tests": {"off_axis_deg": [95]}}, "tests.off_axis_deg.0 must be <= 90"),
    ({"specimen": {"colour": "red"}}, "specimen.colour is not a known field"),
    ({"bonds": {"young_modulus": {"i": float("nan")}}}, "bonds.young_modulus.i must be a finite number"),
    ({"specimen": {"seed": "one"}}, "specimen.seed"),
])
def test_bad_specs_exit_2_naming_the_field(tmp_path, capsys, patch, field):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(patch))
    assert main(["run", str(path), "--quiet"]) == 2
    assert field in capsys.readouterr().err


@pytest.mark.parametrize("fields, message", [
    ('{"mass_damping_adaptve": false}', "solver.mass_damping_adaptve is not a known field"),
    ('{"mass_damping": -1}', "solver.mass_damping must be >= 0"),
    ("[1]", "must be a JSON object of solver fields"),
    ("{mass", "not JSON"),
])
def test_bench_sweep_solver_is_checked_before_work(capsys, fields, message):
    """A bad ``--sweep-solver`` exits 2 naming the field, before any kernel is timed."""
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--device", "cpu", "--sweep", "--sweep-solver", fields])
    assert exc.value.code == 2
    printed = capsys.readouterr()
    assert message in printed.err and "bond-steps" not in printed.out


def test_element_limit_is_refused_before_work():
    with pytest.raises(SpecError, match="more than the limit of 1000"):
        parse_spec({}, max_elements=1000)


def test_empty_spec_is_the_papers_packed_on_off_study():
    s = parse_spec({})
    assert s.specimen.arrangement == "packed" and s.bonds.law == "on_off" and s.specimen.replicates == 10
    assert (s.bonds.young_modulus.i, s.bonds.young_modulus.j, s.bonds.young_modulus.k) == (1e8, 5e6, 1e6)
    assert s.tests.off_axis_deg == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]
    assert 11000 < s.specimen.estimated_elements() < 12000


def test_analysis_formulas_by_hand():
    assert hankinson([0, 90], 10.0, 2.0).tolist() == [10.0, 2.0]
    assert hankinson([45], 10.0, 2.0)[0] == pytest.approx(2 * 10 * 2 / 12)
    assert relative_error([11.0], [10.0])[0] == pytest.approx(0.1)
    # eq. 12 as printed: sqrt(sum d^2) / (n (max - min)), inner angles only
    assert nrmse([0, 30, 60, 90], [10, 6, 3, 2], [10, 5, 4, 2]) == pytest.approx(np.sqrt(2) / (2 * 8))


def test_vtk_files_read_back(tmp_path):
    import meshio

    spec = dict(SMALL_REGULAR, tests={"in_axis": ["x"], "off_axis_deg": [], "strain": 0.05})
    assert main(["run", _write(tmp_path, spec), "--vtk", str(tmp_path / "run"), "--quiet"]) == 0
    mesh = meshio.read(tmp_path / "run_0.vtu")
    assert mesh.points.shape == (216, 3)
    lines = dict(mesh.cells_dict)["line"]
    assert lines.shape == (540, 2)
    disp = mesh.point_data["displacement"]
    # compressed along X by the moving (upper) plate: displacement falls with x
    assert np.corrcoef(mesh.points[:, 0], disp[:, 0])[0, 1] < -0.9
    k = list(mesh.cells_dict).index("line")
    force = mesh.cell_data["axial_force"][k]
    along_x = np.abs(mesh.points[lines[:, 1], 0] - mesh.points[lines[:, 0], 0]) > 1e-4
    assert np.all(force[along_x] < 0)          # compressed bonds along the load
    np.testing.assert_allclose(np.unique(mesh.cell_data["young_modulus"][k]), [1e6, 5e6, 1e8])


def test_packed_specimen_command(tmp_path):
    spec = {"specimen": {"size": 0.002, "seed": 4, "replicates": 3}, "bonds": {"law": "spherical"}}
    out = tmp_path / "p.h5"
    assert main(["specimen", _write(tmp_path, spec), "--out", str(out), "--replicate", "2"]) == 0
    from orthodem.kernels.packing import pack_specimen
    from orthodem.service.study.driver import resolve_device
    # a packing is reproducible on one device: the command packed on the spec's (auto: a GPU where there is one)
    ref = pack_specimen(0.002, R, 0.05, 0.654, 4.53, seed=6, device=resolve_device("auto"))
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["position"][:], ref.position)
        assert f.attrs["seed"] == 6
        e = f["bond_young_modulus"][:]
        assert 1e6 <= e.min() and e.max() <= np.linalg.norm([1e8, 5e6, 1e6])  # eq. 7 peaks at |E_b|
    assert main(["specimen", _write(tmp_path, spec), "--out", str(out), "--replicate", "3"]) == 2


def test_orthotropic_fit_recovers_the_shear_modulus():
    from orthodem.service.study.analysis import orthotropic_fit

    e_i, e_j, g, nu = 80e6, 4e6, 2.5e6, 0.1
    a = np.deg2rad(np.arange(0, 91, 10))
    exact = 1 / (np.cos(a) ** 4 / e_i + np.sin(a) ** 4 / e_j + (1 / g - 2 * nu / e_i) * np.sin(a) ** 2 * np.cos(a) ** 2)
    fit = orthotropic_fit(np.arange(0, 91, 10), exact, nu)
    assert fit["G"] == pytest.approx(g, rel=1e-10)
    assert fit["rmse"] < 1e-6 * e_j


def test_off_axis_without_inner_angles_is_strict_json_with_reasons(tmp_path, capsys):
    """Issue 14, item 1: 0 and 90 deg alone leave eq. (12) and the orthotropic fit undefined:
    null with a reason, and the result file is strict JSON (it held NaN)."""
    spec = dict(SMALL_REGULAR, specimen={"arrangement": "regular", "size": 4 * 2 * R, "element_radius": R},
                tests={"in_axis": ["x"], "off_axis_deg": [0, 90]}, solver={"device": "cpu", "time_step": "power"})
    out = tmp_path / "r.json"
    assert main(["run", _write(tmp_path, spec), "--out", str(out), "--quiet"]) == 0
    result = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in the result"))
    off = result["off_axis"]
    assert off["nrmse"] is None and off["nrmse_reason"] == "needs inner angles strictly between 0 and 90 deg"
    assert off["orthotropic_fit"]["G"] is None and "inner angles" in off["orthotropic_fit"]["reason"]
    assert off["E_hankinson"] == pytest.approx(off["E"])       # eq. 11 meets both ends
    assert [w for w in result["warnings"] if "microbuckling" not in w] == []   # X at 5 %: 6.7 x G_ik
    table = capsys.readouterr().out
    assert "E_hankinson" in table and "nan" not in table   # what is undefined prints "-"


def test_non_finite_numbers_become_null_and_are_named():
    from orthodem.schemas.result import strip_non_finite

    clean, where = strip_non_finite({"a": [1.0, float("nan")], "b": {"c": float("inf"), "d": "x"}, "e": 2})
    assert clean == {"a": [1.0, None], "b": {"c": None, "d": "x"}, "e": 2}
    assert where == ["a.1", "b.c"]

"""Study sets (``orthodem sweep``): a set equals its studies run alone, packings
are shared, the paper's sweep has the runs the issue lists."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import orthodem.service.study.specimens as specimens
from orthodem.paper import PAPER_RADIUS
from orthodem.schemas.spec import parse_calibration, parse_spec
from orthodem.service.cli import main
from orthodem.service.study.driver import plan_studies, run_studies, run_study
from orthodem.service.study.runners import LocalRunner
from orthodem.service.study.sweep import paper_sweep, parse_set

R = PAPER_RADIUS
REGULAR = {"name": "reg", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
           "tests": {"in_axis": ["x", "z"], "off_axis_deg": [], "strain": 0.01, "small_strain": None},
           "solver": {"device": "cpu", "time_step": "power"}}
PACKED = {"specimen": {"arrangement": "packed", "size": 0.0015, "replicates": 2},
          "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [0, 90], "strain": 0.01, "small_strain": None},
          "solver": {"device": "cpu", "time_step": "power"}}


def test_set_equals_studies_alone_and_shares_packings(monkeypatch):
    specs = [parse_spec(REGULAR), parse_spec(dict(PACKED, name="a", bonds={"law": "hankinson"})),
             parse_spec(dict(PACKED, name="b", bonds={"law": "linear"}))]
    bonded = []
    real = specimens.bond_packing

    def counting(position, *args):
        bonded.append(len(position))
        return real(position, *args)

    fabrics = []
    real_fabric = specimens.fabric

    def counting_fabric(position, *args):
        fabrics.append(len(position))
        return real_fabric(position, *args)

    monkeypatch.setattr(specimens, "bond_packing", counting)
    monkeypatch.setattr(specimens, "fabric", counting_fabric)
    together = run_studies(specs)
    assert len(bonded) == 2  # the two replicates, bonded once: the second packed study reuses both packings
    assert len(fabrics) == 3  # the lattice's and one per packing, whichever study reports it
    for spec, outcome in zip(specs, together):
        alone = run_study(spec).result.json_dict()
        assert [s["fabric"] for s in outcome.result.json_dict()["specimens"]] == [s["fabric"] for s in alone["specimens"]]
        assert [r["E"] for r in outcome.result.json_dict()["runs"]] == pytest.approx([r["E"] for r in alone["runs"]], rel=1e-12)
        assert [r["steps"] for r in outcome.result.json_dict()["runs"]] == [r["steps"] for r in alone["runs"]]


def test_planned_in_threads_as_one_after_another():
    """``plan_studies`` builds the studies' runs in threads: every world's arrays are those of the
    studies planned one after another in one thread, in spec order."""
    specs = [parse_spec(REGULAR)] + [parse_spec(dict(PACKED, name=law, bonds={"law": law}))
                                     for law in ("hankinson", "linear", "on_off", "spherical")]
    threaded = plan_studies(specs, "cpu", lambda f, m: None, None, {})
    cache = {}
    serial = [specimens.plan_regular(s) if s.specimen.arrangement == "regular"
              else specimens.plan_packed(s, "cpu", packings=cache)
              for s in specs]
    for (spec_t, runs_t), (spec_s, runs_s) in zip(threaded, serial):
        assert [s.fabric for s in spec_t] == [s.fabric for s in spec_s]
        assert [(r.test, r.axis, r.angle_deg, r.replicate) for r in runs_t] == \
            [(r.test, r.axis, r.angle_deg, r.replicate) for r in runs_s]
        for a, b in zip(runs_t, runs_s):
            np.testing.assert_array_equal(a.world.position, b.world.position)
            np.testing.assert_array_equal(a.world.bonds.stiff, b.world.bonds.stiff)
            np.testing.assert_array_equal(a.world.bonds.young, b.world.bonds.young)
            np.testing.assert_array_equal(a.world.frame, b.world.frame)


class CountingRunner(LocalRunner):
    """The local runner, counting the worlds it is given."""

    worlds = 0

    def run(self, worlds, *args):
        self.worlds += len(worlds)
        return super().run(worlds, *args)


def test_a_test_asked_twice_is_stepped_once():
    """A packed study's off-axis run at 0 deg is its in-axis run along X (same packing, bonds, frame
    and plate): the runner steps it once, and both runs report that world's reading, the one the
    study reads without the 0 deg run."""
    tests = dict(PACKED["tests"], in_axis=["x", "y"], off_axis_deg=[0, 45])
    counting = CountingRunner("cpu")
    runs = run_studies([parse_spec(dict(PACKED, name="a", tests=tests))], runner=counting)[0].result.json_dict()["runs"]
    assert len(runs) == 2 * 4 and counting.worlds == 2 * 3  # per replicate: x (= 0 deg), y, 45 deg
    without = run_study(parse_spec(dict(PACKED, name="a", tests=dict(tests, off_axis_deg=[45])))).result.json_dict()["runs"]
    for rep in range(2):
        x = next(r for r in runs if r["test"] == "in_axis" and r["axis"] == "x" and r["replicate"] == rep)
        zero = next(r for r in runs if r["test"] == "off_axis" and r["angle_deg"] == 0 and r["replicate"] == rep)
        alone = next(r for r in without if r["test"] == "in_axis" and r["axis"] == "x" and r["replicate"] == rep)
        assert zero["E"] == x["E"] == pytest.approx(alone["E"], rel=1e-12) and zero["steps"] == x["steps"]


def test_a_regular_cut_at_0_deg_is_the_lattice_stepped_once():
    spec = parse_spec(dict(REGULAR, tests=dict(REGULAR["tests"], in_axis=["x"], off_axis_deg=[0, 30])))
    counting = CountingRunner("cpu")
    runs = run_studies([spec], runner=counting)[0].result.json_dict()["runs"]
    assert len(runs) == 3 and counting.worlds == 2
    assert runs[1]["E"] == runs[0]["E"] == pytest.approx(math.pi / 4 * spec.bonds.young_modulus.i, rel=1e-3)  # eq. (2)
    assert runs[2]["E"] < 0.5 * runs[0]["E"]  # the 30 deg cut is another world


def test_paper_sweep_has_every_run_of_the_issue():
    specs = paper_sweep()
    assert len(specs) == 1 + 4 + 4 * 6
    runs = 0
    for s in specs:
        reps = s.specimen.replicates
        runs += reps * (len(s.tests.in_axis) + len(s.tests.off_axis_deg))
    # regular 3 + 10; packed 4 laws x 10 x (3 + 10); anisotropy sweep 6 x 4 laws x 10 x 3
    assert runs == 13 + 520 + 720
    assert sum(s.runs() for s in specs) == 1253                  # the paper reads at 5 % only
    assert sum(s.runs() for s in paper_sweep(small_strain=1e-3)) == 2 * 1253
    sweep = [s for s in specs if s.name.startswith("sweep")]
    assert sorted({s.bonds.young_modulus.i for s in sweep}) == [5e6, 25e6, 50e6, 75e6, 100e6, 125e6]
    assert {(s.bonds.young_modulus.j, s.bonds.young_modulus.k) for s in sweep} == {(5e6, 1e6)}


def test_sweep_cli_writes_results_and_rejects_bad_sets(tmp_path, capsys):
    good = tmp_path / "set.json"
    good.write_text(json.dumps({"name": "two", "studies": [REGULAR, dict(REGULAR, name="reg2")]}))
    out = tmp_path / "out.json"
    assert main(["sweep", str(good), "--out", str(out), "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert [s["spec"]["name"] for s in data["studies"]] == ["reg", "reg2"]
    assert data["timing"]["runs"] == 4
    table = capsys.readouterr().out
    assert "reg2" in table and "nan" not in table       # an axis not tested prints "-", never nan
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"studies": [REGULAR, {"specimen": {"size": -1}}]}))
    assert main(["sweep", str(bad), "--quiet"]) == 2
    assert "studies.1.specimen.size" in capsys.readouterr().err
    with pytest.raises(Exception):
        parse_set({"studies": []})


def test_sweep_cli_sets_the_precision_of_every_study(tmp_path):
    """``--precision float32`` runs every study of the set in float32; its lattice moduli are within
    the rule's 0.1 % of float64's (tests/test_precision.py)."""
    one = dict(REGULAR, tests=dict(REGULAR["tests"], in_axis=["x"]))
    good = tmp_path / "set.json"
    good.write_text(json.dumps({"name": "one", "studies": [one]}))
    moduli = {}
    for precision in ("float64", "float32"):
        out = tmp_path / f"{precision}.json"
        assert main(["sweep", str(good), "--precision", precision, "--out", str(out), "--quiet"]) == 0
        study = json.loads(out.read_text())["studies"][0]
        assert study["spec"]["solver"]["precision"] == precision
        moduli[precision] = study["in_axis"]["x"]["E"]
    assert moduli["float32"] == pytest.approx(moduli["float64"], rel=1e-3)
    assert moduli["float32"] != moduli["float64"]  # two precisions were stepped, not one twice


EXAMPLES = sorted((Path(__file__).parent.parent / "examples").glob("*.json"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_every_example_is_a_valid_study_set_or_calibration_target(path):
    data = json.loads(path.read_text())
    if "studies" in data:
        name, specs = parse_set(data)
        assert name and len(specs) == len(data["studies"])
    elif data.get("kind") == "calibration":
        assert parse_calibration(data).name
    else:
        assert parse_spec(data).name

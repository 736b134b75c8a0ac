"""The Python API (``import orthodem``): dicts, models and files in, typed answers out."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import orthodem
from orthodem.paper import PAPER_RADIUS as R
from orthodem.schemas.spec import SpecError, parse_spec

ROOT = Path(__file__).resolve().parents[1]
RTOL = 5e-3
SMALL = {"name": "api", "specimen": {"arrangement": "regular", "size": 4 * 2 * R},
         "tests": {"in_axis": ["x", "y"], "off_axis_deg": [], "strain": 0.01, "small_strain": None},
         "solver": {"device": "cpu", "time_step": "power"}}


def test_run_takes_a_dict_a_model_or_a_file_and_reports_progress(tmp_path):
    seen = []
    a = orthodem.run(SMALL, progress=lambda f, m: seen.append((f, m)))
    b = orthodem.run(parse_spec(SMALL), progress=False)
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(SMALL))
    c = orthodem.run(path, progress=False)
    assert a.result["in_axis"]["x"]["E"] == pytest.approx(1e8 * np.pi / 4, rel=RTOL)  # eq. 2
    assert a.result["in_axis"]["x"]["E"] == b.result["in_axis"]["x"]["E"] == c.result["in_axis"]["x"]["E"]
    assert seen[0][0] == 0.0 and seen[-1] == (1.0, "done")
    assert isinstance(a, orthodem.Study) and a.model.in_axis["y"].E == a.result["in_axis"]["y"]["E"]
    table = a.table()
    assert list(table["axis"]) == ["x", "y"] and (table["E [Pa]"] > 0).all()
    a.save(json_path=tmp_path / "r.json", h5=tmp_path / "r.h5")
    assert json.loads((tmp_path / "r.json").read_text())["in_axis"]["x"]["E"] == a.result["in_axis"]["x"]["E"]


def test_bad_specs_raise_naming_the_field():
    with pytest.raises(SpecError, match="specimen.element_radius must be > 0"):
        orthodem.run({"specimen": {"element_radius": -1}}, progress=False)
    with pytest.raises(SpecError, match="not found"):
        orthodem.run("no/such/spec.json", progress=False)


def test_sweep_specimen_and_calibrate():
    answer = orthodem.sweep([SMALL, dict(SMALL, name="api 2")], progress=False)
    assert [s.result["spec"]["name"] for s in answer.studies] == ["api", "api 2"]
    assert answer.result["timing"]["runs"] == 4 and len(answer.table()) == 4
    built = orthodem.specimen({"specimen": {"arrangement": "regular", "size": 4 * 2 * R}})
    assert built.result["elements"] == 64 and built.result["bonds"] == 144
    cal = orthodem.calibrate({"specimen": {"arrangement": "regular", "size": 4 * 2 * R},
                              "bonds": {"target": {"E_i": 5e7, "E_j": 5e6, "E_k": 1e6}},
                              "solver": {"device": "cpu", "time_step": "power"}}, progress=False)
    assert cal.reachable and cal.bond_young_modulus["i"] == pytest.approx(5e7 * 4 / np.pi)  # eq. 2


def test_the_example_script_runs():
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "python_api.py")], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    assert "E_x" in run.stdout and "eq. 2" in run.stdout


def test_a_study_shows_itself_briefly_in_a_notebook():
    """``repr`` is one line, not the whole result; the HTML view labels its display unit; the
    constants table keeps SI units and names them (eq. 2: E_i = E_bi pi/4)."""
    import math

    study = orthodem.run({"specimen": {"arrangement": "regular", "size": 4 * 2 * 2.381e-4},
                          "tests": {"constants": True, "strain": 0.01}, "solver": {"device": "cpu"}}, progress=False)
    text = repr(study)
    assert text.startswith("Study(") and "\n" not in text and len(text) < 200 and "E_x = 78.54 MPa" in text
    page = study._repr_html_()
    assert "<table>" in page and "78.54 MPa" in page and "nu_ij" in page
    rows = {r["name"]: r for r in study.constants_rows()}
    assert rows["E_i"]["unit"] == "Pa" and rows["nu_ij"]["unit"] == "1"
    assert rows["E_i"]["value"] == pytest.approx(1e8 * math.pi / 4, rel=2e-3)

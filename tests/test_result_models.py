"""Every kind of result (a study, a set, a calibration, a search) is built by the strict models: it
validates against them, every key it carries is declared, and a key that is not is refused; the
JSON Schema and the reference pages of the docs are generated from the same models."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pydantic import ValidationError

import orthodem
from orthodem.schemas.result import CalibrationResult, SetResult, StudyResult
from orthodem.service import reference
from orthodem.service.cli import main

R = 2.381e-4
LATTICE = {"specimen": {"arrangement": "regular", "size": 4 * 2 * R}, "solver": {"device": "cpu"}}
FEW = {"in_axis": ["x", "y", "z"], "off_axis_deg": [], "small_strain": None, "strain": 0.01}


def _strict(model, data: dict) -> None:
    """``data`` validates; with a key no model declares, at the top and deep down, it is refused."""
    model.model_validate(data)
    with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
        model.model_validate({**data, "undeclared": 1})
    runs = data.get("runs") or (data.get("study") or {}).get("runs")
    if runs:
        deep = json.loads(json.dumps(data))
        (deep.get("runs") or deep["study"]["runs"])[0]["undeclared"] = 1
        with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
            model.model_validate(deep)


@pytest.fixture(scope="module")
def study():
    return orthodem.run({**LATTICE, "tests": {"constants": True, "strain": 0.01, "small_strain": 0.001,
                                              "off_axis": {"planes": ["ij"], "angles_deg": [0, 45, 90]}}},
                        progress=False)


def test_a_study_result_is_strict(study):
    _strict(StudyResult, study.result)
    assert isinstance(study.model, StudyResult)
    e_b = 1.0e8 * math.pi / 4  # eq. (2): the lattice's E_x is E_bi pi/4
    assert study.model.in_axis["x"].E == pytest.approx(e_b, rel=2e-3)
    assert study.model.constants.E_i == study.result["constants"]["E_i"]
    assert len(study.result["compliance"]) == 6 and study.result["positive_definite"] is True


def test_a_set_result_is_strict():
    both = orthodem.sweep([{**LATTICE, "name": "a", "tests": FEW},
                           {**LATTICE, "name": "b", "tests": FEW, "bonds": {"young_modulus": {"i": 2e8}}}],
                          progress=False)
    _strict(SetResult, both.result)
    a, b = (s.result["in_axis"]["x"]["E"] for s in both.studies)
    assert b / a == pytest.approx(2.0, rel=1e-3)  # E_x follows E_bi


def test_a_calibration_result_is_strict():
    cal = orthodem.calibrate({**LATTICE, "bonds": {"target": {"E_i": 5e7, "E_j": 5e6, "E_k": 1e6}},
                              "tests": {"strain": 0.01}}, progress=False)
    _strict(CalibrationResult, cal.result)
    assert cal.reachable and cal.bond_young_modulus["i"] == pytest.approx(5e7 * 4 / math.pi)


def test_a_search_result_is_strict():
    target = {**LATTICE, "bonds": {"target": {"Ei_Ej": 4.0}, "young_modulus": {"i": 1e7, "j": 1e7, "k": 1e6}},
              "tests": {**FEW, "strain": 5e-4}, "tolerance": 0.05,
              "search": {"parameters": ["young_modulus.i"], "popsize": 4, "budget": 4}}
    found = orthodem.calibrate(target, progress=False)
    _strict(CalibrationResult, found.result)
    assert found.result["history"][0]["generation"] == 1 and found.result["study"]["runs"]
    StudyResult.model_validate(found.result["study"])


def test_the_openapi_document_describes_the_whole_result(tmp_path):
    from fastapi.testclient import TestClient

    from orthodem.service.api.app import create_app
    from orthodem.service.settings import Settings

    with TestClient(create_app(Settings(data_dir=tmp_path, workers=0))) as client:
        schemas = client.get("/openapi.json").json()["components"]["schemas"]
    run = schemas["RunRecord"]
    assert run.get("additionalProperties") is False
    assert {"certificate", "precision", "rigid_work_share", "status"} <= set(run["properties"])
    assert "[Pa]" in run["properties"]["E"]["description"]


def test_the_schema_command_writes_every_schema(tmp_path):
    assert main(["schema", "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"{n}.schema.json" for n in [*reference.SPECS, *reference.RESULTS])
    result = json.loads((tmp_path / "study-result.schema.json").read_text())
    assert result["additionalProperties"] is False and "runs" in result["required"]


def test_the_reference_pages_in_the_docs_are_generated_from_the_models():
    """``orthodem schema --docs docs/reference`` regenerates them: run it after changing a model."""
    folder = Path(__file__).resolve().parents[1] / "docs" / "reference"
    for name, text in reference.reference_pages().items():
        assert (folder / name).read_text() == text, f"docs/reference/{name} is stale"


def test_every_warning_has_a_stable_code_and_a_page_that_explains_it(study):
    """``warning_details`` is formed from ``warnings`` (one each, in order), every code's anchor is a
    section of docs/guides/warnings.md, and a stored result's details are formed anew on reading."""
    import re

    from orthodem.schemas.result import WARNING_KINDS, warning_detail

    details = study.result["warning_details"]
    assert [d["message"] for d in details] == study.result["warnings"] and details
    page = (Path(__file__).resolve().parents[1] / "docs" / "guides" / "warnings.md").read_text()
    anchors = {re.sub(r"[^a-z0-9 -]", "", h.lower()).strip().replace(" ", "-")
               for h in re.findall(r"^## (.+)$", page, flags=re.M)}
    assert {code for code, _ in WARNING_KINDS} <= anchors
    samples = {"3 of 9 runs did not give a certified reading (buckled, step budget exhausted): ...": "buckled",
               "3 of 9 runs did not give a certified reading (step budget exhausted): ...": "unconverged",
               "2 run(s) did not certify in float32 and were re-run in float64 (solver.precision 'auto')": "precision",
               "off_axis.nrmse was not a finite number: reported as null": "non-finite",
               "something new": "other"}
    assert {m: warning_detail(m).code for m in samples} == samples
    stored = {**study.result, "warning_details": [{"code": "stale", "message": "x", "doc": "y"}]}
    assert StudyResult.model_validate(stored).warning_details == StudyResult.model_validate(study.result).warning_details

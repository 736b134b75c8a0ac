"""Every constant a target (the issue on a real wood, item 1): dimensionless shear targets
G_ab / E_i, per-target tolerances, and the Cauchy ratios of every tensor."""

import numpy as np
import pytest

import orthodem
from orthodem.paper import PAPER_RADIUS as R
from orthodem.schemas.result import RunRecord, StudyResult
from orthodem.schemas.spec import SpecError, parse_calibration, target_tests
from orthodem.service.study.constants import cauchy_ratios, compliance_matrix
from orthodem.service.study.search import readings, within


def test_an_isotropic_solid_with_poisson_a_quarter_meets_the_cauchy_relations():
    """lambda / mu = 2 nu / (1 - 2 nu) = 1 at nu = 1/4: every Cauchy ratio is 1; at nu = 0.3, 1.5."""
    for nu, expected in ((0.25, 1.0), (0.3, 1.5)):
        e, g = 1.0e9, 1.0e9 / (2 * (1 + nu))
        s = compliance_matrix({a: e for a in "ijk"}, {k: nu for k in ("ij", "ik", "jk", "ji", "ki", "kj")},
                              {p: g for p in ("ij", "ik", "jk")})
        assert cauchy_ratios(s) == pytest.approx({"jk": expected, "ik": expected, "ij": expected}, rel=1e-12)


def test_a_lattice_reports_its_cauchy_ratios():
    """Bonds along the axes carry no lateral coupling (nu = 0, so C_12 = 0) while bending gives a
    shear stiffness: every Cauchy ratio of the regular lattice is 0, far from a central-force network's 1."""
    study = orthodem.run({"specimen": {"arrangement": "regular", "size": 4 * 2 * R},
                          "tests": {"constants": True, "strain": 0.01}, "solver": {"device": "cpu"}}, progress=False)
    ratios = study.result["cauchy_ratios"]
    assert set(ratios) == {"ij", "ik", "jk"} and max(abs(v) for v in ratios.values()) < 1e-9


def test_shear_ratio_targets_are_read_from_the_shear_and_the_load_along_i():
    assert target_tests("Gij_Ei") == (["x"], ["ij"]) and target_tests("Gjk_Ei") == (["x"], ["jk"])
    runs = [RunRecord.model_construct(test="in_axis", axis="x", replicate=r, strain_level="test", E=e, converged=True,
                                      poisson={"y": None, "z": None}, plane=None) for r, e in ((0, 4.0), (1, 6.0))]
    runs += [RunRecord.model_construct(test="shear", axis="x", replicate=r, strain_level="test", E=g, converged=True,
                                       poisson={}, plane="ij") for r, g in ((0, 1.0), (1, 2.0))]
    mean, std = readings(StudyResult.model_construct(runs=runs), ["Gij_Ei"])
    assert mean["Gij_Ei"] == pytest.approx(1.5 / 5.0)                      # the ratio of the means
    assert std["Gij_Ei"] == pytest.approx(np.std([1.0 / 4.0, 2.0 / 6.0], ddof=1))  # of the replicates' ratios


BASE = {"specimen": {"arrangement": "regular", "size": 4 * 2 * R}, "solver": {"device": "cpu"}}


def test_per_target_tolerances_judge_each_target():
    cal = parse_calibration({**BASE, "bonds": {"target": {"Ei_Ej": 10.0, "Gij_Ei": 0.05}},
                             "tests": {"in_axis": ["x", "y"], "off_axis_deg": [], "shear": ["ij"]}, "tolerance": 0.01,
                             "search": {"tolerances": {"Gij_Ei": 0.2}}})
    assert within(cal, {"Ei_Ej": 10.05, "Gij_Ei": 0.055})           # 0.5 % and 10 %: within 1 % and 20 %
    assert not within(cal, {"Ei_Ej": 10.5, "Gij_Ei": 0.05})         # 5 % is beyond the default 1 %


@pytest.mark.parametrize("patch, message", [
    ({"bonds": {"target": {"Gij_Ei": 0.05}}, "tests": {"in_axis": ["x"], "off_axis_deg": []}},
     "bonds.target.Gij_Ei needs a direct shear test: tests.shear must include 'ij'"),
    ({"bonds": {"target": {"Gij_Ei": 0.05}}, "tests": {"in_axis": ["x"], "off_axis_deg": [], "shear": ["ij"]},
      "search": {"tolerances": {"E_i": 0.1}}}, "search.tolerances.E_i is the tolerance of no target"),
    ({"bonds": {"target": {"Gij_Ei": 0.05}}, "tests": {"in_axis": ["x"], "off_axis_deg": [], "shear": ["ij"]},
      "search": {"tolerances": {"Gij_Ei": 2.0}}}, "search.tolerances.Gij_Ei must be <= 1"),
    ({"bonds": {"target": {"Gij_Ei": -1.0}}, "tests": {"shear": ["ij"]}}, "bonds.target.Gij_Ei must be > 0"),
])
def test_bad_shear_targets_and_tolerances_are_refused_naming_the_field(patch, message):
    with pytest.raises(SpecError) as exc:
        parse_calibration({**BASE, "search": {}, **patch})
    assert any(m.startswith(message) for m in exc.value.messages), exc.value.messages


def test_a_search_answer_is_judged_on_packings_it_never_saw():
    """``validation``: the best candidate on 3 fresh packings (seeds 1 + 1000 on, the search read 1 and
    2); its readings are those of a study of that candidate on those seeds run apart; std of the mean
    is std / sqrt(3); the answer's ``reachable`` is the fresh packings' verdict."""
    import math

    from orthodem.service.study import calibrate, run_study
    from orthodem.service.study.search import candidate_spec
    from tests.test_search import packed_search

    data = packed_search(validation={"replicates": 3, "seed_offset": 1000})
    answer = calibrate(data).json_dict()
    v = answer["validation"]
    assert v["seeds"] == [1001, 1002, 1003] and not set(v["seeds"]) & {1, 2}
    assert answer["reachable"] == v["within_tolerance"]
    cal = parse_calibration(data)
    spec = candidate_spec(cal, answer["parameters"], cal.tests, answer["scale"])
    spec = spec.model_copy(update={"specimen": spec.specimen.model_copy(update={"seed": 1001, "replicates": 3})})
    alone = run_study(spec).result.json_dict()
    e = {a: alone["in_axis"][a]["E"] for a in "xyz"}
    assert v["achieved"]["Ei_Ej"] == pytest.approx(e["x"] / e["y"], rel=1e-12)
    assert v["achieved"]["Ei_Ek"] == pytest.approx(e["x"] / e["z"], rel=1e-12)
    per = {}                                    # each fresh packing's moduli, from the study run apart
    for r in alone["runs"]:
        if r["test"] == "in_axis" and r["strain_level"] == "test" and r["converged"]:
            per.setdefault(r["replicate"], {})[r["axis"]] = r["E"]
    for name, b in (("Ei_Ej", "y"), ("Ei_Ek", "z")):
        ratios = [p["x"] / p[b] for p in per.values() if "x" in p and b in p]
        assert v["std"][name] == pytest.approx(np.std(ratios, ddof=1), rel=1e-9)
        assert v["std_of_mean"][name] == pytest.approx(np.std(ratios, ddof=1) / math.sqrt(len(ratios)), rel=1e-9)
        assert v["residuals"][name] == pytest.approx(v["achieved"][name] / data["bonds"]["target"][name] - 1)


def test_fresh_packings_must_not_be_searched_ones():
    with pytest.raises(SpecError, match="search.validation.seed_offset must be >= specimen.replicates"):
        parse_calibration({"specimen": {"size": 0.002, "replicates": 3}, "bonds": {"target": {"Ei_Ej": 2.0}},
                           "tests": {"in_axis": ["x", "y"], "off_axis_deg": []},
                           "search": {"validation": {"seed_offset": 2}}})

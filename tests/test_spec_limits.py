"""Every field's range is what the physics and the kernels can take (issue 14, item 4).

Three kinds of tests: values beyond a bound are refused naming the field and
the rule; the corners of the accepted ranges run to a finite, converged
modulus (so a bound is not tighter than it claims); and a run whose reading is
not a modulus (the 3-per-side lattice, which the validator now refuses, built
here behind its back) is reported as not converged with E null, never E = 0.
"""

import json
import math

import numpy as np
import pytest

from orthodem.paper import PAPER_RADIUS as R
from orthodem.schemas.spec import SpecError, parse_spec
from orthodem.service.study.driver import run_study

TINY = {"specimen": {"arrangement": "regular", "size": 5 * 2 * R, "element_radius": R},
        "tests": {"in_axis": ["x"], "off_axis_deg": []}, "solver": {"device": "cpu", "time_step": "power"}}


def merged(patch: dict, base: dict = TINY) -> dict:
    out = json.loads(json.dumps(base))
    for section, fields in patch.items():
        out[section] = {**out.get(section, {}), **fields} if isinstance(fields, dict) else fields
    return out


@pytest.mark.parametrize("patch, message", [
    ({"specimen": {"size": 3 * 2 * R}}, "specimen.size must hold at least 4 elements per side for a regular"),
    ({"specimen": {"arrangement": "packed", "size": 5 * R}}, "specimen.size must hold at least 3 elements per side for a packed"),
    ({"specimen": {"element_radius": 1e-7, "size": 1e-6}}, "specimen.element_radius must be >= 1e-06"),
    ({"specimen": {"density": 1e-3}}, "specimen.density must be >= 0.01"),
    ({"specimen": {"density": 1e10}}, "specimen.density must be <= 1e+09"),
    ({"specimen": {"radius_spread": 0.9}}, "specimen.radius_spread must be <= 0.8"),
    ({"specimen": {"volume_fraction": 0.2}}, "specimen.volume_fraction must be >= 0.5"),
    ({"specimen": {"coordination": 2}}, "specimen.coordination must be >= 2.5"),
    ({"specimen": {"seed": 2**64}}, "specimen.seed must be <= 4294967295"),
    ({"bonds": {"young_modulus": {"i": 1e14}}}, "bonds.young_modulus.i must be <= 1e+13"),
    ({"bonds": {"young_modulus": {"i": 1e13, "j": 1e6, "k": 1e6}}}, "bonds.young_modulus: the largest over the smallest must be <= 1e+06"),
    ({"bonds": {"radius_ratio": 0.01}}, "bonds.radius_ratio must be >= 0.1"),
    ({"bonds": {"model": "timoshenko", "shear_coefficient": 1e-9}}, "bonds.shear_coefficient must be >= 0.1"),
    ({"tests": {"in_axis": ["x", "y", "z"] * 5}}, "tests.in_axis must have at most 12 items"),
    ({"tests": {"off_axis_deg": [k / 10 for k in range(200)]}}, "tests.off_axis_deg must have at most 91 items"),
    ({"tests": {"strain": 1e-9}}, "tests.strain must be >= 1e-06"),
    ({"tests": {"strain": 1e-4}, "solver": {"precision": "float32"}}, "tests.strain must be >= 0.001 with solver.precision float32"),
    ({"solver": {"safety": 1e-3}}, "solver.safety must be >= 0.1"),
    ({"solver": {"tolerance": 1e-300}}, "solver.tolerance must be >= 1e-12"),
    ({"solver": {"tolerance": 0.5}}, "solver.tolerance must be <= 0.01"),
    ({"solver": {"check_every": 1}}, "solver.check_every must be >= 10"),
    ({"solver": {"max_steps": 3_000_000_000}}, "solver.max_steps must be <= 100000000"),
    ({"solver": {"max_steps": 90_000_000, "check_every": 50}}, "solver.max_steps / solver.check_every must be <= 1000000"),
    ({"solver": {"mass_damping": 2}}, "solver.mass_damping must be <= 1 with time_step 'power'"),
    ({"solver": {"damping": 0, "mass_damping": 0}}, "must not all be 0"),
    ({"solver": {"device": "cuda:123456789"}}, "solver.device must match"),
    ({"solver": {"start": "sideways"}}, "solver.start Input should be 'affine' or 'ramp'"),
    ({"solver": {"precision": "float32"}, "bonds": {"young_modulus": {"i": 1e9, "j": 1e9, "k": 1e9}},
      "specimen": {"element_radius": 1e-6, "size": 1e-5, "density": 1e-2}}, "with solver.precision float32"),
    ({"name": "n" * 201}, "name must be at most 200 characters"),
])
def test_beyond_a_bound_is_refused_naming_the_field_and_rule(patch, message):
    with pytest.raises(SpecError) as err:
        parse_spec(merged(patch))
    assert any(message in m for m in err.value.messages), err.value.messages


def test_negative_numbers_keep_the_plain_sign_rule():
    with pytest.raises(SpecError, match=r"^specimen.element_radius must be > 0$"):
        parse_spec(merged({"specimen": {"element_radius": -0.001}}))


def test_job_size_is_bounded_in_all_runs():
    # 100 replicates x (3 in-axis + 91 angles) x 2 (each also read at the default small strain)
    spec = merged({"specimen": {"arrangement": "packed", "size": 0.004, "replicates": 100},
                   "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": list(range(0, 91))}})
    with pytest.raises(SpecError, match=r"the job's 18800 runs hold about \d+ elements in all, more than the limit of 1000000"):
        parse_spec(spec, max_elements=2_000_000, max_job_elements=1_000_000)
    assert parse_spec(spec, max_elements=2_000_000).runs() == 18800   # without the job limit it is accepted


def test_the_run_count_is_the_planners():
    """Every plane's angles, the shear tests and the small-strain reads count (they were left out)."""
    from orthodem.service.study.specimens import plan_regular

    tests = {"in_axis": ["x"], "off_axis_deg": [0, 30], "shear": ["ij", "jk"],
             "off_axis": {"planes": ["ik", "jk"], "angles_deg": [10, 20, 30]}}
    spec = parse_spec(merged({"specimen": {"arrangement": "regular", "size": 0.002}, "tests": tests}))
    assert spec.runs() == (1 + 2 + 3 + 3) * 2 + 2 == len(plan_regular(spec)[1])
    spec = parse_spec(merged({"specimen": {"arrangement": "regular", "size": 0.002},
                              "tests": dict(tests, small_strain=None)}))
    assert spec.runs() == 1 + 2 + 3 + 3 + 2 == len(plan_regular(spec)[1])


CORNERS = [(p, r, d, e) for p in ("float64", "float32") for r in (1e-6, 1.0) for d in (1e-2, 1e9)
           for e in (1.0, 1e13) if p == "float64" or e / (d * r * r) <= 1e17]


@pytest.mark.parametrize("precision, radius, density, modulus", CORNERS)
def test_corners_of_the_accepted_ranges_read_the_lattice_modulus(precision, radius, density, modulus):
    """E_x of an in-axis lattice is E_b pi / 4 (method.md §4.1) at every corner of radius, density
    and modulus that validates, in both precisions: the bounds hold what they let in."""
    spec = parse_spec(merged({"specimen": {"size": 5 * 2 * radius, "element_radius": radius, "density": density},
                              "bonds": {"young_modulus": {"i": modulus, "j": modulus, "k": modulus}},
                              "solver": {"precision": precision}}))
    run = run_study(spec).result.json_dict()["runs"][0]
    assert run["converged"] and run["E"] == pytest.approx(modulus * np.pi / 4, rel=2e-3)


@pytest.mark.parametrize("patch", [
    {"tests": {"strain": 1e-6}}, {"tests": {"strain": 0.1}},
    {"solver": {"tolerance": 1e-12}}, {"solver": {"safety": 1.0, "time_step": "bound"}},
    {"solver": {"mass_damping": 1.0}}, {"solver": {"mass_damping": 10.0, "time_step": "bound"}},
    {"bonds": {"young_modulus": {"i": 1e12, "j": 1e6, "k": 1e6}}},
])
def test_edges_of_the_solver_and_test_ranges_converge(patch):
    spec = parse_spec(merged(patch))
    run = run_study(spec).result.json_dict()["runs"][0]
    assert run["converged"] and math.isfinite(run["E"]) and run["E"] > 0


def test_a_lattice_too_small_to_read_is_not_reported_as_a_converged_modulus():
    """3 per side: one layer out of plate contact; the kernels read E = 0 ``converged`` (in-axis) and a
    strain of 1.72 at 90 deg. The study reports no modulus, not converged, with the reason."""
    spec = parse_spec(merged({"tests": {"in_axis": ["x"], "off_axis_deg": [0, 45, 90]}}))
    spec.specimen.size = 3 * 2 * R        # behind the validator's back
    result = run_study(spec).result.json_dict()
    json.dumps(result, allow_nan=False)
    for run in result["runs"]:
        if run["angle_deg"] in (None, 0.0, 90.0):
            assert run["E"] is None and not run["converged"], run
            assert run["certificate"]["reason"] == "no_strain" and run["status"] == "no strain reading"
    assert result["in_axis"]["x"]["E"] is None and not result["in_axis"]["x"]["converged"]
    assert any("no strain reading" in w for w in result["warnings"])
    assert result["off_axis"]["E_hankinson"] is None and "0 and at 90 deg" in result["off_axis"]["hankinson_reason"]


def test_a_ramp_beyond_the_step_limit_is_refused_before_any_run():
    """Bound time step, contrast 1e6, safety 0.1, 20 periods: about 1e10 ramp steps, which the kernels'
    int32 step counters cannot hold; refused by the driver's preflight with the fields to change."""
    spec = parse_spec(merged({"specimen": {"size": 8 * 2 * R}, "tests": {"in_axis": ["y"]},
                              "bonds": {"young_modulus": {"i": 1e12, "j": 1e6, "k": 1e6}},
                              "solver": {"time_step": "bound", "safety": 0.1, "load_periods": 20}}))
    with pytest.raises(SpecError, match=r"run in_axis y of 'study' would need about .* steps .* solver.time_step 'power'"):
        run_study(spec)

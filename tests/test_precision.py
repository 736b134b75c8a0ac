"""float32 state against float64: the moduli of every kind of test agree within 0.1 % (the rule for
using float32; the displacement-form state of ``kernels/step.py`` holds the increments).

Measured (CPU): the default solver agrees to 4e-6 on every run, the paper preset to 1.3e-4 (a packed
Z run read at kinetic/elastic energy 1e-4, where float32's round-off is a larger share of the motion)."""

import math
from dataclasses import replace

import pytest

from orthodem.kernels.types import Status
from orthodem.schemas.spec import FLOAT32_AUTO_MAX_CONTRAST, SpecError, parse_spec
from orthodem.service.study.driver import run_precision, run_studies, with_precision
from orthodem.service.study.calibrate import calibrate
from orthodem.service.study.runners import LocalRunner

PRECISION_RTOL = 1e-3
"""float32 moduli within 0.1 % of float64's (brief: float32 where measured to agree to 0.1 %)."""

SPECS = [
    {"name": "regular", "specimen": {"arrangement": "regular", "size": 0.004},
     "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [30], "shear": ["ij"], "strain": 0.01}},
    {"name": "packed on_off", "specimen": {"arrangement": "packed", "size": 0.003, "replicates": 1},
     "bonds": {"law": "on_off"}, "tests": {"constants": True, "off_axis_deg": [60]}},
    {"name": "packed hankinson paper", "specimen": {"arrangement": "packed", "size": 0.003, "replicates": 1},
     "bonds": {"law": "hankinson"}, "tests": {"in_axis": ["z"], "off_axis_deg": [], "small_strain": None},
     "solver": {"preset": "paper"}},
]


def _moduli(device, precision):
    specs = [parse_spec({**s, "solver": {**s.get("solver", {}), "precision": precision}}) for s in SPECS]
    out = run_studies(specs, device=device, processes=1)
    return {(o.result.json_dict()["spec"]["name"], r["test"], r["axis"], r["angle_deg"], r["plane"], r["strain_level"]):
            (r["E"], r["converged"]) for o in out for r in o.result.json_dict()["runs"]}


@pytest.fixture(scope="module")
def both(device):
    return _moduli(device, "float64"), _moduli(device, "float32")


def test_every_run_is_certified_in_float32(both):
    f64, f32 = both
    assert f32.keys() == f64.keys()
    assert all(ok for _, ok in f32.values()) and all(ok for _, ok in f64.values())


def test_float32_moduli_agree_with_float64(both):
    f64, f32 = both
    off = {k: f32[k][0] / f64[k][0] - 1.0 for k in f64}
    worst = max(off, key=lambda k: abs(off[k]))
    assert abs(off[worst]) < PRECISION_RTOL, f"{worst}: float32/float64 - 1 = {off[worst]:.2e}"


CONTRAST_SPEC = {"name": "contrast", "specimen": {"arrangement": "regular", "size": 0.004},
                 "bonds": {"young_modulus": {"i": 1e6 * FLOAT32_AUTO_MAX_CONTRAST,
                                             "j": 1e6 * FLOAT32_AUTO_MAX_CONTRAST**0.5, "k": 1e6}},
                 "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [30], "strain": 0.01}}


def test_float32_reads_float64_at_the_largest_contrast_auto_steps_in_float32(device):
    """``precision: auto`` steps in float32 up to ``FLOAT32_AUTO_MAX_CONTRAST``: there float32 must
    still read float64's moduli within 0.1 % (measured: 2.0e-6 at 1e4, lattice and packing)."""
    moduli = {}
    for name in ("float64", "float32"):
        out = run_studies([parse_spec({**CONTRAST_SPEC, "solver": {"precision": name}})], device=device, processes=1)
        runs = out[0].result.json_dict()["runs"]
        assert all(r["converged"] for r in runs)
        moduli[name] = [r["E"] for r in runs]
    off = max(abs(a / b - 1.0) for a, b in zip(moduli["float32"], moduli["float64"]))
    assert off < PRECISION_RTOL, f"float32/float64 - 1 up to {off:.2e} at contrast {FLOAT32_AUTO_MAX_CONTRAST:g}"


@pytest.mark.parametrize("device_name, fields, expected", [
    ("cuda", {}, "float32"),
    ("cuda:1", {}, "float32"),
    ("cpu", {}, "float64"),
    ("cuda", {"tests": {"strain": 5e-4}}, "float64"),
    ("cuda", {"tests": {"small_strain": 1e-4}}, "float64"),
    ("cuda", {"tests": {"shear": ["ij"], "shear_strain": 1e-4}}, "float64"),
    ("cuda", {"bonds": {"young_modulus": {"i": 1e6 * FLOAT32_AUTO_MAX_CONTRAST * 1.01, "j": 1e6, "k": 1e6}}},
     "float64"),
    ("cuda", {"bonds": {"young_modulus": {"i": 1e6 * FLOAT32_AUTO_MAX_CONTRAST, "j": 1e6, "k": 1e6}}}, "float32"),
    ("cuda", {"solver": {"tolerance": 1e-9}}, "float64"),
    ("cuda", {"solver": {"e_change_tol": 1e-5}}, "float64"),
    ("cuda", {"solver": {"tolerance": 1e-5}}, "float32"),  # looser than the converged preset's
    ("cuda", {"solver": {"precision": "float64"}}, "float64"),
    ("cpu", {"solver": {"precision": "float32"}}, "float32"),
])
def test_auto_precision_is_float32_on_a_gpu_within_float32s_measured_range(device_name, fields, expected):
    spec = parse_spec({"specimen": {"arrangement": "regular", "size": 0.004}, **fields})
    assert run_precision(spec, device_name) == expected
    assert with_precision(spec, device_name).solver.precision == expected


def test_float32_is_refused_where_its_strains_stall():
    for tests in ({"strain": 5e-4}, {"small_strain": 5e-4}, {"shear": ["ij"], "shear_strain": 5e-4}):
        field = next(iter(k for k in tests if k != "shear"))
        with pytest.raises(SpecError, match=f"tests.{field} must be >= 0.001 with solver.precision float32"):
            parse_spec({"tests": tests, "solver": {"precision": "float32"}})
    parse_spec({"tests": {"shear_strain": 5e-4}, "solver": {"precision": "float32"}})  # no shear test reads it
    with pytest.raises(SpecError, match="tests.shear_strain must be >= 0.001 with solver.precision float32"):
        calibrate({"specimen": {"size": 0.003, "replicates": 1}, "bonds": {"target": {"G_ij": 1e5}},
                   "search": {"budget": 2, "popsize": 2}, "tests": {"shear": ["ij"], "shear_strain": 5e-4},
                   "solver": {"precision": "float32", "device": "cpu"}})  # a calibration's spec too


class _AsGpu:
    """A runner that the driver takes for a GPU's (``device`` "cuda") but that steps on ``device``,
    and reports every float32 world as out of steps: the float32 floor ``rerun_in_float64`` is for."""

    def __init__(self, device):
        self.inner, self.device, self.calls = LocalRunner(device), "cuda", []

    def run(self, worlds, options, progress, cancelled):
        self.calls.append((options.precision, len(worlds)))
        out = self.inner.run(worlds, options, progress, cancelled)
        if options.precision == "float32":
            out = [replace(r, status=int(Status.STEP_BUDGET)) for r in out]
        return out


def test_auto_reruns_in_float64_what_float32_did_not_certify(device):
    """A study with ``precision: auto`` on a GPU steps in float32; a run that float32 leaves
    uncertified is re-run in float64 and reported as such, and reads the float64 answer."""
    spec = {"specimen": {"arrangement": "regular", "size": 0.004},
            "tests": {"in_axis": ["x", "z"], "off_axis_deg": [], "small_strain": None}}
    runner = _AsGpu(device)
    out = run_studies([parse_spec(spec)], device=device, runner=runner)[0].result.json_dict()
    assert runner.calls == [("float32", 2), ("float64", 2)]
    assert out["spec"]["solver"]["precision"] == "auto"  # the spec as given: it runs the same way again
    assert [r["precision"] for r in out["runs"]] == ["float64", "float64"]
    assert all(r["converged"] for r in out["runs"])
    exact = math.pi / 4 * out["spec"]["bonds"]["young_modulus"]["i"]  # the lattice along X: E_b pi / 4
    assert out["in_axis"]["x"]["E"] == pytest.approx(exact, rel=1e-6)
    assert any("re-run in float64" in w for w in out["warnings"])
    explicit = _AsGpu(device)  # float32 asked for: its runs are reported as float32 gave them
    out = run_studies([parse_spec({**spec, "solver": {"precision": "float32"}})], device=device, runner=explicit)
    assert explicit.calls == [("float32", 2)]
    assert not any(r["converged"] for r in out[0].result.json_dict()["runs"])


def test_a_table_laws_moduli_set_its_float32_limits():
    """A table law's bond moduli are its nodes, not ``bonds.young_modulus`` (which it ignores): a
    contrast of 1e5 in the table steps in float64 under auto, and a node too stiff for the power
    step in float32 is refused there."""
    def spec(values, precision="auto"):
        return parse_spec({"specimen": {"size": 0.003, "replicates": 1}, "solver": {"precision": precision},
                           "bonds": {"law": "table", "table": {"theta_deg": [0, 90], "phi_deg": [0],
                                                               "young_modulus": values}}})

    assert run_precision(spec([[1e6], [1e6 * FLOAT32_AUTO_MAX_CONTRAST]]), "cuda") == "float32"
    assert run_precision(spec([[1e6], [1e6 * FLOAT32_AUTO_MAX_CONTRAST * 10]]), "cuda") == "float64"
    with pytest.raises(SpecError, match="must be <= 1e\\+17 1/s\\^2 with solver.precision float32"):
        spec([[1e7], [1e13]], "float32")  # (a contrast of 1e6, the most a table may have) 1e13 / (1000 kg/m^3 * (0.25 mm)^2) = 1.6e17 1/s^2


def test_only_the_auto_studies_of_a_set_rerun_in_float64(device):
    """An auto study and an explicit float32 study of the same spec step as one float32 set; only the
    auto study's uncertified runs re-run in float64."""
    spec = {"specimen": {"arrangement": "regular", "size": 0.004},
            "tests": {"in_axis": ["x", "z"], "off_axis_deg": [], "small_strain": None}}
    runner = _AsGpu(device)
    auto, explicit = run_studies([parse_spec(spec), parse_spec({**spec, "solver": {"precision": "float32"}})],
                                 device=device, runner=runner)
    assert runner.calls == [("float32", 4), ("float64", 2)]
    assert [r["precision"] for r in auto.result.json_dict()["runs"]] == ["float64"] * 2
    assert all(r["converged"] for r in auto.result.json_dict()["runs"])
    assert [(r["precision"], r["converged"]) for r in explicit.result.json_dict()["runs"]] == [("float32", False)] * 2


def test_an_auto_calibration_reruns_in_float64_and_says_so(device):
    """The Newton calibration on a GPU steps in float32 under auto and re-runs in float64 what float32
    did not certify; its answer counts the runs by precision and warns."""
    target = {"E_i": 5.0e7, "E_j": 5.0e6, "E_k": 1.0e6}
    data = {"specimen": {"arrangement": "regular", "size": 0.0025}, "bonds": {"target": target}, "tolerance": 0.01}
    runner = _AsGpu(device)
    answer = calibrate(data, device=device, runner=runner).json_dict()
    assert runner.calls == [("float32", 3), ("float64", 3)]
    assert answer["reachable"] and answer["runs_by_precision"] == {"float64": 3}
    assert any("re-run in float64" in w for w in answer["warnings"])
    for name, value in target.items():  # the lattice's closed form (eq. 2), read by the float64 re-run
        assert answer["achieved"][name] == pytest.approx(value, rel=0.01)
    plain = calibrate({**data, "solver": {"precision": "float64"}}, device=device, runner=_AsGpu(device)).json_dict()
    assert plain["runs_by_precision"] == {"float64": 3} and not plain["warnings"]

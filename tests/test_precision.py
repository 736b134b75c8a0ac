"""float32 state against float64: the moduli of every kind of test agree within 0.1 % (the rule for
using float32; the displacement-form state of ``kernels/step.py`` holds the increments).

Measured (CPU): the default solver agrees to 4e-6 on every run, the paper preset to 1.3e-4 (a packed
Z run read at kinetic/elastic energy 1e-4, where float32's round-off is a larger share of the motion)."""

import pytest

from orthodem.schemas.spec import parse_spec
from orthodem.service.study.driver import run_studies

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
    return {(o.result["spec"]["name"], r["test"], r["axis"], r["angle_deg"], r["plane"], r["strain_level"]):
            (r["E"], r["converged"]) for o in out for r in o.result["runs"]}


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

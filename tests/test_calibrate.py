"""Calibration to target in-axis moduli (contract.md, Calibration)."""

import json

import numpy as np
import pytest

from orthodem.paper import PAPER_RADIUS
from orthodem.service.cli import main
from orthodem.service.study.calibrate import calibrate

R = PAPER_RADIUS


def test_regular_calibration_is_eq2_checked_by_a_run(tmp_path):
    target = {"E_i": 5.0e7, "E_j": 5.0e6, "E_k": 1.0e6}
    spec = {"specimen": {"arrangement": "regular", "size": 5 * 2 * R}, "bonds": {"target": target},
            "tolerance": 0.01, "solver": {"device": "cpu"}}
    path, out = tmp_path / "t.json", tmp_path / "c.json"
    path.write_text(json.dumps(spec))
    assert main(["calibrate", str(path), "--out", str(out)]) == 0
    answer = json.loads(out.read_text())
    assert answer["reachable"] is True
    e_b = answer["bond_young_modulus"]
    np.testing.assert_allclose([e_b["i"], e_b["j"], e_b["k"]], np.array([5e7, 5e6, 1e6]) * 4 / np.pi, rtol=1e-12)
    for k, v in target.items():
        assert answer["achieved"][k] == pytest.approx(v, rel=0.01)


def test_packed_anisotropy_out_of_reach_is_said_clearly():
    data = {"specimen": {"size": 0.002, "replicates": 1}, "bonds": {"law": "hankinson",
            "target": {"E_i": 5e7, "E_j": 1e6, "E_k": 1e6}}, "solver": {"device": "cpu"}}
    answer = calibrate(data, max_iterations=2).json_dict()
    assert answer["reachable"] is False
    assert "out of reach" in answer["message"] and "E_i/E" in answer["message"]
    assert len(answer["iterations"]) == 2
    assert set(answer["achieved"]) == {"E_i", "E_j", "E_k"}


def test_bad_target_exits_2(tmp_path, capsys):
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"bonds": {"target": {"E_i": -1, "E_j": 1, "E_k": 1}}}))
    assert main(["calibrate", str(path)]) == 2
    assert "bonds.target" in capsys.readouterr().err


def test_packed_calibration_meets_reachable_targets():
    target = {"E_i": 6e6, "E_j": 4e6, "E_k": 3e6}
    data = {"specimen": {"size": 0.002, "replicates": 1}, "bonds": {"law": "hankinson", "target": target},
            "tolerance": 0.01, "solver": {"device": "cpu"}}
    answer = calibrate(data, max_iterations=6).json_dict()
    assert answer["reachable"] is True and len(answer["iterations"]) <= 5
    for k, v in target.items():
        assert answer["achieved"][k] == pytest.approx(v, rel=0.01)

"""The study summary's degrees of anisotropy when a run is left out (hand-computed records)."""

import pytest

from orthodem.service.study.summary import anisotropy_summary


def _record(replicate, axis, e, converged=True):
    return {"test": "in_axis", "axis": axis, "replicate": replicate, "strain_level": "test",
            "E": e, "converged": converged}


def _in_axis(records):
    """The in-axis means the summary would report: each axis over its own certified runs."""
    out = {}
    for axis in "xyz":
        values = [r["E"] for r in records if r["axis"] == axis and r["converged"]]
        out[axis] = {"E": sum(values) / len(values)}
    return out


def test_anisotropy_pairs_replicates_when_a_run_is_left_out():
    # replicate 1 is the stiff packing, and its X run is uncertified (left out)
    e = {0: (10.0, 5.0, 2.0), 1: (30.0, 10.0, 4.0), 2: (12.0, 6.0, 3.0)}
    records = [_record(rep, axis, v, converged=not (rep == 1 and axis == "x"))
               for rep, values in e.items() for axis, v in zip("xyz", values)]
    a = anisotropy_summary(_in_axis(records), records, keep=False)
    # paired over replicates 0 and 2: E_x 11, E_y 5.5, E_z 2.5 (not E_y 7, E_z 3 over all three)
    assert a["Ei_Ej"] == pytest.approx(11 / 5.5, rel=1e-12)
    assert a["Ei_Ek"] == pytest.approx(11 / 2.5, rel=1e-12)
    assert a["Ej_Ek"] == pytest.approx(5.5 / 2.5, rel=1e-12)
    # scatter of the per-replicate ratios (2, 2) and (5, 4): sample std 0 and 1/sqrt(2)
    assert a["std"]["Ei_Ej"] == pytest.approx(0.0, abs=1e-12)
    assert a["std"]["Ei_Ek"] == pytest.approx(2 ** -0.5, rel=1e-12)


def test_anisotropy_is_the_ratio_of_the_means_when_every_replicate_is_complete():
    e = {0: (10.0, 5.0, 2.0), 1: (30.0, 10.0, 4.0)}
    records = [_record(rep, axis, v) for rep, values in e.items() for axis, v in zip("xyz", values)]
    a = anisotropy_summary(_in_axis(records), records, keep=False)
    assert a["Ei_Ej"] == pytest.approx(20 / 7.5, rel=1e-12)
    assert a["Ei_Ek"] == pytest.approx(20 / 3.0, rel=1e-12)

"""The study HDF5 file as the files reference says: zero-padded run groups that sort in run order,
a ``units`` attribute on every dataset, integers stored as integers, and the result's tables as
datasets beside the JSON attribute (read back against the result JSON, the independent record)."""

import json
import math

import h5py
import numpy as np
import pytest

import orthodem
from orthodem.paper import PAPER_RADIUS as R
from orthodem.service.study import StudyFile

SPEC = {"specimen": {"arrangement": "regular", "size": 4 * 2 * R},
        "tests": {"in_axis": ["x", "y", "z"], "off_axis_deg": [0, 10, 20, 30, 40, 50, 60, 70, 80], "strain": 0.01},
        "solver": {"device": "cpu"}}


@pytest.fixture(scope="module")
def h5(tmp_path_factory):
    path = tmp_path_factory.mktemp("h5") / "r.h5"
    study = orthodem.run(SPEC, progress=False)
    study.save(h5=path)
    return path, study.result


def test_run_groups_are_zero_padded_and_sort_in_run_order(h5):
    path, result = h5
    n = len(result["runs"])
    assert n >= 10
    with h5py.File(path) as f:
        names = sorted(f["runs"])
        assert names == [f"{k:0{len(str(n - 1))}d}" for k in range(n)]
        for k in (0, n - 1):
            assert f["runs"][names[k]].attrs["steps"] == result["runs"][k]["steps"]
    with StudyFile(path) as f:
        initial, final = f.run_positions(n - 1)
        assert f.has_run(n - 1) and not f.has_run(n) and initial.shape == final.shape


def test_every_dataset_has_units_and_integers_are_integers(h5):
    path, _ = h5
    units = {}
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: units.update({name: obj.attrs.get("units")})
                     if isinstance(obj, h5py.Dataset) else None)
        assert all(u is not None for u in units.values()), [n for n, u in units.items() if u is None]
        run = f["runs"][sorted(f["runs"])[0]]
        assert run["step"].dtype == np.int64 and run["force"].attrs["units"] == "N"
        assert run["E"].attrs["units"] == "Pa" and run["time"].attrs["units"] == "s"
        assert f["specimens/0/bond_pairs"].dtype == np.int64 and f["specimens/0/position"].attrs["units"] == "m"


def test_the_result_tables_read_back_as_the_result_json(h5):
    path, result = h5
    with h5py.File(path) as f:
        runs = f["tables/runs"][:]
        cols = json.loads(f["tables/runs"].attrs["columns_units"])
        constants = {r["name"].decode(): (r["value"], r["units"].decode()) for r in f["tables/constants"][:]}
    assert cols["E"] == "Pa" and cols["angle_deg"] == "deg"
    assert [r["E"] for r in result["runs"]] == pytest.approx(list(runs["E"]), rel=1e-15)
    assert [bool(c) for c in runs["converged"]] == [r["converged"] for r in result["runs"]]
    assert [a.decode() for a in runs["axis"]] == [r["axis"] for r in result["runs"]]
    angles = [np.nan if r["angle_deg"] is None else r["angle_deg"] for r in result["runs"]]
    assert np.array_equal(np.isnan(runs["angle_deg"]), np.isnan(angles))
    e_i, unit = constants["E_i"]
    assert unit == "Pa" and e_i == pytest.approx(1e8 * math.pi / 4, rel=2e-3)  # eq. (2)
    assert constants["nu_ij"][1] == "1" and math.isnan(constants["G_ij"][0])  # no shear test: null

"""Writers of the HDF5, VTK and JSON files of specimens and studies (docs/reference/files.md);
``store.py`` reads them back."""

from __future__ import annotations

import json
import os
from contextlib import contextmanager
from pathlib import Path

import h5py
import meshio
import numpy as np
from pydantic import BaseModel

from orthodem.kernels.types import HISTORY_FIELDS
from orthodem.schemas.spec import StudySpec

from .specimens import SpecimenData


@contextmanager
def _atomic(path: str | os.PathLike):
    """Write to the yielded ``path + '.tmp'``, then rename it to ``path`` (a crash never leaves half a
    file); a write that fails removes the temporary file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        yield tmp
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _attribute(value):
    """A run record's value as an HDF5 attribute: null as "none", a dict as JSON, a list of numbers
    with nulls as float64 with NaN where a value is null (a diverged run's)."""
    if value is None:
        return "none"
    if isinstance(value, dict):
        return json.dumps(value)
    if isinstance(value, list):
        return np.array([np.nan if v is None else v for v in value], dtype=np.float64)
    return value


def write_json(path, obj) -> None:
    """Write strict JSON atomically (temporary file + rename); NaN or infinity raise ValueError.
    obj: a result model (its ``json_dict``) or JSON-like data."""
    if isinstance(obj, BaseModel):
        obj = obj.json_dict()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=1, allow_nan=False)
    with _atomic(path) as tmp:
        tmp.write_text(text)


HISTORY_UNITS = {"step": "1", "plate_displacement": "m", "force": "N", "strain": "1", "kinetic_energy": "J",
                 "elastic_energy": "J", "force_fixed_plate": "N", "force_moving_plate": "N", "E": "Pa",
                 "residual": "1"}
"""Unit of each history column (``kernels.types.HISTORY_FIELDS``); "1": a count or a ratio."""

RUN_COLUMNS = (("test", "S8", ""), ("axis", "S1", ""), ("angle_deg", "f8", "deg"), ("replicate", "i8", "1"),
               ("plane", "S2", ""), ("strain_level", "S5", ""), ("plate_strain", "f8", "1"), ("E", "f8", "Pa"),
               ("force", "f8", "N"), ("strain", "f8", "1"), ("steps", "i8", "1"), ("converged", "?", ""),
               ("status", "S24", ""), ("precision", "S7", ""))
"""Columns of the ``tables/runs`` dataset: name, HDF5 type, unit (a null number is NaN, a null
string empty)."""


def _dataset(g, name: str, data, units: str):
    """A dataset with its ``units`` attribute ("1" for counts and ratios, "" for names)."""
    d = g.create_dataset(name, data=data)
    d.attrs["units"] = units
    return d


def run_group(index: int, runs: int) -> str:
    """The group of run ``index`` of ``runs``: ``runs/<index>``, zero-padded to the width of the run
    count so that the groups sort in run order."""
    return f"runs/{index:0{len(str(max(runs - 1, 0)))}d}"


def _tables(f, result: dict) -> None:
    """The result's tables as datasets beside its JSON: ``tables/runs`` (one row per run) and, where
    the study read them, ``tables/constants`` (name, value, std, unit)."""
    rows = result["runs"]
    table = np.zeros(len(rows), dtype=[(name, kind) for name, kind, _ in RUN_COLUMNS])
    for k, r in enumerate(rows):
        for name, kind, _ in RUN_COLUMNS:
            value = r.get(name)
            table[name][k] = (np.nan if value is None else value) if kind in ("f8",) else \
                (value or "").encode() if kind.startswith("S") else value
    d = _dataset(f, "tables/runs", table, "")
    d.attrs["columns_units"] = json.dumps({name: unit for name, _, unit in RUN_COLUMNS})
    constants, std = result.get("constants"), result.get("constants_std") or {}
    if constants:
        names = list(constants)
        c = np.zeros(len(names), dtype=[("name", "S5"), ("value", "f8"), ("std", "f8"), ("units", "S2")])
        for k, name in enumerate(names):
            c[k] = (name.encode(), np.nan if constants[name] is None else constants[name],
                    np.nan if std.get(name) is None else std[name], b"1" if name.startswith("nu") else b"Pa")
        _dataset(f, "tables/constants", c, "")


def _write_specimen_group(g, specimen, spec) -> None:
    _dataset(g, "position", specimen.position, "m")
    _dataset(g, "radius", specimen.radius, "m")
    _dataset(g, "bond_pairs", specimen.bond_pairs.astype(np.int64), "1")
    _dataset(g, "bond_radius", specimen.bond_radius, "m")
    _dataset(g, "bond_young_modulus", specimen.bond_young_modulus, "Pa")
    g.attrs["arrangement"] = spec.specimen.arrangement
    g.attrs["seed"] = spec.specimen.seed + specimen.replicate
    g.attrs["replicate"] = specimen.replicate
    g.attrs["volume_fraction"] = specimen.volume_fraction
    g.attrs["coordination"] = specimen.coordination
    g.attrs["reattached_bonds"] = specimen.reattached
    g.attrs["fabric_tensor"] = np.asarray(specimen.fabric["tensor"])
    g.attrs["fabric_axis_share"] = np.asarray(specimen.fabric["axis_share"])


def write_specimen_h5(path, specimen, spec) -> None:
    """One specimen: datasets position, radius, bond_pairs, bond_radius,
    bond_young_modulus; attributes arrangement, seed, volume_fraction,
    coordination, fabric_tensor (3, 3) ``<n (x) n>`` and fabric_axis_share (3,)
    (kernels/fabric.py), spec (normalised spec JSON)."""
    with _atomic(path) as tmp, h5py.File(tmp, "w") as f:
        _write_specimen_group(f, specimen, spec)
        f.attrs["spec"] = spec.model_dump_json()


def write_study_h5(path, outcome) -> None:
    """The whole study (docs/reference/files.md): attribute ``result`` (JSON),
    ``specimens/<replicate>/`` as in the specimen file, ``runs/<index>/`` (zero-padded:
    ``run_group``) the per-run history (one dataset per field of
    kernels.types.HISTORY_FIELDS, sampled at every check, the step count as integers)
    and the initial and final element positions, ``tables/`` the result's tables;
    every dataset carries its ``units``."""
    result = outcome.result.json_dict()
    spec = outcome.result.spec
    with _atomic(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["result"] = json.dumps(result, allow_nan=False)
        f.attrs["spec"] = spec.model_dump_json()
        for s in outcome.specimens:
            _write_specimen_group(f.create_group(f"specimens/{s.replicate}"), s, spec)
        n = len(outcome.runs)
        for k, (run, res) in enumerate(zip(outcome.runs, outcome.run_results)):
            g = f.create_group(run_group(k, n))
            for c, name in enumerate(HISTORY_FIELDS):
                column = res.history[:, c]
                _dataset(g, name, column.astype(np.int64) if name == "step" else column, HISTORY_UNITS[name])
            _dataset(g, "time", res.history[:, 0] * res.dt, "s")
            _dataset(g, "initial_position", run.world.position, "m")
            _dataset(g, "final_position", res.position, "m")
            for key, value in result["runs"][k].items():
                g.attrs[key] = _attribute(value)
        _tables(f, result)


def _vtk_mesh(position, radius, pairs, young, displacement=None, axial_force=None):
    n = len(radius)
    point_data = {"radius": radius}
    if displacement is not None:
        point_data["displacement"] = displacement
    cells = [("vertex", np.arange(n).reshape(-1, 1)), ("line", pairs.astype(np.int64))]
    cell_data = {"young_modulus": [np.zeros(n), young]}
    if axial_force is not None:
        cell_data["axial_force"] = [np.zeros(n), axial_force]
    return meshio.Mesh(position, cells, point_data=point_data, cell_data=cell_data)


def write_specimen_vtk(path, specimen, position=None, young=None) -> None:
    """A ParaView-readable .vtu: spheres as points (radius, displacement) and
    bonds as lines (young_modulus, axial_force = E S (L - L0) / L0, tension > 0)."""
    pos0 = specimen.position
    pos = pos0 if position is None else position
    young = specimen.bond_young_modulus if young is None else young
    i, j = specimen.bond_pairs[:, 0], specimen.bond_pairs[:, 1]
    l0 = np.linalg.norm(pos0[j] - pos0[i], axis=1)
    length = np.linalg.norm(pos[j] - pos[i], axis=1)
    axial = young * np.pi * specimen.bond_radius**2 * (length - l0) / l0
    mesh = _vtk_mesh(pos, specimen.radius, specimen.bond_pairs, young, pos - pos0, axial)
    with _atomic(path) as tmp:
        mesh.write(str(tmp), file_format="vtu")


def write_study_vtk(prefix, outcome) -> list[str]:
    """One .vtu per run at its final state: ``<prefix>_<index>.vtu``."""
    paths = []
    by_rep = {s.replicate: s for s in outcome.specimens}
    for k, (run, res) in enumerate(zip(outcome.runs, outcome.run_results)):
        w = run.world
        specimen = by_rep[run.replicate]
        if len(w.radius) != len(specimen.radius) or not np.array_equal(w.position, specimen.position):
            specimen = SpecimenData(run.replicate, w.position, w.radius, w.bonds.pairs, w.bonds.radius,
                                    w.bonds.young, 0.0)
        path = f"{prefix}_{k}.vtu"
        write_specimen_vtk(path, specimen, res.position, w.bonds.young)
        paths.append(path)
    return paths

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


def _write_specimen_group(g, specimen, spec) -> None:
    g.create_dataset("position", data=specimen.position)
    g.create_dataset("radius", data=specimen.radius)
    g.create_dataset("bond_pairs", data=specimen.bond_pairs.astype(np.int64))
    g.create_dataset("bond_radius", data=specimen.bond_radius)
    g.create_dataset("bond_young_modulus", data=specimen.bond_young_modulus)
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
    """The whole study: attribute ``result`` (JSON), ``specimens/<replicate>/``
    as in the specimen file, ``runs/<index>/`` the per-run history (one dataset
    per field of kernels.types.HISTORY_FIELDS, sampled at every check) and the
    final element positions."""
    result = outcome.result.json_dict()
    spec = outcome.result.spec
    with _atomic(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["result"] = json.dumps(result, allow_nan=False)
        f.attrs["spec"] = spec.model_dump_json()
        for s in outcome.specimens:
            _write_specimen_group(f.create_group(f"specimens/{s.replicate}"), s, spec)
        for k, (run, res) in enumerate(zip(outcome.runs, outcome.run_results)):
            g = f.create_group(f"runs/{k}")
            for c, name in enumerate(HISTORY_FIELDS):
                g.create_dataset(name, data=res.history[:, c])
            g.create_dataset("time", data=res.history[:, 0] * res.dt)
            g.create_dataset("initial_position", data=run.world.position)
            g.create_dataset("final_position", data=res.position)
            for key, value in result["runs"][k].items():
                g.attrs[key] = _attribute(value)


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

"""Reading a study's HDF5 file back (the layout ``files.write_study_h5`` writes): what the API
serves from a stored result, behind one interface."""

from __future__ import annotations

import tempfile
from pathlib import Path

import h5py
import numpy as np

from .files import run_group, write_specimen_vtk
from .specimens import SpecimenData


class StudyFileError(Exception):
    """A stored study file that does not read back (truncated, overwritten, not HDF5)."""


class StudyFile:
    """A study's HDF5 file, opened for reading: ``with StudyFile(path) as f: f.run_positions(3)``.

    Opening checks that the file is a study file (an HDF5 file with the ``result`` attribute);
    every read raises ``StudyFileError`` where the file does not read back."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self.file = h5py.File(self.path, "r")
        except OSError as exc:
            raise StudyFileError(f"the HDF5 result {self.path.name} does not open: {exc}") from None
        if "result" not in self.file.attrs:
            self.file.close()
            raise StudyFileError(f"the HDF5 result {self.path.name} has no result attribute")

    def __enter__(self) -> "StudyFile":
        return self

    def __exit__(self, *exc) -> None:
        self.file.close()

    def _run(self, index: int) -> str:
        """The group of run ``index``: zero-padded, or as files written before the padding named it."""
        runs = len(self.file["runs"]) if "runs" in self.file else 0
        padded = run_group(index, runs)
        return padded if padded in self.file else f"runs/{index}"

    def has_run(self, index: int) -> bool:
        return index >= 0 and self._run(index) in self.file

    def has_specimen(self, replicate: int) -> bool:
        return f"specimens/{replicate}" in self.file

    def run_positions(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Initial and final element positions [m], shape [N, 3] each, of run ``index``."""
        try:
            g = self.file[self._run(index)]
            return g["initial_position"][:], g["final_position"][:]
        except (OSError, KeyError) as exc:
            raise StudyFileError(f"run {index} of {self.path.name} does not read back: {exc}") from None

    def specimen(self, replicate: int) -> SpecimenData:
        """Specimen ``replicate`` as it was built."""
        try:
            g = self.file[f"specimens/{replicate}"]
            return SpecimenData(replicate, g["position"][:], g["radius"][:], g["bond_pairs"][:],
                                g["bond_radius"][:], g["bond_young_modulus"][:], float(g.attrs["volume_fraction"]))
        except (OSError, KeyError) as exc:
            raise StudyFileError(f"specimen {replicate} of {self.path.name} does not read back: {exc}") from None

    def specimen_vtk(self, replicate: int) -> bytes:
        """The .vtu (VTK unstructured grid) of specimen ``replicate``."""
        specimen = self.specimen(replicate)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "specimen.vtu"
            write_specimen_vtk(path, specimen)
            return path.read_bytes()

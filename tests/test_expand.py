"""The batch's bond arrays expanded on the device from each distinct bond set (``kernels/expand.py``)
against the plain concatenation of every world's arrays on the host."""

from dataclasses import replace

import numpy as np

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import bonds_from_geometry, bond_geometry
from orthodem.kernels.expand import shared_bonds
from orthodem.kernels.types import SolverOptions
from tests.helpers import E_PAPER, lattice_world


def test_expanded_bond_arrays_are_the_concatenation_of_the_worlds(device):
    """Worlds sharing all their bond arrays (one lattice along X and Y), sharing the geometry alone (the
    same lattice with other moduli) and a world of its own: every per-bond array is the concatenation,
    the pairs numbered in the batch, in both precisions; each distinct set is kept once."""
    x = lattice_world(4, axis=0)
    y = replace(x, axis=1)
    g = bond_geometry(x.position, x.radius, x.bonds.pairs, np.ones(len(x.bonds.len0)), x.density)
    softer = replace(x, bonds=replace(bonds_from_geometry(g, 0.5 * E_PAPER[0]), pairs=x.bonds.pairs,
                                      len0=x.bonds.len0, direction=x.bonds.direction, reference=x.bonds.reference))
    other = lattice_world(3, axis=2)
    worlds = [x, other, y, softer]
    shared = shared_bonds(worlds, np.float64)
    n = len(x.bonds.len0)
    assert len(shared.len0) == n + len(other.bonds.len0) and len(shared.stiff) == 2 * n + len(other.bonds.len0)
    offsets = np.cumsum([0] + [len(w.radius) for w in worlds])
    for precision in ("float64", "float32"):
        m = Batch(worlds, SolverOptions(precision=precision), device=device).model
        dtype = m.p.np_dtype
        expected = {
            "bond_elem": np.concatenate([w.bonds.pairs + o for w, o in zip(worlds, offsets)]),
            "bond_len0": np.concatenate([w.bonds.len0 for w in worlds]).astype(dtype),
            "bond_dir": np.concatenate([w.bonds.direction for w in worlds]).astype(dtype),
            "bond_ref": np.concatenate([w.bonds.reference for w in worlds]).astype(dtype),
            "bond_stiff": np.concatenate([w.bonds.stiff for w in worlds]).astype(dtype),
            "bond_damp": np.concatenate([w.bonds.damp for w in worlds]).astype(dtype),
        }
        for name, want in expected.items():
            np.testing.assert_array_equal(getattr(m, name).numpy(), want, err_msg=f"{name} {precision}")

"""The batch's element, CSR and bond arrays expanded on the device from each distinct specimen
(``kernels/expand.py``) against the plain concatenation of every world's arrays on the host."""

from dataclasses import replace

import numpy as np

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import bonds_from_geometry, bond_geometry
from orthodem.kernels.bonds import element_mass
from orthodem.kernels.expand import NO_PLATE, shared_bonds
from orthodem.kernels.shear import shear_roles
from orthodem.kernels.types import SolverOptions
from tests.helpers import E_PAPER, lattice_world


def test_expanded_bond_arrays_are_the_concatenation_of_the_worlds(device):
    """Worlds sharing all their bond arrays (one lattice along X and Y), sharing the geometry alone (the
    same lattice with other moduli), Timoshenko beams with their own moduli, Poisson ratio and damping
    on the same lattice's geometry built again, and a world of its own: every per-bond array is the
    concatenation, the pairs numbered in the batch, and the beam constants computed on the device are
    those of ``bonds.beam_constants`` on the host bit for bit, in both precisions; each distinct set is
    kept once."""
    x = lattice_world(4, axis=0)
    y = replace(x, axis=1)
    n = len(x.bonds.len0)
    softer = replace(x, bonds=replace(x.bonds, young=np.full(n, 0.5 * E_PAPER[0])))
    g = bond_geometry(x.position, x.radius, x.bonds.pairs, np.ones(n), x.density)
    timoshenko = replace(x, bonds=bonds_from_geometry(g, np.linspace(1e6, 1e8, n), poisson=0.25, damping=0.1,
                                                      model="timoshenko"))
    other = lattice_world(3, axis=2)
    worlds = [x, other, y, softer, timoshenko]
    shared = shared_bonds(worlds)
    assert sum(map(len, shared.len0)) == 2 * n + len(other.bonds.len0)
    assert sum(map(len, shared.young)) == 3 * n + len(other.bonds.len0)
    assert timoshenko.bonds.stiff[:, 3].min() > 0.0  # the shear parameter: the kernel computes it too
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


def reference_csr(pairs_list: list[np.ndarray], counts: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The batch's CSR list by a plain loop over elements: each element's bonds where it is the j end
    (entry ``b``), then where it is the i end (``-(b + 1)``), in bond order; row starts (N + 1,)."""
    rows, first_bond = [], 0
    for pairs, n in zip(pairs_list, counts):
        for e in range(n):
            js = [first_bond + b for b in range(len(pairs)) if pairs[b, 1] == e]
            is_ = [-(first_bond + b) - 1 for b in range(len(pairs)) if pairs[b, 0] == e]
            rows.append(js + is_)
        first_bond += len(pairs)
    return np.cumsum([0] + [len(r) for r in rows]), np.array([x for r in rows for x in r])


def test_expanded_element_arrays_are_the_concatenation_of_the_worlds(device):
    """Every per-element array and the CSR list of a batch of worlds sharing their spheres (a lattice
    along X and Y), a world of its own, a world without plates and a shear test: the concatenation
    over the worlds (positions, radii, masses in the state's precision as numpy rounds them; gaps to
    the plates from the sphere bounds; the shear roles and drives; the CSR list by a plain loop)."""
    x = lattice_world(4, axis=0)
    y = replace(x, axis=1)
    other = lattice_world(3, axis=2)
    free = replace(lattice_world(2), plates=False)
    shear = replace(lattice_world(4), test="shear", axis=0, shear_axis=1, strain=0.01)
    worlds = [x, other, y, free, shear]
    for precision in ("float64", "float32"):
        m = Batch(worlds, SolverOptions(precision=precision), device=device).model
        dtype = m.p.np_dtype
        mass = np.concatenate([element_mass(w.radius, w.density)[0] for w in worlds])
        inertia = np.concatenate([element_mass(w.radius, w.density)[1] for w in worlds])
        gaps = []
        for w in worlds:
            lo, hi = (w.position - w.radius[:, None]).min(0), (w.position + w.radius[:, None]).max(0)
            x_a = w.position[:, w.axis]
            gap = np.stack([x_a - w.radius - lo[w.axis], hi[w.axis] - x_a - w.radius], axis=1)
            gaps.append(gap if w.plates and w.test != "shear" else np.full_like(gap, NO_PLATE))
        lo, hi = (shear.position - shear.radius[:, None]).min(0), (shear.position + shear.radius[:, None]).max(0)
        role, drive = shear_roles(shear.position, shear.radius, 0, 1, lo, hi)
        n_other = sum(len(w.radius) for w in worlds[:-1])
        roles = np.concatenate([np.zeros(n_other, np.int32), role])
        drives = np.concatenate([np.zeros((n_other, 3)), drive * shear.strain])
        start, entries = reference_csr([w.bonds.pairs for w in worlds], [len(w.radius) for w in worlds])
        expected = {
            "elem_world": np.repeat(np.arange(len(worlds)), [len(w.radius) for w in worlds]),
            "elem_pos0": np.concatenate([w.position for w in worlds]).astype(dtype),
            "elem_radius": np.concatenate([w.radius for w in worlds]).astype(dtype),
            "elem_mass": mass.astype(dtype), "elem_inv_mass": (1.0 / mass).astype(dtype),
            "elem_inv_inertia": (1.0 / inertia).astype(dtype),
            "elem_gap0": np.concatenate(gaps).astype(dtype), "elem_role": roles, "elem_drive": drives.astype(dtype),
            "elem_bond_start": start, "elem_bond_list": entries,
            "bond_world": np.repeat(np.arange(len(worlds)), [len(w.bonds.len0) for w in worlds]),
        }
        for name, want in expected.items():
            np.testing.assert_array_equal(getattr(m, name).numpy(), want, err_msg=f"{name} {precision}")


def test_axis_moduli_are_the_voigt_sums_in_any_frame():
    """``build.axis_moduli`` (the ramp length's affine moduli, its fourth powers shared per bond
    geometry and frame) against the sum ``E_a = sum_b k_ax L0^2 (n_b . m_a)^4 / V`` bond by bond, for
    two moduli on one geometry in two frames (the shared fourth powers must not mix them)."""
    from orthodem.kernels.build import axis_moduli
    from orthodem.kernels.lattice import plane_rotation

    x = lattice_world(3, axis=0)
    softer = replace(x, bonds=replace(x.bonds, young=np.linspace(1e6, 3e6, len(x.bonds.len0))))
    for world in (x, softer):
        for frame in (np.eye(3), plane_rotation(0, 1, 30.0)):
            w = replace(world, frame=frame)
            b = w.bonds
            want = [sum(b.young[k] * b.area[k] / b.len0[k] * b.len0[k] ** 2 * (b.direction[k] @ frame[:, a]) ** 4
                        for k in range(len(b.len0))) / 2.0 for a in range(3)]
            np.testing.assert_allclose(axis_moduli(w, 2.0), want, rtol=1e-12)


def test_setup_memo_drops_a_value_once_its_array_is_gone():
    """The batch set-up's memo (``build._Memo``) keeps a value while its arrays live and drops it when
    one is gone, so a new array (perhaps at the same address) is computed afresh."""
    import gc

    from orthodem.kernels.build import _Memo

    memo = _Memo()
    a, b = np.zeros(4), np.ones(4)
    assert memo.get((a, b), "sum", lambda: a.sum() + b.sum()) == 4.0
    assert memo.get((a, b), "sum", lambda: -1.0) == 4.0 and len(memo) == 1
    del a
    gc.collect()
    assert len(memo) == 0
    c = np.full(4, 2.0)
    assert memo.get((c, b), "sum", lambda: c.sum() + b.sum()) == 12.0

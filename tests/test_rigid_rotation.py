"""Off-axis tests measure the material, not a mechanism (issue 19).

A rotated cut touches frictionless plates at a few asperities whose couple the
plates cannot resist. The issue's case: a 13-sphere cut (one-layer slab, the
cube per layer) of the paper's lattice at 40 and 50 deg, 1 % strain. Free
(the paper's set-up), the specimen turns by degrees and reads far below the
orthotropic law; with the rotation suppressed (the default) it does not turn.
Against closed forms: the lattice's orthotropic law (E_i, E_j from eq. 2,
G_ij = (3 pi / 16) E_bi E_bj / (E_bi + E_bj), nu_ij = 0, tests/test_shear_modulus.py)
for a large cut; the static reference with the same constraint is in
tests/test_static_reference.py.
"""

import numpy as np
import pytest

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.lattice import rotated_cut_lattice
from orthodem.kernels.types import SolverOptions, World
from orthodem.service.python_api import run
from orthodem.service.study.summary import rotation_threshold
from tests.helpers import E_PAPER, R
from tests.test_shear_modulus import closed_form_shear_modulus

LAW_RTOL = 0.05          # issue 19: a large cut's curve within 5 % of the orthotropic law


def orthotropic_law(alpha_deg, e_b) -> np.ndarray:
    """E(alpha) [Pa] of the infinite lattice: 1/E = c^4/E_i + s^4/E_j + s^2 c^2 / G_ij (nu_ij = 0)."""
    a = np.deg2rad(np.asarray(alpha_deg, float))
    c2, s2 = np.cos(a) ** 2, np.sin(a) ** 2
    e_i, e_j = e_b[0] * np.pi / 4, e_b[1] * np.pi / 4
    return 1.0 / (c2**2 / e_i + s2**2 / e_j + s2 * c2 / closed_form_shear_modulus(e_b[0], e_b[1]))


def cut_world(n, alpha, e_b, strain) -> World:
    cut = rotated_cut_lattice(n * 2 * R, R, alpha, layers=1)
    bonds = build_bonds(cut.position, cut.radius, cut.bond_pairs, np.asarray(e_b)[cut.bond_axis])
    return World(cut.position, cut.radius, bonds, axis=0, strain=strain, frame=cut.frame)


def test_the_turn_is_detected_and_suppressed(device):
    worlds = [cut_world(13, a, E_PAPER, 0.01) for a in (40.0, 50.0)]
    free = Batch(worlds, SolverOptions(rotation="free"), device=device).run()
    held = Batch(worlds, SolverOptions(), device=device).run()
    law = orthotropic_law([40.0, 50.0], E_PAPER)
    for f, h, e in zip(free, held, law):
        assert f.converged and h.converged
        print(f"free: turned {f.rotation_deg:.2f} deg, E/law {f.E / e:.3f}, rigid work {f.rigid_work_share:.3f}; "
              f"suppressed: {h.rotation_deg:.1e} deg, E/law {h.E / e:.3f}, couple {np.linalg.norm(h.couple):.2e} N m")
        assert f.rotation_deg > 10 * rotation_threshold(0.01)       # measured 4.6 deg: the mechanism
        assert abs(f.rotation[2]) > 0.9 * np.linalg.norm(f.rotation)  # about Z, the axis of the cut
        assert f.E < 0.5 * e                                          # measured -80 %, -72 %
        assert f.rigid_work_share > 0.0
        assert h.rotation_deg < 1e-3 * rotation_threshold(0.01)       # removed
        assert np.linalg.norm(h.couple) > 0.0                         # and the constraint's reaction recorded
        assert h.E > 0.85 * e                                         # measured -5 %, -7 % (a small cut)


def test_a_large_cut_follows_the_orthotropic_law(device):
    """n = 41 slab, E_b = (10, 5, 1) MPa (linear at 5 % strain, tests/test_shear_modulus.py): measured
    1.5-3.2 % below the law at 10-80 deg, the finite cut's softer faces."""
    e_b = np.array([1.0e7, 5.0e6, 1.0e6])
    angles = [10, 20, 30, 40, 50, 60, 70, 80]
    res = Batch([cut_world(41, a, e_b, 0.05) for a in angles], SolverOptions(), device=device).run()
    e = np.array([r.E for r in res])
    print("E / orthotropic law:", np.round(e / orthotropic_law(angles, e_b), 4))
    assert all(r.converged for r in res)
    np.testing.assert_allclose(e, orthotropic_law(angles, e_b), rtol=LAW_RTOL)


def test_a_study_warns_when_a_free_specimen_turns():
    spec = {"name": "free cut", "specimen": {"arrangement": "regular", "size": 13 * 2 * R},
            "tests": {"in_axis": [], "off_axis_deg": [40], "strain": 0.01, "small_strain": None},
            "solver": {"device": "cpu", "rotation": "free"}}
    result = run(spec, progress=False).result
    run_ = result["runs"][0]
    assert run_["rotation_deg"] > rotation_threshold(0.01)
    assert abs(run_["rigid_rotation_deg"][2]) > 0.9 * run_["rotation_deg"]
    assert any("turned bodily" in w for w in result["warnings"])
    spec["solver"]["rotation"] = "suppressed"
    held = run(spec, progress=False).result
    assert held["warnings"] == [] and held["runs"][0]["rotation_deg"] < 1e-3 * rotation_threshold(0.01)


def test_the_constraint_sums_spread_over_rows_read_the_same(device, monkeypatch):
    """The rotation constraint's per-world sums spread over 32 rows per world (the GPU's layout,
    ``kernels/step.py``) read what one row reads: the same moduli to round-off, the turn removed."""
    import orthodem.kernels.tuning as tuning

    worlds = [cut_world(9, a, E_PAPER, 0.01) for a in (30.0, 60.0)]
    counts = {}
    results = {}
    for slots in (1, 32):
        monkeypatch.setattr(tuning, "momentum_slots", lambda device, s=slots: s)
        batch = Batch(worlds, SolverOptions(), device=device)
        counts[slots] = batch.data.world_momentum.shape[0]
        results[slots] = batch.run()
    assert counts == {1: 2, 32: 64}
    for one, spread in zip(results[1], results[32]):
        assert one.converged and spread.converged
        assert spread.E == pytest.approx(one.E, rel=1e-9)
        assert spread.rotation_deg < 1e-3 * rotation_threshold(0.01)


def test_block_sums_read_what_every_element_adding_its_own_reads(device, monkeypatch):
    """Block sums (a block of one world's elements adds its plate reactions and constraint sums once,
    ``kernels/step.py``; a check's sums, ``kernels/measure.py`` and ``beam.py``) read what per-element
    atomics read: the same moduli, and shear modulus, to round-off. Blocks of 8 and 4 lanes (Warp's
    CPU blocks turned on for this test), so that 9^3-sphere cuts have blocks of one world and blocks
    that straddle two."""
    import warp as wp

    import orthodem.kernels.tuning as tuning

    slab = rotated_cut_lattice(9 * 2 * R, R, 0.0, layers=1)  # a shear test: the virial is summed in blocks
    shear = World(slab.position, slab.radius, build_bonds(slab.position, slab.radius, slab.bond_pairs,
                  np.asarray(E_PAPER)[slab.bond_axis]), axis=0, shear_axis=1, test="shear", strain=1e-3)
    worlds = [cut_world(9, a, E_PAPER, 0.01) for a in (30.0, 60.0)] + [shear]
    assert len(worlds[0].radius) % 8 != 0
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    results = {}
    for on in (False, True):
        monkeypatch.setattr(tuning, "element_block", lambda device: 8)
        monkeypatch.setattr(tuning, "sums_block", lambda device: 4)
        monkeypatch.setattr(tuning, "block_sums", lambda device, on=on: on)
        batch = Batch(worlds, SolverOptions(), device=device)
        assert batch.model.elem_block == 8 and batch.model.sums_block == 4 and batch.model.block_sums == on
        results[on] = batch.run()
    for each, block in zip(results[False], results[True]):
        assert each.converged and block.converged and block.E > 0
        assert block.E == pytest.approx(each.E, rel=1e-9)
        assert block.force == pytest.approx(each.force, rel=1e-9)  # the plate reactions
        assert block.steps == each.steps and block.residual == pytest.approx(each.residual, rel=1e-6)
        assert block.poisson == pytest.approx(each.poisson, rel=1e-6, abs=1e-12)
    for block in results[True][:2]:
        assert block.rotation_deg < 1e-3 * rotation_threshold(0.01)

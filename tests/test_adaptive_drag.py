"""The adaptive mass drag (kernels/measure.py, ``adapted_drag``) against a mode of known frequency.

A mode of angular frequency ``omega`` under a mass drag ``c > 2 omega`` is overdamped: late in a
relaxation its velocity decays as ``exp(-lam t)``, ``lam = c / 2 - sqrt(c^2 / 4 - omega^2)``, and the
kinetic energy as ``exp(-2 lam t)``. From such a history the drag must come out as ``2 omega``
(critical) exactly; it must stay as it is where the mode is not overdamped, the decay is not steady
(a transient, two modes) or the energy does not fall; and a packing that creeps along a slow mode
must read the same modulus in a fraction of the steps of the fixed drag.
"""

import math

import numpy as np
import pytest
import warp as wp

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.build import world_setup
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.measure import DRAG_FLOOR, adapted_drag
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import FLAG_ADAPT_DRAG, HIST_KINETIC, HIST_STEP, HISTORY_FIELDS, SolverOptions, World
from orthodem.schemas.spec import parse_spec
from orthodem.service.study.driver import solver_options
from tests.helpers import E_PAPER, R, lattice_world

DT = 4.0e-7        # [s] time step
EVERY = 50         # steps between checks
WINDOW = 4         # checks in a first-mode period
DRAG = 2.0e4       # [1/s] the drag in force
CEILING = 2.0e4    # [1/s] the set-up's drag
EXACT = 1e-9       # closed form in float64
READ = 2e-4        # a certified read against a tight one (e_change_tol 1e-4, as test_certificate)


@wp.kernel
def _adapt(history: wp.array3d(dtype=wp.float64), window: int, dt: wp.float64, drag: wp.float64,
           ceiling: wp.float64, ke_in: wp.array(dtype=wp.float64), step_in: wp.array(dtype=wp.int32),
           drag_out: wp.array(dtype=wp.float64)):
    w = wp.tid()
    drag_out[w] = adapted_drag(history, w, history.shape[1], window, step_in[w], ke_in[w], dt, drag, ceiling)


def adapt(device, series: list[np.ndarray], drag: float = DRAG) -> np.ndarray:
    """The drag [1/s] ``adapted_drag`` gives after each kinetic-energy series [J] (one row per check,
    ``EVERY`` steps apart; the last is this check, the others the history)."""
    checks = len(series[0])
    hist = np.zeros((len(series), checks - 1, len(HISTORY_FIELDS)))
    hist[:, :, HIST_STEP] = EVERY * np.arange(1, checks)
    for w, ke in enumerate(series):
        hist[w, :, HIST_KINETIC] = ke[:-1]
    out = wp.zeros(len(series), dtype=wp.float64, device=device)
    wp.launch(_adapt, dim=len(series), device=device, outputs=[out], inputs=[
        wp.array(hist, dtype=wp.float64, device=device), WINDOW, DT, drag, CEILING,
        wp.array([ke[-1] for ke in series], dtype=wp.float64, device=device),
        wp.array(np.full(len(series), EVERY * checks), dtype=wp.int32, device=device)])
    return out.numpy()


def rates(per_interval: np.ndarray) -> np.ndarray:
    """Kinetic energy [J] at every check of a decay whose rate [1/s] over each interval is given."""
    return 1e-9 * np.exp(-2.0 * DT * EVERY * np.concatenate([[0.0], np.cumsum(per_interval)]))


def decay(rate: float, checks: int = 12) -> np.ndarray:
    """Kinetic energy [J] of a mode whose velocity decays at ``rate`` [1/s], at every check."""
    return rates(np.full(checks - 1, rate))


def overdamped_rate(omega: float, drag: float) -> float:
    """The slow decay rate [1/s] of a mode of angular frequency ``omega`` [rad/s] under ``drag``."""
    return drag / 2.0 - math.sqrt(drag**2 / 4.0 - omega**2)


def test_an_overdamped_mode_gets_its_critical_drag(device):
    omegas = np.array([0.05, 0.1, 0.3, 0.4]) * DRAG  # lam / c: 0.0025 ... 0.2
    drags = adapt(device, [decay(overdamped_rate(o, DRAG)) for o in omegas])
    np.testing.assert_allclose(drags, 2.0 * omegas, rtol=EXACT)


def test_a_mode_near_critical_or_faster_keeps_the_drag(device):
    """lam >= c / 4: a mode with omega above sqrt(3) / 4 c (0.87 of critical; here 0.44 c), or an
    underdamped one (lam = c / 2), is left alone."""
    rates = [overdamped_rate(0.44 * DRAG, DRAG), DRAG / 2.0]
    assert rates[0] > DRAG / 4
    np.testing.assert_allclose(adapt(device, [decay(r) for r in rates]), DRAG, rtol=0)


def test_an_unsteady_or_rising_energy_keeps_the_drag(device):
    """Two modes (the faster not yet gone: the rates over the last interval and the window differ by
    60 %, both below c / 4), a rate rising 3 % a check (the transient after a cut, 4.6 % over the
    window), a rising energy, and a history shorter than the window: nothing read. The same two
    modes once the faster has died out read the slower; a rate drifting up 0.1 % a check (a steady
    creep) is read, at its last interval's rate."""
    slow, fast = overdamped_rate(0.1 * DRAG, DRAG), 0.5 * DRAG
    two_modes = decay(slow, checks=24) + decay(fast, checks=24) * 1e3
    rising = rates(slow * 1.03 ** np.arange(11))
    for series in (two_modes, rising, decay(-slow)):
        assert adapt(device, [series])[0] == DRAG
    assert adapt(device, [decay(slow, checks=WINDOW - 1)])[0] == DRAG
    late = decay(slow, checks=80)[-12:] + decay(fast, checks=80)[-12:] * 1e3
    assert adapt(device, [late])[0] == pytest.approx(0.2 * DRAG, rel=1e-6)
    drift = slow * 1.001 ** np.arange(11)
    expected = 2.0 * math.sqrt(drift[-1] * (DRAG - drift[-1]))
    assert adapt(device, [rates(drift)])[0] == pytest.approx(expected, rel=1e-9)


def test_the_drag_stops_at_its_floor(device):
    """A mode far softer than the drag was set for (omega = c / 100) gets the floor, not 2 omega."""
    drag = adapt(device, [decay(overdamped_rate(0.01 * DRAG, DRAG), checks=12)])[0]
    assert drag == pytest.approx(DRAG_FLOOR * CEILING, rel=EXACT)
    assert 2.0 * 0.01 * DRAG < DRAG_FLOOR * CEILING


def test_a_creeping_packing_reads_the_same_modulus_in_far_fewer_steps(device):
    """A 5 mm on-off packing at 5 % along its stiff axis creeps along a soft mode the axial drag
    overdamps (measured: 12,150 steps with the drag fixed, +1.0e-4 from the tight read). Adapted, it
    reads within 2e-4 of the tight read (KE/E 1e-12, residual 1e-6, e_change 1e-7; twice the
    certificate's tolerance, as ``test_certificate``; measured +5e-5) in less than a third of the
    steps (measured 2,800), and the fixed drag reads within it too."""
    pk = pack_specimen(0.005, R, 0.05, 0.654, 4.53, seed=1)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    young = law_modulus(direction_cosines(branch, np.eye(3)), E_PAPER, "on_off")
    world = World(pk.position, pk.radius, build_bonds(pk.position, pk.radius, pk.bond_pairs, young), axis=0,
                  strain=0.05)
    adapted = Batch([world], SolverOptions(), device=device).run()[0]
    fixed = Batch([world], SolverOptions(mass_damping_adaptive=False), device=device).run()[0]
    tight = Batch([world], SolverOptions(tolerance=1e-12, residual_tol=1e-6, e_change_tol=1e-7),
                  device=device).run()[0]
    print(f"adapted {adapted.E / tight.E - 1:+.2e} ({adapted.steps} steps), fixed {fixed.E / tight.E - 1:+.2e} "
          f"({fixed.steps}), tight {tight.steps}")
    assert adapted.converged and fixed.converged and tight.converged
    assert adapted.E == pytest.approx(tight.E, rel=READ)
    assert fixed.E == pytest.approx(tight.E, rel=READ)
    assert 3 * adapted.steps < fixed.steps


@pytest.mark.parametrize("solver, adaptive, flagged", [
    ({}, True, True),                                      # the default relaxation
    ({"mass_damping_adaptive": False}, False, False),      # the drag held fixed
    ({"preset": "paper"}, False, False),                   # the paper's: no mass drag at all
    ({"preset": "paper", "mass_damping": 0.5, "mass_damping_adaptive": True}, True, True),
])
def test_the_spec_field_reaches_the_worlds(solver, adaptive, flagged):
    """``solver.mass_damping_adaptive`` sets the kernels' option, and the world flag only where a mass
    drag is in force."""
    spec = parse_spec({"name": "drag", "specimen": {"arrangement": "regular", "size": 8 * R, "element_radius": R},
                       "tests": {"in_axis": ["x"], "off_axis_deg": []}, "solver": solver})
    options = solver_options(spec)
    assert options.mass_damping_adaptive is adaptive
    flags = world_setup([lattice_world(4, axis=0)], options, bound_step=False).flags
    assert bool(flags[0] & int(FLAG_ADAPT_DRAG)) is flagged

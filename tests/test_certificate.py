"""The certificate's ``e_change`` (kernels/measure.py) against histories of E with a known limit.

A creep ``E_k = E_inf (1 + A q^k)`` changes by a factor ``R = q^W`` from one window of W checks to
the next; what is left of it at check n, ``E_inf A q^n``, is the geometric sum of the changes still
to come, ``|d2| R / (1 - R)``: the figure must read it exactly, where the largest change over one
window reads ``1 - R`` of it (a slow creep, R near 1, read by that alone looks settled long before
it is). An oscillation is read by its largest change over the window; a creep that does not slow
down by ``MAX_CREEP_WINDOWS`` windows of its change; a creep that turns (two modes of opposite
signs, E standing still at the turn) is not readable until it has gone one way for two windows.
And on a creeping 5 mm packing, against a tight read.
"""

import math

import numpy as np
import pytest
import warp as wp

from orthodem.kernels.batch import Batch
from orthodem.kernels.bonds import build_bonds
from orthodem.kernels.laws import direction_cosines, law_modulus
from orthodem.kernels.measure import INFINITE, MAX_CREEP_WINDOWS, TURN_FLOOR, e_change
from orthodem.kernels.packing import pack_specimen
from orthodem.kernels.types import (
    HIST_E,
    HIST_ELASTIC,
    HIST_KINETIC,
    HIST_RESIDUAL,
    HIST_STEP,
    HISTORY_FIELDS,
    SolverOptions,
    World,
)
from tests.helpers import E_PAPER, R

E_INF = 100.0e6    # [Pa]
WINDOW = 8         # checks in one window
EXACT = 1e-9       # closed-form sums in float64
TOL = 1e-4         # e_change_tol of the converged preset


@wp.kernel
def _read(history: wp.array3d(dtype=wp.float64), window: int, tol: wp.float64,
          modulus_in: wp.array(dtype=wp.float64), change_out: wp.array(dtype=wp.float64)):
    w = wp.tid()
    change_out[w] = e_change(history, w, history.shape[1], window, modulus_in[w], tol)


def read(device, series: list[np.ndarray], window: int = WINDOW) -> np.ndarray:
    """``e_change`` of each series of E [Pa]: its last value is this check, the others the history."""
    hist = np.zeros((len(series), len(series[0]) - 1, len(HISTORY_FIELDS)))
    for w, e in enumerate(series):
        hist[w, :, HIST_E] = e[:-1]
    modulus = wp.array([e[-1] for e in series], dtype=wp.float64, device=device)
    out = wp.zeros(len(series), dtype=wp.float64, device=device)
    wp.launch(_read, dim=len(series), inputs=[wp.array(hist, dtype=wp.float64, device=device), window, TOL, modulus],
              outputs=[out], device=device)
    return out.numpy()


def creep(amplitude: float, ratio: float, checks: int) -> np.ndarray:
    """``E_inf (1 + A R^(k / W))``, k = 0..checks: a creep falling by ``ratio`` per window."""
    return E_INF * (1.0 + amplitude * ratio ** (np.arange(checks + 1) / WINDOW))


def window_change(e: np.ndarray) -> float:
    return float(np.abs(e[-1] - e[-WINDOW - 1:-1]).max() / abs(e[-1]))


def test_a_slow_creep_reads_what_is_left_of_it(device):
    """Creeps from above and below, slow and fast (R = 0.97, 0.8, 0.3 per window): the figure is
    |E - E_inf| / E, or the change over the window where that is larger (R < 1/2); for R = 0.97 the
    change over one window is 3 % of it (below a tolerance of 1e-4 while E is still 0.25 % off)."""
    series = [creep(a, q, 6 * WINDOW) for a, q in ((0.003, 0.97), (-0.003, 0.97), (0.01, 0.8), (-0.02, 0.3))]
    got = read(device, series)
    for e, g in zip(series, got):
        np.testing.assert_allclose(g, max(abs(e[-1] - E_INF) / e[-1], window_change(e)), rtol=EXACT)
    assert got[3] == pytest.approx(window_change(series[3]), rel=EXACT)
    assert got[3] > abs(series[3][-1] - E_INF) / series[3][-1]
    slow = series[0]
    assert window_change(slow) < 1e-4 < got[0] and got[0] > 2e-3


def test_an_oscillation_reads_its_largest_change_over_the_window(device):
    """E_inf (1 + a sin(2 pi k / W)) over whole periods: d1 = d2 = 0, nothing to extrapolate."""
    k = np.arange(3 * WINDOW + 1)
    e = E_INF * (1.0 + 1e-4 * np.sin(2 * math.pi * k / WINDOW + 0.3))
    np.testing.assert_allclose(read(device, [e])[0], window_change(e), rtol=EXACT)


def test_a_creep_that_does_not_slow_down_counts_the_cap(device):
    """A steady drift by c per check (R = 1): MAX_CREEP_WINDOWS windows of its change; one barely slowing
    (R = 0.999) is capped alike."""
    k = np.arange(3 * WINDOW + 1)
    drift = E_INF * (1.0 + 1e-7 * k)
    slowing = creep(1e-3, 0.999, 3 * WINDOW)
    got = read(device, [drift, slowing])
    np.testing.assert_allclose(got[0], MAX_CREEP_WINDOWS * 1e-7 * WINDOW * E_INF / drift[-1], rtol=1e-6)
    np.testing.assert_allclose(got[1], MAX_CREEP_WINDOWS * abs(slowing[-1] - slowing[-WINDOW - 1]) / slowing[-1],
                               rtol=EXACT)


def test_a_window_of_history_is_needed_two_for_the_extrapolation(device):
    """With fewer than W earlier checks the figure is undefined (INFINITE): no certificate yet; with W
    to 2 W - 1 it is the largest change over the window alone; from 2 W the creep's extrapolation."""
    assert read(device, [creep(3e-3, 0.97, WINDOW - 1)])[0] == pytest.approx(INFINITE)
    for checks in (WINDOW, 2 * WINDOW - 1):
        e = creep(3e-3, 0.97, checks)
        np.testing.assert_allclose(read(device, [e])[0], window_change(e), rtol=EXACT)
    e = creep(3e-3, 0.97, 2 * WINDOW)
    np.testing.assert_allclose(read(device, [e])[0], abs(e[-1] - E_INF) / e[-1], rtol=EXACT)


def test_a_creep_that_turns_is_not_read_until_it_goes_one_way(device):
    """Two modes of opposite signs, ``E_inf (1 + 0.1 q1^k - 0.003 q2^k)`` with a fast q1 = 0.85 and a
    slow q2 = 0.995 per check: E falls, turns at check 44 and creeps back up. Read two checks after
    the turn it is INFINITE (the largest change over the window alone reads 5e-5, below the
    tolerance, while E is 0.23 % off); two windows after the turn the creep reads at least what is
    left of it (the window before it, holding the turn, barely moved: capped at MAX_CREEP_WINDOWS),
    and once the fast mode has died out of both windows it reads what is left of it (seven windows
    on; until then the fast mode makes r larger: read high, never low)."""
    k = np.arange(200)
    e = E_INF * (1.0 + 0.1 * 0.85 ** k - 0.003 * 0.995 ** k)
    turn = int(np.argmin(e))
    near, after, clear = e[: turn + 3], e[: turn + 2 * WINDOW + 2], e[: turn + 7 * WINDOW + 1]
    assert turn > 2 * WINDOW and window_change(near) < TOL and abs(near[-1] / E_INF - 1) > 2e-3
    assert read(device, [near])[0] == pytest.approx(INFINITE)
    left = abs(after[-1] - E_INF) / after[-1]
    assert read(device, [after])[0] >= left > 10 * window_change(after)
    left = abs(clear[-1] - E_INF) / clear[-1]
    assert read(device, [clear])[0] == pytest.approx(left, rel=0.05) and window_change(clear) < left / 10


def triangle(half: int, checks: int) -> np.ndarray:
    """A zigzag 0, 1, .., half, half - 1, .., 0, 1, .. over checks + 1 checks."""
    k = np.arange(checks + 1) % (2 * half)
    return np.minimum(k, 2 * half - k).astype(float)


def test_a_turn_after_a_long_run_is_a_creep_reversing_a_short_one_an_oscillation(device):
    """Zigzags with steps of 2 x TURN_FLOOR x tol / W: one going up 1.5 windows and down again turns
    after a run longer than a window (INFINITE); one turning every half window is an oscillation
    (its largest change over the window); the same short zigzag at half the floor has no
    direction (its largest change, never the creep's extrapolation)."""
    step = 2 * TURN_FLOOR * TOL / WINDOW
    long_run = E_INF * (1.0 + step * triangle(3 * WINDOW // 2, 4 * WINDOW))
    short = E_INF * (1.0 + step * triangle(WINDOW // 2, 4 * WINDOW))
    quiet = E_INF * (1.0 + 0.25 * step * triangle(WINDOW // 2, 4 * WINDOW))
    assert read(device, [long_run])[0] == pytest.approx(INFINITE)
    np.testing.assert_allclose(read(device, [short, quiet]), [window_change(short), window_change(quiet)], rtol=EXACT)


def window_change_read(result, window: int, load_steps: int, opt: SolverOptions) -> tuple[float, int]:
    """(E [Pa], step) where the largest change over one window alone, the certificate before the creep's
    extrapolation, would have read ``result``'s history (with the same energy and residual limits)."""
    h = result.history
    e = h[:, HIST_E]
    for k in range(window, len(h)):
        at_rest = (h[k, HIST_STEP] >= load_steps and h[k, HIST_KINETIC] <= opt.tolerance * h[k, HIST_ELASTIC]
                   and h[k, HIST_RESIDUAL] <= opt.residual_tol)
        if at_rest and np.abs(e[k] - e[k - window:k]).max() <= opt.e_change_tol * abs(e[k]):
            return float(e[k]), int(h[k, HIST_STEP])
    raise AssertionError("the window change alone never reads it")


def test_a_creeping_packing_is_read_where_it_settles(device):
    """A 5 mm on-off packing (E_b 100 / 5 / 1 MPa) compressed 5 % along its stiff axis creeps along a slow
    overdamped mode by about 1e-4 of E a period for tens of periods (measured: the window change alone
    reads it at 2,600 steps, +0.35 % from the tight read). The default reads it within 2e-4 of the tight
    read (KE/E 1e-9, residual 1e-6, e_change 1e-7), and the window change alone on the same history is
    more than 0.2 % off: the extrapolation is what reads it. The drag is held fixed here: adapted
    (``tests/test_adaptive_drag.py``) the creep is over in a fifth of the steps, and the window change
    alone then reads 3.3e-4 off."""
    pk = pack_specimen(0.005, R, 0.05, 0.654, 4.53, seed=1)
    branch = pk.position[pk.bond_pairs[:, 1]] - pk.position[pk.bond_pairs[:, 0]]
    young = law_modulus(direction_cosines(branch, np.eye(3)), E_PAPER, "on_off")
    world = World(pk.position, pk.radius, build_bonds(pk.position, pk.radius, pk.bond_pairs, young), axis=0,
                  strain=0.05)
    opt = SolverOptions(mass_damping_adaptive=False)
    batch = Batch([world], opt, device=device)
    default = batch.run()[0]
    tight = Batch([world], SolverOptions(tolerance=1e-9, residual_tol=1e-6, e_change_tol=1e-7), device=device).run()[0]
    early, step = window_change_read(default, int(batch.model.world_window.numpy()[0]), int(batch.model.n_load[0]), opt)
    print(f"default {default.E / tight.E - 1:+.2e} ({default.steps} steps), window change alone "
          f"{early / tight.E - 1:+.2e} ({step}), tight {tight.steps} steps")
    assert default.converged and tight.converged
    assert default.E == pytest.approx(tight.E, rel=2e-4)
    assert abs(early / tight.E - 1) > 2e-3 and step < default.steps


def test_a_creep_that_has_just_turned_is_not_read(device):
    """A fast transient and a slow creep of opposite signs, the transient over within a window: E (the
    recorded history of a 5 mm packing along X at 5 % from the affine start, W = 2 checks, relative to
    its tight read) rose for three checks, fell for two and creeps back up. Its largest change over
    the window is below the tolerance while E is still 0.16 % off: not readable (INFINITE) until it has
    gone up for two windows; a zigzag turning every half window still reads its largest change."""
    recorded = np.array([-4.700e-3, -3.014e-3, -1.923e-3, -1.673e-3, -1.718e-3, -1.727e-3, -1.695e-3,
                         -1.660e-3, -1.620e-3])
    e = E_INF * (1.0 + recorded)
    assert np.abs(e[-1] - e[-3:-1]).max() / e[-1] < TOL < abs(recorded[-1])
    assert read(device, [e], window=2)[0] == pytest.approx(INFINITE)
    step = 4 * TURN_FLOOR * TOL / WINDOW
    zigzag = E_INF * (1.0 + step * triangle(WINDOW // 2, 4 * WINDOW + 2))
    np.testing.assert_allclose(read(device, [zigzag])[0], window_change(zigzag), rtol=EXACT)

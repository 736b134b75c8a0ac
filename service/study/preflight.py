"""What a study's runs will cost, checked before any batch is built.

The kernels count steps in int32 and keep one history row (64 B) per check
of every world. With ``time_step: "bound"`` the step of a world is the
Gershgorin bound (``kernels.bonds.stable_time_step``) and its ramp is
``load_periods`` first periods (``kernels.build.first_period``): both known
from the world alone, so the ramp's step count is known before the run. A
large bond-modulus contrast with a low ``safety`` and long ramps reaches
10^10 steps (measured: E_b 1e12/1e6/1e6, safety 0.1, 20 periods, a 21^3
lattice): such a study is refused here with the reason instead of
overflowing. (``time_step: "power"`` measures its step while the batch is
built, a step 15-40 times the bound's, so the bound would over-estimate its
cost: its budget is bounded by the spec's ranges alone.)
"""

from __future__ import annotations

import math

from orthodem.kernels.bonds import stable_time_step
from orthodem.kernels.build import cross_section, first_period, stiffest_bond
from orthodem.kernels.types import SolverOptions, World
from orthodem.schemas.spec import MAX_RECORDS, MAX_STEPS, SpecError


def ramp_steps(world: World, options: SolverOptions) -> float:
    """Steps of the loading ramp of ``world`` with the bound time step (as ``kernels.build`` sets them)."""
    length, _, _, area = cross_section(world.position, world.radius, world.axis)
    k_contact = options.contact_stiffness * stiffest_bond(world)
    dt = stable_time_step(world.radius, world.density, world.bonds, k_contact, options.safety)
    dt /= math.sqrt(1.0 + options.local_damping)
    return options.load_periods * first_period(world, area, length) / dt


def check_budgets(worlds: list[World], options: SolverOptions, labels: list[str]) -> None:
    """Refuse (SpecError) runs whose step budget (the spec's, or the kernels' default of
    10 ramps + 50,000) passes MAX_STEPS, or whose checks pass MAX_RECORDS."""
    if options.time_step != "bound" or not worlds:
        return
    worst, label = max((ramp_steps(w, options), lab) for w, lab in zip(worlds, labels) if w.plates)
    budget = options.max_steps or 10 * worst + 50_000
    if options.max_steps is None and budget > MAX_STEPS:
        raise SpecError([f"run {label} would need about {worst:.3g} steps for its loading ramp alone (the bound "
                         f"time step), a budget beyond the limit of {MAX_STEPS}: use solver.time_step 'power', "
                         f"a larger solver.safety, fewer solver.load_periods or a smaller bond-modulus contrast"])
    if budget / options.check_every > MAX_RECORDS:
        raise SpecError([f"run {label} would record about {budget / options.check_every:.3g} checks, more than the "
                         f"limit of {MAX_RECORDS}: raise solver.check_every"])

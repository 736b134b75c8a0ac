"""Frictionless plates normal to the load (docs/method.md §6, "rigid, frictionless plates").

Two plates normal to the world's load axis ``a``: the fixed one at the
specimen's low end, the moving one at its high end, travelling ``plate(t)``
towards the fixed one. An element's gaps to them are ``gap0 + u_a`` and
``gap0' - u_a - plate`` (``gap0`` the gaps before the test, 0 for the
extreme elements, ``u`` its displacement): the state is a displacement, so the
gaps are small numbers in float32 too.

Rigid contact (the default, ``CONTACT_RIGID``): an exact unilateral
constraint. An element that reaches a plate is *held* by it: its normal
coordinate and velocity are set by the plate at every step (``elem_predict``)
and the normal component of its force is the plate's reaction, counted while
the bonds push it against the plate; it is released, and moves freely again,
the step its bonds pull it away (``elem_correct``). No stiffness is involved,
so the modulus is the rigid-plate limit by construction, and the plates add
nothing to the stable time step. Frictionless: the tangential motion of a held
element is free.

Penalty contact (``CONTACT_PENALTY``, the paper's code): a normal spring
``k_c`` on the overlap with viscous damping ``2 eta sqrt(k_c m)``, clamped at
zero (no tension); its answer depends on ``k_c``, which is why it is not the
default (docs/internals/kernels.md#plates-and-the-rigid-rotation).
"""

import functools
from typing import Callable, NamedTuple

import warp as wp

from .precision import Precision

FREE, HELD_LO, HELD_HI = wp.constant(0), wp.constant(1), wp.constant(2)
"""``elem_contact`` values: free, held by the fixed plate, held by the moving plate."""


class ContactFuncs(NamedTuple):
    """Warp functions of the plate contacts (see the module docstring)."""

    hold: Callable
    rigid_reaction: Callable
    penalty_forces: Callable


@functools.cache
def contact_funcs(p: Precision) -> ContactFuncs:
    """The contact functions for precision ``p``."""
    S = p.scalar

    @wp.func
    def hold(contact: int, gap_lo: S, gap_hi: S) -> int:
        """Contact state after a drift: a held element stays held (only its force releases it);
        a free one is caught by the plate it reached."""
        if contact != FREE:
            return contact
        if gap_lo <= S(0.0):
            return HELD_LO
        if gap_hi <= S(0.0):
            return HELD_HI
        return FREE

    @wp.func
    def rigid_reaction(contact: int, f_n: S) -> S:
        """Reaction [N] (>= 0) of the plate holding an element whose other forces have the normal
        component ``f_n`` [N] (along the load axis); negative when those forces pull it away."""
        if contact == HELD_LO:
            return -f_n
        if contact == HELD_HI:
            return f_n
        return S(-1.0)

    @wp.func
    def penalty_forces(gap_lo: S, gap_hi: S, v_n: S, plate_rate: S, kc: S, cc: S):
        """Normal forces [N] (>= 0) of the fixed and the moving plate on an element with normal
        velocity ``v_n`` [m/s]; the moving plate approaches at ``plate_rate`` [m/s]."""
        f_lo = S(0.0)
        f_hi = S(0.0)
        if gap_lo < S(0.0):
            f_lo = wp.max(-kc * gap_lo - cc * v_n, S(0.0))
        if gap_hi < S(0.0):
            f_hi = wp.max(-kc * gap_hi + cc * (v_n + plate_rate), S(0.0))
        return f_lo, f_hi

    return ContactFuncs(hold, rigid_reaction, penalty_forces)

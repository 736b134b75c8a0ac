"""An independent reference: the linear static solution of the same bond network.

Six DOF per element (displacement u, small rotation vector theta). Each beam's
12 x 12 stiffness is the Hessian of its small-strain energy

    U = 1/2 k_ax e^2 + 2 k_b (a.a + a.b + b.b) + 1/2 k_t phi^2,
    e = n.(u_j - u_i),  psi = n x (u_j - u_i) / L0,
    a = P theta_i - psi,  b = P theta_j - psi,  P = I - n n^T,  phi = n.(theta_j - theta_i),

assembled with scipy.sparse and solved directly. Nothing of the DEM's code is
used but the bond constants and the specimen's geometry (``World``).

Plates (frictionless, normal to the load axis a; the moving one displaced by
``delta = strain x L`` towards the fixed one):

- ``contact="rigid"``: exact unilateral constraints solved by an active set.
  An element held by the fixed plate has ``u_a = -gap_lo``, by the moving one
  ``u_a = gap_hi - delta`` (its gaps before the test); the set starts with
  the elements that touch and is updated until every held element is pushed
  by its plate (reaction of the right sign) and no free element penetrates.
- ``contact="penalty"``: the elements touching a plate before the test are
  tied to it by the normal spring ``k_c`` of the DEM's penalty contact.

Rigid modes the frictionless plates leave free: with ``rotation="suppressed"``
(the DEM's default) the constraint ``sum m r x u + I theta = 0`` (three
Lagrange multipliers, r the rest position about the centre of mass) removes
the rigid rotation exactly as the DEM's projection does, and ``sum m u_b = 0``
the lateral translations; with ``"free"`` they are pinned by springs 1e-9
times the stiffest bond (as before), which a linear solve needs.

The modulus is read exactly as the DEM reads it (eqs. 8-10): mean plate
reaction (the plates' multipliers, which hold the bonds and the rotation
constraint's share on the held elements) over the section, regression
strain over the elements not held by a plate.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from orthodem.kernels.bonds import element_mass
from orthodem.kernels.build import cross_section
from orthodem.kernels.types import World


def _skew(v):
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1),
                     np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], 1)


def bond_stiffness(n, len0, k_ax, k_b, k_t, phi=None) -> np.ndarray:
    """(B, 12, 12) beam stiffness matrices, DOF order (u_i, theta_i, u_j, theta_j).

    With a Timoshenko shear parameter ``phi`` the bending energy is
    ``k_b / (1 + phi) ((2 + phi/2)(a.a + b.b) + 2 (1 - phi/2) a.b)``.
    """
    phi = np.zeros_like(len0) if phi is None else phi
    B = len(n)
    eye = np.broadcast_to(np.eye(3), (B, 3, 3))
    proj = eye - n[:, :, None] * n[:, None, :]
    cross_n = _skew(n) / len0[:, None, None]          # psi = cross_n @ (u_j - u_i)
    zero = np.zeros((B, 3, 3))
    g_e = np.concatenate([-n, np.zeros((B, 3)), n, np.zeros((B, 3))], 1)[:, None, :]
    g_a = np.concatenate([cross_n, proj, -cross_n, zero], 2)
    g_b = np.concatenate([cross_n, zero, -cross_n, proj], 2)
    g_p = np.concatenate([np.zeros((B, 3)), -n, np.zeros((B, 3)), n], 1)[:, None, :]
    t = lambda m: np.transpose(m, (0, 2, 1))  # noqa: E731
    k = (k_ax[:, None, None] * t(g_e) @ g_e
         + (2 * k_b / (1 + phi))[:, None, None] * ((2 + phi / 2)[:, None, None] * (t(g_a) @ g_a + t(g_b) @ g_b)
                                                   + (1 - phi / 2)[:, None, None] * (t(g_a) @ g_b + t(g_b) @ g_a))
         + k_t[:, None, None] * t(g_p) @ g_p)
    return k


def stiffness_matrix(world: World) -> sp.csr_matrix:
    """Global (6 N, 6 N) bond stiffness, DOF order (u, theta) per element."""
    b = world.bonds
    n_el = len(world.radius)
    k = bond_stiffness(b.direction, b.len0, b.stiff[:, 0], b.stiff[:, 1], b.stiff[:, 2], b.stiff[:, 3])
    dofs = np.concatenate([6 * b.pairs[:, :1] + np.arange(6), 6 * b.pairs[:, 1:] + np.arange(6)], 1)
    rows = np.repeat(dofs, 12, axis=1)
    cols = np.tile(dofs, (1, 12))
    return sp.coo_matrix((k.ravel(), (rows.ravel(), cols.ravel())), shape=(6 * n_el, 6 * n_el)).tocsr()


def rigid_mode_rows(world: World) -> np.ndarray:
    """(5, 6 N) constraint rows: the rotation ``sum m r x u + I theta`` (3) and the lateral
    translations ``sum m u_b`` (2) of the specimen."""
    n_el = len(world.radius)
    mass, inertia = element_mass(world.radius, world.density)
    r = world.position - mass @ world.position / mass.sum()
    rows = np.zeros((5, n_el, 6))
    for k in range(3):  # (r x u)_k = (e_k x r) . u
        rows[k, :, :3] = mass[:, None] * np.cross(np.eye(3)[k], r)
        rows[k, :, 3 + k] = inertia
    for row, b in zip((3, 4), [a for a in range(3) if a != world.axis]):
        rows[row, :, b] = mass
    return rows.reshape(5, 6 * n_el)


def _solve(K, rows, fixed: np.ndarray, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimise 1/2 u K u with ``u[fixed] = value`` and ``rows u = 0``: u (6 N,) and the force
    (6 N,) the plates must apply on the fixed DOFs (their multipliers; 0 elsewhere)."""
    n = K.shape[0]
    free = np.setdiff1d(np.arange(n), fixed)
    u = np.zeros(n)
    u[fixed] = value
    K_ff = K[free][:, free]
    rhs = -K[free][:, fixed] @ value
    if rows is None:
        u[free] = spla.spsolve(K_ff.tocsc(), rhs)
        constraint = np.zeros(n)
    else:
        C_f = sp.csr_matrix(rows[:, free])
        saddle = sp.bmat([[K_ff, C_f.T], [C_f, None]]).tocsc()
        sol = spla.splu(saddle).solve(np.concatenate([rhs, -rows[:, fixed] @ value]))
        u[free] = sol[: len(free)]
        constraint = rows.T @ sol[len(free):]  # K u + C^T mu = plate forces
    plates = np.zeros(n)
    plates[fixed] = (K @ u + constraint)[fixed]
    return u, plates


def _pinning(world: World, K) -> sp.csr_matrix:
    """Springs 1e-9 times the stiffest bond on every DOF (the free rigid modes of a linear solve)."""
    b = world.bonds
    return sp.diags(1e-9 * b.stiff[:, 0].max() * np.tile([1, 1, 1, 0, 0, 0], len(world.radius))
                    + 1e-9 * b.stiff[:, 1].max() * np.tile([0, 0, 0, 1, 1, 1], len(world.radius)))


SLACK = 1e-3
"""A contact whose reaction (over the largest) or penetration (over the plate travel) stays below this
when the active set cycles is at its limit (zero gap, zero force): either choice is the solution."""


def _rigid_plates(world: World, K, rows, delta: float, gaps: np.ndarray, max_passes: int = 50):
    """Active-set solve of the rigid unilateral plates: (u (N, 6), held (N,) 0/1/2, reactions (N,))."""
    ax, n_el = world.axis, len(world.radius)
    held = np.where(gaps[:, 0] <= 0.0, 1, np.where(gaps[:, 1] <= 0.0, 2, 0))
    seen = set()
    for _ in range(max_passes):
        idx = np.flatnonzero(held)
        target = np.where(held[idx] == 1, -gaps[idx, 0], gaps[idx, 1] - delta)
        u, plates = _solve(K, rows, 6 * idx + ax, target)
        u, push = u.reshape(n_el, 6), plates.reshape(n_el, 6)[:, ax]   # the plates' force along the load
        reaction = np.where(held == 1, push, np.where(held == 2, -push, 0.0))
        gap_lo, gap_hi = gaps[:, 0] + u[:, ax], gaps[:, 1] - u[:, ax] - delta
        pull = -np.minimum(reaction, 0.0) / max(np.abs(reaction).max(), 1e-300)
        dig = -np.minimum(np.minimum(gap_lo, gap_hi), 0.0) * (held == 0) / delta
        release, catch = (held > 0) & (pull > 1e-9), (held == 0) & (dig > 1e-9)
        key = held.tobytes()
        if not release.any() and not catch.any() or key in seen and max(pull.max(), dig.max()) < SLACK:
            return u, held, reaction
        seen.add(key)
        held[release] = 0
        held[catch] = np.where(gap_lo[catch] < gap_hi[catch], 1, 2)
    raise RuntimeError("active set did not settle")


def _penalty_plates(world: World, K, rows, delta: float, gaps: np.ndarray, k_contact_factor: float,
                    max_passes: int = 50):
    """Penalty springs ``k_c`` on the overlap of the elements that penetrate a plate (an active set:
    the springs act where the solution overlaps, as the DEM's penalty contact does)."""
    ax, n_el = world.axis, len(world.radius)
    kc = k_contact_factor * world.bonds.stiff[:, 0].max()
    held = np.where(gaps[:, 0] <= 0.0, 1, np.where(gaps[:, 1] <= 0.0, 2, 0))
    for _ in range(max_passes):
        diag, rhs = np.zeros(6 * n_el), np.zeros(6 * n_el)
        dof = 6 * np.arange(n_el) + ax
        diag[dof[held > 0]] = kc
        rhs[dof[held == 1]] = -kc * gaps[held == 1, 0]                 # spring on -(gap_lo + u_a)
        rhs[dof[held == 2]] = kc * (gaps[held == 2, 1] - delta)        # spring on -(gap_hi - u_a - delta)
        A = K + sp.diags(diag)
        if rows is None:
            u = spla.spsolve(A.tocsc(), rhs)
        else:
            saddle = sp.bmat([[A, sp.csr_matrix(rows).T], [sp.csr_matrix(rows), None]]).tocsc()
            u = spla.splu(saddle).solve(np.concatenate([rhs, np.zeros(len(rows))]))[: 6 * n_el]
        u = u.reshape(n_el, 6)
        over_lo, over_hi = -(gaps[:, 0] + u[:, ax]), -(gaps[:, 1] - u[:, ax] - delta)
        new = np.where(over_lo > 0.0, 1, np.where(over_hi > 0.0, 2, 0))
        if np.array_equal(new, held):
            reaction = np.where(held == 1, kc * over_lo, np.where(held == 2, kc * over_hi, 0.0))
            return u, held, reaction
        held = new
    raise RuntimeError("penalty contact set did not settle")


def plate_gaps(world: World) -> np.ndarray:
    """(N, 2) gaps [m] of every element to the fixed (low) and the moving (high) plate before the test."""
    _, lo, hi, _ = cross_section(world.position, world.radius, world.axis)
    x = world.position[:, world.axis]
    return np.stack([x - world.radius - lo, hi - x - world.radius], axis=1)


def static_modulus(world: World, contact: str = "rigid", rotation: str = "suppressed",
                   k_contact_factor: float = 1.0) -> dict:
    """Small-strain modulus [Pa] of ``world`` under its compression test (see the module docstring)."""
    ax = world.axis
    length, lo, hi, area = cross_section(world.position, world.radius, world.axis)
    K = stiffness_matrix(world)
    rows = rigid_mode_rows(world) if rotation == "suppressed" else None
    if rows is None:
        K = K + _pinning(world, K)
    delta = world.strain * length
    gaps = plate_gaps(world)
    if contact == "rigid":
        u, held, reaction = _rigid_plates(world, K, rows, delta, gaps)
    else:
        u, held, reaction = _penalty_plates(world, K, rows, delta, gaps, k_contact_factor)
    f_low, f_high = reaction[held == 1].sum(), reaction[held == 2].sum()
    inner = held == 0
    s = world.position[:, ax]
    x0 = s[inner] - s[inner].mean()
    eps = -np.sum(x0 * (u[inner, ax] - u[inner, ax].mean())) / np.sum(x0**2)
    force = 0.5 * (f_low + f_high)
    center = 0.5 * ((world.position - world.radius[:, None]).min(0) + (world.position + world.radius[:, None]).max(0))
    poisson = {}
    for lat in [(ax + 1) % 3, (ax + 2) % 3]:
        y0 = world.position[inner, lat] - center[lat]
        y0 = y0 - y0.mean()
        spread = np.sum(y0**2)  # zero for a cut one element across ``lat``: no lateral strain to read there
        poisson[lat] = np.sum(y0 * (u[inner, lat] - u[inner, lat].mean())) / spread / eps if spread > 0 else np.nan
    return {"E": force / (area * eps), "force": force, "strain": eps, "poisson": poisson,
            "reaction_balance": (f_high - f_low) / force, "touching": int((held > 0).sum()), "u": u}

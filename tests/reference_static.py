"""An independent reference: the linear static solution of the same bond network.

Six DOF per element (displacement u, small rotation vector theta). Each beam's
12 x 12 stiffness is the Hessian of its small-strain energy

    U = 1/2 k_ax e^2 + 2 k_b (a.a + a.b + b.b) + 1/2 k_t phi^2,
    e = n.(u_j - u_i),  psi = n x (u_j - u_i) / L0,
    a = P theta_i - psi,  b = P theta_j - psi,  P = I - n n^T,  phi = n.(theta_j - theta_i),

assembled with scipy.sparse and solved once. Plates: the elements touching a
plate plane before the test are tied to it by the same normal penalty spring
``k_c`` as the DEM contact; the moving plate is displaced by ``strain x L``.
Rigid modes the frictionless plates leave free are pinned by springs 1e-9
times the stiffest bond. The modulus is read exactly as the DEM reads it
(eqs. 8-10): mean plate reaction over the section, regression strain over the
elements not touching a plate.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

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


def static_modulus(world: World, k_contact_factor: float = 1.0, touch_tol: float = 1e-3) -> dict:
    """Small-strain modulus [Pa] of ``world`` under its compression test."""
    b = world.bonds
    n_el = len(world.radius)
    K = stiffness_matrix(world)

    ax = world.axis
    length, lo, hi, area = cross_section(world.position, world.radius, ax)
    s = world.position[:, ax]
    tol = touch_tol * world.radius
    low = s - world.radius <= lo + tol
    high = s + world.radius >= hi - tol
    kc = k_contact_factor * b.stiff[:, 0].max()
    delta = world.strain * length
    diag = np.zeros(6 * n_el)
    rhs = np.zeros(6 * n_el)
    diag[6 * np.flatnonzero(low) + ax] += kc
    diag[6 * np.flatnonzero(high) + ax] += kc
    rhs[6 * np.flatnonzero(high) + ax] += -kc * delta
    diag += 1e-9 * b.stiff[:, 0].max() * np.tile([1, 1, 1, 0, 0, 0], n_el) \
        + 1e-9 * b.stiff[:, 1].max() * np.tile([0, 0, 0, 1, 1, 1], n_el)
    u = spla.spsolve((K + sp.diags(diag)).tocsc(), rhs).reshape(n_el, 6)

    f_low = np.sum(-kc * u[low, ax])
    f_high = np.sum(kc * (u[high, ax] + delta))
    inner = ~(low | high)
    x0 = s[inner] - s[inner].mean()
    eps = -np.sum(x0 * (u[inner, ax] - u[inner, ax].mean())) / np.sum(x0**2)
    force = 0.5 * (f_low + f_high)
    center = 0.5 * ((world.position - world.radius[:, None]).min(0) + (world.position + world.radius[:, None]).max(0))
    poisson = {}
    for lat in [(ax + 1) % 3, (ax + 2) % 3]:
        y0 = world.position[inner, lat] - center[lat]
        y0 = y0 - y0.mean()
        poisson[lat] = np.sum(y0 * (u[inner, lat] - u[inner, lat].mean())) / np.sum(y0**2) / eps
    return {"E": force / (area * eps), "force": force, "strain": eps, "poisson": poisson,
            "reaction_balance": (f_high - f_low) / force, "touching": int((low | high).sum())}

"""Bond constants of the beam model (docs/method.md §2), computed once on the host.

Section: ``r_b = radius_ratio (r_i + r_j) / 2``, one ratio for all bonds or one
per bond (direction-dependent sections), ``S = pi r_b^2``,
``I_b = pi r_b^4 / 4``, ``J = 2 I_b``, ``G = E / (2 (1 + nu))``.
Elements are created with identity orientation, so both body-frame chord
directions equal the initial chord ``n0`` and both torsion references equal one
unit vector normal to ``n0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


def element_mass(radius: np.ndarray, density: float) -> tuple[np.ndarray, np.ndarray]:
    """Mass [kg] and moment of inertia [kg m^2] of solid spheres, each (N,)."""
    mass = density * 4.0 / 3.0 * np.pi * radius**3
    return mass, 0.4 * mass * radius**2


@dataclass
class BondModel:
    """Per-bond values, all (B,) or (B, 3), SI, and the beam constants they give.

    pairs: (B, 2) int with i < j; len0 [m]; direction: (B, 3) unit n0 (body
    frames of both ends); reference: (B, 3) unit torsion reference normal to n0;
    radius: beam radius r_b [m]; young [Pa]; area S [m^2]; inertia I_b [m^4];
    m_red [kg] and i_red [kg m^2]: reduced mass and moment of inertia of each
    pair; poisson nu [1]; damping eta [1] (``beam.py``); kappa: the Timoshenko
    shear coefficient, 0 for Euler–Bernoulli.

    The beam constants ``stiff`` (B, 4) and ``damp`` (B, 3) (``beam_constants``)
    are computed from these on first use, on the host. A batch does not ask
    for them: its expansion kernel computes them on the device from ``young``
    and the geometry (``expand.py``), bit for bit the same. A packed study's
    runs each have their own moduli (a law in a frame), so holding their
    constants on the host would cost 56 B a bond a run of fresh memory, whose
    first touch threads take in turn: planning measured several times slower
    that way (docs/internals/kernels.md#beam-constants-on-the-device).
    """

    pairs: np.ndarray
    len0: np.ndarray
    direction: np.ndarray
    reference: np.ndarray
    radius: np.ndarray
    young: np.ndarray
    area: np.ndarray
    inertia: np.ndarray
    m_red: np.ndarray
    i_red: np.ndarray
    poisson: float = 0.3
    damping: float = 0.2
    kappa: float = 0.0

    @cached_property
    def stiff(self) -> np.ndarray:
        """(E S / L0 [N/m], E I_b / L0 [N m], G J / L0 [N m], Phi) (B, 4), Phi the Timoshenko shear
        parameter (0 for Euler–Bernoulli)."""
        return beam_constants(self)[0]

    @cached_property
    def damp(self) -> np.ndarray:
        """(c_ax [N s/m], beta_b [s], c_tor [N m s]) (B, 3)."""
        return beam_constants(self)[1]

    def axial_stiffness(self) -> np.ndarray:
        """E S / L0 [N/m] (B,), as ``stiff[:, 0]`` (bit for bit), without the other constants."""
        return self.young * self.area / self.len0


def beam_constants(b: BondModel) -> tuple[np.ndarray, np.ndarray]:
    """``stiff`` (B, 4) and ``damp`` (B, 3) of ``b`` (docs/method.md §2): ``k_ax = E S / L0``, ``k_b = E I_b /
    L0``, ``k_tor = G J / L0`` (``G = E / (2 (1 + nu))``, ``J = 2 I_b``), ``Phi = 12 E I_b / (kappa G S
    L0^2)``; ``c_ax = 2 eta sqrt(k_ax m_red)``, ``beta_b = 2 eta / sqrt(6 k_b / i_red)``, ``c_tor = 2 eta
    sqrt(k_tor i_red)``. ``expand.beam_row`` is the same arithmetic in the same order."""
    shear = b.young / (2.0 * (1.0 + b.poisson))
    k_ax = b.young * b.area / b.len0
    k_b = b.young * b.inertia / b.len0
    k_tor = shear * 2.0 * b.inertia / b.len0
    if b.kappa > 0.0:
        phi = 12.0 * b.young * b.inertia / (b.kappa * shear * b.area * b.len0**2)
    else:
        phi = np.zeros_like(b.len0)
    c_ax = 2.0 * b.damping * np.sqrt(k_ax * b.m_red)
    beta_b = 2.0 * b.damping / np.sqrt(6.0 * k_b / b.i_red)
    c_tor = 2.0 * b.damping * np.sqrt(k_tor * b.i_red)
    return np.stack([k_ax, k_b, k_tor, phi], axis=1), np.stack([c_ax, beta_b, c_tor], axis=1)


def canonical_pairs(pairs: np.ndarray) -> np.ndarray:
    """Bond pairs (B, 2) with each row sorted, so that results never depend on i/j order."""
    return np.sort(np.asarray(pairs, dtype=np.int64).reshape(-1, 2), axis=1)


def torsion_reference(n0: np.ndarray) -> np.ndarray:
    """A unit vector normal to each unit vector of ``n0`` (B, 3)."""
    helper = np.zeros_like(n0)
    helper[np.arange(len(n0)), np.argmin(np.abs(n0), axis=1)] = 1.0
    ref = np.cross(n0, helper)
    return ref / np.linalg.norm(ref, axis=1, keepdims=True)


@dataclass
class BondGeometry:
    """What the bond constants of a specimen share whatever the moduli: pairs
    (B, 2) i < j, len0 [m], direction (B, 3), reference (B, 3), radius r_b [m],
    area S [m^2], inertia I_b [m^4], reduced mass m_red [kg] and reduced
    moment of inertia i_red [kg m^2] of each pair."""

    pairs: np.ndarray
    len0: np.ndarray
    direction: np.ndarray
    reference: np.ndarray
    radius: np.ndarray
    area: np.ndarray
    inertia: np.ndarray
    m_red: np.ndarray
    i_red: np.ndarray


def bond_radius(radius: np.ndarray, pairs: np.ndarray, radius_ratio: float | np.ndarray = 1.0) -> np.ndarray:
    """Beam radius ``r_b = radius_ratio (r_i + r_j) / 2`` [m] (B,) of bonds ``pairs`` (B, 2)
    between spheres of ``radius`` (N,) [m]; radius_ratio: a scalar or (B,) [1], > 0."""
    ratio = np.asarray(radius_ratio, dtype=np.float64)
    if ratio.ndim and ratio.shape != (len(pairs),):
        raise ValueError(f"radius_ratio must be a scalar or one per bond ({len(pairs)},), not {ratio.shape}")
    if np.any(ratio <= 0.0):
        raise ValueError("radius_ratio must be > 0")
    return (ratio if ratio.ndim else float(ratio)) * 0.5 * (radius[pairs[:, 0]] + radius[pairs[:, 1]])


def bond_geometry(position: np.ndarray, radius: np.ndarray, pairs: np.ndarray,
                  radius_ratio: float | np.ndarray = 1.0, density: float = 1000.0) -> BondGeometry:
    """The geometry of bonds ``pairs`` (B, 2) between spheres at ``position`` (N, 3) [m] of
    ``radius`` (N,) [m]; radius_ratio: one ratio or one per bond (B,) [1] (``bond_radius``);
    density [kg/m^3]."""
    pairs = canonical_pairs(pairs)
    i, j = pairs[:, 0], pairs[:, 1]
    d = position[j] - position[i]
    len0 = np.linalg.norm(d, axis=1)
    if np.any(len0 <= 0.0):
        raise ValueError("bonded elements must not coincide")
    n0 = d / len0[:, None]
    rb = bond_radius(radius, pairs, radius_ratio)
    mass, moment = element_mass(radius, density)
    return BondGeometry(pairs, len0, n0, torsion_reference(n0), rb, np.pi * rb**2, np.pi * rb**4 / 4.0,
                        mass[i] * mass[j] / (mass[i] + mass[j]), moment[i] * moment[j] / (moment[i] + moment[j]))


def bonds_from_geometry(
    g: BondGeometry,
    young: np.ndarray,
    poisson: float = 0.3,
    damping: float = 0.2,
    model: str = "euler_bernoulli",
    shear_coefficient: float | None = None,
) -> BondModel:
    """The bonds of geometry ``g`` with Young's moduli ``young`` (B,) or scalar [Pa] (see
    ``build_bonds``); their beam constants are computed where they are used (``BondModel``)."""
    young = np.broadcast_to(np.asarray(young, dtype=np.float64), g.len0.shape).copy()
    if model == "timoshenko":
        kappa = shear_coefficient if shear_coefficient is not None else 6 * (1 + poisson) / (7 + 6 * poisson)
        if kappa <= 0:
            raise ValueError("shear_coefficient must be > 0")
    elif model == "euler_bernoulli":
        kappa = 0.0
    else:
        raise ValueError(f"model must be 'euler_bernoulli' or 'timoshenko', not {model!r}")
    return BondModel(pairs=g.pairs, len0=g.len0, direction=g.direction, reference=g.reference, radius=g.radius,
                     young=young, area=g.area, inertia=g.inertia, m_red=g.m_red, i_red=g.i_red,
                     poisson=float(poisson), damping=float(damping), kappa=float(kappa))


def build_bonds(
    position: np.ndarray,
    radius: np.ndarray,
    pairs: np.ndarray,
    young: np.ndarray,
    poisson: float = 0.3,
    radius_ratio: float | np.ndarray = 1.0,
    density: float = 1000.0,
    damping: float = 0.2,
    model: str = "euler_bernoulli",
    shear_coefficient: float | None = None,
) -> BondModel:
    """Beam constants for bonds ``pairs`` between spheres at ``position`` (N, 3) [m].

    young: (B,) or scalar bond Young's modulus [Pa]; radius_ratio: scalar or (B,)
    (``bond_radius``); damping: fraction eta of
    critical damping of each bond mode (see ``beam.py``); model:
    ``"euler_bernoulli"`` or ``"timoshenko"``, the latter with shear
    coefficient ``k`` (default ``6 (1 + nu) / (7 + 6 nu)``, a solid circle) and
    shear parameter ``Phi = 12 E I / (k G S L0^2)``.
    """
    return bonds_from_geometry(bond_geometry(position, radius, pairs, radius_ratio, density), young, poisson,
                               damping, model, shear_coefficient)


def stable_time_step(
    radius: np.ndarray,
    density: float,
    bonds: BondModel,
    k_contact: float,
    safety: float,
) -> float:
    """Stable explicit time step [s] of one specimen (docs/method.md §3).

    Bounds the highest angular frequency by Gershgorin's theorem on the
    mass-normalised stiffness matrix ``M^-1/2 K M^-1/2``: each element's
    translational row collects per bond ``k_t / m_i`` (diagonal),
    ``k_t / sqrt(m_i m_j)`` (neighbour) and the bending couplings
    ``6 E I / L0^2 / sqrt(m I)``, with ``k_t = E S / L0 + 12 E I / L0^3``; the
    rotational row ``(4 E I / L0 + G J / L0) / I_i``, ``(2 E I / L0 + G J / L0) /
    sqrt(I_i I_j)`` and the same couplings; a plate adds ``k_contact / m_i``.
    Every bond damping term is stiffness-proportional (``beta = c / k``), so the
    highest mode has damping ratio ``zeta = max(beta) omega_max / 2``, and the step is
    ``safety * 2 / omega_max * (sqrt(1 + zeta^2) - zeta)``.
    """
    mass, moment = element_mass(radius, density)
    i, j = bonds.pairs[:, 0], bonds.pairs[:, 1]
    k_ax, k_b, k_tor = bonds.stiff[:, :3].T  # Euler-Bernoulli bounds Timoshenko from above
    l0 = bonds.len0
    k_t = k_ax + 12.0 * k_b / l0**2
    k_c = 6.0 * k_b / l0
    rows_t = np.zeros(len(radius))
    rows_r = np.zeros(len(radius))
    for a, b in ((i, j), (j, i)):
        rows_t += np.bincount(a, k_t / mass[a] + k_t / np.sqrt(mass[a] * mass[b])
                              + k_c / np.sqrt(mass[a] * moment[a]) + k_c / np.sqrt(mass[a] * moment[b]),
                              minlength=len(radius))
        rows_r += np.bincount(a, (4.0 * k_b + k_tor) / moment[a] + (2.0 * k_b + k_tor) / np.sqrt(moment[a] * moment[b])
                              + 2.0 * k_c / np.sqrt(mass[a] * moment[a]) + 2.0 * k_c / np.sqrt(mass[b] * moment[a]),
                              minlength=len(radius))
    rows_t += k_contact / mass
    omega = np.sqrt(max(rows_t.max(), rows_r.max()))
    # every damping term is stiffness-proportional with beta = c / k
    beta = np.concatenate([bonds.damp[:, 0] / k_ax, bonds.damp[:, 1], bonds.damp[:, 2] / k_tor])
    zeta = float(np.max(beta)) * omega / 2.0
    return safety * 2.0 / omega * (np.sqrt(1.0 + zeta**2) - zeta)

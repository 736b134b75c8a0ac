"""What a study reports from its measured moduli (method.md §7, eqs. 11–13)."""

from __future__ import annotations

import numpy as np


def hankinson(alpha_deg, e0: float, e90: float) -> np.ndarray:
    """Eq. (11): ``E0 E90 / (E0 sin^2 a + E90 cos^2 a)`` [Pa] at angles ``alpha_deg``."""
    a = np.deg2rad(np.asarray(alpha_deg, dtype=float))
    return e0 * e90 / (e0 * np.sin(a) ** 2 + e90 * np.cos(a) ** 2)


def relative_error(measured, reference) -> np.ndarray:
    """Eq. (13): ``(E - E_th) / E_th`` at each angle."""
    measured, reference = np.asarray(measured, float), np.asarray(reference, float)
    return (measured - reference) / reference


def nrmse(alpha_deg, measured, reference) -> float:
    """Eq. (12) exactly as printed in the paper:
    ``sqrt(sum (E - E_th)^2) / (n (max E - min E))`` over the angles strictly
    between 0 and 90 degrees (``n`` of them), ``max E - min E`` taken over all
    measured angles. (Not the usual RMSE / range: the paper's own Table 6 cannot
    be recomputed from it; rankings, not values, compare.)
    """
    a = np.asarray(alpha_deg, float)
    e, th = np.asarray(measured, float), np.asarray(reference, float)
    inner = (a > 0) & (a < 90)
    n = int(inner.sum())
    spread = float(e.max() - e.min())
    if n == 0 or spread == 0.0:
        return float("nan")
    return float(np.sqrt(np.sum((e[inner] - th[inner]) ** 2)) / (n * spread))


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof = 1; 0 for a single value)."""
    v = np.asarray(values, dtype=float)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def anisotropy(e_i: float, e_j: float, e_k: float) -> dict[str, float]:
    """Degrees of anisotropy ``E_i/E_j``, ``E_i/E_k``, ``E_j/E_k``."""
    return {"Ei_Ej": e_i / e_j, "Ei_Ek": e_i / e_k, "Ej_Ek": e_j / e_k}

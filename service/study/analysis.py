"""What a study reports from its measured moduli (docs/method.md §7, eqs. 11–13).

A figure that is undefined for the data (no inner angles, a zero spread, a
missing modulus) is ``None``, never NaN or infinity: the result is JSON.
"""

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


def nrmse_undefined(alpha_deg, measured) -> str | None:
    """Why eq. (12) is undefined for these angles [deg] and moduli [Pa], or None when it is defined."""
    a, e = np.asarray(alpha_deg, float), np.asarray(measured, float)
    if not np.any((a > 0) & (a < 90)):
        return "needs inner angles strictly between 0 and 90 deg"
    if float(e.max() - e.min()) == 0.0:
        return "the measured moduli do not vary over the angles (max E = min E)"
    return None


def nrmse(alpha_deg, measured, reference) -> float | None:
    """Eq. (12) exactly as printed in the paper:
    ``sqrt(sum (E - E_th)^2) / (n (max E - min E))`` over the angles strictly
    between 0 and 90 degrees (``n`` of them), ``max E - min E`` taken over all
    measured angles. (Not the usual RMSE / range: the paper's own Table 6 cannot
    be recomputed from it; rankings, not values, compare.) None where
    ``nrmse_undefined`` gives a reason.
    """
    if nrmse_undefined(alpha_deg, measured) is not None:
        return None
    a = np.asarray(alpha_deg, float)
    e, th = np.asarray(measured, float), np.asarray(reference, float)
    inner = (a > 0) & (a < 90)
    return float(np.sqrt(np.sum((e[inner] - th[inner]) ** 2)) / (int(inner.sum()) * float(e.max() - e.min())))


def mean_std(values) -> tuple[float | None, float | None]:
    """Mean and sample standard deviation (ddof = 1; 0 for a single value) of the values that
    are defined (not None); (None, None) when none is."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return None, None
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


def anisotropy(e_i: float | None, e_j: float | None, e_k: float | None) -> dict[str, float | None]:
    """Degrees of anisotropy ``E_i/E_j``, ``E_i/E_k``, ``E_j/E_k`` (None where a modulus is missing or 0)."""
    return {"Ei_Ej": _ratio(e_i, e_j), "Ei_Ek": _ratio(e_i, e_k), "Ej_Ek": _ratio(e_j, e_k)}


def orthotropic_fit(alpha_deg, measured, nu_ij: float = 0.0) -> dict:
    """Least-squares fit of the orthotropic compliance law to an off-axis curve:

        1 / E(a) = cos^4 a / E_i + sin^4 a / E_j + (1 / G_ij - 2 nu_ij / E_i) sin^2 a cos^2 a

    with ``E_i = E(0)``, ``E_j = E(90)`` the measured ends and ``nu_ij`` the
    measured Poisson ratio; the one unknown coefficient of ``sin^2 cos^2`` is
    fitted linearly in compliance over the inner angles. Returns G [Pa], nu,
    E_fit (at every angle) and rmse [Pa] of E_fit against the measurement; G and
    rmse are None, with ``reason``, when no inner angle fixes the coefficient or the
    fitted compliance gives no positive G.
    """
    a = np.deg2rad(np.asarray(alpha_deg, float))
    e = np.asarray(measured, float)
    e_i, e_j = e[np.argmin(a)], e[np.argmax(a)]
    c2, s2 = np.cos(a) ** 2, np.sin(a) ** 2
    base = c2**2 / e_i + s2**2 / e_j
    mixed = s2 * c2
    inner = mixed > 1e-12
    if not inner.any():
        return {"G": None, "nu": float(nu_ij), "E_fit": None, "rmse": None,
                "reason": "the fit needs inner angles strictly between 0 and 90 deg"}
    coef = float(np.sum(mixed[inner] * (1.0 / e[inner] - base[inner])) / np.sum(mixed[inner] ** 2))
    compliance = coef + 2.0 * nu_ij / e_i
    e_fit = 1.0 / (base + coef * mixed)
    if not compliance > 0.0 or not np.all(np.isfinite(e_fit)):
        return {"G": None, "nu": float(nu_ij), "E_fit": None, "rmse": None,
                "reason": "the fitted shear compliance is not positive: the curve is not an orthotropic law's"}
    return {"G": float(1.0 / compliance), "nu": float(nu_ij), "E_fit": e_fit.tolist(),
            "rmse": float(np.sqrt(np.mean((e_fit - e) ** 2)))}

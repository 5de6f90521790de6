"""Beverloo's law for a slot: the peer baseline of the arch model.

    Q_Bev = C (1 - eps) sqrt(g) (D - k d)^(3/2)        [m^2/s, solid volume per unit slot length]
    W_Bev = rho L Q_Bev                                  [kg/s, slot of length L]

The 2-D (slot) form of Beverloo et al. (1961) with the empty-annulus correction
D - k d. **Assumptions, not fits:** k = 1.5 (Beverloo's value, also the seed paper's
k_p) and C = 1.03, a commonly quoted discharge coefficient for slots (see
``shared/reference/arch-model.md``); both are parameters. The law is 0 where
D <= k d (no effective opening). numpy broadcasting over all arguments.
"""

from __future__ import annotations

import numpy as np

from model.arch import G_DEFAULT

#: discharge coefficient of the slot law (assumption: commonly quoted slot value) [-]
C_DEFAULT = 1.03
#: empty-annulus coefficient (assumption: Beverloo's k = 1.5) [-]
K_DEFAULT = 1.5


def beverloo_slot(
    d: np.ndarray | float,
    D: np.ndarray | float,
    eps: np.ndarray | float,
    *,
    C: float = C_DEFAULT,
    k: float = K_DEFAULT,
    g: float = G_DEFAULT,
) -> np.ndarray | float:
    """Beverloo slot flow Q [m^2/s] for particle diameter d [m], slot width D [m], porosity eps [-].

    Returns a float for scalar inputs, an array otherwise; 0 where D <= k d.
    """
    d_a, D_a, e_a = (np.asarray(x, dtype=float) for x in (d, D, eps))
    if np.any(d_a <= 0) or np.any(D_a <= 0) or not np.all(np.isfinite(d_a) & np.isfinite(D_a)):
        raise ValueError("d and D must be finite and > 0 m")
    if np.any(e_a < 0) or np.any(e_a >= 1) or not np.all(np.isfinite(e_a)):
        raise ValueError("eps must be in [0, 1)")
    if not (C > 0 and k >= 0 and g > 0):
        raise ValueError("need C > 0, k >= 0, g > 0")
    opening = np.maximum(D_a - k * d_a, 0.0)
    q = C * (1.0 - e_a) * np.sqrt(g) * opening**1.5
    return float(q) if q.ndim == 0 else q


def beverloo_mass_flow(
    d: np.ndarray | float,
    D: np.ndarray | float,
    eps: np.ndarray | float,
    rho: np.ndarray | float,
    L: np.ndarray | float,
    *,
    C: float = C_DEFAULT,
    k: float = K_DEFAULT,
    g: float = G_DEFAULT,
) -> np.ndarray | float:
    """Beverloo mass flow W = rho L Q_Bev [kg/s]; rho particle density [kg/m^3], L slot length [m]."""
    q = np.asarray(beverloo_slot(d, D, eps, C=C, k=k, g=g))
    return _scalar_or_array(np.asarray(rho, dtype=float) * np.asarray(L, dtype=float) * q)


def _scalar_or_array(x: np.ndarray) -> np.ndarray | float:
    return float(x) if x.ndim == 0 else x

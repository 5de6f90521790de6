"""Analytical free-fall arch model (Tang, Chan & Zhu 2022) and the Beverloo slot law.

numpy only; no Warp. See docs/arch-model.md.

    from model import predict, predict_array, beverloo_slot
    r = predict(2.27e-3, 25e-3, 25.3, 0.35)        # d [m], D [m], phi [deg], eps -> ArchResult
    r.M, r.S0, r.Q_eq5, r.Q_eq6, r.status          # 17, 0.01136 m, 6.29e-3 m^2/s, 6.63e-3 m^2/s, OK
"""

from model.arch import (
    CLOSURES,
    DEFAULT_CLOSURE,
    G_DEFAULT,
    KP_DEFAULT,
    ArchModelError,
    ArchResult,
    Reason,
    eq5_flow,
    eq6_flow,
    predict,
)
from model.beverloo import beverloo_mass_flow, beverloo_slot
from model.inverse import fit_slot_length, fit_slot_length_to_rows, invert_d
from model.vectorized import ArchArrays, predict_array

__all__ = [
    "CLOSURES",
    "DEFAULT_CLOSURE",
    "G_DEFAULT",
    "KP_DEFAULT",
    "ArchArrays",
    "ArchModelError",
    "ArchResult",
    "Reason",
    "beverloo_mass_flow",
    "beverloo_slot",
    "eq5_flow",
    "eq6_flow",
    "fit_slot_length",
    "fit_slot_length_to_rows",
    "invert_d",
    "predict",
    "predict_array",
]

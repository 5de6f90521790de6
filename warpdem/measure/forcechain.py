"""Force-chain statistics of one frame's contact list (numpy only; no Warp).

A pure function of the Frame: the live run loop and ``warpdem replay --stats`` get identical
numbers for identical frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from warpdem.frame import Frame

#: Frame fields :func:`force_chain_stats` reads (``id`` only for the coordination number)
FORCECHAIN_FIELDS = frozenset({"i", "j", "fn", "id"})

PERCENTILES = (10, 50, 90, 99)


@dataclass(frozen=True)
class ForceChainStats:
    """Statistics of the normal contact forces of one frame [N]. Force entries are ``None`` when
    the frame has no contacts (never NaN)."""

    contact_count: int  #: contacts counted (particle-particle, plus particle-wall if included)
    particle_contact_count: int  #: particle-particle contacts (``j >= 0``)
    wall_contact_count: int  #: particle-wall contacts (``j < 0``)
    fn_mean_N: float | None
    fn_max_N: float | None
    fn_p10_N: float | None
    fn_p50_N: float | None
    fn_p90_N: float | None
    fn_p99_N: float | None
    strong_fraction: float | None  #: fraction of the contacts with fn > mean fn
    strong_force_share: float | None  #: share of the total fn carried by those strong contacts
    coordination: float | None  #: mean contacts per particle: (2 pp + pw) / particles (walls counted)

    def to_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


def force_chain_stats(frame: Frame, *, include_walls: bool = True) -> ForceChainStats:
    """Force-chain statistics of ``frame`` (needs ``i``, ``j``, ``fn``; ``id`` for the coordination).

    ``include_walls``: count particle-wall contacts in the force statistics (the coordination
    number always counts them once, as one contact of one particle)."""
    if frame.fn is None or frame.j is None:
        raise ValueError("force-chain statistics need the contact fields 'j' and 'fn'")
    fn_all = np.asarray(frame.fn, dtype=np.float64)
    wall = np.asarray(frame.j) < 0
    n_w = int(wall.sum())
    n_pp = int(wall.size - n_w)
    fn = fn_all if include_walls else fn_all[~wall]
    n_particles = None if frame.id is None else int(np.asarray(frame.id).shape[0])
    coord = None
    if n_particles:
        coord = float((2 * n_pp + n_w) / n_particles)
    if fn.size == 0:
        return ForceChainStats(0, n_pp, n_w, *([None] * 8), coordination=coord)
    mean = float(fn.mean())
    pct = [float(v) for v in np.percentile(fn, PERCENTILES)]
    strong = fn > mean
    total = float(fn.sum())
    return ForceChainStats(
        contact_count=int(fn.size),
        particle_contact_count=n_pp,
        wall_contact_count=n_w,
        fn_mean_N=mean,
        fn_max_N=float(fn.max()),
        fn_p10_N=pct[0],
        fn_p50_N=pct[1],
        fn_p90_N=pct[2],
        fn_p99_N=pct[3],
        strong_fraction=float(strong.mean()),
        strong_force_share=float(fn[strong].sum() / total) if total > 0 else 0.0,
        coordination=coord,
    )

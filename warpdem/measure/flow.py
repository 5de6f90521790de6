"""Discharge flow rate from crossing events: steady window, error bar, clog detection.

Input: the discharge events of a run, i.e. the times [s] at which grains crossed the orifice
plane (see :meth:`warpdem.hopper.HopperGeometry.crossed_orifice`) and their masses [kg], plus the
gate-opening time ``t_open_s`` and the end of the run ``t_end_s``.

Status (:func:`analyze_discharge`; :class:`DischargeMonitor` applies the same rule online):

* ``"clogged"``: the first gap of at least ``clog_timeout_s`` without a crossing (counting from
  ``t_open_s``, between events, and up to ``t_end_s``) that either ends with the flow resuming or
  reaches ``t_end_s`` with grains still above the orifice. The clog time is the last crossing
  before the gap (``t_open_s`` if none); later events are ignored. A clogged run reports the flow
  rate it had before the clog when that window is long enough, else no rate: never a rate of 0.
* ``"drained"``: the silo has emptied down to its dead zone. Either no grain is left above the
  opening (the bed over it is gone) and the flow stopped or dwindled to a trickle: a final gap of
  at least ``clog_timeout_s``, or nothing left in the silo, or (the trickle rule) the discharge
  rate over the last ``clog_timeout_s`` (grains crossing in ``(t - T, t]``, a full window after
  ``t_open_s``) below ``drained_rate_fraction`` (default 0.01) times the steady rate, the peak
  rate over the same window length (the largest number of grains that crossed in any
  ``(t_k - T, t_k]`` ending at an event ``t_k``, over ``T``; ``drained_rate_fraction = 0``
  switches the trickle rule off). Or (the repose rule) over the last ``clog_timeout_s`` (a full
  window after ``t_open_s``) fewer than one grain on average could still be brought to the
  opening by gravity.

  The repose rule (:func:`reachable_by_gravity`): a flat-bottomed silo keeps a dead zone on the
  floor shoulders beside the opening. A grain there can reach the opening under gravity only if
  it lies above the opening or above the line that rises from the nearer edge of the opening at
  the angle of repose ``theta``, ``tan(theta) = mu`` (the friction angle, the angle the arch
  model uses): ``bottom > s tan(theta)``, ``bottom`` the height of the grain's lowest point above
  the orifice plane, ``s`` the horizontal distance of its centre from the edge. Grains below that
  line rest on a slope no steeper than the angle of repose, or on the floor, where gravity does no
  work along the way to the opening. The count is averaged over the samples of the window
  (:class:`DischargeMonitor`) because discs without rolling resistance keep creeping off such
  heaps: a grain now and then rises over the line and rolls off. That creep is the trickle that
  kept the seed scene from ever meeting the trickle rule (~200 grains after the silo emptied, a
  few per cent of the peak rate for seconds); "fewer than one grain on average" is the point at
  which only single grains are left on the move.
* ``"time_limit"``: otherwise (the run was stopped while grains still flowed).

Steady window ``[a, b]`` (the rule): ``a = t_open_s + skip_start_s`` skips the start transient;
``b`` is the earliest of the end of the flow (the clog time, or ``t_end_s``) and the event at
which the mass still in the silo falls below ``end_mass_fraction`` of the mass at opening
(``mass_initial_kg``), which cuts the final drain when the fill gets low. With
``mass_initial_kg=None`` (e.g. a run with reinjection, whose inventory is constant) there is no
drain cut, except for a drained run, where the total discharged mass stands in for it. A window
with fewer than ``min_events`` events gives no rate (``note`` says why).

Rate and uncertainty: ``W = (mass crossing in [a, b)) / (b - a)`` [kg/s]. Its standard error is
from **batch means**: the window is cut into ``batches`` equal intervals, the rate of each is
taken and ``stderr = sd(batch rates) / sqrt(batches)`` (1 sigma), combined in quadrature with the
count resolution ``0.5 * mean event mass / (b - a)`` (a window edge cuts at most one event, which
matters only for very regular streams). Batch means make no Poisson assumption: they stay valid
for correlated (bursty) flow as long as a batch is much longer than the correlation time of the
flow (for the seed scene, arch breaking at D/v ~ 10 ms vs batches of ~0.3 s). With 10 batches the
error of W lies within 1 stderr about 66 % of the time (Student t, 9 dof), within 2 about 92 %.

Per unit length (``length_m``): 2D rates are per disc thickness, 3D slot rates per slot length
(the depth): ``Q = W / (rho_s * length)`` [m^2/s] is the solid area flux through the slot;
a circular orifice has no length and reports the solid volume flux ``W / rho_s`` [m^3/s].
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "STATUSES",
    "SteadyWindowRule",
    "FlowResult",
    "analyze_discharge",
    "find_clog",
    "DischargeMonitor",
    "recent_rate",
    "trickle_rates",
    "reachable_by_gravity",
]

STATUSES = ("drained", "clogged", "time_limit")


@dataclass(frozen=True)
class SteadyWindowRule:
    """The steady-window and batch settings (module doc); ``from_run_config`` reads ``[run]``."""

    skip_start_s: float = 0.25
    end_mass_fraction: float = 0.3
    batches: int = 10
    min_events: int = 50

    def __post_init__(self) -> None:
        if self.skip_start_s < 0 or not 0 <= self.end_mass_fraction < 1:
            raise ValueError("need skip_start_s >= 0 and 0 <= end_mass_fraction < 1")
        if self.batches < 2 or self.min_events < self.batches:
            raise ValueError("need batches >= 2 and min_events >= batches")

    @classmethod
    def from_run_config(cls, run: Any) -> SteadyWindowRule:
        return cls(run.steady_skip_start_s, run.steady_end_mass_fraction, run.steady_batches, run.steady_min_events)


@dataclass(frozen=True)
class FlowResult:
    """Outcome of :func:`analyze_discharge`. Rates are None when no steady window was found.

    ``mass_rate_kg_s``, ``solid_rate_m3_s`` and ``particles_per_s`` are through the simulated
    orifice (2D: for the disc thickness); ``q_m2_s`` is ``solid_rate_m3_s / length_m`` (2D: solid
    area flux per unit thickness; 3D slot: per unit slot length; None for a circle). ``*_err``:
    1-sigma batch-means standard errors. ``batch_mass_rates_kg_s``: the batch rates."""

    status: str
    t_open_s: float
    t_end_s: float
    events: int
    mass_out_kg: float
    clog_time_s: float | None
    window_s: tuple[float, float] | None
    window_events: int
    particles_per_s: float | None
    particles_per_s_err: float | None
    mass_rate_kg_s: float | None
    mass_rate_err_kg_s: float | None
    solid_rate_m3_s: float | None
    solid_rate_err_m3_s: float | None
    length_m: float | None
    q_m2_s: float | None
    q_err_m2_s: float | None
    batch_mass_rates_kg_s: tuple[float, ...] = ()
    method: str = "batch_means"
    note: str = ""

    @property
    def has_rate(self) -> bool:
        return self.mass_rate_kg_s is not None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["window_s"] = list(self.window_s) if self.window_s else None
        d["batch_mass_rates_kg_s"] = list(self.batch_mass_rates_kg_s)
        return d

    def results_flow_rate(self, dim: int) -> dict[str, Any]:
        """The ``flow_rate`` block of ``results.json`` (issue 4 keys): ``particles_per_s``,
        ``solid_rate`` (2D: m^2/s per unit thickness; 3D: m^3/s), ``mass_rate`` (2D: kg/s per metre
        of thickness; 3D: kg/s), ``stderr`` (same sub-keys), ``window_s``; plus
        ``solid_rate_per_length_m2_s`` for a 3D slot."""
        per = self.length_m if (dim == 2 and self.length_m) else 1.0

        def div(v: float | None, k: float) -> float | None:
            return None if v is None else v / k

        solid = self.q_m2_s if dim == 2 else self.solid_rate_m3_s
        solid_err = self.q_err_m2_s if dim == 2 else self.solid_rate_err_m3_s
        out: dict[str, Any] = {
            "particles_per_s": self.particles_per_s,
            "solid_rate": solid,
            "mass_rate": div(self.mass_rate_kg_s, per),
            "stderr": {
                "particles_per_s": self.particles_per_s_err,
                "solid_rate": solid_err,
                "mass_rate": div(self.mass_rate_err_kg_s, per),
            },
            "window_s": list(self.window_s) if self.window_s else None,
            "method": self.method,
            "window_events": self.window_events,
        }
        if dim == 3 and self.length_m:
            out["solid_rate_per_length_m2_s"] = self.q_m2_s
            out["stderr"]["solid_rate_per_length_m2_s"] = self.q_err_m2_s
        return out


def find_clog(
    times_s: np.ndarray, t_open_s: float, t_end_s: float, clog_timeout_s: float, particles_above_orifice: int
) -> float | None:
    """Clog time [s] by the module rule, or None. ``times_s`` sorted."""
    edges = np.concatenate([[t_open_s], times_s[times_s >= t_open_s], [t_end_s]])
    gaps = np.diff(edges)
    long = np.flatnonzero(gaps >= clog_timeout_s)
    for k in long:
        final = k == gaps.size - 1
        if not final or particles_above_orifice > 0:  # the flow resumed, or grains remain stuck
            return float(edges[k])
    return None


def trickle_rates(times_s: np.ndarray, t_now_s: float, window_s: float) -> tuple[float, float]:
    """``(peak, recent)`` rates [grains/s] for the trickle rule (module doc): ``peak`` = the
    largest count of events in ``(t_k - T, t_k]`` over events ``t_k <= t_now_s``, ``recent`` =
    the count in ``(t_now_s - T, t_now_s]``, both over ``T = window_s``. ``times_s`` sorted."""
    t = times_s[times_s <= t_now_s]
    if t.size == 0:
        return 0.0, 0.0
    k = np.arange(t.size)
    peak = int(np.max(k - np.searchsorted(t, t - window_s, side="right") + 1))
    recent = int(t.size - np.searchsorted(t, t_now_s - window_s, side="right"))
    return peak / window_s, recent / window_s


def _trickle(peak: float, recent: float, fraction: float) -> bool:
    return peak > 0 and recent < fraction * peak


def reachable_by_gravity(
    height_m: ArrayLike, edge_distance_m: ArrayLike, radius_m: ArrayLike, tan_repose: float
) -> np.ndarray:
    """(n,) bool: grains that gravity can still bring to the opening (the repose rule, module doc).

    ``height_m``: centre heights above the orifice plane [m]; ``edge_distance_m``: horizontal
    distance of the centre from the nearer edge of the opening [m], <= 0 over the opening;
    ``radius_m``: radii [m]; ``tan_repose``: tangent of the angle of repose (>= 0). Grains below
    the plane (already out) are never reachable."""
    h = np.asarray(height_m, dtype=np.float64)
    s = np.asarray(edge_distance_m, dtype=np.float64)
    r = np.asarray(radius_m, dtype=np.float64)
    if not (math.isfinite(tan_repose) and tan_repose >= 0):
        raise ValueError(f"tan_repose must be finite and >= 0, got {tan_repose!r}")
    return (h >= 0) & ((s <= 0) | (h - r > s * tan_repose))


def analyze_discharge(
    times_s: ArrayLike,
    masses_kg: ArrayLike,
    *,
    t_open_s: float,
    t_end_s: float,
    density_kg_m3: float,
    length_m: float | None,
    clog_timeout_s: float,
    particles_above_orifice: int,
    particles_in_silo: int | None = None,
    mass_initial_kg: float | None = None,
    rule: SteadyWindowRule | None = None,
    drained_rate_fraction: float = 0.01,
    reaching_opening_mean: float | None = None,
) -> FlowResult:
    """Status, steady window and flow rate with its standard error (module doc for the rules).

    ``times_s``, ``masses_kg``: (n,) crossing times [s] and masses [kg] (any order);
    ``particles_above_orifice`` / ``particles_in_silo``: counts at ``t_end_s``;
    ``mass_initial_kg``: mass in the silo when the gate opened (None: no drain cut);
    ``length_m``: per-length normalisation (2D thickness, 3D slot depth; None for a circle);
    ``drained_rate_fraction``: the trickle rule's fraction of the steady rate (0: off);
    ``reaching_opening_mean``: the mean count, over the last ``clog_timeout_s``, of grains that
    gravity can bring to the opening (:func:`reachable_by_gravity`,
    :attr:`DischargeMonitor.reaching_mean`; None: the repose rule is off)."""
    rule = rule or SteadyWindowRule()
    t = np.asarray(times_s, dtype=np.float64).reshape(-1)
    m = np.asarray(masses_kg, dtype=np.float64).reshape(-1)
    if t.shape != m.shape:
        raise ValueError(f"times_s {t.shape} and masses_kg {m.shape} differ")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(m)) and np.all(m > 0)):
        raise ValueError("times must be finite and masses finite and > 0")
    if not t_end_s >= t_open_s or not clog_timeout_s > 0 or not density_kg_m3 > 0:
        raise ValueError("need t_end_s >= t_open_s, clog_timeout_s > 0, density_kg_m3 > 0")
    order = np.argsort(t, kind="stable")
    t, m = t[order], m[order]
    keep = t >= t_open_s
    t, m = t[keep], m[keep]

    clog = find_clog(t, t_open_s, t_end_s, clog_timeout_s, particles_above_orifice)
    if clog is not None:
        status = "clogged"
        keep = t <= clog
        t, m = t[keep], m[keep]
        t_stop = clog
    else:
        final_gap = t_end_s - (t[-1] if t.size else t_open_s)
        flow_stopped = final_gap >= clog_timeout_s or particles_in_silo == 0
        if not flow_stopped and t_end_s - t_open_s >= clog_timeout_s:
            flow_stopped = _trickle(*trickle_rates(t, t_end_s, clog_timeout_s), drained_rate_fraction)
        reposed = reaching_opening_mean is not None and reaching_opening_mean < 1.0
        status = "drained" if (particles_above_orifice == 0 and flow_stopped) or reposed else "time_limit"
        t_stop = t_end_s

    a = t_open_s + rule.skip_start_s
    b = t_stop
    m0 = mass_initial_kg if mass_initial_kg is not None else (float(m.sum()) if status == "drained" else None)
    if m0 is not None and t.size:
        cum = np.cumsum(m)
        hit = np.flatnonzero(m0 - cum < rule.end_mass_fraction * m0)
        if hit.size:
            b = min(b, float(t[hit[0]]))

    base = dict(
        status=status,
        t_open_s=float(t_open_s),
        t_end_s=float(t_end_s),
        events=int(t.size),
        mass_out_kg=float(m.sum()),
        clog_time_s=clog,
        length_m=length_m,
    )
    none = dict(
        particles_per_s=None,
        particles_per_s_err=None,
        mass_rate_kg_s=None,
        mass_rate_err_kg_s=None,
        solid_rate_m3_s=None,
        solid_rate_err_m3_s=None,
        q_m2_s=None,
        q_err_m2_s=None,
    )
    if not b > a:
        return FlowResult(
            **base,
            window_s=None,
            window_events=0,
            **none,
            note=f"no steady window: it would end at {b:.6g} s, before its start {a:.6g} s",
        )
    sel = (t >= a) & (t < b)
    n_w = int(sel.sum())
    if n_w < rule.min_events:
        return FlowResult(
            **base,
            window_s=(a, b),
            window_events=n_w,
            **none,
            note=f"only {n_w} events in the steady window (< min_events = {rule.min_events})",
        )
    tw, mw = t[sel], m[sel]
    span = b - a
    nb = rule.batches
    dt_b = span / nb
    idx = np.minimum(((tw - a) / dt_b).astype(np.int64), nb - 1)
    mass_b = np.bincount(idx, weights=mw, minlength=nb) / dt_b
    count_b = np.bincount(idx, minlength=nb) / dt_b
    m_mean = float(mw.mean())
    w = float(mw.sum() / span)
    n_rate = n_w / span
    w_err = math.hypot(float(mass_b.std(ddof=1)) / math.sqrt(nb), 0.5 * m_mean / span)
    n_err = math.hypot(float(count_b.std(ddof=1)) / math.sqrt(nb), 0.5 / span)
    vol, vol_err = w / density_kg_m3, w_err / density_kg_m3
    q = q_err = None
    if length_m:
        q, q_err = vol / length_m, vol_err / length_m
    return FlowResult(
        **base,
        window_s=(a, b),
        window_events=n_w,
        particles_per_s=n_rate,
        particles_per_s_err=n_err,
        mass_rate_kg_s=w,
        mass_rate_err_kg_s=w_err,
        solid_rate_m3_s=vol,
        solid_rate_err_m3_s=vol_err,
        q_m2_s=q,
        q_err_m2_s=q_err,
        batch_mass_rates_kg_s=tuple(float(x) for x in mass_b),
    )


class DischargeMonitor:
    """Online stop rule for the run loop (same rule as :func:`analyze_discharge`).

    Call :meth:`record` with the crossings of each step and :meth:`check` whenever convenient;
    ``check`` returns a status when the run should stop, else None."""

    def __init__(
        self, *, t_open_s: float, clog_timeout_s: float, time_limit_s: float, drained_rate_fraction: float = 0.01
    ) -> None:
        self.t_open_s = float(t_open_s)
        self.clog_timeout_s = float(clog_timeout_s)
        self.time_limit_s = float(time_limit_s)
        self.drained_rate_fraction = float(drained_rate_fraction)
        self.last_crossing_s: float | None = None
        self.crossings = 0
        self._window: deque[float] = deque()  # crossing times in (last - T, last]
        self.peak_count = 0  #: the most crossings in any (t_k - T, t_k] so far
        self._reach: deque[tuple[float, int]] = deque()  # (t, grains gravity can bring) in (t - T, t]

    def record(self, t_s: float, n_crossed: int) -> None:
        """``n_crossed`` grains crossed the orifice at time ``t_s`` [s] (calls in time order)."""
        if n_crossed > 0:
            t = float(t_s)
            self.crossings += int(n_crossed)
            self.last_crossing_s = t
            w = self._window
            w.extend([t] * int(n_crossed))
            while w[0] <= t - self.clog_timeout_s:
                w.popleft()
            self.peak_count = max(self.peak_count, len(w))

    def rates(self, t_s: float) -> tuple[float, float]:
        """``(peak, recent)`` rates [grains/s] of the trickle rule at ``t_s`` (:func:`trickle_rates`)."""
        T = self.clog_timeout_s
        recent = sum(1 for x in self._window if x > t_s - T)
        return self.peak_count / T, recent / T

    @property
    def quiet_since_s(self) -> float:
        """Time of the last crossing, or the opening time if none yet [s]."""
        return self.last_crossing_s if self.last_crossing_s is not None else self.t_open_s

    def check(
        self,
        t_s: float,
        *,
        particles_above_orifice: int,
        particles_in_silo: int,
        particles_reaching_opening: int | None = None,
    ) -> str | None:
        """The status to stop with, or None. ``particles_reaching_opening``: the repose rule's
        count at ``t_s`` (:func:`reachable_by_gravity`; None: rule off)."""
        if particles_reaching_opening is not None:
            self._reach.append((float(t_s), int(particles_reaching_opening)))
            while self._reach[0][0] <= t_s - self.clog_timeout_s:
                self._reach.popleft()
        if particles_in_silo == 0:
            return "drained"
        if t_s - self.quiet_since_s >= self.clog_timeout_s:
            return "clogged" if particles_above_orifice > 0 else "drained"
        m = self.reaching_mean
        if m is not None and t_s - self.t_open_s >= self.clog_timeout_s and m < 1.0:
            return "drained"
        if (
            particles_above_orifice == 0
            and t_s - self.t_open_s >= self.clog_timeout_s
            and _trickle(*self.rates(t_s), self.drained_rate_fraction)
        ):
            return "drained"
        if t_s - self.t_open_s >= self.time_limit_s:
            return "time_limit"
        return None

    @property
    def reaching_mean(self) -> float | None:
        """Mean repose-rule count over the samples in the last ``clog_timeout_s`` (None: none)."""
        if not self._reach:
            return None
        return sum(n for _, n in self._reach) / len(self._reach)

    @property
    def clog_time_s(self) -> float:
        """The clog time to report when ``check`` returned "clogged" [s]."""
        return self.quiet_since_s


def recent_rate(times_s: ArrayLike, masses_kg: ArrayLike, t_now_s: float, span_s: float) -> float:
    """Mass rate over the last ``span_s`` seconds [kg/s] (for progress display, no error bar)."""
    t = np.asarray(times_s, dtype=np.float64)
    m = np.asarray(masses_kg, dtype=np.float64)
    if span_s <= 0:
        raise ValueError("span_s must be > 0")
    sel = (t > t_now_s - span_s) & (t <= t_now_s)
    return float(m[sel].sum() / span_s)

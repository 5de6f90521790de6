"""Flow-rate estimator: recovery and error-bar coverage on synthetic streams, window rule,
clog / drained / time-limit statuses, per-length conversion, the online monitor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from warpdem.measure import DischargeMonitor, SteadyWindowRule, analyze_discharge, find_clog, recent_rate

M = 0.0104  # kg per grain (the seed disc, 1 m thick)
RHO = 2580.0


def poisson(rng, rate, t0, t1):
    n = rng.poisson(rate * (t1 - t0))
    return np.sort(rng.uniform(t0, t1, n))


def bursty(rng, burst_rate, t0, t1, mean_size=4):
    """Compound Poisson: bursts of 1 + Poisson(mean_size - 1) grains within 1 ms (correlated)."""
    starts = poisson(rng, burst_rate, t0, t1)
    sizes = 1 + rng.poisson(mean_size - 1, starts.size)
    t = np.repeat(starts, sizes) + rng.uniform(0, 1e-3, sizes.sum())
    return np.sort(t[t < t1])


def run(times, *, t_end, above=100, **kw):
    kw.setdefault("rule", SteadyWindowRule(skip_start_s=0.25, end_mass_fraction=0.3, batches=10, min_events=50))
    return analyze_discharge(
        times,
        np.full(len(times), M),
        t_open_s=0.0,
        t_end_s=t_end,
        density_kg_m3=RHO,
        length_m=1.0,
        clog_timeout_s=0.5,
        particles_above_orifice=above,
        **kw,
    )


def test_poisson_rate_recovered():
    rng = np.random.default_rng(0)
    lam = 1500.0  # grains/s, the seed scene's order of magnitude
    res = run(poisson(rng, lam, 0.0, 4.0), t_end=4.0)
    assert res.status == "time_limit" and res.window_s == (0.25, 4.0)
    # 4 standard errors: P(|t_9| > 4) = 0.3 %, and the seed is fixed
    assert abs(res.mass_rate_kg_s - lam * M) < 4 * res.mass_rate_err_kg_s
    assert abs(res.particles_per_s - lam) < 4 * res.particles_per_s_err
    # the error bar is the right size: Poisson sd of the rate is sqrt(lam/T) (within 50 %, the
    # spread of a 9-dof standard deviation)
    assert res.particles_per_s_err == pytest.approx(math.sqrt(lam / 3.75), rel=0.5)
    assert res.solid_rate_m3_s == pytest.approx(res.mass_rate_kg_s / RHO)
    assert res.q_m2_s == pytest.approx(res.mass_rate_kg_s / RHO / 1.0)


@pytest.mark.parametrize("kind", ["poisson", "bursty"])
def test_error_bar_coverage(kind):
    """Over many seeds, |W - W_true| < 1 stderr ~66 % and < 2 stderr ~92 % (Student t, 9 dof)."""
    rng = np.random.default_rng(12345)
    n_rep, lam = 400, 800.0
    within1 = within2 = 0
    for _ in range(n_rep):
        if kind == "poisson":
            t, true = poisson(rng, lam, 0.0, 3.0), lam * M
        else:
            t, true = bursty(rng, lam / 4, 0.0, 3.0), lam * M  # mean burst size 4
        res = run(t, t_end=3.0)
        err = abs(res.mass_rate_kg_s - true)
        within1 += err < res.mass_rate_err_kg_s
        within2 += err < 2 * res.mass_rate_err_kg_s
    c1, c2 = within1 / n_rep, within2 / n_rep
    # expected P(|t_9| < 1) = 0.657, P(|t_9| < 2) = 0.923; binomial sd over 400 reps: 0.024, 0.013
    assert 0.657 - 0.08 < c1 < 0.657 + 0.08, c1
    assert c2 > 0.923 - 0.05, c2


def test_error_bar_shrinks_as_root_window():
    """The batch-means error bar of a stationary stream scales as 1/sqrt(window): over 60 seeds of a bursty
    stream the median ratio err(0.25-1.0 s) / err(0.25-4.0 s) is sqrt(3.75 / 0.75) = 2.24. Each error bar is a
    9-dof standard deviation (~24 % spread), so one pair scatters widely; the median of 60 ratios has a spread
    of about 5 %, and the tolerance is 15 % (3 sigma)."""
    rng = np.random.default_rng(2024)
    ratios = []
    for _ in range(60):
        t = bursty(rng, 300.0, 0.0, 4.0)
        short, long = run(t[t < 1.0], t_end=1.0), run(t, t_end=4.0)
        ratios.append(short.particles_per_s_err / long.particles_per_s_err)
    assert float(np.median(ratios)) == pytest.approx(math.sqrt(3.75 / 0.75), rel=0.15)


def test_naive_poisson_error_would_undercover_bursty():
    """Sanity of the synthetic bursty stream: the sqrt(N) Poisson error is ~2x too small for it,
    which the batch-means error bar must not be (coverage test above)."""
    rng = np.random.default_rng(7)
    res = run(bursty(rng, 200.0, 0.0, 3.0), t_end=3.0)
    span = res.window_s[1] - res.window_s[0]
    naive = math.sqrt(res.window_events) / span
    # Var of a compound Poisson count = lam_b E[s^2]; E[s^2]/E[s] = (1 + 3 + 9)/4 = 3.25 -> 1.8x
    assert res.particles_per_s_err > 1.3 * naive


@pytest.mark.parametrize("seed", range(20))
def test_regular_stream_within_error_bar(seed):
    rng = np.random.default_rng(seed)
    lam = rng.uniform(300, 2000)
    t = np.arange(rng.uniform(0, 1 / lam), 3.0, 1 / lam)
    res = run(t, t_end=3.0)
    # a window edge cuts at most one event: |error| < m/T, and stderr >= 0.5 m / T by construction
    assert abs(res.mass_rate_kg_s - lam * M) < 2 * res.mass_rate_err_kg_s
    assert abs(res.mass_rate_kg_s - lam * M) < M / (res.window_s[1] - res.window_s[0]) * (1 + 1e-9)


def test_start_skip_and_drain_cut():
    rng = np.random.default_rng(3)
    # ramp up for 0.2 s, steady 1000/s to t = 3, then a slow drain at 200/s for 1 s
    t = np.concatenate([poisson(rng, 300, 0.0, 0.2), poisson(rng, 1000, 0.2, 3.0), poisson(rng, 200, 3.0, 4.0)])
    m_total = len(t) * M
    res = run(t, t_end=5.0, above=0, mass_initial_kg=m_total + 50 * M)  # 50 grains stay in the silo
    assert res.status == "drained" and res.clog_time_s is None
    a, b = res.window_s
    assert a == 0.25
    # the window ends at the event after which the silo holds < 30 % of its initial mass
    cum = np.cumsum(np.full(len(t), M))
    expect_b = t[np.flatnonzero((m_total + 50 * M) - cum < 0.3 * (m_total + 50 * M))[0]]
    assert b == expect_b
    # ~930 grains left at that point, more than the 250 still to go at t = 3 s: the window is
    # inside the steady part, and recovers its rate within 4 stderr (P(|t_9| > 4) = 0.3 %)
    assert b < 3.0
    assert abs(res.particles_per_s - 1000) < 4 * res.particles_per_s_err


def test_drained_without_initial_mass_cuts_the_tail():
    rng = np.random.default_rng(4)
    t = poisson(rng, 1000, 0.0, 2.0)
    res = run(t, t_end=3.0, above=0)
    assert res.status == "drained"
    # the total discharged mass stands in for the initial mass: the window ends at the event
    # where 30 % of it remains, i.e. the ceil(0.7 n)-th event
    assert res.window_s[1] == t[int(np.ceil(0.7 * len(t))) - 1]


def test_clog_detected_with_time_and_prior_rate():
    rng = np.random.default_rng(5)
    t = poisson(rng, 1000, 0.0, 2.0)
    res = run(t, t_end=3.0, above=12)
    assert res.status == "clogged"
    assert res.clog_time_s == t[-1]
    assert res.window_s == (0.25, t[-1]) and res.has_rate
    assert abs(res.particles_per_s - 1000) < 4 * res.particles_per_s_err
    # the same stream with nothing left above the orifice is a drained run, not a clog
    assert run(t, t_end=3.0, above=0).status == "drained"
    # still flowing at the time limit
    assert run(t, t_end=2.2, above=12).status == "time_limit"


def test_clog_without_flow_has_no_rate_never_zero():
    res = run(np.array([0.01, 0.02]), t_end=2.0, above=40)
    assert res.status == "clogged" and res.clog_time_s == 0.02
    assert res.mass_rate_kg_s is None and res.particles_per_s is None and "no steady window" in res.note
    res = run(np.array([]), t_end=2.0, above=40)
    assert res.status == "clogged" and res.clog_time_s == 0.0 and res.mass_rate_kg_s is None
    d = res.results_flow_rate(2)
    assert d["mass_rate"] is None and d["solid_rate"] is None


def test_internal_gap_is_a_clog_and_later_events_ignored():
    t = np.concatenate([np.linspace(0, 1, 1001), np.linspace(2, 3, 1001)])
    assert find_clog(t, 0.0, 3.0, 0.5, 0) == 1.0  # flow resumed after a 1 s stop
    res = run(t, t_end=3.0, above=0)
    assert res.status == "clogged" and res.clog_time_s == 1.0 and res.events == 1001


def test_too_few_events_gives_no_rate():
    res = run(np.linspace(0.3, 0.4, 20), t_end=0.6, above=0, particles_in_silo=0)
    assert res.status == "drained" and not res.has_rate and "min_events" in res.note


def test_per_length_and_results_dict():
    rng = np.random.default_rng(6)
    t = poisson(rng, 1000, 0.0, 3.0)
    m = np.full(len(t), M)
    kw = dict(t_open_s=0.0, t_end_s=3.0, density_kg_m3=RHO, clog_timeout_s=0.5, particles_above_orifice=5)
    r2 = analyze_discharge(t, m, length_m=0.5, **kw)  # a 2D disc thickness of 0.5 m
    assert r2.q_m2_s == pytest.approx(r2.mass_rate_kg_s / (RHO * 0.5), rel=1e-12)
    d = r2.results_flow_rate(2)
    assert d["solid_rate"] == r2.q_m2_s and d["mass_rate"] == pytest.approx(r2.mass_rate_kg_s / 0.5)
    assert set(d) >= {"particles_per_s", "solid_rate", "mass_rate", "stderr", "window_s"}
    assert set(d["stderr"]) >= {"particles_per_s", "solid_rate", "mass_rate"}
    r3 = analyze_discharge(t, m, length_m=0.02, **kw)  # 3D slot, 20 mm deep
    d3 = r3.results_flow_rate(3)
    assert d3["solid_rate"] == r3.solid_rate_m3_s and d3["solid_rate_per_length_m2_s"] == r3.q_m2_s
    rc = analyze_discharge(t, m, length_m=None, **kw)  # circle: no length
    assert rc.q_m2_s is None and "solid_rate_per_length_m2_s" not in rc.results_flow_rate(3)


def test_monitor_matches_rule():
    mon = DischargeMonitor(t_open_s=1.0, clog_timeout_s=0.5, time_limit_s=3.0)
    assert mon.check(1.2, particles_above_orifice=10, particles_in_silo=100) is None
    mon.record(1.3, 2)
    assert mon.check(1.7, particles_above_orifice=10, particles_in_silo=98) is None
    assert mon.check(1.8, particles_above_orifice=10, particles_in_silo=98) == "clogged"
    assert mon.clog_time_s == 1.3 and mon.crossings == 2
    assert mon.check(1.8, particles_above_orifice=0, particles_in_silo=30) == "drained"
    assert mon.check(1.4, particles_above_orifice=3, particles_in_silo=0) == "drained"
    mon.record(3.9, 1)
    assert mon.check(4.0, particles_above_orifice=3, particles_in_silo=30) == "time_limit"


def test_recent_rate():
    t = np.linspace(0, 1, 101)
    assert recent_rate(t, np.full(101, 2.0), 1.0, 0.5) == pytest.approx(100 * 2.0, rel=0.03)


# ---- the trickle rule of "drained" ----------------------------------------------------------
def _shoulder_stream(rng, t_end=6.0):
    """A flat silo: steady 1000/s to 2 s, then ~2 % of the grains trickle off the floor
    shoulders at 5/s (0.5 % of the steady rate) until t_end, with nothing left above the slot."""
    return np.concatenate([poisson(rng, 1000, 0.0, 2.0), np.arange(2.1, t_end, 0.2)])


def _monitor_stop(t, *, above_after, fraction=0.01, every=0.01, t_max=10.0, timeout=0.5):
    """Drive a DischargeMonitor the way the run loop does (samples every ``every`` s): the
    status and time it stops at. ``above_after``: grains above the slot are gone from then on."""
    mon = DischargeMonitor(t_open_s=0.0, clog_timeout_s=timeout, time_limit_s=t_max, drained_rate_fraction=fraction)
    k = 0
    for i in range(1, int(round(t_max / every)) + 1):
        now = i * every
        while k < t.size and t[k] <= now:
            mon.record(float(t[k]), 1)
            k += 1
        st = mon.check(now, particles_above_orifice=0 if now >= above_after else 5, particles_in_silo=40)
        if st is not None:
            return st, now
    raise AssertionError("the monitor never stopped")


def test_trickle_after_the_drain_is_drained():
    rng = np.random.default_rng(11)
    t = _shoulder_stream(rng)
    # gaps of 0.2 s < clog_timeout_s: by the old rule this would run on to the time limit
    assert run(t, t_end=6.0, above=0, drained_rate_fraction=0.0).status == "time_limit"
    res = run(t, t_end=6.0, above=0)
    assert res.status == "drained" and res.clog_time_s is None and res.has_rate
    assert abs(res.particles_per_s - 1000) < 4 * res.particles_per_s_err
    # with grains still above the slot it is not drained (the trickle may be a partial clog)
    assert run(t, t_end=6.0, above=3).status == "time_limit"
    # the online monitor stops as soon as the last clog_timeout_s holds < 1 % of the peak rate,
    # and analyze_discharge at that time gives the same status
    st, when = _monitor_stop(t, above_after=2.0)
    assert st == "drained" and 2.0 < when < 2.6
    assert run(t[t <= when], t_end=when, above=0).status == "drained"
    # one sample earlier the same stream is still flowing by both rules
    assert run(t[t <= when - 0.01], t_end=when - 0.01, above=0).status == "time_limit"


def test_trickle_rule_threshold_and_rates():
    from warpdem.measure.flow import trickle_rates

    # ~909 grains/s to 1 s (spacing 1.1 ms: no event on a window edge), then three stragglers
    t = np.concatenate([0.0011 * np.arange(1, 910), [1.2, 1.4, 1.6]])
    peak, recent = trickle_rates(t, 1.85, 0.5)
    assert peak == 455 / 0.5 and recent == 2 / 0.5  # 455 events span 0.4994 s; (1.35, 1.85]: 1.4, 1.6
    assert trickle_rates(t, 0.1005, 0.5) == (91 / 0.5, 91 / 0.5)  # only events up to t_now count
    # 4 grains/s vs a peak of 910/s: 0.44 %: drained at 1 %, not at 0.1 %
    assert run(t, t_end=1.85, above=0).status == "drained"
    assert run(t, t_end=1.85, above=0, drained_rate_fraction=0.001).status == "time_limit"
    st, _ = _monitor_stop(t, above_after=1.0, fraction=0.001, t_max=3.0)
    assert st == "drained"  # only once the 0.5 s gap after 1.6 s has passed (the gap rule)
    # a steady stream with nothing above the slot (a transient) is not a trickle
    rng = np.random.default_rng(12)
    t2 = poisson(rng, 1000, 0.0, 3.0)
    assert run(t2, t_end=2.5, above=0).status == "time_limit"


def test_monitor_and_rule_agree_on_random_streams():
    """Online and offline stop rules give the same status at the monitor's stop time."""
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        t_flow = rng.uniform(0.8, 3.0)
        trickle = rng.uniform(0.5, 30.0)  # grains/s after the drain (0.05-3 % of 1000/s)
        t = np.concatenate([poisson(rng, 1000, 0.0, t_flow), poisson(rng, trickle, t_flow, 8.0)])
        st, when = _monitor_stop(t, above_after=t_flow, t_max=8.0)
        res = run(t[t <= when], t_end=when, above=0 if when >= t_flow else 5)
        assert res.status == st, (seed, st, when)

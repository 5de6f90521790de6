"""The drained rule's repose criterion (warpdem/measure/flow.py, module doc): a flat-bottomed silo
is drained when, over the last clog_timeout_s, fewer than one grain on average could still be
brought to the opening by gravity (above the opening, or above the line rising from its edges at
the angle of repose atan(mu)), even while discs without rolling resistance keep trickling off the
floor shoulders above the trickle rule's fraction of the peak rate.

Fast synthetic checks of the geometry and the monitor, and (``validation``, ~1-2 min on this CPU)
the seed silo with 2,000 discs, which empties and then trickles for seconds."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from tests.integration.validation_log import record, run_point
from warpdem.measure.flow import DischargeMonitor, analyze_discharge, reachable_by_gravity, trickle_rates

R = 1e-3  # [m] grain radius of the synthetic cases


def test_reachable_geometry():
    tan = 0.5
    # over the opening: always; below the plane: never (already out)
    assert reachable_by_gravity([0.01, -0.001], [-0.001, -0.001], [R, R], tan).tolist() == [True, False]
    # on the floor (bottom at 0, or pressed in by an overlap) beside the opening: never
    assert not reachable_by_gravity([R, 0.95 * R], [1e-4, 0.05], [R, R], tan).any()
    # a grain whose lowest point is just above / below the repose line from the edge
    s = 0.02
    line = s * tan
    assert reachable_by_gravity([R + line * 1.01], [s], [R], tan).all()
    assert not reachable_by_gravity([R + line * 0.99], [s], [R], tan).any()
    # frictionless (tan = 0): anything stacked off the floor can still slide in
    assert reachable_by_gravity([2.7 * R], [0.05], [R], 0.0).all()
    with pytest.raises(ValueError, match="tan_repose"):
        reachable_by_gravity([0.0], [0.0], [R], -1.0)


def _trickle_stream(rate_peak=1000.0, t_peak=1.0, rate_tail=40.0, t_end=6.0, seed=1):
    """Crossing times: a dense flow for t_peak seconds, then a steady trickle (Poisson)."""
    rng = np.random.default_rng(seed)
    dense = np.sort(rng.uniform(0.0, t_peak, int(rate_peak * t_peak)))
    tail = np.cumsum(rng.exponential(1.0 / rate_tail, int(rate_tail * (t_end - t_peak) * 1.5))) + t_peak
    return np.concatenate([dense, tail[tail < t_end]])


def _monitor_run(times, reach_of_t, dt=0.01, t_limit=6.0, T=1.0):
    mon = DischargeMonitor(t_open_s=0.0, clog_timeout_s=T, time_limit_s=t_limit, drained_rate_fraction=0.01)
    k = 0
    t = 0.0
    while True:
        t = round(t + dt, 10)
        while k < times.size and times[k] <= t:
            mon.record(float(times[k]), 1)
            k += 1
        n = reach_of_t(t)
        above = 0 if n is None else min(n, 1)
        st = mon.check(t, particles_above_orifice=above, particles_in_silo=300, particles_reaching_opening=n)
        if st is not None:
            return st, t, mon


def test_monitor_ends_a_trickle_on_the_repose_rule():
    times = _trickle_stream()
    # after t = 3 s one grain in four samples is over the line (mean 0.25 < 1); before, 5 at a time
    st, t, mon = _monitor_run(times, lambda t: 5 if t < 3.0 else (1 if int(round(t * 100)) % 4 == 0 else 0))
    assert st == "drained"
    # the window mean (100 samples of 10 ms) drops below 1 once fewer than 16 samples of the 5s are
    # left in it: (5 x + 0.25 (100 - x)) / 100 < 1 <=> x < 15.8, i.e. at t = 3.85 s
    assert t == pytest.approx(3.85, abs=0.015)
    peak, recent = trickle_rates(times, t, 1.0)
    assert recent > 0.01 * peak  # the trickle rule alone would not have stopped it
    # the offline analysis agrees given the same window mean
    fl = analyze_discharge(times[times <= t], np.ones(int((times <= t).sum())), t_open_s=0.0, t_end_s=t,
                           density_kg_m3=2500.0, length_m=1.0, clog_timeout_s=1.0, particles_above_orifice=1,
                           particles_in_silo=300, reaching_opening_mean=mon.reaching_mean)
    assert fl.status == "drained"


def test_monitor_keeps_going_while_grains_can_still_reach():
    times = _trickle_stream()
    # on average 1.5 grains above the line: the dead zone has not come to rest; time limit
    st, t, mon = _monitor_run(times, lambda t: 1 if int(round(t * 100)) % 2 else 2)
    assert st == "time_limit" and mon.reaching_mean == pytest.approx(1.5, abs=0.02)
    # and without the repose count (None) the old rules alone hold on to the time limit as well
    st, _, _ = _monitor_run(times, lambda t: None)  # type: ignore[arg-type,return-value]
    assert st == "time_limit"


def test_monitor_never_drains_on_the_repose_rule_before_a_full_window():
    # nothing can reach the opening from the start (an empty stream with above = 0 otherwise
    # drains on the final gap at T too): the repose rule waits for one full window after opening
    times = _trickle_stream(rate_peak=2000.0, t_peak=2.0, rate_tail=1.0, t_end=2.0)
    st, t, _ = _monitor_run(times, lambda t: 0)
    assert st == "drained" and t == pytest.approx(1.0, abs=0.011)


@pytest.mark.validation
def test_seed_silo_that_empties_ends_drained(tmp_path):
    """The seed silo (0.2 m, D = 25 mm, d = 2.27 mm) with 2,000 discs instead of 12,000 (a ~24 mm
    bed): it empties in ~2 s and then trickles off the shoulders at 1-5 % of the peak rate; with
    the repose rule it ends drained, before the time limit, with the steady window closed first.
    How long the trickle lasts is chaotic: a change of summation order moves it by seconds (session 51, one
    thread: drained 6.40 s after opening with the scatter pass, 7.62 s with the lane pass, the CPU's default;
    4.96 s in session 22). So the limit is 12 s, well past those, and the rule (not the limit) must end it."""
    from warpdem.measure.flow import trickle_rates as tr

    # the trickle rule at the engine's default 1 % of the peak (the seed config stops at 10 %, which the
    # trickle off the shoulders, 2-5 % of the peak, never reaches): the repose rule must end the run.
    # One CPU thread: the seed config asks for one per core since session 21, and the discharge is chaotic, so
    # another thread count sums some forces in another order and follows another path (on this 2-core VM, two
    # threads: still trickling at the 8 s limit, session 22; one thread: drained 4.96 s after opening, as recorded)
    t_max = 12.0  # [s] the discharge's limit (run.discharge_max_s)
    res = run_point("configs/hopper2d_seed.toml", ["particles.count=2000", f"run.discharge_max_s={t_max}",
                                                   "run.drained_rate_fraction=0.01",
                                                   'numerics.device="cpu"', "numerics.cpu_threads=1"], tmp_path, "cpu")
    d = json.loads((tmp_path / "results.json").read_text())
    t = np.sort(np.loadtxt(tmp_path / "crossings.csv", delimiter=",", skiprows=1)[:, 1])
    t_end = res.t_end_s
    peak, recent = tr(t, t_end, res.config.run.clog_timeout_s)
    rows = [r for r in csv.DictReader(open(tmp_path / "series.csv")) if r["phase"] == "discharge"]
    last = [int(r["reaching_opening"]) for r in rows if float(r["time_s"]) > t_end - res.config.run.clog_timeout_s]
    record("drained_seed2000", {"status": res.status, "t_discharge_s": t_end - res.t_open_s, "books": d["books"],
                                "peak_rate_per_s": peak, "recent_rate_per_s": recent,
                                "window_s": d["flow_rate"]["window_s"], "reaching_mean_last_window": np.mean(last),
                                "wall_s": res.wall_s})
    assert res.status == "drained"
    assert t_end - res.t_open_s < t_max - 0.5  # (the rule ended it, not the limit)
    assert recent > res.config.run.drained_rate_fraction * peak  # the trickle rule would have gone on
    assert np.mean(last) < 1.0
    assert d["flow_rate"]["window_s"][1] < t_end  # the steady window had closed before the stop
    # what is left fits in the dead zone: two heaps no steeper than the angle of repose on the
    # shoulders L = (W - D)/2 wide, area <= 2 * L^2 tan(theta) / 2, at packing <= 0.91 (hexagonal)
    g = res.config.geometry
    L = 0.5 * (g.width_m - g.aperture_m)
    area = L * L * res.config.material.friction
    grain = math.pi * (0.5 * res.config.particles.size.mean_m(2)) ** 2
    assert d["books"]["in_silo"] * grain <= 0.91 * area

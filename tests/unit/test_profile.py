"""Centreline velocity profile: the free-fall (acceleration) height and the velocity minimum."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from warpdem.frame import Frame
from warpdem.measure.profile import CentrelineProfile

G = 9.81
D = 0.02
d = 0.002
ORI = {"x0": 0.0, "y0": 0.0, "width": D}


def free_fall_frame(t: float, S: float, rng, n: int = 4000, creep: float = 0.01, noise: float = 0.0) -> Frame:
    """Particles on and off the centreline from -D to 6 D: below S falling at sqrt(2 g (S - y)),
    above S creeping down at ``creep`` m/s at S, a little faster higher up (the bulk above the
    arch region), so the speed has its minimum at S."""
    x = rng.uniform(-D, D, n)
    y = rng.uniform(-D, 6 * D, n)
    vy = np.where(y < S, -np.sqrt(2 * G * np.clip(S - y, 0, None)), -(creep + 1.0 * (y - S)))
    vy = vy + noise * rng.standard_normal(n)
    return Frame(step=0, time=t, dim=2, position=np.c_[x, y], velocity=np.c_[np.zeros(n), vy])


@pytest.mark.parametrize("S", [0.5 * D, 1.0 * D, 1.7 * D])
def test_steady_free_fall_gives_the_arch_height(S: float) -> None:
    rng = np.random.default_rng(1)
    p = CentrelineProfile(ORI, d, G)
    for k in range(20):
        p.add(0.01 * k, free_fall_frame(0.01 * k, S, rng))
    out = p.summary((0.0, 1.0))
    assert out["accel_height_m"] is not None and abs(out["accel_height_m"] - S) <= d
    assert abs(out["velocity_min_height_m"] - S) <= d
    # free fall below: the pooled acceleration is g within the tolerance there
    h = np.array(out["profile_height_m"])
    a = np.array([np.nan if v is None else v for v in out["profile_accel_m_s2"]])
    low = (h > -D + 1.5 * d) & (h < S - 1.5 * d)
    assert np.all(np.abs(a[low] - G) < 0.2 * G)
    json.dumps(out, allow_nan=False)


def test_uniform_field_has_no_free_fall_height() -> None:
    rng = np.random.default_rng(2)
    p = CentrelineProfile(ORI, d, G)
    for k in range(10):
        n = 3000
        pos = np.c_[rng.uniform(-D, D, n), rng.uniform(-D, 6 * D, n)]
        vel = np.c_[np.zeros(n), np.full(n, -0.05)]
        p.add(0.01 * k, Frame(step=k, time=0.01 * k, dim=2, position=pos, velocity=vel))
    out = p.summary((0.0, 1.0))
    assert out["accel_height_m"] is None and out["accel_height_reason"]
    assert out["accel_height_stderr_m"] is None and out["accel_height_stderr_reason"]
    s = json.dumps(out, allow_nan=False)  # never NaN
    assert "NaN" not in s


def test_batches_give_a_finite_stderr() -> None:
    rng = np.random.default_rng(3)
    S = 1.2 * D
    p = CentrelineProfile(ORI, d, G, batches=5)
    for k in range(50):
        p.add(0.01 * k, free_fall_frame(0.01 * k, S, rng, n=1500, noise=0.02))
    out = p.summary((0.0, 1.0))
    assert len(out["accel_height_batches_m"]) == 5
    for k in ("accel_height", "velocity_min_height"):
        se = out[f"{k}_stderr_m"]
        assert se is not None and math.isfinite(se) and 0 <= se < 2 * d
        assert abs(out[f"{k}_batch_mean_m"] - S) <= 1.5 * d


def test_window_selects_samples_and_empty_window_is_none() -> None:
    rng = np.random.default_rng(4)
    p = CentrelineProfile(ORI, d, G)
    for k in range(10):
        p.add(0.1 * k, free_fall_frame(0.1 * k, D, rng, n=500))
    assert p.summary((0.25, 0.55))["profile_samples"] == 3
    out = p.summary(None)
    assert out["accel_height_m"] is None and out["velocity_min_height_m"] is None
    assert out["accel_height_reason"] == "no steady window"


def test_3d_circle_centreline_uses_the_radius() -> None:
    o = {"x0": 0.0, "y0": 0.0, "z0": 0.0, "width": D, "shape": "circle"}
    p = CentrelineProfile(o, d, G)
    pos = np.array([[0.0, 0.0, 0.01], [0.0, 0.4 * D, 0.01], [0.2 * D, 0.0, 0.01]])
    vel = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -5.0], [0.0, 0.0, -1.0]])
    p.add(0.0, Frame(step=0, time=0.0, dim=3, position=pos, velocity=vel))
    prof = p.profile()
    assert prof["count"].sum() == 2  # the one at |r| = 0.4 D is off the centreline
    k = int(np.nanargmax(prof["count"]))
    assert prof["v_m_s"][k] == pytest.approx(-1.0)


def test_speed_falling_to_the_top_of_the_range_has_no_velocity_minimum() -> None:
    """A deep bed's converging flow: the speed decreases monotonically with height all the way
    up (no minimum inside [0, 5 D]): None with a reason, not the top bin's height."""
    rng = np.random.default_rng(5)
    p = CentrelineProfile(ORI, d, G)
    for k in range(10):
        n = 4000
        y = rng.uniform(-D, 6 * D, n)
        vy = -np.sqrt(2 * G * np.clip(D - y, 0, None)) - 0.5 / (1.0 + y / d)  # slower with height
        pos = np.c_[rng.uniform(-D, D, n), y]
        p.add(0.01 * k, Frame(step=k, time=0.01 * k, dim=2, position=pos, velocity=np.c_[np.zeros(n), vy]))
    out = p.summary((0.0, 1.0))
    assert out["velocity_min_height_m"] is None and "no minimum" in out["velocity_min_height_reason"]
    assert out["accel_height_m"] is not None  # the free-fall height is still there

"""Initial fill: no overlaps, clear of the walls, deterministic, polydisperse 1:10, fast;
reinjection at the top without overlaps."""

from __future__ import annotations

import copy
import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from warpdem.config import config_from_dict, load_config
from warpdem.fill import initial_particles, make_rng, reinject_positions, sample_radii
from warpdem.hopper import build_hopper

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def min_clearance(pos, r, rows=None, period=None) -> float:
    """Brute force: min over pairs (i in rows, j != i) of |x_i - x_j| - r_i - r_j [m]."""
    rows = np.arange(len(r)) if rows is None else rows
    best = math.inf
    for chunk in np.array_split(rows, max(1, len(rows) // 256)):
        dd = np.zeros((len(chunk), len(r)))
        for ax in range(pos.shape[1]):
            d = pos[chunk, None, ax] - pos[None, :, ax]
            if period is not None and ax == period[0]:
                d -= period[1] * np.round(d / period[1])
            dd += d * d
        dist = np.sqrt(dd) - r[chunk, None] - r[None, :]
        dist[np.arange(len(chunk)), chunk] = math.inf
        best = min(best, float(dist.min()))
    return best


def wall_clearance_2d(geom, pos, r) -> float:
    """Smallest distance minus radius from the particles to any 2D wall segment [m]."""
    best = math.inf
    for w in geom.walls:
        a, b = w.p0, w.p1
        ab = b - a
        t = np.clip(((pos - a) @ ab) / (ab @ ab), 0.0, 1.0)
        d = np.linalg.norm(pos - (a + t[:, None] * ab), axis=1) - r
        best = min(best, float(d.min()))
    return best


def scene(dim=2, n=300, dist=None, **geom):
    d = {
        "scene": {"name": "t", "dim": dim, "seed": 3},
        "particles": {"count": n, "density_kg_m3": 2500.0},
        "material": {"friction": 0.5},
        "contact": {"kn_N_m": 1e5, "kt_N_m": 1e5, "damping_ratio": 0.1},
        "geometry": geom or {"kind": "silo2d", "width_m": 0.1, "aperture_m": 0.02},
    }
    if dist is None:
        d["particles"]["diameter_m"] = 0.004
    else:
        d["particles"]["distribution"] = dist
    return config_from_dict(copy.deepcopy(d))


def test_seed_fill_no_overlap_count_and_speed():
    cfg = load_config(CONFIGS / "hopper2d_seed.toml")
    t0 = time.perf_counter()
    geom = build_hopper(cfg)
    pos, r = initial_particles(cfg, geom)
    elapsed = time.perf_counter() - t0
    assert pos.shape == (12000, 2) and r.shape == (12000,)
    # spec: 12,000 discs "well under a second" (measured ~0.03 s; 1 s leaves room for a slow CI)
    assert elapsed < 1.0
    sub = make_rng(0, "test").choice(12000, 600, replace=False)
    # gaps are >= 5 % of d by construction; any float rounding is ~1e-16 m
    assert min_clearance(pos, r, rows=sub) >= 0.0
    assert wall_clearance_2d(geom, pos, r) > 0.0
    assert np.all(pos[:, 1] - r > 0.0)  # above the gate


def test_fill_deterministic_by_seed():
    cfg = scene()
    g = build_hopper(cfg)
    p1, r1 = initial_particles(cfg, g)
    p2, r2 = initial_particles(cfg, build_hopper(cfg))
    assert np.array_equal(p1, p2) and np.array_equal(r1, r2)
    other = config_from_dict({**_raw(cfg), "scene": {"name": "t", "dim": 2, "seed": 4}})
    p3, _ = initial_particles(other, build_hopper(other))
    assert not np.array_equal(p1, p3)


def _raw(cfg):
    from warpdem.config import config_to_dict

    return config_to_dict(cfg)


POLY = {"kind": "uniform", "d_min_m": 0.4e-3, "d_max_m": 4e-3}  # 1:10


def test_polydisperse_1_to_10_2d():
    cfg = scene(n=3000, dist=POLY)
    g = build_hopper(cfg)
    pos, r = initial_particles(cfg, g)
    assert r.min() >= 0.2e-3 and r.max() <= 2e-3 and r.max() / r.min() > 8
    assert min_clearance(pos, r) >= 0.0  # all pairs
    assert wall_clearance_2d(g, pos, r) > 0.0


@pytest.mark.parametrize("periodic", [True, False])
def test_polydisperse_1_to_10_3d(periodic):
    cfg = scene(
        dim=3, n=2000, dist=POLY, kind="silo3d", width_m=0.03, depth_m=0.012, aperture_m=0.01, depth_periodic=periodic
    )
    g = build_hopper(cfg)
    pos, r = initial_particles(cfg, g)
    L = cfg.geometry.depth_m
    assert min_clearance(pos, r, period=(1, L) if periodic else None) >= 0.0
    W = cfg.geometry.width_m
    assert np.all(np.abs(pos[:, 0]) + r < W / 2) and np.all(pos[:, 2] - r > 0)
    if periodic:
        assert np.all((pos[:, 1] >= -L / 2) & (pos[:, 1] < L / 2))
    else:
        assert np.all(np.abs(pos[:, 1]) + r < L / 2)


@settings(max_examples=25, deadline=None)
@given(
    ratio=st.floats(1.0, 10.0),
    angle=st.floats(10.0, 80.0),
    n=st.integers(1, 400),
    seed=st.integers(0, 2**31),
)
def test_wedge_fill_property(ratio, angle, n, seed):
    dist = {"kind": "uniform", "d_min_m": 4e-3 / ratio, "d_max_m": 4e-3} if ratio > 1.001 else None
    d = {
        "scene": {"name": "t", "dim": 2, "seed": seed},
        "particles": {"count": n, "density_kg_m3": 2500.0},
        "material": {"friction": 0.5},
        "contact": {"kn_N_m": 1e5, "kt_N_m": 1e5, "damping_ratio": 0.1},
        "geometry": {"kind": "wedge2d", "width_m": 0.08, "aperture_m": 0.015, "half_angle_deg": angle},
    }
    if dist:
        d["particles"]["distribution"] = dist
    else:
        d["particles"]["diameter_m"] = 4e-3
    cfg = config_from_dict(d)
    g = build_hopper(cfg)
    pos, r = initial_particles(cfg, g)
    assert len(r) == n
    if n > 1:
        assert min_clearance(pos, r) >= 0.0
    assert wall_clearance_2d(g, pos, r) > 0.0


def test_sizes_are_sampled_from_the_distribution():
    dist = {"kind": "discrete", "diameters_m": [2e-3, 3e-3], "fractions": [0.25, 0.75]}
    cfg = scene(n=4000, dist=dist)
    r = sample_radii(cfg)
    frac = np.mean(r == 1e-3)
    # binomial: 0.25 +- 4 sigma, sigma = sqrt(0.25*0.75/4000) = 0.0068
    assert abs(frac - 0.25) < 4 * 0.0068
    assert np.array_equal(r, sample_radii(cfg))


def test_reinject_positions_clear_of_current_particles():
    cfg = scene(n=400)
    g = build_hopper(cfg)
    pos, r = initial_particles(cfg, g)
    rng = make_rng(1, "t")
    # a first batch lands in the top band; a second batch must clear the bed and the first batch
    r1 = np.full(15, 0.002)
    p1, ok1 = reinject_positions(g, r1, pos, r, rng)
    assert ok1.all()  # a 0.1 m x 12 mm band has room for 15 discs of 4 mm
    cur_p, cur_r = np.vstack([pos, p1]), np.concatenate([r, r1])
    r2 = make_rng(2, "t").uniform(0.001, 0.002, 30)
    p2, ok2 = reinject_positions(g, r2, cur_p, cur_r, rng)
    assert ok2.sum() >= 20
    allp, allr = np.vstack([cur_p, p2[ok2]]), np.concatenate([cur_r, r2[ok2]])
    assert min_clearance(allp, allr, rows=np.arange(400, len(allr))) >= 0.0
    assert wall_clearance_2d(g, allp[400:], allr[400:]) > 0.0
    assert np.all(np.isnan(p2[~ok2]))
    band_lo = g.fill.top_m - 3.5 * 0.004
    assert np.all(allp[400:, 1] - allr[400:] >= band_lo)


def test_reinject_3d_periodic():
    cfg = scene(dim=3, n=300, kind="silo3d", width_m=0.03, depth_m=0.012, aperture_m=0.01, depth_periodic=True)
    g = build_hopper(cfg)
    pos, r = initial_particles(cfg, g)
    new_r = np.full(20, 0.002)
    new_p, placed = reinject_positions(g, new_r, pos, r, make_rng(2, "t"))
    assert placed.all()
    allp, allr = np.vstack([pos, new_p]), np.concatenate([r, new_r])
    assert min_clearance(allp, allr, rows=np.arange(300, 320), period=(1, 0.012)) >= 0.0
    assert np.all(new_p[:, 2] > np.max(pos[:, 2]) - 0.01)  # in the band at the top

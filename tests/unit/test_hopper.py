"""Hopper geometry: slot edges, closed walls, gate, domain, orifice crossing."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from warpdem.config import config_from_dict, load_config
from warpdem.fill import initial_particles
from warpdem.hopper import GATE_NAME, HoledPlane, build_hopper
from warpdem.walls import Plane, Rect, Segment

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

BASE2 = {
    "scene": {"name": "t", "dim": 2, "seed": 1},
    "particles": {"count": 200, "density_kg_m3": 2500.0, "diameter_m": 0.004},
    "material": {"friction": 0.5},
    "contact": {"kn_N_m": 1e5, "kt_N_m": 1e5, "damping_ratio": 0.1},
    "geometry": {"kind": "silo2d", "width_m": 0.1, "aperture_m": 0.02},
}


def cfg2(**geom):
    d = copy.deepcopy(BASE2)
    d["geometry"].update(geom)
    return config_from_dict(d)


def cfg3(**geom):
    d = copy.deepcopy(BASE2)
    d["scene"]["dim"] = 3
    del d["particles"]["count"]
    d["geometry"] = {
        "kind": "silo3d",
        "width_m": 0.04,
        "depth_m": 0.02,
        "aperture_m": 0.012,
        "fill_height_m": 0.02,
        **geom,
    }
    return config_from_dict(d)


def by_name(geom):
    return {w.name: w for w in geom.walls}


@pytest.mark.parametrize("offset", [0.0, 0.013])
def test_silo2d_slot_is_exactly_d_and_walls_closed(offset):
    cfg = cfg2(orifice_offset_m=offset)
    g = build_hopper(cfg)
    w = by_name(g)
    D = cfg.geometry.aperture_m
    assert all(isinstance(x, Segment) for x in g.walls)
    # sharp slot edges: floor parts end exactly at xc -+ D/2 (exact float equality)
    assert w["floor_left"].p1[0] == offset - D / 2 and w["floor_right"].p0[0] == offset + D / 2
    assert w["floor_right"].p0[0] - w["floor_left"].p1[0] == pytest.approx(D, abs=1e-15)
    # gate spans the slot exactly, in the floor plane
    assert np.array_equal(w[GATE_NAME].p0, w["floor_left"].p1) and np.array_equal(w[GATE_NAME].p1, w["floor_right"].p0)
    assert w[GATE_NAME].open_at is None
    # one closed polyline: each segment starts where the previous one ends
    for a, b in zip(g.walls[:-1], g.walls[1:], strict=True):
        assert np.array_equal(a.p1, b.p0), (a.name, b.name)
    # side walls reach the top of the domain, the floor is at the orifice plane
    assert g.walls[0].p0[1] == g.domain.hi[1] == g.walls[-1].p1[1]
    assert g.orifice.height_m == 0.0 and g.orifice.width_m == D and g.orifice.center[0] == offset
    assert g.orifice.length_m == cfg.particles.thickness_m


def test_wedge2d_walls():
    cfg = cfg2(kind="wedge2d", half_angle_deg=30.0)
    g = build_hopper(cfg)
    w = by_name(g)
    D = cfg.geometry.aperture_m
    assert w["wedge_left"].p1[0] == -D / 2 and w["wedge_right"].p0[0] == D / 2
    for a, b in zip(g.walls[:-1], g.walls[1:], strict=True):
        assert np.array_equal(a.p1, b.p0)
    d = w["wedge_right"].p1 - w["wedge_right"].p0
    assert math.degrees(math.atan2(d[0], d[1])) == pytest.approx(30.0, abs=1e-12)  # from vertical
    assert w["wedge_right"].p1[0] == cfg.geometry.width_m / 2


def test_gate_switch():
    g = build_hopper(cfg2())
    assert [g.walls[i].name for i in g.gate_indices()] == [GATE_NAME]
    g2 = g.with_gate_open_at(1.25)
    assert g2.walls[g.gate_indices()[0]].open_at == 1.25
    assert all(w.open_at is None for w in g2.walls if w.name != GATE_NAME)
    assert g.walls[g.gate_indices()[0]].open_at is None  # the original is unchanged


def test_domain_holds_fill_and_drop_zone():
    cfg = load_config(CONFIGS / "hopper2d_seed.toml")
    g = build_hopper(cfg)
    pos, r = initial_particles(cfg, g)
    assert g.domain.lo[1] == -cfg.geometry.drop_height_m < 0
    assert np.all(pos - r[:, None] > g.domain.lo) and np.all(pos + r[:, None] < g.domain.hi)
    assert np.max(pos[:, 1] + r) <= g.initial_top_m <= g.domain.hi[1] - cfg.geometry.headroom_m + 1e-12
    assert g.domain.hi[1] > cfg.fill_height_m
    assert np.array_equal(g.gravity, [0.0, -9.81])


def test_silo3d_slot_periodic():
    cfg = cfg3(depth_periodic=True)
    g = build_hopper(cfg)
    w = by_name(g)
    D, L = cfg.geometry.aperture_m, cfg.geometry.depth_m
    assert g.domain.periodic == (False, True, False)
    assert g.domain.hi[1] - g.domain.lo[1] == L  # exactly one period
    assert "side_front" not in w and isinstance(w["side_left"], Plane)
    fl, fr, gate = w["floor_left"], w["floor_right"], w[GATE_NAME]
    assert all(isinstance(x, Rect) for x in (fl, fr, gate))
    # slot edges at -+D/2, floor spans the side walls, strips span the depth and overhang the
    # period by d_max on each side (positions wrap only at rebuilds)
    assert fl.center[0] + fl.half_u[0] == pytest.approx(-D / 2, abs=1e-15)
    assert fr.center[0] - fr.half_u[0] == pytest.approx(D / 2, abs=1e-15)
    assert fl.center[0] - fl.half_u[0] == pytest.approx(-cfg.geometry.width_m / 2, abs=1e-15)
    d_max = cfg.particles.size.d_max_m
    assert gate.half_u[0] == D / 2
    assert gate.half_v[1] == fl.half_v[1] == fr.half_v[1] == pytest.approx(L / 2 + d_max, rel=1e-15)
    assert g.orifice.kind == "slot" and g.orifice.length_m == L
    assert np.array_equal(g.gravity, [0.0, 0.0, -9.81])


def test_silo3d_circle_walled():
    cfg = cfg3(orifice="circle", depth_periodic=False, depth_m=0.04)
    g = build_hopper(cfg)
    w = by_name(g)
    R = cfg.geometry.aperture_m / 2
    assert g.domain.periodic == (False, False, False)
    assert {"side_front", "side_back"} <= set(w)
    floor, gate = w["floor"], w[GATE_NAME]
    assert isinstance(floor, HoledPlane) and floor.hole_radius_m == R
    # the gate square covers the hole (inscribed circle) and sits just below the floor plane
    assert gate.half_u[0] >= R and gate.half_v[1] >= R and -g.fill.gap_m < gate.center[2] < 0
    assert g.orifice.kind == "circle" and g.orifice.length_m is None
    assert g.orifice.area == pytest.approx(math.pi * R * R)


def test_crossed_orifice_2d():
    g = build_hopper(cfg2())
    D = 0.02
    prev = np.array([[0.0, 0.001], [0.009, 0.0], [0.02, 0.001], [0.0, -0.001], [0.0, 0.002], [-0.0095, 0.003]])
    now = np.array([[0.0, -0.001], [0.009, -1e-9], [0.02, -0.001], [0.0, 0.001], [0.0, 0.001], [-0.0105, -0.001]])
    mask, frac = g.orifice.crossing(prev, now)
    # inside; on the plane going down; over the floor (outside); upwards; not crossing;
    # crossing at x = -0.0095 - 0.75*0.001 = -0.01025, just outside D/2 = 0.01
    assert mask.tolist() == [True, True, False, False, False, False]
    assert frac[0] == pytest.approx(0.5) and np.isnan(frac[2])
    assert np.array_equal(g.crossed_orifice(prev, now), mask)
    inside = g.above_orifice(np.array([[0.0, 0.01], [D, 0.01], [0.0, -0.01]]))
    assert inside.tolist() == [True, False, False]


def test_crossed_orifice_3d_circle_and_periodic_slot():
    g = build_hopper(cfg3(orifice="circle", depth_periodic=False, depth_m=0.04))
    prev = np.array([[0.0, 0.0, 0.001], [0.005, 0.004, 0.001], [0.0055, 0.0, 0.001]])
    now = prev - [0.0, 0.0, 0.002]
    # R = 6 mm: r = 0 and 6.4 mm (outside) and 5.5 mm (inside)
    assert g.crossed_orifice(prev, now).tolist() == [True, False, True]
    gs = build_hopper(cfg3(depth_periodic=True))
    L = 0.02
    prev = np.array([[0.0, L / 2 - 1e-4, 0.001]])
    now = np.array([[0.0, -L / 2 + 1e-4, -0.001]])  # wrapped across the periodic depth
    assert gs.crossed_orifice(prev, now).tolist() == [True]

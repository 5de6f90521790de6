"""The arch rule and force-chain statistics on hand-built frames."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.recording.synth import arch_frame, hopper_frame, semicircle
from warpdem.frame import Frame
from warpdem.measure.arch import ARCH_FIELDS, ArchParams, Orifice, find_arch
from warpdem.measure.forcechain import force_chain_stats

R_DISC = 1.0e-3


@pytest.mark.parametrize("n", [7, 8, 9, 13])
def test_semicircle_gives_its_apex(n: int) -> None:
    fr, o, facts = arch_frame(n, R_DISC)
    a = find_arch(fr, o)
    assert a.found, a.reason
    # the apex centre height is r + R (odd n) or r + R cos(dtheta/2) (even n) by construction;
    # the rule returns a particle height itself, so only sin/cos rounding matters (~1e-16 rel)
    assert a.height_m == pytest.approx(facts["S"], rel=1e-12)
    assert a.particle_ids == facts["ids"]  # the whole arch, left to right
    assert abs(a.apex_x_m) <= R_DISC * (1 + 1e-9)  # at the middle (even n: one of the two top discs)
    assert a.apex_id in facts["ids"][(n - 1) // 2 : n // 2 + 1]


def test_semicircle_numbers() -> None:
    c, R = semicircle(9, R_DISC)
    assert np.allclose(np.linalg.norm(np.diff(c, axis=0), axis=1), 2 * R_DISC, rtol=1e-12)
    assert c[4, 1] == pytest.approx(R_DISC + R, rel=1e-15)


def test_broken_arch_gives_no_arch() -> None:
    fr, o, _ = arch_frame(9)
    keep = ~((fr.i == 104) & (fr.j == 105))  # remove the contact right of the apex
    broken = replace(fr, **{k: getattr(fr, k)[keep] for k in ("i", "j", "point", "normal", "fn", "ft")})
    a = find_arch(broken, o)
    assert not a.found and a.height_m is None and a.particle_ids == ()
    assert a.reason == "no force chain spans the orifice"


def test_weaker_higher_arch_does_not_change_the_answer() -> None:
    fr, o, facts = arch_frame(9)
    fr2, o2, _ = arch_frame(9, higher=0.5)
    a, b = find_arch(fr, o), find_arch(fr2, o2)
    assert b.found and b.height_m == a.height_m and b.particle_ids == a.particle_ids == facts["ids"]
    # ... nor does a stronger one lying above: the rule takes the lowest spanning arch
    fr3, o3, _ = arch_frame(9, higher=5.0)
    c = find_arch(fr3, o3, {"force_fraction": 0.01})
    assert c.height_m == a.height_m and c.particle_ids == facts["ids"]


def test_threshold_behaviour() -> None:
    fr, o, facts = arch_frame(9, higher=1.0)
    weak = fr.fn.copy()
    weak[(fr.i == 104) & (fr.j == 105)] = 0.05  # one weak link in the lower arch (others 1 N)
    fr = replace(fr, fn=weak)
    # threshold 0.1 * mean fn (~0.1 N) cuts the weak link: the arch is the upper one
    a = find_arch(fr, o)
    assert a.found and a.height_m > facts["S"] + 1.5 * R_DISC
    assert set(a.particle_ids).isdisjoint({104}) or a.height_m > facts["S"]
    # a lower threshold keeps it: the lower arch again
    b = find_arch(fr, o, ArchParams(force_fraction=0.01))
    assert b.height_m == pytest.approx(facts["S"], rel=1e-12)
    # an absolute threshold overrides the fraction; fn must exceed it strictly
    c = find_arch(fr, o, ArchParams(min_force_N=0.05))
    assert c.height_m > facts["S"] and c.threshold_N == 0.05
    d = find_arch(fr, o, ArchParams(min_force_N=0.049))
    assert d.height_m == b.height_m
    # above every force: nothing transmits
    e = find_arch(fr, o, ArchParams(min_force_N=10.0))
    assert not e.found and e.reason == "no force-transmitting contacts near the orifice"


def test_overhanging_ends_reach_the_supports_through_the_floor_contacts() -> None:
    fr, o, facts = arch_frame(9)
    wider = dict(o, width=o["width"] + 3 * R_DISC)  # arch ends now stand over the gap
    a = find_arch(fr, wider)
    assert a.found and a.height_m == pytest.approx(facts["S"], rel=1e-12)
    assert a.particle_ids[0] >= 500 and a.particle_ids[-1] >= 500  # floor discs are the supports


def test_pure_function_of_the_frame_independent_of_row_order() -> None:
    fr, o = hopper_frame(seed=4)
    a = find_arch(fr, o)
    rng = np.random.default_rng(1)
    pp, pc = rng.permutation(fr.id.size), rng.permutation(fr.fn.size)
    shuffled = replace(
        fr,
        **{k: getattr(fr, k)[pp] for k in ("id", "position", "velocity", "radius", "spin")},
        **{k: getattr(fr, k)[pc] for k in ("i", "j", "point", "normal", "fn", "ft")},
    )
    b = find_arch(shuffled, o)
    assert a.found and b.height_m == a.height_m and b.particle_ids == a.particle_ids
    assert find_arch(fr, o) == a  # repeatable
    # the hopper picture: the arch is the dome's edge (dome height 8 mm, disc radius 1 mm)
    assert 0.006 < a.height_m < 0.009


def test_no_arch_reasons() -> None:
    fr, o, _ = arch_frame(9)
    far = dict(o, x0=1.0)
    assert find_arch(fr, far).reason == "no particles near the orifice"
    no_contacts = replace(fr, i=fr.i[:0], j=fr.j[:0], fn=fr.fn[:0])
    r = find_arch(no_contacts, o)
    assert not r.found and r.reason == "no particle contacts near the orifice"
    with pytest.raises(ValueError, match="needs the frame fields"):
        find_arch(replace(fr, fn=None), o)
    assert ARCH_FIELDS == {"id", "position", "radius", "i", "j", "fn"}
    with pytest.raises(ValueError, match="width"):
        Orifice(0.0, 0.0, -1.0)
    with pytest.raises(ValueError, match="force_fraction"):
        ArchParams(force_fraction=-1)


def _extrude(fr: Frame, ys: list[float], broken: set[int], z0: float = 0.0) -> Frame:
    """Copies of a 2D (x, height) frame at depths ``ys`` of a 3D hopper frame (x, depth y,
    vertical z; floor at z = z0); copy k loses its apex contact if k in broken."""
    n = fr.id.size
    parts: dict[str, list] = {k: [] for k in ("id", "position", "radius", "i", "j", "fn")}
    for k, y in enumerate(ys):
        off = 10_000 * (k + 1)
        parts["id"].append(fr.id + off)
        parts["position"].append(np.column_stack([fr.position[:, 0], np.full(n, y), fr.position[:, 1] + z0]))
        parts["radius"].append(fr.radius)
        keep = np.ones(fr.fn.size, bool) if k not in broken else ~((fr.i == 104) & (fr.j == 105))
        parts["i"].append(fr.i[keep] + off)
        parts["j"].append(fr.j[keep] + off)
        parts["fn"].append(fr.fn[keep])
    return Frame(step=0, time=0.0, dim=3, **{k: np.concatenate(v) for k, v in parts.items()})


def test_3d_slot_by_slabs_and_circle() -> None:
    # 3D hopper frame: vertical z, slot along the depth y, slabs along y
    fr2, o, facts = arch_frame(9)
    t = 3 * 2 * R_DISC  # slab thickness (slab_d = 3 diameters)
    z0 = 0.05  # the floor plane z = z0
    fr = _extrude(fr2, [-t, 0.0, t], broken={2}, z0=z0)
    o3 = {"x0": o["x0"], "y0": 0.0, "z0": z0, "width": o["width"]}
    a = find_arch(fr, o3)
    assert a.found and len(a.slabs) == 3 and a.slab_fraction == pytest.approx(2 / 3)
    assert [s.found for s in a.slabs] == [True, True, False]
    assert a.height_m == pytest.approx(facts["S"], rel=1e-12)  # above the floor z0, not above y = 0
    assert a.reason == "2 of 3 slabs hold an arch"
    circ = find_arch(fr, dict(o3, shape="circle", y0=t))  # only the slab through y0 = t: broken
    assert not circ.found and len(circ.slabs) == 1
    circ = find_arch(fr, dict(o3, shape="circle", y0=0.0))
    assert circ.found and circ.slab_fraction == 1.0
    with pytest.raises(ValueError, match="3D"):
        find_arch(fr2, dict(o, shape="circle"))
    # the old convention (vertical y in 3D) finds nothing: the floor is at z = z0
    assert not find_arch(fr, dict(o3, z0=z0 + 1.0)).found


def test_3d_slot_periodic_depth() -> None:
    """A periodic depth L is cut into round(L / t) slabs, indices modulo that count: a copy just
    past the box edge (positions are wrapped only at neighbour-list rebuilds) joins slab 0."""
    fr2, o, facts = arch_frame(9)
    t = 3 * 2 * R_DISC
    L = 3 * t
    o3 = {"x0": o["x0"], "y0": 0.0, "z0": 0.0, "width": o["width"], "depth_period": L}
    fr = _extrude(fr2, [0.0, t, -t], broken={1, 2})
    a = find_arch(fr, o3)
    assert len(a.slabs) == 3 and [s.found for s in a.slabs] == [True, False, False]
    # the intact copy shifted by one period lands in the same slab, same answer
    shifted = replace(fr, position=fr.position + np.where(fr.id[:, None] < 20_000, [0.0, L, 0.0], 0.0))
    b = find_arch(shifted, o3)
    assert [s.found for s in b.slabs] == [True, False, False] and b.height_m == a.height_m
    assert a.height_m == pytest.approx(facts["S"], rel=1e-12)
    # a period of 3.4 slab thicknesses: 3 slabs of L / 3
    c = find_arch(fr, dict(o3, depth_period=3.4 * t))
    assert len(c.slabs) == 3
    with pytest.raises(ValueError, match="depth_period"):
        find_arch(fr, dict(o3, depth_period=-1.0))


def test_force_chain_stats_by_hand() -> None:
    fn = np.array([1.0, 2.0, 3.0, 6.0])
    fr = Frame(
        step=0, time=0.0, dim=2, id=np.arange(4), i=np.array([0, 1, 2, 3]), j=np.array([1, 2, 3, -1]), fn=fn
    )
    s = force_chain_stats(fr)
    assert (s.contact_count, s.particle_contact_count, s.wall_contact_count) == (4, 3, 1)
    assert s.fn_mean_N == 3.0 and s.fn_max_N == 6.0 and s.fn_p50_N == 2.5
    assert s.strong_fraction == 0.25 and s.strong_force_share == 0.5  # only 6 N > 3 N
    assert s.coordination == (2 * 3 + 1) / 4
    s = force_chain_stats(fr, include_walls=False)
    assert s.contact_count == 3 and s.fn_mean_N == 2.0
    empty = force_chain_stats(replace(fr, i=fr.i[:0], j=fr.j[:0], fn=fn[:0]))
    assert empty.contact_count == 0 and empty.fn_mean_N is None and empty.coordination == 0.0
    d = empty.to_dict()
    assert not any(isinstance(v, float) and math.isnan(v) for v in d.values())


def test_3d_frame_renders_the_depth_slab(tmp_path) -> None:
    """``render_png`` on a 3D hopper frame: the slab through y0, drawn in x-z (no error, a file)."""
    pytest.importorskip("matplotlib")
    from warpdem.measure.arch import Orifice as ArchOrifice
    from warpdem.replay import render_png

    fr2, o, _ = arch_frame(9)
    t = 3 * 2 * R_DISC
    fr = _extrude(fr2, [-t, 0.0, t], broken=set(), z0=0.05)
    orifice = ArchOrifice(o["x0"], 0.0, o["width"], z0=0.05)
    a = find_arch(fr, orifice)
    path = tmp_path / "f.png"
    render_png(fr, path, orifice=orifice, arch=a, zoom=True)
    assert a.found and path.stat().st_size > 1000

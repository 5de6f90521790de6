"""Issue 7, item 1: Hertz normal impact against the Chung & Ooi (2011) benchmark cases (closed
forms of elastic Hertz theory in ../shared/reference/verification/dem_hertz_chung_ooi_closed_form.csv,
copied below), and the restitution delivered by the Tsuji-type dashpot with the damping factor of
:func:`warpdem.engine.laws.hertz_damping_factor`.

Measurement (3D, gravity off, float64, dt = t_c/100 of the closed form). Before and after contact a
sphere flies force-free, which the leapfrog reproduces exactly, so: the overlap is read from the
positions at every step; its maximum over the steps is delta_max (sampling error <= (pi/100)^2/8 of
delta_max ~ 1e-4 for a half-sine-like pulse), the largest contact force over the steps F_max (same
order); the contact duration is the time between the zero crossings of the overlap, each located by
linear interpolation between the two steps around it (the overlap is linear in t there: error
O(dt^2 d^2delta/dt^2) ~ 1e-4 t_c). Tolerances: the issue's 1 % for delta_max, F_max, t_c; 0.1 %
for e = 1 undamped (the leapfrog is time-reversible: measured ~1e-6).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, domain
from warpdem.engine.laws import _hertz_impact, hertz_damping_factor
from warpdem.engine.scene import HertzContact, hertz_contact_time, hertz_max_overlap
from warpdem.walls import Plane

# test, material, E [Pa], nu, rho [kg/m^3], R [m], speed of each sphere [m/s], partner,
# E* [Pa], R* [m], m* [kg], v_rel [m/s], delta_max [m], F_max [N], t_c [s]  (the reference CSV)
CHUNG_OOI = [
    ("T1", "glass", 4.8e10, 0.2, 2800, 0.01, 10.0, "sphere", 2.5e10, 0.005, 0.0058643, 20.0, 2.7411e-4, 10697,
     4.0339e-5),
    ("T1", "limestone", 2e10, 0.25, 2500, 0.01, 10.0, "sphere", 1.0667e10, 0.005, 0.005236, 20.0, 3.683e-4, 7108.2,
     5.4201e-5),
    ("T2", "aluminium_alloy", 7e10, 0.3, 2699, 0.1, 0.2, "rigid", 7.6923e10, 0.1, 11.306, 0.2, 4.9717e-5, 11370,
     7.3166e-4),
    ("T2", "magnesium_alloy", 4e10, 0.35, 1800, 0.1, 0.2, "rigid", 4.5584e10, 0.1, 7.5398, 0.2, 5.2123e-5, 7232.7,
     7.6707e-4),
    ("T3", "aluminium_oxide", 3.8e11, 0.23, 4000, 0.0025, 3.9, "rigid", 4.0122e11, 0.0025, 2.618e-4, 3.9, 8.0888e-6,
     615.35, 6.1045e-6),
    ("T3", "cast_iron", 1e11, 0.25, 7000, 0.0025, 3.9, "rigid", 1.0667e11, 0.0025, 4.5815e-4, 3.9, 1.7189e-5, 506.76,
     1.2972e-5),
]
RIGID = HertzContact(youngs_modulus_Pa=math.inf, poisson_ratio=0.3)


def _impact(device, mat: HertzContact, rho: float, r: float, v_rel: float, wall: bool, dt: float,
            clip: bool = True, max_steps: int = 100000):
    """One head-on impact (two equal spheres at -+v_rel/2 along x, or one sphere falling on a rigid
    plane at v_rel). Returns (overlap per step [m], largest fn per step [N], dt, velocity after
    separation along the approach axis [m/s])."""
    gap = 5.0 * v_rel * dt  # a few force-free steps before contact
    if wall:
        x = np.array([[0.0, 0.0, r + gap]])
        v = np.array([[0.0, 0.0, -v_rel]])
        walls = (Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),)
    else:
        x = np.array([[-r - 0.5 * gap, 0.0, 0.0], [r + 0.5 * gap, 0.0, 0.0]])
        v = np.array([[0.5 * v_rel, 0.0, 0.0], [-0.5 * v_rel, 0.0, 0.0]])
        walls = ()
    sc = Scene(dim=3, radius=np.full(len(x), r), density=rho, contact=mat, walls=walls,
               wall_contacts={"wall": RIGID if mat.restitution == 1.0 else
                              HertzContact(math.inf, 0.3, restitution=mat.restitution)},
               domain=domain((-4 * r,) * 3, (4 * r,) * 3), gravity=np.zeros(3), clip_normal=clip,
               impact_speed_m_s=v_rel)
    sim = Simulation(sc, x, v, device=device, precision="float64", dt=dt)
    overlaps, forces = [], []
    for _ in range(max_steps):
        sim.advance(1, store=True)
        xs = sim.positions()
        delta = r - xs[0, 2] if wall else 2 * r - float(np.linalg.norm(xs[1] - xs[0]))
        overlaps.append(delta)
        fn = sim.contacts()["fn"]
        forces.append(float(fn.max()) if fn.size else 0.0)
        if len(overlaps) > 3 and max(overlaps) > 0 and delta < 0 and overlaps[-2] < 0 and forces[-1] == 0.0:
            break
    vel = sim.velocities()
    v_after = vel[0, 2] if wall else vel[1, 0] - vel[0, 0]
    return np.array(overlaps), np.array(forces), v_after


def _duration(overlaps: np.ndarray, dt: float) -> float:
    """Time between the interpolated zero crossings of the overlap samples (step k at t = k dt)."""
    pos = np.flatnonzero(overlaps > 0)
    a, b = pos[0], pos[-1]
    t_on = (a - overlaps[a] / (overlaps[a] - overlaps[a - 1])) * dt
    t_off = (b + overlaps[b] / (overlaps[b] - overlaps[b + 1])) * dt
    return t_off - t_on


@pytest.mark.parametrize("case", CHUNG_OOI, ids=[f"{c[0]}-{c[1]}" for c in CHUNG_OOI])
def test_chung_ooi_elastic_impact(device, case):
    test, _name, e_mod, nu, rho, r, speed, partner, e_star, r_star, m_star, v_rel, dmax, fmax, tc = case
    mat = HertzContact(youngs_modulus_Pa=e_mod, poisson_ratio=nu)
    wall = partner == "rigid"
    # our closed forms reproduce the reference table (5 significant digits there, inputs such as
    # E* = 1.0667e10 rounded too: agreement to 5e-4)
    m = rho * 4.0 / 3.0 * math.pi * r**3
    assert m_star == pytest.approx(m if wall else m / 2, rel=5e-4)
    assert hertz_max_overlap(e_star, r_star, m_star, v_rel) == pytest.approx(dmax, rel=5e-4)
    assert hertz_contact_time(e_star, r_star, m_star, v_rel) == pytest.approx(tc, rel=5e-4)
    dt = tc / 100.0
    overlaps, forces, v_after = _impact(device, mat, rho, r, v_rel, wall, dt)
    # the engine's mixing rule gives the table's E* (rigid wall: the particle term only)
    sc_e = (1.0 - nu * nu) / e_mod
    assert e_star == pytest.approx(1.0 / (sc_e if wall else 2 * sc_e), rel=5e-4)
    assert overlaps.max() == pytest.approx(dmax, rel=0.01)
    assert forces.max() == pytest.approx(fmax, rel=0.01)
    assert _duration(overlaps, dt) == pytest.approx(tc, rel=0.01)
    # elastic: e = 1 within 0.1 %
    e = abs(v_after) / v_rel
    assert abs(e - 1.0) < 1e-3, f"e = {e:.6f}"


def test_damping_factor_inverts_the_dimensionless_impact():
    """gamma(e) solves the dimensionless impact to 1e-6 and is monotone; undamped: gamma = 0, the
    contact lasts 3.2181 T (Hertz: t_c = 2.868 (m*^2/(R* E*^2 v))^(1/5) = 3.2181 (3/4)^(2/5) ...)."""
    assert hertz_damping_factor(1.0) == 0.0
    assert _hertz_impact(0.0, False)[1] == pytest.approx(2.868 / (0.75**0.4), rel=2e-4)
    es = (0.3, 0.5, 0.7, 0.9, 0.95)
    for clip in (True, False):
        g = [hertz_damping_factor(e, clip) for e in es]
        assert all(a > b > 0 for a, b in zip(g, g[1:], strict=False))
        for e, gam in zip(es, g, strict=True):
            assert _hertz_impact(gam, clip)[0] == pytest.approx(e, abs=1e-6)
    # the clipped law needs more damping for the same e (no tensile dashpot at the end)
    assert hertz_damping_factor(0.5, True) > hertz_damping_factor(0.5, False)
    # independent check: unclipped, the solver reproduces the literature closed form gamma = sqrt(5) beta,
    # beta = -ln e / sqrt(ln^2 e + pi^2) (the EDEM/LIGGGHTS dashpot) to 1e-4 (measured 3e-6 relative);
    # clipped, the same closed form would miss (e = 0.3 -> 0.397), the solver's gamma is larger
    for e in es:
        beta = -math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
        assert hertz_damping_factor(e, False) == pytest.approx(math.sqrt(5) * beta, rel=1e-4)
    b03 = -math.log(0.3) / math.sqrt(math.log(0.3) ** 2 + math.pi**2)
    assert _hertz_impact(math.sqrt(5) * b03, True)[0] == pytest.approx(0.397, abs=1e-3)
    with pytest.raises(ValueError, match="restitution"):
        hertz_damping_factor(0.0)


@pytest.mark.parametrize("clip", [True, False])
@pytest.mark.parametrize("wall", [False, True])
def test_delivered_restitution_equals_requested(device, wall, clip):
    """e in [0.3, 0.95], glass spheres (R = 5 mm) at two impact speeds 100x apart (e of this dashpot
    does not depend on the speed): delivered within 1 % of requested (the issue's target) at
    dt = t_c/50; the dashpot sees the O(dt^2) velocity estimate, so measured within ~1e-3."""
    r, rho = 0.005, 2800.0
    worst = 0.0
    for e in (0.3, 0.5, 0.7, 0.9, 0.95):
        mat = HertzContact(youngs_modulus_Pa=4.8e10, poisson_ratio=0.2, restitution=e)
        for v_rel in (0.05, 5.0):
            m = rho * 4.0 / 3.0 * math.pi * r**3
            e_star = 1.0 / ((1 - 0.2**2) / 4.8e10 * (1 if wall else 2))
            tc = hertz_contact_time(e_star, r if wall else r / 2, m if wall else m / 2, v_rel)
            _o, _f, v_after = _impact(device, mat, rho, r, v_rel, wall, tc / 50.0, clip=clip)
            got = abs(v_after) / v_rel
            worst = max(worst, abs(got / e - 1.0))
    assert worst < 0.01, f"delivered restitution off by {worst:.3g} (relative)"


def test_hertz_time_step_rule_and_refusals(device):
    """critical step = min(Rayleigh time, 2/omega_max at the largest overlap of an impact at
    impact_speed_m_s); for a frictionless pair the latter is 0.496 t_c: omega^2 = dF/d delta / m* at
    delta_max with 0.5 m* v^2 = (2/5) k delta_max^(5/2) gives 2/omega = 1.4606 delta_max / v, and
    t_c = 3.2181 (m* v^2/k)^(2/5) / v = 2.9432 delta_max / v."""
    mat = HertzContact(youngs_modulus_Pa=4.8e10, poisson_ratio=0.2)
    r, rho, v = 0.01, 2800.0, 20.0
    sc = Scene(dim=3, radius=np.full(2, r), density=rho, contact=mat, domain=domain((-1,) * 3, (1,) * 3),
               gravity=np.zeros(3), impact_speed_m_s=v)
    t = sc.hertz_time_steps()
    m = rho * 4 / 3 * math.pi * r**3
    e_star = 4.8e10 / (2 * (1 - 0.04))
    assert t["contact_s"] == pytest.approx(hertz_contact_time(e_star, r / 2, m / 2, v), rel=1e-12)
    assert t["stability_s"] / t["contact_s"] == pytest.approx(1.4606 / 2.9432, rel=1e-3)
    g = 4.8e10 / 2.4
    assert t["rayleigh_s"] == pytest.approx(math.pi * r * math.sqrt(rho / g) / (0.1631 * 0.2 + 0.8766), rel=1e-12)
    assert sc.critical_time_step() == min(t["rayleigh_s"], t["stability_s"])
    # a slower impact allows a longer step (t_c ~ v^(-1/5)) until the Rayleigh time takes over
    slow = Scene(dim=3, radius=np.full(2, r), density=rho, contact=mat, domain=domain((-1,) * 3, (1,) * 3),
                 gravity=np.zeros(3), impact_speed_m_s=0.01)
    assert slow.hertz_time_steps()["stability_s"] > t["stability_s"]
    x = np.array([[-0.5, 0, 0], [0.5, 0, 0]])
    from warpdem.engine import SceneError

    with pytest.raises(SceneError, match="exceeds the stability limit"):
        Simulation(sc, x, device=device, dt=1.01 * sc.critical_time_step())
    with pytest.raises(SceneError, match="impact_speed_m_s"):
        Scene(dim=3, radius=np.full(2, r), density=rho, contact=mat, domain=domain((-1,) * 3, (1,) * 3))
    with pytest.raises(SceneError, match="3D spheres"):
        Scene(dim=2, radius=np.full(2, r), density=rho, contact=mat, domain=domain((-1,) * 2, (1,) * 2),
              impact_speed_m_s=1.0)
    with pytest.raises(SceneError, match="poisson_ratio"):
        HertzContact(youngs_modulus_Pa=1e9, poisson_ratio=0.6)


def test_hertz_config_keys():
    """contact.model = "hertz" in a scene file: its keys validated by name, the linear keys refused,
    2D refused, the scene built with the Hertz law and the stated impact speed."""
    import tomllib

    from warpdem.config import ConfigError, config_from_dict, load_config
    from warpdem.run import build_simulation

    base = "configs/hopper3d_slot.toml"
    with open(base, "rb") as fh:
        raw = tomllib.load(fh)
    for k in ("kn_N_m", "kt_N_m", "damping_ratio"):
        raw["contact"].pop(k, None)
    hz = ["contact.model=hertz", "contact.youngs_modulus_Pa=1e7", "contact.poisson_ratio=0.3",
          "contact.restitution=0.6", "contact.impact_speed_max_m_s=2.0", "contact.wall.youngs_modulus_Pa=inf"]
    cfg = config_from_dict(raw, overrides=hz)
    c = cfg.contact
    assert (c.model, c.youngs_modulus_Pa, c.restitution, c.wall.youngs_modulus_Pa) == ("hertz", 1e7, 0.6, math.inf)
    assert c.wall.restitution == 0.6 and c.wall.poisson_ratio == 0.3  # wall defaults to the particle values
    assert c.kn_N_m is None and cfg.k_max_N_m is None
    # the resolved config (run dirs write it) round-trips, the rigid wall's E = inf included
    from warpdem.config import config_to_toml

    assert config_from_dict(tomllib.loads(config_to_toml(cfg))) == cfg
    t = cfg.hertz_time_steps()
    assert cfg.critical_dt_s == min(t["rayleigh_s"], t["stability_s"])
    with pytest.raises(ConfigError, match=r"contact\.kn_N_m.*hertz"):
        config_from_dict(raw, overrides=hz + ["contact.kn_N_m=1e3"])
    with pytest.raises(ConfigError, match=r"contact\.restitution = 1\.5: out of range"):
        config_from_dict(raw, overrides=hz + ["contact.restitution=1.5"])
    with pytest.raises(ConfigError, match=r"contact\.impact_speed_max_m_s: missing"):
        config_from_dict(raw, overrides=hz[:4])
    with pytest.raises(ConfigError, match=r"contact\.wall\.youngs_modulus_Pa.*linear"):
        load_config(base, overrides=["contact.wall.youngs_modulus_Pa=1e9"])
    with pytest.raises(ConfigError, match=r"contact\.model.*3D spheres"):
        config_from_dict(raw, overrides=hz + ["scene.dim=2"])
    sim, _geom = build_simulation(cfg, device="cpu")
    assert sim.features.hertz and sim.scene.impact_speed_m_s == 2.0
    assert sim.scene.contact.restitution == 0.6 and sim.scene.contact.friction == cfg.material.friction
    # the config's limit uses d_min (a lighter, smaller sphere than any drawn): never above the scene's
    assert cfg.critical_dt_s <= sim.dt_critical <= 1.3 * cfg.critical_dt_s

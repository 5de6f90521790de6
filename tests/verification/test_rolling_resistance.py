"""Issue 7, item 2: rolling resistance, constant directional torque model (Zhou et al. 1999; Ai et
al. 2011 model A): a disc (2D, on a Segment) and a sphere (3D, on a Plane) rolling on a floor.

Closed form. Particle of mass m, radius R, inertia I = c m R^2 (c = 1/2 disc, 2/5 sphere) on a
floor inclined at theta (gravity tilted instead of the floor), normal force F_n = m g cos(theta),
overlap delta = F_n / kn, rolling radius R' = R - delta/2 (the branch vector to the contact
point), rolling without slip (v = omega R'), resisting torque mu_r R |F_n| (R* = R for a wall):
    m a = m g sin(theta) + F_t,   I a / R' = -R' F_t - mu_r R F_n
=>  a = g (sin(theta) - mu_r (R/R') cos(theta)) / (1 + c R^2/R'^2);
flat floor: a constant deceleration mu_r g R R'/(R'^2 + c R^2) until the particle stops at
t = v0/|a| and stays; an incline rolls the particle down only above the critical angle
tan(theta_c) = mu_r R/R'. Below it the torque cap (|M_r| <= I |omega| / dt, laws.rolling_torque)
leaves a creep spin omega = dt T / I (T = R' m g sin(theta), the friction moment that holds the
particle): a speed dt g sin(theta) R'^2 / (c R^2), O(dt) (here ~1e-5 m/s, vs 0.3 m/s^2 of
acceleration just above the critical angle).

Measurement: float64, damped normal and tangential springs (zeta 0.3: the contact transients die
within ~10 ms), friction 0.5 (never slides: |F_t| < mu F_n), mu_r = 0.05. Deceleration from a
least-squares line through v(t) over the rolling phase. Once the contact transients have died the
forces are constant, which the leapfrog integrates exactly: measured deceleration and incline
acceleration within 1e-10 of the closed forms (tolerance 1e-6), distance to the stop within 7e-6
(the stop falls inside a step; tolerance 1e-4), creep speed equal to the cap's dt g sin(theta)
R'^2/(c R^2) to 1e-5 (tolerance 1 %).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.verification.energy_books import assert_balance_closes, books
from tests.verification.helpers import (
    Scene,
    Simulation,
    box_3d_planes,
    by_id,
    domain,
    epsd_pile_3d,
    lattice_polydisperse,
)
from warpdem.engine import LinearContact, SceneError
from warpdem.walls import Plane, Segment

R, RHO, G, MU, MUR, V0 = 5e-3, 2500.0, 9.81, 0.5, 0.05, 0.2


def _roller(device, dim: int, theta: float, v0: float, model: str = "constant"):
    """Particle resting on the floor y = 0 (z = 0) at its equilibrium overlap, moving along +x at
    v0 and rolling; gravity tilted by theta towards +x. Returns (sim, R', c)."""
    kn = 1e5 if dim == 2 else 1e3
    law = LinearContact(kn=kn, damping_ratio=0.3, tangential_damping_ratio=0.3, friction=MU, rolling_friction=MUR)
    floor = Segment((-0.2, 0.0), (0.5, 0.0)) if dim == 2 else Plane((0, 0, 0), (0, 0, 1))
    g = np.zeros(dim)
    g[0], g[-1] = G * math.sin(theta), -G * math.cos(theta)
    sc = Scene(dim=dim, radius=np.array([R]), density=RHO, contact=law, walls=(floor,),
               domain=domain((-0.2,) + (-0.05,) * (dim - 1), (0.5,) + (0.05,) * (dim - 1)), gravity=g,
               rolling_model=model)
    m = float(sc.mass[0])
    delta = m * G * math.cos(theta) / kn
    rp = R - 0.5 * delta
    x = np.zeros((1, dim))
    x[0, -1] = R - delta
    v = np.zeros((1, dim))
    v[0, 0] = v0
    spin = np.array([-v0 / rp]) if dim == 2 else np.array([[0.0, v0 / rp, 0.0]])
    sim = Simulation(sc, x, v, spin, device=device, precision="float64")
    return sim, rp, (0.5 if dim == 2 else 0.4)


def _speed_series(sim, t_end: float, samples: int):
    t, vx = [], []
    for k in range(1, samples + 1):
        sim.run_until(t_end * k / samples)
        t.append(sim.time)
        vx.append(sim.velocities()[0, 0])
    return np.array(t), np.array(vx)


@pytest.mark.parametrize("dim", [2, 3])
def test_rolling_on_a_flat_floor_decelerates_and_stops(device, dim):
    sim, rp, c = _roller(device, dim, 0.0, V0)
    assert sim.features.rolling
    a = MUR * G * R * rp / (rp * rp + c * R * R)
    t_stop = V0 / a
    t, vx = _speed_series(sim, 0.9 * t_stop, 45)
    keep = t > 0.02  # after the contact transients
    slope, icpt = np.polyfit(t[keep], vx[keep], 1)
    assert -slope == pytest.approx(a, rel=1e-6), f"deceleration {-slope:.5g} vs closed form {a:.5g}"
    assert icpt == pytest.approx(V0, rel=1e-6)
    # still rolling without slip: v = -omega R' (2D), omega_y R' (3D)
    w = sim.spins()[0]
    roll = -w * rp if dim == 2 else w[1] * rp
    assert roll == pytest.approx(sim.velocities()[0, 0], rel=1e-6)
    # it stops and stays stopped (no chatter): speed below 1e-4 v0 from 1.2 t_stop to 1.5 t_stop
    sim.run_until(1.2 * t_stop)
    x_stop = sim.positions()[0, 0]
    _t, v_after = _speed_series(sim, 1.5 * t_stop, 10)
    assert np.all(np.abs(v_after[-8:]) < 1e-4 * V0)
    assert abs(sim.positions()[0, 0] - x_stop) < 1e-5 * R
    # distance rolled: v0^2 / (2 a)
    assert x_stop == pytest.approx(V0 * V0 / (2 * a), rel=1e-4)


@pytest.mark.parametrize("dim", [2, 3])
def test_rolling_on_an_incline_only_above_the_critical_angle(device, dim):
    sim0, rp, c = _roller(device, dim, 0.0, 0.0)
    theta_c = math.atan(MUR * R / rp)
    # below: creeps at the O(dt) cap speed at most
    theta = math.atan(0.5 * math.tan(theta_c))
    sim, rp, c = _roller(device, dim, theta, 0.0)
    _t, vx = _speed_series(sim, 0.3, 30)
    creep = sim.dt * G * math.sin(theta) * rp * rp / (c * R * R)
    assert np.all(np.abs(vx[5:]) <= 1.01 * creep), f"max speed {np.abs(vx[5:]).max():.3g} vs creep {creep:.3g}"
    assert creep < 1e-4  # the creep is an O(dt) artefact, negligible against rolling
    # above: accelerates as the closed form says
    theta = math.atan(2.0 * math.tan(theta_c))
    sim, rp, c = _roller(device, dim, theta, 0.0)
    t, vx = _speed_series(sim, 0.3, 30)
    a = G * (math.sin(theta) - MUR * (R / rp) * math.cos(theta)) / (1 + c * R * R / (rp * rp))
    slope = np.polyfit(t[t > 0.05], vx[t > 0.05], 1)[0]
    assert slope == pytest.approx(a, rel=1e-6)


def test_rolling_resistance_needs_friction_and_books_close(device):
    """mu_r without any Coulomb friction is refused (no spin is integrated); a frictional pile of
    spheres with rolling resistance (pair and wall) closes the energy balance (the rolling torque's
    work is in the friction book)."""
    with pytest.raises(SceneError, match="rolling_friction > 0 needs Coulomb friction"):
        Scene(dim=2, radius=np.full(2, R), density=RHO, domain=domain((-1, -1), (1, 1)),
              contact=LinearContact(kn=1e3, rolling_friction=0.1))
    lo, hi = np.zeros(3), np.array([0.012, 0.012, 0.03])
    x, r = lattice_polydisperse(3, 40, lo, hi, 0.8e-3, 1.2e-3, seed=5)
    law = LinearContact(kn=333.0, damping_ratio=0.3, friction=0.5, rolling_friction=0.1)
    sc = Scene(dim=3, radius=r, density=2500.0, contact=law, walls=box_3d_planes(lo, hi),
               domain=domain(lo - 0.01, hi + 0.01))
    v = np.random.default_rng(4).normal(size=x.shape) * 0.2
    sim = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2)
    assert sim.features.rolling
    assert_balance_closes(books(sim, 12, 500))


def test_rolling_friction_config_keys():
    """contact.rolling_friction (mu_r) reaches the scene, walls default to it, a wall table can
    override it; rolling without any Coulomb friction is refused naming the key."""
    from warpdem.config import ConfigError, load_config
    from warpdem.run import build_simulation

    cfg = load_config("configs/hopper2d_ci.toml", overrides=["contact.rolling_friction=0.1"])
    assert cfg.contact.rolling_friction == 0.1 and cfg.contact.wall.rolling_friction == 0.1
    sim, _ = build_simulation(cfg, device="cpu")
    assert sim.features.rolling and sim.scene.contact.rolling_friction == 0.1
    assert np.all(sim.w_mur.numpy() == np.float32(0.1))
    cfg = load_config("configs/hopper2d_ci.toml",
                      overrides=["contact.rolling_friction=0.1", "contact.wall.rolling_friction=0.0"])
    assert cfg.contact.wall.rolling_friction == 0.0
    assert not build_simulation(load_config("configs/hopper2d_ci.toml"), device="cpu")[0].features.rolling
    cfg = load_config("configs/hopper2d_ci.toml", overrides=["contact.rolling_friction=0.1",
                                                             "contact.rolling_model=epsd",
                                                             "contact.rolling_damping_ratio=0.5"])
    sim, _ = build_simulation(cfg, device="cpu")
    assert sim.features.epsd and sim.scene.rolling_damping_ratio == 0.5
    with pytest.raises(ConfigError, match=r"contact\.rolling_model = 'typeC': not an allowed value"):
        load_config("configs/hopper2d_ci.toml", overrides=["contact.rolling_model=typeC"])
    with pytest.raises(ConfigError, match=r"contact\.rolling_friction = 0\.1: rolling resistance needs Coulomb"):
        load_config("configs/hopper2d_ci.toml", overrides=["contact.rolling_friction=0.1", "material.friction=0.0",
                                                            "contact.wall.friction=0.0"])
    with pytest.raises(ConfigError, match=r"contact\.rolling_friction = -1\.0: out of range"):
        load_config("configs/hopper2d_ci.toml", overrides=["contact.rolling_friction=-1.0"])


# ----------------------------------------------------------------------------- EPSD (model C)
@pytest.mark.parametrize("dim", [2, 3])
def test_epsd_rolls_like_the_constant_torque_when_mobilised_and_holds_below_the_critical_angle(device, dim):
    """Model C (elastic-plastic spring-dashpot, Ai et al. 2011): while rolling the spring is at full
    mobilisation, so the torque is mu_r R |F_n| as in model A (same closed forms, tolerance 1e-6:
    exact for constant forces); below the critical angle the rolling spring holds the particle
    still: the start transient (the load step on the rolling spring, damped by eta_r = 0.3) decays
    and after 1 s the speed stays below 1e-7 m/s (model A creeps at ~3e-5 m/s there) and the
    particle within 1e-6 R of where it settled (model A: 1.4e-5 m in the same 0.5 s)."""
    # rolling: above the critical angle it accelerates exactly as model A
    sim, rp, c = _roller(device, dim, 0.0, 0.0, "epsd")
    assert sim.features.epsd and sim.rhist.shape[0] == 0 and sim.wrhist.dtype == sim.k.spin_t
    theta_c = math.atan(MUR * R / rp)
    theta = math.atan(2.0 * math.tan(theta_c))
    sim, rp, c = _roller(device, dim, theta, 0.0, "epsd")
    t, vx = _speed_series(sim, 0.3, 30)
    a = G * (math.sin(theta) - MUR * (R / rp) * math.cos(theta)) / (1 + c * R * R / (rp * rp))
    assert np.polyfit(t[t > 0.05], vx[t > 0.05], 1)[0] == pytest.approx(a, rel=1e-6)
    assert sim.wrhist.shape[0] >= 1
    # below: held
    theta = math.atan(0.5 * math.tan(theta_c))
    sim, rp, c = _roller(device, dim, theta, 0.0, "epsd")
    sim.run_until(1.0)  # the rolling mode (omega_r = sqrt(k_r/(I + m R^2)) ~ 44 rad/s) damps as exp(-0.3 omega_r t)
    x_settled = sim.positions()[0, 0]
    _t, vx = _speed_series(sim, 1.5, 10)
    assert np.all(np.abs(vx) < 1e-7), f"speeds {vx}"
    assert abs(sim.positions()[0, 0] - x_settled) < 1e-6 * R


def test_epsd_rolling_springs_survive_rebuilds_and_books_close(device):
    """A frictional pile with EPSD rolling resistance run twice: with a thin skin (rebuilds every few
    steps, particles reordered: the rolling springs must be carried over like the tangential
    history) and a skin so large the list is never rebuilt. The trajectories agree to rounding
    (a rolling spring lost at a rebuild would change them at once); the energy balance closes,
    the rolling spring's energy inside the elastic energy and its losses in the friction book."""
    sc, x, v = epsd_pile_3d()
    # on CUDA the float atomics sum in a different order every step, and the pile's chaos amplifies
    # that to 3.5e-5 m over 6000 steps (measured on the H100): with Warp's deterministic mode the
    # order is fixed per run, as on the CPU, and only the reordering at rebuilds differs
    det = device != "cpu"
    thin = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2, skin=1e-4, deterministic=det)
    thick = Simulation(sc, x, v, device=device, precision="float64", dt_fraction=0.2, skin=0.05, deterministic=det)
    samples = books(thin, 12, 500)
    thick.advance(12 * 500)
    assert thin.rebuild_count > 20 and thick.rebuild_count == 1
    (xa,) = by_id(thin, thin.positions())
    (xb,) = by_id(thick, thick.positions())
    # summation order differs between the two runs (rounding 1e-16 amplified by the pile's chaos over
    # 6000 steps: measured 1.2e-8 m, and 4e-9 m for the same pile without rolling resistance); the
    # rolling springs zeroed once (at step 1500) move particles by 9e-4 m
    assert np.max(np.abs(xa - xb)) < 1e-6
    assert_balance_closes(samples)

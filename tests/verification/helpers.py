"""Closed forms and small scene builders shared by the verification tests.

Units SI. All builders return plain numpy data; the tests own the Simulation objects.
Particles are reordered by cell at every neighbour rebuild, so every per-particle readout
goes through :func:`by_id` (rows sorted by particle id; ids are 0..n-1 and nothing is
removed in these scenes unless a test says so).
"""

from __future__ import annotations

import math

import numpy as np

from warpdem.engine import Gauge, LinearContact, Scene, Simulation
from warpdem.walls import Domain, Plane, Segment

EPS64 = float(np.finfo(np.float64).eps)
EPS32 = float(np.finfo(np.float32).eps)


# ----------------------------------------------------------------------------- closed forms
def unclipped_impact(zeta: float, omega0: float) -> tuple[float, float]:
    """Linear spring-dashpot, contact ends at zero overlap (tensile dashpot allowed):
    e = exp(-pi zeta / sqrt(1 - zeta^2)), t_c = pi / (omega0 sqrt(1 - zeta^2))."""
    s = math.sqrt(1.0 - zeta * zeta)
    return math.exp(-math.pi * zeta / s), math.pi / (omega0 * s)


def clipped_impact(zeta: float, omega0: float) -> tuple[float, float, float]:
    """Linear spring-dashpot with the normal force clipped at zero.

    Overlap ODE delta'' + 2 beta delta' + omega0^2 delta = 0, delta(0) = 0, delta'(0) = v0:
    delta = (v0/omega) e^{-beta t} sin(omega t), beta = zeta omega0, omega = omega0 sqrt(1 - zeta^2).
    The force m (omega0^2 delta + 2 beta delta') vanishes at tan(omega t_e) = -2 beta omega /
    (omega^2 - beta^2), i.e. omega t_e = pi - atan2(2 beta omega, omega^2 - beta^2) (atan2 keeps
    the branch right for zeta > 1/sqrt 2); then e = -delta'(t_e)/v0 =
    -e^{-beta t_e} (cos omega t_e - (beta/omega) sin omega t_e). After t_e the particles separate
    force-free at e v0 with the overlap delta(t_e) left, so the overlap lasts
    t_o = t_e + delta(t_e) / (e v0).

    Returns (e, t_e [s], t_o [s]).
    """
    beta = zeta * omega0
    om = omega0 * math.sqrt(1.0 - zeta * zeta)
    phase = math.pi - math.atan2(2.0 * beta * om, om * om - beta * beta)
    t_e = phase / om
    decay = math.exp(-beta * t_e)
    e = -decay * (math.cos(phase) - (beta / om) * math.sin(phase))
    delta_e_over_v0 = decay * math.sin(phase) / om
    return e, t_e, t_e + delta_e_over_v0 / e


# ----------------------------------------------------------------------------- readouts
def by_id(sim: Simulation, *arrays: np.ndarray) -> list[np.ndarray]:
    """Rows of ``arrays`` (in the simulation's current order) sorted by particle id."""
    order = np.argsort(sim.ids(), kind="stable")
    return [a[order] for a in arrays]


def list_slots(sim: Simulation) -> np.ndarray:
    """The slots of the pair list that hold a pair (each live row's first ``pair_cnt`` slots: start + L k in the
    sliced list of L lanes, start + k in CSR), sorted. The rest is padding, whose springs no pass reads: the scatter
    pass leaves there what an earlier list put, the lane pass stores zeros (change 116)."""
    n, lanes = sim.n, max(1, int(sim.list_lanes))
    start = sim.pair_start.numpy()[: n + 1].astype(np.int64)
    cnt = sim.pair_cnt.numpy()[:n].astype(np.int64) if lanes > 1 else np.diff(start)
    start = start[:n]
    k = np.arange(int(cnt.max()) if n else 0)
    slots = start[:, None] + lanes * k[None, :]
    return np.sort(slots[k[None, :] < cnt[:, None]])


def assert_same_run_up_to_rounding(a: Simulation, b: Simulation, x_tol: float = 1e-12, rel: float = 1e-9) -> None:
    """Two float64 runs of one scene that differ only in the order of some float sums: positions
    within ``x_tol`` [m] (round-off grown over the run), velocities within 1e-8 of the largest,
    the books within ``rel`` (keys a run does not keep are skipped)."""
    import pytest

    xa, va = by_id(a, a.positions(), a.velocities())
    xb, vb = by_id(b, b.positions(), b.velocities())
    assert np.abs(xa - xb).max() < x_tol
    assert np.abs(va - vb).max() < 1e-8 * max(1.0, np.abs(va).max())
    da, db = a.diagnostics(), b.diagnostics()
    for key in ("kinetic_energy_J", "elastic_energy_J", "damping_dissipated_J", "friction_dissipated_J", "contacts"):
        if key in da:
            assert db[key] == pytest.approx(da[key], rel=rel, abs=1e-15), key


def assert_same_silo_run(a: Simulation, b: Simulation, steps: int) -> None:
    """Two runs of :func:`silo_2d` (a gauge, removals) are the same run to the bit: steps, rebuilds, removals,
    the state, the removed ids and steps, the crossings (some of which must have been seen)."""
    assert b.step_count == a.step_count == steps
    assert b.rebuild_count == a.rebuild_count > 20
    assert b.removed_count == a.removed_count >= 10
    for get in ("ids", "positions", "velocities", "spins"):
        np.testing.assert_array_equal(getattr(b, get)(), getattr(a, get)(), err_msg=get)
    np.testing.assert_array_equal(np.concatenate(b.removed_ids), np.concatenate(a.removed_ids))
    np.testing.assert_array_equal(np.concatenate(b.removed_steps), np.concatenate(a.removed_steps))
    for u, w in zip(b.crossings(), a.crossings(), strict=True):
        np.testing.assert_array_equal(u, w)
        assert u.size >= 10  # (the gauge saw the grains leave: the comparison compares something)


def state(sim: Simulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, synchronised velocities, spins) sorted by id."""
    return by_id(sim, sim.positions(), sim.velocities(), sim.spins())


def kinetic_by_id(sim: Simulation) -> np.ndarray:
    """Translational + rotational kinetic energy of every particle [J], sorted by id."""
    x, v, w = state(sim)
    sc = sim.scene
    ids = np.sort(sim.ids())
    m, inertia = sc.mass[ids], sc.inertia[ids]
    rot = w * w if sc.dim == 2 else (w * w).sum(1)
    return 0.5 * m * (v * v).sum(1) + 0.5 * inertia * rot


# ----------------------------------------------------------------------------- builders
def box_2d(lo, hi) -> tuple[Segment, ...]:
    """Four segments along the edges of the rectangle [lo, hi]: floor, right, top, left."""
    (x0, y0), (x1, y1) = lo, hi
    return (
        Segment((x0, y0), (x1, y0), name="floor"),
        Segment((x1, y0), (x1, y1), name="right"),
        Segment((x1, y1), (x0, y1), name="top"),
        Segment((x0, y1), (x0, y0), name="left"),
    )


def box_3d_planes(lo, hi) -> tuple[Plane, ...]:
    """Six inward planes bounding [lo, hi]: floor z = lo[2] first, then the lid and the
    side walls x = lo[0], x = hi[0], y = lo[1], y = hi[1]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out = []
    for axis in (2, 0, 1):
        for side, p in ((1.0, lo), (-1.0, hi)):
            nrm = np.zeros(3)
            nrm[axis] = side
            out.append(Plane(p.copy(), nrm, name=f"axis{axis}{'lo' if side > 0 else 'hi'}"))
    return tuple(out)


def lattice_polydisperse(
    dim: int, n: int, lo, hi, rmin: float, rmax: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` radii uniform in [rmin, rmax] on the lowest sites of a square lattice of pitch
    2.04 rmax inside [lo, hi] (vertical axis = last), jittered without initial overlap."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pitch = 2.04 * rmax
    counts = np.floor((hi - lo - 2 * rmax) / pitch).astype(int) + 1
    if int(np.prod(counts)) < n:
        raise ValueError(f"box too small for {n} particles on pitch {pitch}")
    grids = np.meshgrid(*[lo[a] + rmax + pitch * np.arange(counts[a]) for a in range(dim)], indexing="ij")
    sites = np.stack([g.reshape(-1) for g in grids], 1)
    pos = sites[np.argsort(sites[:, dim - 1], kind="stable")][:n]
    rad = rng.uniform(rmin, rmax, n)
    jitter = 0.5 * (pitch - 2 * rmax)
    pos = pos + rng.uniform(-jitter, jitter, pos.shape)
    return pos, rad


def linear(kn: float, zeta: float = 0.0, mu: float = 0.0, kt: float | None = None, zeta_t: float = 0.0):
    return LinearContact(kn=kn, kt=kt, damping_ratio=zeta, tangential_damping_ratio=zeta_t, friction=mu)


def domain(lo, hi, periodic=()) -> Domain:
    return Domain(lo=np.asarray(lo, float), hi=np.asarray(hi, float), periodic=tuple(periodic))


__all__ = [
    "EPS32",
    "EPS64",
    "Scene",
    "Simulation",
    "box_2d",
    "box_3d_planes",
    "by_id",
    "clipped_impact",
    "domain",
    "kinetic_by_id",
    "lattice_polydisperse",
    "linear",
    "state",
    "unclipped_impact",
]


# ----------------------------------------------------------------------------- small silo
def epsd_pile_3d() -> tuple[Scene, np.ndarray, np.ndarray]:
    """A frictional polydisperse 3D pile (40 spheres of 0.8-1.2 mm in a 12 x 12 x 30 mm plane box) with EPSD
    rolling resistance, and random initial velocities (0.2 m/s rms): (scene, positions, velocities)."""
    lo, hi = np.zeros(3), np.array([0.012, 0.012, 0.03])
    x, r = lattice_polydisperse(3, 40, lo, hi, 0.8e-3, 1.2e-3, seed=5)
    law = LinearContact(kn=333.0, damping_ratio=0.3, friction=0.5, rolling_friction=0.2)
    sc = Scene(dim=3, radius=r, density=2500.0, contact=law, walls=box_3d_planes(lo, hi),
               domain=domain(lo - 0.01, hi + 0.01), rolling_model="epsd")
    return sc, x, np.random.default_rng(4).normal(size=x.shape) * 0.2


def silo_2d(
    contact: LinearContact,
    *,
    nx: int = 10,
    ny: int = 6,
    r: float = 1.0e-3,
    spacing: float = 2.2,
    y0: float = 2.0,
    half_width: float = 12.0,
    slot_half: float = 2.5,
    height: float = 0.05,
    jitter: float = 0.05,
    seed: int = 3,
    gate_open_at: float = 2.0e-3,
):
    """A small 2D silo: nx x ny discs of radius r (lattice spacing ``spacing`` r from height
    ``y0`` r, jittered by
    ``jitter`` r) above a floor of two Segments with a slot of half-width ``slot_half`` r under
    a gate that opens at ``gate_open_at`` [s], side walls ``half_width`` r from the axis and
    ``height`` [m] tall; the grains start falling at 0.3 m/s (+ 0.05 m/s noise); a gauge 2 r
    under the slot. Returns (scene, positions, velocities, gauge) [SI]."""
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    pos = np.stack([(i.ravel() - (nx - 1) / 2) * spacing * r, y0 * r + j.ravel() * spacing * r], 1)
    rng = np.random.default_rng(seed)
    pos += rng.uniform(-jitter * r, jitter * r, pos.shape)
    half, slot = half_width * r, slot_half * r
    walls = (
        Segment([-half, 0.0], [-slot, 0.0], name="floor"),
        Segment([slot, 0.0], [half, 0.0], name="floor"),
        Segment([-slot, 0.0], [slot, 0.0], name="gate", open_at=gate_open_at),
        Segment([-half, 0.0], [-half, height], name="side"),
        Segment([half, 0.0], [half, height], name="side"),
    )
    scene = Scene(
        dim=2,
        radius=np.full(len(pos), r),
        density=2500.0,
        contact=contact,
        domain=Domain(lo=[-half - 4 * r, -6 * r], hi=[half + 4 * r, height + 0.01], periodic=(False, False)),
        walls=walls,
    )
    vel = rng.normal(0.0, 0.05, pos.shape) + np.array([0.0, -0.3])
    gauge = Gauge(axis=1, level=-2 * r, lo=(-slot, 0.0), hi=(slot, 0.0))
    return scene, pos, vel, gauge


def check_device_default(monkeypatch, device: str, attr: str, env: str):
    """A Simulation option ``attr`` that defaults on for CUDA and off on the CPU, with env ``env``
    (0 / 1) overriding the default: both checked on the small silo. Returns (scene, positions,
    velocities) for further checks."""
    monkeypatch.delenv(env, raising=False)
    sc, x, v, _ = silo_2d(LinearContact(kn=1e4, kt=1e4, damping_ratio=0.3, friction=0.4))
    assert getattr(Simulation(sc, x, v, device=device), attr) == (device != "cpu")
    monkeypatch.setenv(env, "1" if device == "cpu" else "0")
    assert getattr(Simulation(sc, x, v, device=device), attr) == (device == "cpu")
    return sc, x, v


def wall_load_window(sim: Simulation, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vertical wall loads [N] (summed over walls) of the current stored step and of the next ``steps``
    steps (each stored), and the vertical momentum sum m v_n [kg m/s] (synchronised) and the kinetic energy [J]
    at the first and the last of them: the pieces of the impulse balance over the window."""
    m = sim.masses()
    p, ke = [float(m @ sim.velocities()[:, 1])], [sim.diagnostics()["kinetic_energy_J"]]
    loads = [float(sim.wall_forces()[:, 1].sum())]
    for _ in range(steps):
        sim.advance(1, store=True)
        loads.append(float(sim.wall_forces()[:, 1].sum()))
    m = sim.masses()  # (rows are re-sorted at rebuilds)
    p.append(float(m @ sim.velocities()[:, 1]))
    ke.append(sim.diagnostics()["kinetic_energy_J"])
    return np.array(loads), np.array(p), np.array(ke)

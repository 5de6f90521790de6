"""The energy books across a particle that leaves the domain while in contact (docs/stability.md, "Contacts cut by
a particle that leaves").

A particle that leaves the domain is taken out of every contact at once. Its contacts' elastic energy is booked
once, into the damping book of the particle that left (the leapfrog's trapezoid over the leave step's two positions
for the normal spring; the tangential and EPSD rolling springs as their release books them). There are two booking
sites:
- the force pass after the leave step (kernels.pair_cut_energy, wall_cut_energy, through the force accumulator
  and integrate);
- a rebuild that comes first (kernels.cut_books), as at the last step of every advance.

Before this, the whole elastic energy of the cut contacts left ``energy_total_J`` unbooked. In the two-disc case
that was 0.59 % of the total, and all of the contact's elastic energy: ``docs/cpu_s36/cut_two_bodies.txt``.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import Scene, Simulation, domain
from warpdem.engine import LinearContact
from warpdem.engine.scene import HertzContact
from warpdem.walls import Plane, Segment

R = 1e-3


def _law(kind: str):
    if kind == "hertz":
        return HertzContact(youngs_modulus_Pa=1e8, poisson_ratio=0.3, friction=0.5), {"impact_speed_m_s": 1.0}
    if kind == "epsd":
        law = LinearContact(kn=1e4, damping_ratio=0.0, friction=0.5, rolling_friction=0.1)
        return law, {"rolling_model": "epsd", "rolling_damping_ratio": 0.0}  # (undamped: the spring loads)
    return LinearContact(kn=1e4, damping_ratio=0.0, friction=0.5), {}


def _pair_scene(dim: int, kind: str) -> tuple:
    """Disc B rides on disc A (overlap 0.05 r), sliding sideways (the tangential spring loads), both falling
    out through the floor of an empty box at 0.5 m/s; no damping, no gravity. A leaves at step ~200 of 1e-7 s."""
    law, extra = _law(kind)
    lo = (-0.01, 0.0) if dim == 2 else (-0.01, 0.0, -0.01)
    hi = (0.01, 0.02) if dim == 2 else (0.01, 0.02, 0.01)
    sc = Scene(dim=dim, radius=np.full(2, R), density=2500.0, contact=law, domain=domain(lo, hi, (False,) * dim),
               walls=(), **extra)
    h = np.sqrt((1.95 * R) ** 2 - (0.3 * R) ** 2)
    x = np.zeros((2, dim))
    x[0, :2] = [-R, 0.01 * R]
    x[1, :2] = [-R + 0.3 * R, 0.01 * R + h]
    v = np.zeros((2, dim))
    v[:, 1] = -0.5
    v[1, 0] = 0.02
    # (EPSD: B spun at 2e3 rad/s, which loads the rolling spring to ~0.04 rad in the 200 steps, below its cap:
    # 4e-3 of the normal spring's energy)
    return sc, x, v, (np.array([0.0, 2e3]) if dim == 2 else np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2e3]]))


def _wall_scene(dim: int, kind: str) -> tuple:
    """One disc (sphere) pressed into a floor (overlap 0.05 r) and sliding along it at 0.5 m/s, its centre 0.002 r
    from the box's side (x = 0.01 m), the floor reaching beyond it: it leaves at step ~40 (4e-6 s), still in
    contact (the spring takes ~4e-5 s (Hertz) to ~1e-3 s (linear) to push it off the floor)."""
    law, extra = _law(kind)
    if dim == 2:
        lo, hi = (-0.01, -0.01), (0.01, 0.01)
        walls = (Segment([-0.02, 0.0], [0.02, 0.0], name="floor"),)
    else:
        lo, hi = (-0.01, -0.01, -0.01), (0.01, 0.01, 0.01)
        walls = (Plane([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], name="floor"),)
    sc = Scene(dim=dim, radius=np.full(1, R), density=2500.0, contact=law, domain=domain(lo, hi, (False,) * dim),
               walls=walls, **extra)
    x = np.zeros((1, dim))
    x[0, :2] = [0.01 - 0.002 * R, 0.95 * R]
    v = np.zeros((1, dim))
    v[0, 0] = 0.5
    # (EPSD: spun at 5e4 rad/s against the floor, which loads the rolling spring to ~0.02 rad before it leaves,
    # below its cap: 4e-3 of the normal spring's energy)
    return sc, x, v, (np.array([5e4]) if dim == 2 else np.array([[0.0, 0.0, 5e4]]))


def _run(scene, x, v, w, device, one_advance: bool, steps: int, **kw) -> tuple[float, float, float, int]:
    """(E_total at the start, at the end [J], the elastic energy at the start [J], particles left); one advance
    of ``steps`` (the force pass books the cut) or ``steps`` advances of one step (the rebuild does)."""
    kw = {"precision": "float64", **kw}
    sim = Simulation(scene, x, v, w if scene.rolling else None, device=device, dt=1e-7, track_energy=True, **kw)
    sim.advance(1, store=True)
    d0 = sim.diagnostics()
    if one_advance:
        sim.advance(steps, store=True)
    else:
        for k in range(steps):
            sim.advance(1, store=k == steps - 1)
    d = sim.diagnostics()
    return d0["energy_total_J"], d["energy_total_J"], d0["elastic_energy_J"], sim.removed_count


@pytest.mark.parametrize("one_advance", [True, False], ids=["force_pass", "rebuild"])
@pytest.mark.parametrize(
    ("dim", "kind", "force_pass", "books"),
    [
        (2, "linear", "scatter", "atomic"),
        (2, "linear", "scatter", "contact"),
        (2, "linear", "gather", "atomic"),
        (2, "linear", "pairs", "atomic"),
        (2, "linear", "records", "atomic"),
        (2, "linear", "full", "atomic"),
        (2, "epsd", "scatter", "atomic"),
        (3, "hertz", "scatter", "atomic"),
        (3, "hertz", "full", "atomic"),
    ],
)
def test_the_books_close_across_a_pair_contact_cut_by_a_leaving_particle(device, dim, kind, force_pass, books,
                                                                          one_advance):
    """A leaves the domain while pressed into B; E_total before and after differ by much less than the contact's
    elastic energy E_c. Tolerance 1e-4 E_c: measured here (float64, every case) -6.3e-9 E_c linear and -1.5e-6 E_c
    Hertz, the size of the leapfrog's own drift over the 250 steps (Hertz: 4e-6 E_c before A leaves); unbooked,
    the gap was 1 E_c."""
    sc, x, v, w = _pair_scene(dim, kind)
    e0, e1, e_el, left = _run(sc, x, v, w, device, one_advance, 250, force_pass=force_pass, books=books)
    assert left == 1 and e_el > 1e-6
    assert abs(e1 - e0) < 1e-4 * e_el, (e1 - e0, e_el)


@pytest.mark.parametrize("one_advance", [True, False], ids=["force_pass", "rebuild"])
@pytest.mark.parametrize(("dim", "kind"), [(2, "linear"), (2, "epsd"), (3, "hertz")])
def test_the_books_close_across_a_wall_contact_cut_by_a_leaving_particle(device, dim, kind, one_advance):
    """The same for a wall contact: a disc pressed into a floor slides out of the box's side, still in contact.
    Tolerance as above, 1e-4 of the contact's elastic energy at the start (measured: -2.2e-9 linear, -4.5e-6
    Hertz)."""
    sc, x, v, w = _wall_scene(dim, kind)
    e0, e1, e_el, left = _run(sc, x, v, w, device, one_advance, 100)
    assert left == 1 and e_el > 1e-7
    assert abs(e1 - e0) < 1e-4 * e_el, (e1 - e0, e_el)


@pytest.mark.parametrize("one_advance", [True, False], ids=["force_pass", "rebuild"])
@pytest.mark.parametrize("packed", [True, False], ids=["packed", "separate"])
def test_the_books_close_across_a_cut_contact_in_float32(device, packed, one_advance):
    """The pair case in float32, with the force accumulators packed into one record (the CUDA default) or kept
    apart: the energy reaches integrate through the record's force slot. Tolerance 1e-2 E_c: float32 positions
    carry ~1e-7 relative error, 1e-8 m here, which moves the contact's energy (k delta ddelta, 5e-9 J) by ~4e-4
    E_c a step."""
    sc, x, v, w = _pair_scene(2, "linear")
    e0, e1, e_el, left = _run(sc, x, v, w, device, one_advance, 250, precision="float32", packed_acc=packed)
    assert left == 1 and e_el > 1e-6
    assert abs(e1 - e0) < 1e-2 * e_el, (e1 - e0, e_el)


def _gate_scene(dim: int, kind: str, open_at: float | None) -> tuple:
    """One disc (sphere) pressed into a floor named "gate" (overlap 0.05 r), sliding along it at 0.5 m/s (EPSD: and
    spun, as in _wall_scene), in the middle of the box; no gravity. The gate is switched off after 50 steps, while
    the disc still presses into it (``open_at``: by the wall's own opening time)."""
    law, extra = _law(kind)
    lo, hi = ((-0.01, -0.01), (0.01, 0.01)) if dim == 2 else ((-0.01, -0.01, -0.01), (0.01, 0.01, 0.01))
    if dim == 2:
        walls = (Segment([-0.02, 0.0], [0.02, 0.0], name="gate", open_at=open_at),)
    else:
        walls = (Plane([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], name="gate", open_at=open_at),)
    sc = Scene(dim=dim, radius=np.full(1, R), density=2500.0, contact=law, domain=domain(lo, hi, (False,) * dim),
               walls=walls, gravity=np.zeros(dim), **extra)
    x = np.zeros((1, dim))
    x[0, 1] = 0.95 * R
    v = np.zeros((1, dim))
    v[0, 0] = 0.5
    return sc, x, v, (np.array([5e4]) if dim == 2 else np.array([[0.0, 0.0, 5e4]]))


@pytest.mark.parametrize("how", ["set_wall_active", "open_at"])
@pytest.mark.parametrize(("dim", "kind"), [(2, "linear"), (2, "epsd"), (3, "hertz")])
def test_the_books_close_across_a_gate_switched_off_under_a_particle(device, dim, kind, how):
    """Switching a wall off cuts its contacts; their elastic energy is booked (kernels.wall_off_books), and E_total
    before and after differ by much less than the contact's energy E_c. Tolerance 1e-4 E_c, as above (measured:
    -3.2e-9 E_c linear, -4.1e-6 E_c Hertz). Unbooked, the gap was 1 E_c: the CI silo's gate took 5.3e-4 J at its
    opening, more than the whole discharge's drift (docs/stability.md). The contacts act until the force pass
    before the switch's rebuild, so they are booked there; booked at the switch, one step early, Hertz is off by
    one step's change of E_c (1.9e-3 E_c here, the disc being pushed off the gate at 0.4 m/s)."""
    dt = 1e-7
    sc, x, v, w = _gate_scene(dim, kind, 50.5 * dt if how == "open_at" else None)
    sim = Simulation(sc, x, v, w if sc.rolling else None, device=device, precision="float64", dt=dt,
                     track_energy=True)
    sim.advance(1, store=True)
    d0 = sim.diagnostics()
    sim.advance(50, store=True)
    if how == "set_wall_active":
        sim.set_wall_active("gate", False)
    sim.advance(50, store=True)
    d = sim.diagnostics()
    assert d["elastic_energy_J"] == 0.0 and d0["elastic_energy_J"] > 1e-7  # (the gate is off: no contact left)
    assert abs(d["energy_total_J"] - d0["energy_total_J"]) < 1e-4 * d0["elastic_energy_J"]


def test_a_checkpoint_between_a_gate_switch_and_its_rebuild_keeps_the_booking(tmp_path):
    """The wall switched off waits for the next step's rebuild to be booked: a checkpoint taken in between keeps
    it, so the restarted run books it too. Undamped, the damping book holds only the cut contact's energy, which is
    the elastic energy at the switch to one step's change of it (~1e-6 of it here; tolerance 1e-4); and the
    restarted run is the uninterrupted one to the bit (CPU)."""
    sc, x, v, _ = _gate_scene(2, "linear", None)
    a = Simulation(sc, x, v, device="cpu", precision="float64", dt=1e-7, track_energy=True)
    a.advance(50, store=True)
    e_el = a.diagnostics()["elastic_energy_J"]
    a.set_wall_active("gate", False)
    path = a.checkpoint(tmp_path / "gate.npz")
    a.advance(20, store=True)
    b = Simulation.from_checkpoint(path, device="cpu")
    b.advance(20, store=True)
    da, db = a.diagnostics(), b.diagnostics()
    assert da["energy_total_J"] == db["energy_total_J"]
    assert db["damping_dissipated_J"] == pytest.approx(e_el, rel=1e-4)

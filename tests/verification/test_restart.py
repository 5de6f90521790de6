"""Checkpoint and restart (warpdem.engine.checkpoint): a restarted run is the uninterrupted run.

The whole state is compared, not a few fields: at every comparison step both runs are written
to a checkpoint and every entry (each device array as raw bytes, contact lists, tangential and
rolling histories and their double buffers included; the host books; the per-contact store) must
be byte-equal. On CPU execution is serial, so equality is exact; on CUDA float atomics sum in any
order, so there the same comparison is made with Warp's deterministic mode on
(``Simulation(deterministic=True)``), which is what makes a CUDA restart reproducible.

Scenes: a 2D silo (60 discs, friction 0.4 with rolling resistance, normal and tangential
dashpots, Segment walls, a gate that opens at 2 ms, a gauge under the slot, grains removed when
they fall out of the domain) and a 3D Hertz box (periodic in x and y, a vibrating floor, EPSD
rolling springs, particles injected mid-run).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from tests.verification.helpers import silo_2d
from warpdem.engine import Gauge, LinearContact, Scene, Simulation
from warpdem.engine import checkpoint as ckpt
from warpdem.engine.scene import HertzContact
from warpdem.walls import Domain, Motion, Plane

R = 1.0e-3
DT = 1.0e-5
T_END = 3000  # steps: the gate opens at step 200, grains cross the gauge from ~1300, leave from ~1900


def _silo_scene(friction: float = 0.4) -> tuple[Scene, np.ndarray, np.ndarray, Gauge]:
    law = LinearContact(
        kn=1e5, kt=1e5, damping_ratio=0.2, tangential_damping_ratio=0.1, friction=friction, rolling_friction=0.05
    )
    return silo_2d(law)


def _silo(device: str, **kw) -> Simulation:
    scene, pos, vel, gauge = _silo_scene()
    return Simulation(scene, pos, vel, device=device, dt=DT, gauge=gauge, **kw)


def _opts(device: str) -> dict:
    # CUDA: bit-identity needs Warp's deterministic reductions (float atomics otherwise sum in any order)
    return {"deterministic": True} if device != "cpu" else {}


def _state(sim: Simulation, path, keep: bool = False) -> tuple[dict[str, np.ndarray], dict]:
    """Every entry of a checkpoint of ``sim`` (arrays) and the state part of its metadata."""
    ckpt.save(sim, path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "meta.json"}
    meta = ckpt.read_meta(path)
    if not keep:
        os.unlink(path)
    return arrays, {k: meta[k] for k in ("step", "time_s", "fingerprint", "host_kinds", "host_values", "has_store")}


def _assert_same(a: tuple, b: tuple, where: str) -> None:
    (arr_a, meta_a), (arr_b, meta_b) = a, b
    assert meta_a == meta_b, f"{where}: host books differ"
    assert sorted(arr_a) == sorted(arr_b), f"{where}: different entries"
    differ = [k for k in arr_a if arr_a[k].shape != arr_b[k].shape or arr_a[k].tobytes() != arr_b[k].tobytes()]
    assert not differ, f"{where}: entries differ bitwise: {differ}"


def _run(sim: Simulation, stops: list[int], start: int, folder, tag: str, forced=frozenset()) -> dict:
    """Advance through ``stops`` (steps > start) with one ``advance(k, store=True)`` per segment,
    writing a checkpoint ``folder/{tag}_{stop}.npz`` at each; at a step in ``forced`` force a
    neighbour rebuild (switching an active wall on again sets the rebuild flag and changes nothing
    else). Returns {stop: full state}."""
    out, s = {}, start
    for stop in stops:
        if stop <= start:
            continue
        sim.advance(stop - s, store=True)
        s = stop
        out[stop] = _state(sim, folder / f"{tag}_{stop}.npz", keep=True)
        if stop in forced:
            sim.set_wall_active("floor", True)
    return out


def _rebuild_steps(device: str) -> np.ndarray:
    """Steps at which the silo rebuilds its neighbour lists (a probe run, one step at a time)."""
    sim = _silo(device, **_opts(device))
    counts = []
    for _ in range(T_END):
        sim.advance(1)
        counts.append(sim.rebuild_count)
    return np.flatnonzero(np.diff(counts)) + 2  # count rose during step k+2 (1-based steps)


def test_restart_is_bit_identical(device, tmp_path):
    """Restart at three points; the restarted run follows the uninterrupted one's schedule:
    (a) step 150, before the gate opens at step 200: the opening forces a rebuild after the restore;
    (b) right after a neighbour rebuild, then a rebuild forced five steps later (in both runs);
    (c) mid-way between two rebuilds, compared before the next rebuild (no rebuild in between)
    and at the end, 3000 steps, after tens of rebuilds, crossings and removals."""
    rebuilds = _rebuild_steps(device)
    c_after = int(rebuilds[rebuilds >= 1500][0])  # the step whose end state follows a rebuild
    gaps = np.diff(rebuilds)
    k = int(np.flatnonzero((rebuilds[:-1] >= 2000) & (gaps >= 10))[0])
    c_mid = int(rebuilds[k] + gaps[k] // 2)
    c_mid_cmp = int(rebuilds[k + 1] - 1)  # the step before the next rebuild
    forced = frozenset({c_after + 5})
    stops = sorted({150, 200, 210, c_after - 1, c_after, c_after + 5, c_after + 10, c_mid, c_mid_cmp, T_END})

    ref_sim = _silo(device, **_opts(device))
    ref = _run(ref_sim, stops, 0, tmp_path, "ref", forced)  # (writing checkpoints does not perturb it)
    # the reference does what the cases need
    books = {s: ref[s][1]["host_values"] for s in stops}
    assert books[200]["rebuild_count"] > books[150]["rebuild_count"], "the gate opening rebuilds after step 150"
    assert books[c_after]["rebuild_count"] == books[c_after - 1]["rebuild_count"] + 1, "rebuild at c_after"
    assert books[c_after + 10]["rebuild_count"] >= books[c_after + 5]["rebuild_count"] + 1, "forced rebuild"
    assert books[c_mid_cmp]["rebuild_count"] == books[c_mid]["rebuild_count"], "no rebuild in (c_mid, c_mid_cmp]"
    assert c_mid_cmp - c_mid >= 4
    assert books[T_END]["rebuild_count"] - books[c_mid]["rebuild_count"] >= 10
    assert books[T_END]["removed_count"] >= 1 and books[c_after]["removed_count"] < books[T_END]["removed_count"]
    assert np.count_nonzero(ref[c_mid][0]["dev/hist"]) > 10, "tangential springs are loaded at the restart point"
    ref_diag = ref_sim.diagnostics()
    ref_pid, ref_t = ref_sim.crossings()
    assert ref_pid.size >= 3

    for c in (150, c_after, c_mid):
        sim = Simulation.from_checkpoint(tmp_path / f"ref_{c}.npz", device=device, **_opts(device))
        _assert_same(_state(sim, tmp_path / "now.npz"), ref[c], f"restored at {c}")
        got = _run(sim, stops, c, tmp_path, f"from{c}", forced)
        for s, st in got.items():
            _assert_same(st, ref[s], f"restart at step {c}, compared at step {s}")
        assert sim.diagnostics() == ref_diag
        pid, t = sim.crossings()
        np.testing.assert_array_equal(pid, ref_pid)
        np.testing.assert_array_equal(t, ref_t)


def test_partial_restarts_would_differ(tmp_path):
    """The bit-identity above is a sensitive test: restarts that drop part of the state leave the
    uninterrupted trajectory within 600 steps: (1) the checkpoint restored but the tangential
    springs zeroed (what a contact list rebuilt from scratch would carry); (2) a new Simulation
    from the positions, synchronised velocities, spins and ids alone (a restart from a frame:
    histories, dashpot estimates and the leapfrog half step are lost)."""
    ref = _silo("cpu")
    ref.advance(1200)
    path = ref.checkpoint(tmp_path / "c.npz")
    no_hist = Simulation.from_checkpoint(path)
    assert np.count_nonzero(no_hist.hist.numpy()) >= 4, "loaded tangential springs at the restart"
    no_hist.hist.zero_()
    no_hist.whist.zero_()
    scene, _, _, gauge = _silo_scene()
    order = np.argsort(ref.ids())
    x, v, w = ref.positions()[order], ref.velocities()[order], ref.spins()[order]
    assert np.array_equal(ref.ids()[order], np.arange(scene.count)), "no removals yet: rows are ids"
    frame = Simulation(scene, x, v, w, dt=DT, gauge=gauge)
    frame.step_count, frame.time = ref.step_count, ref.time
    for sim in (ref, no_hist, frame):
        sim.advance(600, store=True)
    x_ref = ref.positions()[np.argsort(ref.ids())]
    for sim in (no_hist, frame):
        x_other = sim.positions()[np.argsort(sim.ids())]
        assert x_other.shape == x_ref.shape and not np.array_equal(x_other, x_ref)


def test_hertz_3d_periodic_moving_wall_injection(device, tmp_path):
    """3D: Hertz-Mindlin spheres, periodic x and y, a vibrating floor (wall work book, wall
    displacement at the last rebuild), EPSD rolling springs, particles removed (4 spare rows
    start outside the domain) and injected into their rows at step 600 (the injected books);
    restart at step 400 and compare at 600 (before and after the injection) and at 1500."""
    n, r = 36, 1.0e-3
    rng = np.random.default_rng(7)
    g = np.stack(np.meshgrid(np.arange(3), np.arange(3), np.arange(4), indexing="ij"), -1).reshape(-1, 3)
    pos = (g + 0.5) * 1.99 * r + rng.uniform(-0.02 * r, 0.02 * r, (n, 3))  # overlapping: contacts at once
    box = 3 * 1.99 * r
    far = np.column_stack([np.full(4, 0.5 * box), np.full(4, 0.5 * box), 0.5 + 0.01 * np.arange(4)])  # above it
    x0 = np.vstack([pos, far])
    v0 = np.vstack([rng.normal(0.0, 0.3, (n, 3)), np.zeros((4, 3))])
    w0 = rng.normal(0.0, 300.0, (n + 4, 3))
    mat = HertzContact(youngs_modulus_Pa=5e7, poisson_ratio=0.3, restitution=0.6, friction=0.5, rolling_friction=0.1)
    shake = Motion((0.0, 0.0, 0.0), (0.0, 0.0, 2e-5), 300.0)  # 20 um at 300 Hz
    floor = Plane(point=[0.0, 0.0, 0.0], normal=[0.0, 0.0, 1.0], motion=shake)
    scene = Scene(
        dim=3, radius=np.full(n + 4, r), density=2500.0, contact=mat, impact_speed_m_s=1.0, rolling_model="epsd",
        domain=Domain(lo=[0.0, 0.0, -0.01], hi=[box, box, 0.03], periodic=(True, True, False)), walls=(floor,),
    )

    def schedule(sim, start):
        out, s = {}, start
        for stop in (400, 600, 1500):
            if stop <= start:
                continue
            sim.advance(stop - s, store=True)
            s = stop
            out[stop] = _state(sim, tmp_path / f"s3_{id(sim)}_{stop}.npz")
            if stop == 600:
                sim.add_particles(
                    np.array([[0.5 * box, 0.5 * box, 0.02], [0.25 * box, 0.7 * box, 0.022]]), np.full(2, r),
                    np.array([1000, 1001]), velocities=np.array([[0.0, 0.0, -0.2], [0.1, 0.0, -0.3]]),
                )
        return out

    ref_sim = Simulation(scene, x0, v0, w0, device=device, **_opts(device))
    ref = schedule(ref_sim, 0)
    books = {s: ref[s][1]["host_values"] for s in ref}
    assert books[400]["removed_count"] == 4 and books[1500]["injected_count"] == 2
    assert books[1500]["rebuild_count"] - books[400]["rebuild_count"] >= 2
    assert np.count_nonzero(ref[400][0]["dev/rhist"]) > 0, "rolling springs are loaded at the restart point"
    assert ref[1500][0]["dev/wall_work"][0] != 0.0

    run = Simulation(scene, x0, v0, w0, device=device, **_opts(device))
    run.advance(400, store=True)
    sim = Simulation.from_checkpoint(run.checkpoint(tmp_path / "h3.npz"), device=device, **_opts(device))
    got = schedule(sim, 400)
    for s in (600, 1500):
        _assert_same(got[s], ref[s], f"3D restart at 400, compared at {s}")
    assert sim.diagnostics() == ref_sim.diagnostics()


# ---------------------------------------------------------------------- refusals and failures
def test_scene_mismatch_is_refused(tmp_path):
    sim = _silo("cpu")
    sim.advance(50)
    path = sim.checkpoint(tmp_path / "c.npz")
    other_scene, pos, vel, gauge = _silo_scene(friction=0.3)
    other = Simulation(other_scene, pos, vel, dt=DT, gauge=gauge)
    with pytest.raises(ckpt.CheckpointError, match=r"different scene or run: scene\.contact differ"):
        ckpt.restore(other, path)
    with pytest.raises(ckpt.CheckpointError, match=r"scene\.contact differ"):
        Simulation.from_checkpoint(path, scene=other_scene)
    scene, pos, vel, gauge = _silo_scene()
    finer = Simulation(scene, pos, vel, dt=0.5 * DT, gauge=gauge)  # same scene, another dt
    with pytest.raises(ckpt.CheckpointError, match=r"run differ.*dt = 1e-05 s.*dt = 5e-06 s"):
        ckpt.restore(finer, path)
    # a compiled feature the checkpoint's state depends on (the pair list's layout): named, with both values
    sliced = Simulation(scene, pos, vel, dt=DT, gauge=gauge, list_lanes=8)
    with pytest.raises(ckpt.CheckpointError, match=r"features \(list_lanes: 1 in the checkpoint, 8 here\) differ"):
        ckpt.restore(sliced, path)
    # the matching scene passed explicitly is accepted
    again = Simulation.from_checkpoint(path, scene=_silo_scene()[0])
    assert again.step_count == 50 and again.n == sim.n


def test_truncated_or_corrupt_checkpoint_is_a_clear_error(tmp_path):
    sim = _silo("cpu")
    sim.advance(20)
    path = sim.checkpoint(tmp_path / "c.npz")
    raw = open(path, "rb").read()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ckpt.CheckpointError, match="truncated or corrupt"):
        Simulation.from_checkpoint(cut)
    # one flipped byte inside the positions entry: the zip CRC catches it
    at = raw.find(b"dev/x.npy")
    bad = bytearray(raw)
    bad[at + 200] ^= 0xFF
    flipped = tmp_path / "flipped.npz"
    flipped.write_bytes(bytes(bad))
    with pytest.raises(ckpt.CheckpointError, match="truncated or corrupt"):
        ckpt.load(flipped)
    with pytest.raises(ckpt.CheckpointError, match="does not exist"):
        ckpt.load(tmp_path / "missing.npz")
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ckpt.CheckpointError, match="not a warpdem checkpoint"):
        ckpt.load(other)


def test_failed_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    """Nothing lost on failure: a write that dies half-way leaves the old file whole and no
    temporary file behind."""
    sim = _silo("cpu")
    sim.advance(20)
    path = sim.checkpoint(tmp_path / "c.npz")
    before = open(path, "rb").read()
    sim.advance(20)

    def dies(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(ckpt.np, "savez", dies)
    with pytest.raises(OSError, match="disk full"):
        sim.checkpoint(path)
    monkeypatch.undo()
    assert open(path, "rb").read() == before
    assert sorted(os.listdir(tmp_path)) == ["c.npz"]
    assert Simulation.from_checkpoint(path).step_count == 20


def test_extra_metadata_and_unknown_state_attribute(tmp_path):
    sim = _silo("cpu")
    rng = np.random.default_rng(11)
    rng.random(5)
    path = sim.checkpoint(tmp_path / "c.npz", extra={"rng": rng.bit_generator.state, "stage": "discharge"})
    meta = ckpt.read_meta(path)
    assert meta["schema_version"] == ckpt.SCHEMA_VERSION and meta["step"] == 0
    back = np.random.default_rng()
    back.bit_generator.state = meta["extra"]["rng"]
    assert np.array_equal(back.random(4), rng.random(4)), "the RNG continues where it was saved"
    with pytest.raises(ckpt.CheckpointError, match="JSON-serialisable"):
        sim.checkpoint(tmp_path / "d.npz", extra={"bad": object()})
    sim.some_new_book = {1, 2}  # state of a type the checkpoint does not know: refused, not dropped
    with pytest.raises(ckpt.CheckpointError, match="'some_new_book'"):
        sim.checkpoint(tmp_path / "e.npz")


def test_forced_rebuild_interval_survives_a_restart(tmp_path):
    """``rebuild_every`` sets where the rebuilds fall (and so the list order and the rounding): the
    checkpoint keeps it, and the restarted run goes on bit for bit (CPU)."""
    ref = _silo("cpu", rebuild_every=7)
    ref.advance(300, store=True)
    ckpt.save(ref, tmp_path / "k7.npz")
    sim = Simulation.from_checkpoint(tmp_path / "k7.npz")
    assert sim.rebuild_every == 7
    r0 = ref.rebuild_count
    for s in (ref, sim):
        s.advance(140, store=True)
    assert ref.rebuild_count - r0 >= 140 // 7
    _assert_same(_state(sim, tmp_path / "a.npz"), _state(ref, tmp_path / "b.npz"), "after 140 steps")


def test_a_checkpoint_of_an_earlier_version_loads():
    """A checkpoint written by the tree of session 47 (ad63729: the 2D test silo, float32, scatter pass, step 100)
    loads into this version, which added compiled features (list_sort) and arrays (pair_rows, empty here) since:
    a feature at the value the older checkpoints had is left out of the fingerprint, and an empty array holds no
    state. Restored, it is the state a run of this version reaches at step 100 (the same scatter pass: to the
    bit), and it continues to the same state 100 steps on."""
    from pathlib import Path

    from tests.verification.helpers import silo_2d
    from warpdem.engine import LinearContact

    path = Path(__file__).parent / "data" / "checkpoint_ad63729.npz"
    old = Simulation.from_checkpoint(path)
    assert old.step_count == 100 and old.list_sort == 0
    sc, x, v, g = silo_2d(LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4))
    now = Simulation(sc, x, v, gauge=g, precision="float32", dt_fraction=0.2)
    now.advance(100)
    assert old.positions().tobytes() == now.positions().tobytes()
    old.advance(100)
    now.advance(100)
    assert old.positions().tobytes() == now.positions().tobytes()
    assert old.velocities().tobytes() == now.velocities().tobytes()


@pytest.mark.parametrize("books", ["atomic", "contact"])
@pytest.mark.parametrize("packed_first", [True, False])
def test_a_checkpoint_restores_into_the_other_accumulator_layout(device, tmp_path, packed_first, books):
    """The accumulators (the last force pass's f, fd, fdt, tq, which the next step's integrate reads) are packed
    into one record on CUDA's scatter pass and kept apart elsewhere (the CPU, the lane pass, the deterministic
    mode): a checkpoint of one layout restores into the other (the silo with energy books and friction: all four
    fields; with the contact books fd and fdt stay apart in both), and the runs go on as one. On the CPU both
    layouts sum the same terms in the same order, so the state is the same to the bit 300 steps on; on CUDA (float
    atomics) one step on, the velocities agree to 1e-5 of the largest (a particle's force is a sum of <= ~8 float32
    terms), where a lost force would be off by its whole dt f / m."""
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, tangential_damping_ratio=0.1, friction=0.4)
    scene, pos, vel, gauge = silo_2d(law)

    def make(packed):
        return Simulation(scene, pos, vel, device=device, dt=DT, gauge=gauge, precision="float32",
                          track_energy=True, packed_acc=packed, books=books)

    a = make(packed_first)
    assert a.packed_acc == packed_first
    a.advance(2500)  # (the gate open, grains flowing and leaving)
    path = a.checkpoint(tmp_path / "a.npz")
    b = make(not packed_first)
    ckpt.restore(b, path)
    assert b.packed_acc != packed_first and b.step_count == a.step_count
    f_a = a.f.numpy()
    assert np.abs(f_a).max() > 0 and np.array_equal(b.f.numpy(), f_a)  # (the forces a step reads, moved)
    assert np.array_equal(b.tq.numpy(), a.tq.numpy()) and np.array_equal(b.fd.numpy(), a.fd.numpy())
    if device == "cpu":
        a.advance(300, store=True)
        b.advance(300, store=True)
        assert a.removed_count > 0
        for key in ("positions", "velocities", "spins"):
            np.testing.assert_array_equal(getattr(b, key)(), getattr(a, key)())
        da, db = a.diagnostics(), b.diagnostics()
        for key in ("energy_total_J", "friction_dissipated_J", "damping_dissipated_J"):
            assert db[key] == da[key], key
    else:
        a.advance(1)
        b.advance(1)
        va, vb = a.velocities(), b.velocities()
        assert np.abs(vb - va).max() <= 1e-5 * np.abs(va).max()

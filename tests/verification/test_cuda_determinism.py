"""Warp's deterministic mode (``Simulation(deterministic=True)``, see warpdem.engine.checkpoint).

On CUDA the force kernel scatters forces, torques and the energy books to partner particles
and walls with float atomics, which sum in whatever order the threads arrive: two runs of the
same scene differ in the last bits after one step, and a granular flow amplifies that. With the
deterministic mode Warp records those updates, sorts them by (destination, thread) and reduces
them in that order, so two runs must agree bit for bit: every device array and host book,
compared through a checkpoint of each (tests/verification/test_restart.py ``_state``).

On CPU (serial) the option must change nothing: a run with it equals a run without, bit for bit.

Scenes: a 2D silo of 600 discs (friction + rolling resistance + dashpots, Segment walls, a gate
opening at 2 ms, a gauge, removals) and a 3D box of 288 spheres falling through a HoledPlane
(a circular gauge under the hole, removals), periodic in x and y.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verification.helpers import silo_2d
from tests.verification.test_restart import _assert_same, _state
from warpdem.engine import Gauge, LinearContact, Scene, Simulation
from warpdem.walls import Domain, HoledPlane

R = 1.0e-3


def _silo_2d(device: str, **kw) -> Simulation:
    law = LinearContact(
        kn=4e5, kt=4e5, damping_ratio=0.2, tangential_damping_ratio=0.1, friction=0.5, rolling_friction=0.05
    )
    scene, pos, vel, gauge = silo_2d(
        law, nx=30, ny=20, spacing=2.05, y0=1.5, half_width=32.0, slot_half=4.0, height=0.08, jitter=0.02, seed=5
    )
    return Simulation(scene, pos, vel, device=device, dt=1e-5, gauge=gauge, **kw)


def _box_3d(device: str, **kw) -> Simulation:
    m, layers = 6, 8
    g = np.stack(np.meshgrid(np.arange(m), np.arange(m), np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(6)
    pos = (g + 0.5) * 2.05 * R + rng.uniform(-0.02 * R, 0.02 * R, g.shape)
    box = m * 2.05 * R
    hole = 2.6 * R
    c = (0.5 * box, 0.5 * box, 0.0)
    walls = (HoledPlane(point=list(c), normal=[0.0, 0.0, 1.0], hole_radius_m=hole, name="floor"),)
    scene = Scene(
        dim=3, radius=np.full(len(pos), R), density=2500.0, walls=walls,
        contact=LinearContact(kn=2e4, kt=2e4, damping_ratio=0.2, friction=0.5, rolling_friction=0.02),
        domain=Domain(lo=[0.0, 0.0, -0.004], hi=[box, box, 0.04], periodic=(True, True, False)),
    )
    vel = rng.normal(0.0, 0.05, pos.shape) + np.array([0.0, 0.0, -0.3])
    gauge = Gauge(axis=2, level=-2 * R, lo=(0.0, 0.0), hi=(box, box), radius=hole, center=c)
    return Simulation(scene, pos, vel, device=device, dt=5e-6, gauge=gauge, **kw)


SCENES = {"silo_2d": _silo_2d, "box_3d": _box_3d}


def _trace(sim: Simulation, tmp_path, tag: str, steps: int = 4000, every: int = 1000) -> list:
    out = []
    for k in range(steps // every):
        sim.advance(every, store=True)
        sim.diagnostics()
        out.append(_state(sim, tmp_path / f"{tag}_{k}.npz"))
    return out


def _assert_flowed(sim: Simulation) -> None:
    """The scene exercised the scatters: many contacts, rebuilds, crossings and removals."""
    assert sim.rebuild_count >= 20
    assert sim.removed_count >= 3, sim.removed_count
    assert sim.crossings()[0].size >= 3


def test_option_values():
    import warp as wp

    from warpdem.engine.checkpoint import deterministic_mode

    assert deterministic_mode(False) is None and deterministic_mode(None) is None
    assert deterministic_mode(True) == wp.DeterministicMode.RUN_TO_RUN
    assert deterministic_mode("gpu_to_gpu") == wp.DeterministicMode.GPU_TO_GPU
    with pytest.raises(ValueError, match="deterministic must be False, True, 'run_to_run' or 'gpu_to_gpu'"):
        deterministic_mode("always")


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_deterministic_option_changes_nothing_on_cpu(scene, tmp_path, monkeypatch):
    import warp as wp

    # (the deterministic mode takes the radix cell sort, Simulation._pick_cell_sort: the plain run takes it too, so
    # that the two launch the same kernels; the counting sort's permutation is the radix sort's, test_cell_sort.py)
    monkeypatch.setenv("WARPDEM_CELL_SORT", "radix")
    plain = SCENES[scene]("cpu")
    det = SCENES[scene]("cpu", deterministic=True)
    # the option reached Warp: other kernel modules, built with the deterministic module option
    assert det.deterministic == wp.DeterministicMode.RUN_TO_RUN and plain.deterministic is None
    assert det.k.forces.module.options["deterministic"] == wp.DeterministicMode.RUN_TO_RUN
    assert plain.k.forces.module.options["deterministic"] == wp.DeterministicMode.NOT_GUARANTEED
    assert det.k.forces.module.name != plain.k.forces.module.name
    a, b = _trace(plain, tmp_path, "plain"), _trace(det, tmp_path, "det")
    _assert_flowed(plain)
    for k, (sa, sb) in enumerate(zip(a, b, strict=True)):
        _assert_same(sa, sb, f"{scene}: deterministic on vs off on CPU, output {k}")


@pytest.mark.parametrize("graphs", [False, True], ids=["eager", "graphs"])
@pytest.mark.parametrize("scene", sorted(SCENES))
def test_two_cuda_runs_agree_bit_for_bit(scene, graphs, tmp_path):
    import warp as wp

    if not wp.is_cuda_available():
        pytest.skip("needs CUDA (on CPU runs are deterministic without the option)")
    a = SCENES[scene]("cuda:0", deterministic=True, graphs=graphs)
    b = SCENES[scene]("cuda:0", deterministic=True, graphs=graphs)
    ta, tb = _trace(a, tmp_path, "a"), _trace(b, tmp_path, "b")
    _assert_flowed(a)
    if graphs:
        assert a.graph_captures >= 1
    for k, (sa, sb) in enumerate(zip(ta, tb, strict=True)):
        _assert_same(sa, sb, f"{scene} on CUDA (graphs {graphs}), deterministic: output {k} of 4")


def test_bench_tool_writes_json(tmp_path, monkeypatch):
    """tools/bench_determinism.py (the lead runs it on the GPU): on CPU a tiny case runs, the
    JSON goes to $OUT with both modes per case, and the rerun from a checkpoint is bit-identical."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "tools" / "bench_determinism.py"
    spec = importlib.util.spec_from_file_location("bench_determinism", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    monkeypatch.setenv("OUT", str(tmp_path))
    rc = tool.main(["--device", "cpu", "--dim", "2", "--n", "500", "--steps", "40", "--warmup", "5", "--graphs", "off"])
    assert rc == 0
    doc = json.loads((tmp_path / "bench_determinism.json").read_text())
    rows = doc["results"]
    assert [r["deterministic"] for r in rows] == [False, True]
    for r in rows:
        assert r["bit_identical_rerun"] is True and r["steps"] == 40 and r["ms_per_step"] > 0
    assert "cost_vs_off" in rows[1] and doc["meta"]["warp"]


@pytest.mark.parametrize("deterministic", [False, True], ids=["default", "deterministic"])
def test_the_energy_books_close_in_the_deterministic_mode(device, deterministic):
    """A gauge makes integrate take its event slots from atomic_add's return, and in Warp's deterministic mode on
    CUDA such a kernel runs twice a step (a counting phase, whose stores Warp holds back, then the real one):
    integrate's books, a native reduction before session 55, landed in both, so the damping and friction books
    would hold twice the work (kernels.build_kernels' two_phase). The 60-disc silo with its gauge, the dashpots,
    friction and the books in integrate (no rolling resistance): the balance closes to 1 % of the energy
    dissipated (energy_books' tolerance; a doubled share of the books is an error of ~100 %), in both modes."""
    from tests.verification.energy_books import assert_balance_closes, books

    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, tangential_damping_ratio=0.1, friction=0.4)
    scene, pos, vel, gauge = silo_2d(law)
    sim = Simulation(scene, pos, vel, device=device, dt=1e-5, gauge=gauge, precision="float64", track_energy=True,
                     deterministic=deterministic)
    assert sim.features.books_in_integrate and sim.features.gauge
    samples = books(sim, 6, 500)
    assert_balance_closes(samples)
    assert samples[-1]["friction_dissipated_J"] > 0 and samples[-1]["damping_dissipated_J"] > 0

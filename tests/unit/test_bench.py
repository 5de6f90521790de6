"""warpdem bench: the traffic model's documented values and the JSON keys the performance
issue names (timings themselves are not asserted: speed is measured by tools, not tests)."""

from __future__ import annotations

import json

import pytest

from warpdem.bench import main, min_bytes_per_particle_step


def test_min_bytes_model_documented_values():
    # 2D float32, 3 contacts: 2*5*4 + 12 + 2*3*4 + 4 = 80, + 3*(4 + 16) = 140
    assert min_bytes_per_particle_step(2, "float32", 3.0) == 140.0
    # 3D float32, 6 contacts: 2*9*4 + 12 + 2*6*4 + 4 = 136, + 6*(4 + 24) = 304
    assert min_bytes_per_particle_step(3, "float32", 6.0) == 304.0
    # float64 doubles every float field, not the int32 index/offset
    assert min_bytes_per_particle_step(2, "float64", 3.0) == 2 * 140.0 - 4 - 3 * 4
    # the gather pass also reads its reverse row: offset 4, per contact slot + owner 8 and history d s
    assert min_bytes_per_particle_step(2, "float32", 3.0, "gather") == 140.0 + 4 + 3 * (8 + 8)
    assert min_bytes_per_particle_step(3, "float32", 6.0, "gather") == 304.0 + 4 + 6 * (8 + 12) == 428.0
    # the full list: each pair's index and springs' copy twice, and the owned count per row
    assert min_bytes_per_particle_step(2, "float32", 3.0, "full") == 80 + 4 + 3 * 2 * 20 == 204.0
    assert min_bytes_per_particle_step(3, "float32", 6.0, "full") == 136 + 4 + 6 * 2 * 28 == 476.0


def test_bench_force_passes_side_by_side(tmp_path):
    out = tmp_path / "b.json"
    argv = ["--dim", "3", "--n", "300", "--steps", "10", "--force-pass", "scatter", "gather", "--json", str(out)]
    assert main(argv) == 0
    rows = json.loads(out.read_text())["results"]
    assert [r["force_pass"] for r in rows] == ["scatter", "gather"]
    assert rows[1]["bytes_per_particle_step"] > rows[0]["bytes_per_particle_step"]


@pytest.mark.parametrize(("precision", "picked"), [("float32", "lanes"), ("float64", "scatter")])
def test_bench_times_the_pass_a_run_takes(tmp_path, monkeypatch, precision, picked):
    """Without --force-pass the bench times the pass numerics.force_pass = "auto" gives a run on the CPU: the lane
    pass in float32, the scatter pass in float64 (the lane pass is float32 only). Until session 51 it timed the
    Simulation's default, the scatter pass, which a float32 run on the CPU does not take."""
    monkeypatch.delenv("WARPDEM_FORCE_PASS", raising=False)
    out = tmp_path / "b.json"
    argv = ["--dim", "2", "--n", "300", "--steps", "10", "--device", "cpu", "--precision", precision,
            "--json", str(out)]
    assert main(argv) == 0
    assert [r["force_pass"] for r in json.loads(out.read_text())["results"]] == [picked]


def test_bench_skips_a_refused_combination_and_times_the_rest(tmp_path, capsys):
    """The full pass refuses CPU threads: the bench says so and keeps the other three cases."""
    out = tmp_path / "b.json"
    argv = ["--dim", "2", "--n", "300", "--steps", "10", "--force-pass", "scatter", "full", "--threads", "1", "2",
            "--json", str(out)]
    assert main(argv) == 0
    rows = json.loads(out.read_text())["results"]
    assert sorted((r["force_pass"], r["cpu_threads"]) for r in rows) == [("full", 1), ("scatter", 1), ("scatter", 2)]
    assert "skipped: dim 2, n 300, force pass full, threads 2" in capsys.readouterr().out


@pytest.mark.parametrize("dim", [2, 3])
def test_bench_json_has_the_issue_keys(tmp_path, device, dim):
    out = tmp_path / "b.json"
    assert main(["--dim", str(dim), "--n", "400", "--steps", "20", "--device", device, "--json", str(out)]) == 0
    row = json.loads(out.read_text())["results"][0]
    for key in ("dim", "n", "device", "particle_steps_per_s", "bytes_per_particle_step", "bound_fraction", "compile_s"):
        assert key in row, key
    assert row["dim"] == dim and row["steps"] == 20
    assert 0.0 < row["bound_fraction"] < 1.0  # a step cannot beat the copy bandwidth bound
    # the state alone (x, v, radius, 1/m in float32, id: 4 (2 d + 2) + 4 bytes) is a lower bound
    assert row["memory_bytes_per_particle"] >= 4 * (2 * dim + 2) + 4
    # the accumulator layout that ran: packed records on CUDA with the scatter pass (the 2D default there)
    assert row["packed_acc"] == (device != "cpu" and row["force_pass"] == "scatter")
    assert row["forces_cap"] == 0  # (a cap only where WARPDEM_WAVE_FIT=1 asks and the waves gain: not 400 rows)


def test_bench_syncs_and_skin_follow_a_run(tmp_path, device):
    """The bench's skin is a run's (numerics.skin_fraction x d); --sync-every 0 reads the flag back as
    a run does (numerics.sync_every = 0, auto: per 64 steps on CUDA, per step on the CPU), K times K."""
    from warpdem.bench import build, run_sync_every
    from warpdem.config import NumericsConfig
    from warpdem.run import CUDA_SYNC_EVERY

    assert (run_sync_every("cuda:0", 0), run_sync_every("cpu", 0), run_sync_every("cuda:0", 1)) == (64, 1, 1)

    out = tmp_path / "b.json"
    assert main(["--dim", "2", "--n", "300", "--steps", "20", "--device", device, "--sync-every", "0", "4",
                 "--rebuild-every", "5", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["results"]
    auto = CUDA_SYNC_EVERY if device.startswith("cuda") else 1
    assert [r["sync_every"] for r in rows] == [auto, 4]
    # the forced rebuilds (the packing at rest trips no displacement test) whatever the blocks:
    # steps 5, 10, 15, 20 of the timed 20 (the bench's 2 warm-up steps and its warm-up cycles of
    # output_every = 100 steps come before, so the phase is the same)
    assert [r["rebuilds"] for r in rows] == [4, 4], [r["rebuilds"] for r in rows]
    assert all(r["warmup_steps"] % 100 == 0 and r["warmup_steps"] >= 100 for r in rows)
    sim = build(2, 300, device, "float32")
    assert sim.skin == pytest.approx(NumericsConfig.skin_fraction * 2.0 * float(sim.rad.numpy()[0]), rel=1e-6)


class _CapturingSim:
    """A stand-in for the bench's Simulation: each advance captures a graph while ``new`` lasts."""

    def __init__(self, new: int) -> None:
        self.new, self.graph_captures, self.rebuild_captures, self.steps, self.stores = new, 0, 0, 0, 0
        self.output_captures = 0  # (the queued outputs' graphs: change 91)

    def advance(self, steps: int, store: bool = False) -> None:
        self.steps += steps
        if self.new > 0:
            self.new -= 1
            self.graph_captures += 1

    def diagnostics(self) -> dict:
        self.stores += 1
        return {}


@pytest.mark.parametrize(("new", "cycles"), [(0, 1), (1, 2), (3, 4), (10, 4)])
def test_warm_up_runs_until_a_cycle_captures_nothing(new, cycles):
    """The warm-up runs whole output cycles of the timed schedule until one captures no new graph
    (at most WARMUP_CYCLES): here each cycle is one advance, and the first ``new`` capture."""
    from warpdem.bench import WARMUP_CYCLES, warm_up

    assert WARMUP_CYCLES == 4
    sim = _CapturingSim(new)
    assert warm_up(sim, 50) == 50 * cycles == sim.steps
    assert sim.stores == cycles  # one output (diagnostics) per cycle, as in the timed loop


def test_bench_times_no_first_capture(tmp_path, device):
    """The timed loop makes no graph of its own (on the CPU there are none; on CUDA the warm-up took them)."""
    out = tmp_path / "b.json"
    assert main(["--dim", "2", "--n", "400", "--steps", "200", "--device", device, "--json", str(out)]) == 0
    row = json.loads(out.read_text())["results"][0]
    assert row["captures_timed"] == 0 and row["warmup_steps"] >= 100


@pytest.mark.parametrize(
    ("args", "name", "said"),
    [
        (["--n", "0"], "--n", "0 is out of range (allowed: an integer >= 1)"),
        (["--n", "-5"], "--n", "-5 is out of range"),
        (["--steps", "0"], "--steps", "0 is out of range (allowed: an integer >= 1)"),
        (["--steps", "x"], "--steps", "'x' is not an integer"),
        (["--output-every", "0"], "--output-every", "allowed: an integer >= 1"),
        (["--rebuild-every", "-1"], "--rebuild-every", "allowed: an integer >= 0"),
        (["--threads", "-2"], "--threads", "allowed: an integer >= 0"),
    ],
)
def test_bench_refuses_bad_counts_naming_the_option(capsys, args, name, said):
    """A count out of range is refused before anything is built (argparse's exit 2), the message naming the
    option, the value and what is allowed (before: --n 0 reported a reach of 4 m, --n -5 a math domain error,
    --steps 0 a rate of 0)."""
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {name}: " in err and said in err

"""tools/bench_recording.py on the CI scene: the recording rate is one frame per 1/60 s of
simulated time (real-time 60 fps replay), the byte counts add up exactly, the JSON has the table."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

pytest.importorskip("mcap")
pytest.importorskip("warp")

REPO = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location("bench_recording", REPO / "tools" / "bench_recording.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_recording_rate_and_sizes(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "b.json"
    args = [str(REPO / "configs" / "hopper2d_ci.toml"), "--set", "run.discharge_max_s=0.15",
            "--set", "run.steady_skip_start_s=0.05", "--modes", "none", "mcap", "--repeat", "1",
            "--no-warmup", "--json", str(out), "--work", str(tmp_path / "w")]
    assert _tool().main(args) == 0
    doc = json.loads(out.read_text())
    assert doc["every_s"] == 1 / 60 and {r["mode"] for r in doc["samples"]} == {"none", "mcap"}
    m = doc["best"]["mcap"]
    # one frame at each k/60 s up to the last step's time (the first step at or after each)
    t_end = m["steps"] * m["dt_s"]
    assert m["frames"] == math.floor(t_end * 60 + 1e-6) + 1
    # contact messages: a 32-byte header per frame + 36 B per contact (float32 2D: point 8,
    # normal 8, fn 4, ft 8, i 4, j 4), exactly
    raw = 32 * m["frames"] + 36 * m["contacts_total"]
    assert m["raw_bytes_by_topic"]["/warpdem/contacts"] == raw
    assert m["B_per_contact"] == m["mcap_bytes"] / m["contacts_total"]
    assert m["overhead_pct"] == 100 * (m["wall_s"] / doc["best"]["none"]["wall_s"] - 1)
    assert "recording cost" in capsys.readouterr().out

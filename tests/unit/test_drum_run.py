"""`warpdem run DRUM.toml`: the rotating-drum scene from the command line (warpdem.drum.run_drum_cli).

The dynamic angle of repose must change sign with the sense of rotation and keep its size (mirror
symmetry x -> -x of the drum; the initial bed is not exactly mirror-symmetric, jittered lattice,
so the two magnitudes agree only within their statistical errors), and the energy books, with
the drum's work in them, must close within 1 % of the energy dissipated (the drum tests' target,
tests/verification/test_rotating_drum.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from warpdem.cli import main

DRUM = str(Path(__file__).resolve().parents[2] / "configs" / "drum3d.toml")


def _run(tmp_path: Path, omega: float) -> dict:
    out = tmp_path / f"w{omega:+g}"
    rc = main(["run", DRUM, "--device", "cpu", "--quiet", "--out", str(out),
               "--set", "run.duration_s=0.8", "--set", f"drum.omega_rad_s={omega}"])
    assert rc == 0
    assert (out / "series.csv").read_text().count("\n") == 18  # header + 17 samples: t = 0, 0.05, ..., 0.8
    return json.loads((out / "results.json").read_text())


def test_drum_angle_flips_with_the_rotation_and_books_close(tmp_path):
    a, b = _run(tmp_path, 3.0), _run(tmp_path, -3.0)
    for r in (a, b):
        assert r["particles"] == 300 and r["repose_angle_samples"] == 9
        assert abs(r["energy"]["residual_relative"]) < 1e-2
        assert r["energy"]["wall_work_J"] > 0  # the drum lifts the bed either way
    # a positive omega about +y lifts the bed on the -x side: the surface rises towards -x
    assert a["repose_angle_deg"] > 20 and b["repose_angle_deg"] < -20
    # measured (cpu): +37.5 +- 2.2 and -40.4 +- 1.7 deg over 0.25-0.5 s; 3 sigma of the difference
    se = math.hypot(a["repose_angle_stderr_deg"], b["repose_angle_stderr_deg"])
    assert abs(a["repose_angle_deg"] + b["repose_angle_deg"]) < 3 * se + 1.0


def test_bad_drum_key_names_the_key(tmp_path, capsys):
    rc = main(["run", DRUM, "--quiet", "--out", str(tmp_path), "--set", "drum.radius=0.02"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "drum.radius" in err and "radius_m" in err
    rc = main(["run", DRUM, "--quiet", "--out", str(tmp_path), "--set", "drum.omega_rad_s=\"fast\""])
    assert rc == 2 and "omega_rad_s" in capsys.readouterr().err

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

import numpy as np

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


def test_the_run_directory_reloads_and_plots(tmp_path):
    """config.toml loads back to the run's scene (every key, the defaults filled in); drum.png is written and
    results.json says so."""
    from warpdem.drum import load_drum

    out = tmp_path / "r"
    rc = main(["run", DRUM, "--device", "cpu", "--quiet", "--out", str(out), "--set", "run.duration_s=0.1",
               "--set", "contact.friction=0.4"])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    assert res["status"] == "done" and res["device"] == "cpu" and res["cpu_threads"] == 1
    back = load_drum(out / "config.toml")
    ref = load_drum(DRUM)
    assert back.friction == 0.4 and back.duration_s == 0.1
    for f in ref.__dataclass_fields__:
        if f not in ("source", "friction", "duration_s"):
            assert getattr(back, f) == getattr(ref, f), f
    assert (out / "drum.png").stat().st_size > 10_000 and res["plots"]["drum.png"] == "written"


def test_an_interrupted_or_failed_run_keeps_its_samples(tmp_path, monkeypatch):
    """SIGINT ends the run at the next sample, an error in the run ends it at once: either way results.json
    (its status saying which), series.csv (the samples so far) and config.toml are written; exit status 1."""
    import os
    import signal

    from warpdem.engine import Simulation

    orig = Simulation.run_until
    calls = {"n": 0}

    def interrupt_at_third(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            os.kill(os.getpid(), signal.SIGINT)  # (the run's handler takes it: no KeyboardInterrupt)
        return orig(self, *a, **kw)

    monkeypatch.setattr(Simulation, "run_until", interrupt_at_third)
    out = tmp_path / "i"
    assert main(["run", DRUM, "--device", "cpu", "--quiet", "--out", str(out), "--set", "run.duration_s=0.5"]) == 1
    res = json.loads((out / "results.json").read_text())
    assert res["status"] == "interrupted" and abs(res["t_end_s"] - 0.15) < res["dt_s"]  # (run_until ends on a step)
    assert (out / "series.csv").read_text().count("\n") == 1 + 4  # t = 0, 0.05, 0.10, 0.15
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler is put back

    def fail_at_second(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise FloatingPointError("non-finite state (test)")
        return orig(self, *a, **kw)

    calls["n"] = 0
    monkeypatch.setattr(Simulation, "run_until", fail_at_second)
    out = tmp_path / "f"
    assert main(["run", DRUM, "--device", "cpu", "--quiet", "--out", str(out), "--set", "run.duration_s=0.5"]) == 1
    res = json.loads((out / "results.json").read_text())
    assert res["status"] == "failed" and "non-finite state (test)" in res["note"]
    assert (out / "series.csv").read_text().count("\n") == 1 + 2 and (out / "config.toml").exists()


def test_bad_drum_device_names_the_key(tmp_path, capsys):
    rc = main(["run", DRUM, "--quiet", "--out", str(tmp_path), "--set", "numerics.device=\"gpu\""])
    assert rc == 2 and "numerics.device" in capsys.readouterr().err
    rc = main(["run", DRUM, "--quiet", "--out", str(tmp_path), "--set", "numerics.cpu_threads=-1"])
    assert rc == 2 and "cpu_threads" in capsys.readouterr().err


def test_angle_stderr_counts_correlated_samples_once():
    """angle_stats on an AR(1) series x_k = phi x_{k-1} + e_k: the standard error of the mean is
    sigma_x / sqrt(n) sqrt((1 + phi) / (1 - phi)) for n >> 1/(1 - phi) (sigma_x^2 = sigma_e^2 / (1 - phi^2)).
    n = 20,000: rho is estimated to ~ sqrt((1 - phi^2) / n) = 0.006, and the sample std to ~0.5 %, so the
    stderr to ~2 % (phi = 0.6; the factor's derivative in rho is ~1.6); 6 % allowed. Independent samples
    (phi = 0) keep the plain std / sqrt(n) to within the same margin."""
    from warpdem.drum import angle_stats

    rng = np.random.default_rng(7)
    n = 20_000
    for phi in (0.0, 0.6):
        e = rng.standard_normal(n)
        x = np.empty(n)
        x[0] = e[0] / math.sqrt(1.0 - phi * phi)
        for i in range(1, n):
            x[i] = phi * x[i - 1] + e[i]
        st = angle_stats(40.0 + x)
        sigma_x = 1.0 / math.sqrt(1.0 - phi * phi)
        want = sigma_x / math.sqrt(n) * math.sqrt((1.0 + phi) / (1.0 - phi))
        assert abs(st["stderr"] / want - 1.0) < 0.06, (phi, st)
        assert abs(st["rho"] - phi) < 0.03
    one = angle_stats(np.array([40.0]))
    assert one["n"] == 1 and math.isnan(one["stderr"])

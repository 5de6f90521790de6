"""``warpdem study accuracy``: the grid, the error rule, the results file, and a tiny study on
the CI scene end to end (a run that blows up and a device that is absent are results, a rerun
skips what is done, an interrupted study keeps what it finished)."""

from __future__ import annotations

import json
import math

import pytest

from model import arch as am
from model import beverloo
from warpdem import study as st
from warpdem.config import load_config

CI = "configs/hopper2d_ci.toml"


@pytest.fixture(scope="module")
def cfg():
    return load_config(CI)


# ------------------------------------------------------------------ plan
def test_star_plan_reference_first_deduplicated(cfg):
    grid = st.Grid(
        dt_fraction=(0.1, 0.05, 0.02),
        stiffness_scale=(1.0, 0.1),
        precision=("float32", "float64"),
        window_s=(0.45, 0.9),
        seeds=(1, 2),
    )
    plan = st.make_plan(cfg, grid)
    ref = plan.reference
    assert plan.settings[0] == ref
    assert (ref.dt_fraction, ref.stiffness_scale, ref.precision, ref.window_s) == (0.02, 1.0, "float64", 0.9)
    # base: the scene's dt_fraction 0.05, float32, window = discharge_max_s - steady_skip_start_s = 0.9 s
    assert plan.base == st.Setting(0.05, 1.0, "float32", 0.9, "cpu")
    keys = [s.key for s in plan.settings]
    assert len(keys) == len(set(keys))
    # plane 3 x 2 = 6, + float64 at base, + window 0.45 (0.9 is the base), + reference = 9
    assert len(plan.settings) == 9
    full = st.make_plan(cfg, st.Grid(**{**grid.__dict__, "design": "full"}))
    assert len(full.settings) == 3 * 2 * 2 * 2  # the reference is one of the combinations


def test_quick_grid(cfg):
    plan = st.make_plan(cfg, st.default_grid(quick=True), quick=True)
    assert plan.seeds == (cfg.scene.seed, cfg.scene.seed + 1)
    assert plan.reference == st.Setting(0.02, 1.0, "float64", 0.9, "cpu")
    # plane 3 x 2, + float64 at base, + half window; the reference is not in the plane (float64)
    assert len(plan.settings) == 1 + 6 + 1 + 1


def test_bad_axis_values_are_refused_naming_the_flag(cfg):
    for grid, flag in (
        (st.Grid(dt_fraction=(0.0,)), "--dt-fraction"),
        (st.Grid(stiffness_scale=(-1.0,)), "--stiffness"),
        (st.Grid(precision=("float16",)), "--precision"),
        (st.Grid(design="cube"), "--design"),
    ):
        with pytest.raises(st.ConfigError, match=flag):
            st.make_plan(cfg, grid)


def test_cli_refuses_bad_axes_and_budgets_once_and_makes_nothing(tmp_path, capsys):
    """On the command line: a bad axis value is one line naming the flag, the value and what is allowed, with the
    command's name once (it was printed twice); a negative budget is refused by the parser. Nothing is written."""
    from warpdem.cli import main

    out = tmp_path / "study"
    assert main(["study", "accuracy", str(CI), "--dt-fraction", "-1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("warpdem study accuracy: command line: --dt-fraction = -1.0: bad study axis "
                   "(allowed: numbers in (0, 1])")
    with pytest.raises(SystemExit) as e:
        main(["study", "accuracy", str(CI), "--budget-s", "-3", "--out", str(out)])
    assert e.value.code == 2 and "argument --budget-s: -3 is out of range" in capsys.readouterr().err
    assert not out.exists()


def test_stiffness_scale_reaches_particles_and_every_wall_material(cfg):
    s = st.Setting(0.05, 0.01, "float64", 0.4, "cpu")
    c = load_config(CI, s.overrides(cfg))
    with_gate = load_config(CI, ["material.walls.gate.kn_N_m=3e5"])  # a named wall material
    c3 = load_config(CI, ["material.walls.gate.kn_N_m=3e5", *s.overrides(with_gate)])
    assert c.contact.kn_N_m == cfg.contact.kn_N_m * 0.01 and c.contact.kt_N_m == cfg.contact.kt_N_m * 0.01
    assert c.contact.wall.kn_N_m == cfg.contact.wall.kn_N_m * 0.01
    assert c3.material.walls["gate"].kn_N_m == 3e5 * 0.01
    assert c.run.discharge_max_s == cfg.run.steady_skip_start_s + 0.4
    assert (c.numerics.dt_fraction, c.numerics.precision) == (0.05, "float64")
    # same scene, other settings and seed: same fingerprint; another scene value: another one
    fp = st.fingerprint(CI, [], cfg)
    assert fp == st.fingerprint(CI, ["scene.seed=99", "numerics.dt_fraction=0.02"], cfg)
    assert fp != st.fingerprint(CI, ["geometry.aperture_m=0.024"], cfg)


# ------------------------------------------------------------------ statistics
def _rec(key_setting: st.Setting, seed: int, q: float, q_se: float = 1e-4, status: str = "time_limit", wall=1.0):
    return {
        "key": key_setting.key,
        "seed": seed,
        "setting": key_setting.__dict__,
        "status": status,
        "q": q,
        "q_se": q_se,
        "wall_s": wall,
        "particle_steps": 1000,
        "dt_s": 1e-5,
        "fc_height": None,
        "accel_height": None,
        "porosity": None,
    }


def test_error_rule_recomputed_exactly(cfg):
    plan = st.make_plan(
        cfg,
        st.Grid(
            dt_fraction=(0.1, 0.02), stiffness_scale=(1.0,), precision=("float32",), window_s=(0.9,), seeds=(1, 2, 3)
        ),
    )
    ref_s, coarse = plan.reference, next(s for s in plan.settings if s.dt_fraction == 0.1)
    recs = [_rec(ref_s, k, q, wall=10.0) for k, q in zip((1, 2, 3), (1.00, 1.02, 0.98), strict=True)]
    recs += [_rec(coarse, k, q, wall=2.0) for k, q in zip((1, 2, 3), (1.10, 1.12, 1.14), strict=True)]
    ref, pts = st.summarize(plan, recs)
    p = next(x for x in pts if x.setting == coarse)
    se_ref = 0.02 / math.sqrt(3)  # sample std of (1.00, 1.02, 0.98) = 0.02
    se = 0.02 / math.sqrt(3)
    e, sig = p.errors["q"]
    assert e == pytest.approx(0.12, rel=1e-12)
    assert sig == pytest.approx(math.hypot(se, se_ref) / 1.0, rel=1e-12)
    assert p.verdict("q") == "disc."  # 0.12 > 2 x 0.0163
    # |e| + 2 sigma = 0.12 + 0.0327 = 0.153
    assert p.meets(0.16) == (True, True) and p.meets(0.15) == (False, True) and p.meets(0.10) == (False, False)
    assert st.pareto(pts, ref) == [p]  # the reference itself (error 0 by definition) is left out
    rec = st.recommend(pts, ref)
    assert rec[2]["q"] == (None, "none")  # 10 %: nothing in the grid but the reference
    # within noise: a 1 % difference with a 2 % seed spread
    recs2 = recs[:3] + [_rec(coarse, k, q, wall=2.0) for k, q in zip((1, 2, 3), (1.01, 1.03, 0.99), strict=True)]
    _, pts2 = st.summarize(plan, recs2)
    assert next(x for x in pts2 if x.setting == coarse).verdict("q") == "noise"


def test_one_seed_uses_the_runs_own_stderr(cfg):
    plan = st.make_plan(
        cfg,
        st.Grid(dt_fraction=(0.1, 0.02), stiffness_scale=(1.0,), precision=("float32",), window_s=(0.9,), seeds=(1,)),
    )
    recs = [_rec(plan.reference, 1, 2.0, q_se=0.03), _rec(plan.settings[1], 1, 2.1, q_se=0.04)]
    _, pts = st.summarize(plan, recs)
    e, sig = pts[1].errors["q"]
    assert e == pytest.approx(0.05) and sig == pytest.approx(0.05 / 2.0)


def test_results_file_torn_line_fingerprint_and_last_record_wins(tmp_path):
    p = tmp_path / "results.jsonl"
    st.append_result(p, {"key": "a", "seed": 1, "status": "failed", "fingerprint": "x"})
    st.append_result(p, {"key": "a", "seed": 1, "status": "time_limit", "fingerprint": "x"})
    st.append_result(p, {"key": "b", "seed": 1, "status": "time_limit", "fingerprint": "other"})
    with open(p, "a") as fh:
        fh.write('{"key": "c", "se')  # a crash in the middle of a write
    recs, ignored = st.read_results(p, "x")
    assert [(r["key"], r["status"]) for r in recs] == [("a", "time_limit")]
    assert ignored == 2


def test_models_are_timed_and_compared_exactly():
    exp = {"q_m2_s": 6.22e-3, "d_m": 0.00227, "D_m": 0.025, "friction_angle_deg": 25.3, "porosity": 0.35}
    pts = st.model_points(None, exp)
    r = am.predict(0.00227, 0.025, 25.3, 0.35)
    qb = beverloo.beverloo_slot(0.00227, 0.025, 0.35)
    got = {p.name: p for p in pts}
    assert got["arch model Eq. 6 (experiment inputs)"].q == r.Q_eq6
    assert got["Beverloo (experiment inputs)"].err_exp == pytest.approx((qb - 6.22e-3) / 6.22e-3, rel=1e-12)
    for p in pts:
        assert 0 < p.time_s < 0.1  # microseconds to milliseconds per call, never a DEM run


# ------------------------------------------------------------------ end to end
def test_tiny_study_records_failures_skips_done_and_survives_interruption(tmp_path, monkeypatch):
    """CI scene, 0.1 s window: the base (dt 0.1) and the reference (dt 0.1, float64), one
    blow-up (stiffness x0.01 at dt 0.2: the speed guard), one absent device (cuda:7), 1 seed."""
    grid = st.Grid(
        dt_fraction=(0.2, 0.1, 0.05),
        stiffness_scale=(1.0, 0.01),
        precision=("float32",),
        window_s=(0.1,),
        device=("cpu", "cuda:7"),
        seeds=(3,),
    )
    grid_small = st.Grid(**{**grid.__dict__, "dt_fraction": (0.2, 0.1), "stiffness_scale": (0.01, 1.0)})
    calls = []
    real = st.run_one

    def counted(*a, **k):
        calls.append(a[3].key)
        if len(calls) == 2 and counted.interrupt:
            raise KeyboardInterrupt  # the user stops the study in the middle of its second run
        return real(*a, **k)

    counted.interrupt = True
    monkeypatch.setattr(st, "run_one", counted)
    out = tmp_path / "study"
    kw = dict(out_dir=out, base_overrides=["run.settle_max_s=0.2"], show=False, command="test")
    with pytest.raises(KeyboardInterrupt):
        st.run_study(CI, grid_small, **kw)
    first, _ = st.read_results(out / "results.jsonl")
    assert len(first) == 1  # the finished run is kept
    counted.interrupt = False
    calls.clear()
    remaining, md = st.run_study(CI, grid_small, **kw)
    assert remaining == 0
    assert first[0]["key"] not in calls  # not run again
    recs, _ = st.read_results(out / "results.jsonl")
    by_key = {r["key"]: r for r in recs}
    blown = by_key["dt0.2_k0.01_float32_w0.1_cpu"]
    # stopped by a guard, with its message: the speed guard (a step longer than half the skin) or
    # the overlap guard (a contact deeper than 0.4 d), whichever trips first
    assert blown["status"] == "failed" and "SimulationError" in blown["error"]
    assert "skin" in blown["error"] or "overlaps a neighbour" in blown["error"], blown["error"]
    absent = by_key["dt0.1_k1_float32_w0.1_cuda7"]
    assert absent["status"] == "refused" and "cuda:7" in absent["error"]
    ref = by_key["dt0.1_k1_float64_w0.1_cpu"]
    assert ref["status"] == "time_limit" and ref["q"] > 0 and ref["particle_steps"] == ref["particles"] * ref["steps"]
    calls.clear()
    remaining, md = st.run_study(CI, grid_small, **kw)
    assert remaining == 0 and calls == []  # everything done: nothing runs
    text = md.read_text()
    assert "| dt 0.1, k x1, 64-bit, window 0.1 s, cpu (reference) | ok 1/1 |" in text
    assert "SimulationError" in text and "cuda:7" in text
    assert "Beverloo (DEM inputs)" in text
    # budget 0: the study stops before the first missing run and says how many remain
    remaining, _ = st.run_study(CI, grid, **{**kw, "budget_s": 0.0})
    assert remaining > 0
    saved = json.loads((out / "results.jsonl").read_text().splitlines()[0])
    assert saved["fingerprint"] == st.fingerprint(CI, ["run.settle_max_s=0.2"], load_config(CI))

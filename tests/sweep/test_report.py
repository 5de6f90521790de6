"""The report's aggregation over repeats (exact recomputed values) and rendering from a table
with several seeds, a clog and a failed run (synthetic rows; no runs, no Dask)."""

from __future__ import annotations

import csv
import math

import pytest

from warpdem.sweep.report import aggregate, mean_se, render_report
from warpdem.sweep.table import RESULT_COLUMNS


def row(dd: float, mu: float, q: float | None, *, status="time_limit", seed=1, q_err=1e-4, fc=0.01):
    d = 0.002
    return {
        "point": f"p-{dd}-{mu}-{seed}",
        "scene.seed": seed,
        "D_over_d": dd,
        "status": status,
        "flow.q_m2_s": q,
        "flow.q_err_m2_s": q_err if q is not None else None,
        "arch.force_chain_height_m": fc,
        "arch.force_chain_height_stderr_m": 1e-3,
        "arch.accel_height_m": 0.5 * fc,
        "arch.accel_height_stderr_m": 5e-4,
        "arch.velocity_min_height_m": 2 * fc,
        "arch.velocity_min_height_stderr_m": 2e-3,
        "model.d_m": d,
        "model.D_m": dd * d,
        "model.friction_angle_deg": math.degrees(math.atan(mu)),
        "model.porosity": 0.1,
        "model.S0_m": 0.4 * dd * d,
        "model.Q_eq5_m2_s": 1.1e-3 * dd,
        "model.Q_eq6_m2_s": 1.2e-3 * dd,
        "model.Q_beverloo_m2_s": 0.9e-3 * dd,
        "wall_s": 10.0,
        "device": "cuda:0",
    }


def test_mean_se_rule():
    m, se = mean_se([1.0, 2.0, 4.0], [None, None, None])
    assert m == pytest.approx(7 / 3, rel=1e-15)
    sd = math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2)
    assert se == pytest.approx(sd / math.sqrt(3), rel=1e-14)  # across seeds: std(ddof=1)/sqrt(n)
    assert mean_se([3.0], [0.25]) == (3.0, 0.25)  # one seed: the run's own error
    assert mean_se([], []) == (None, None)


def test_aggregate_groups_repeats_and_skips_runs_without_values():
    rows = [
        row(5, 0.3, 5e-3, seed=1),
        row(5, 0.3, 6e-3, seed=2),
        row(5, 0.3, None, seed=3, status="clogged"),  # clogged before a rate: counted, not averaged
        row(10, 0.3, 1.2e-2),
        row(5, 0.7, 4e-3),
        {"point": "failed", "status": "failed", "D_over_d": None},  # no result: no group
    ]
    groups = aggregate(rows)
    assert [(g["D_over_d"], g["mu"]) for g in groups] == [(5, 0.3), (10, 0.3), (5, 0.7)]  # by mu, then D/d
    g = groups[0]
    assert g["runs"] == 3 and g["n_q"] == 2 and g["statuses"] == {"time_limit": 2, "clogged": 1}
    assert g["q"] == pytest.approx(5.5e-3, rel=1e-15)
    assert g["q_se"] == pytest.approx(math.sqrt(((0.5e-3) ** 2 * 2) / 1) / math.sqrt(2), rel=1e-12)
    assert g["model.Q_eq5_m2_s"] == pytest.approx(5.5e-3, rel=1e-15)
    assert groups[1]["q_se"] == 1e-4  # a single run keeps its batch-means error


def test_render_report_with_seeds_a_clog_and_a_failure(tmp_path):
    rows = [
        row(dd, mu, 1e-3 * dd * (1 + 0.05 * s) / (1 + mu), seed=s)
        for dd in (5, 10, 15)
        for mu in (0.1, 0.5)
        for s in (1, 2, 3)
    ]
    rows.append(row(5, 0.9, None, status="clogged"))
    rows.append({"point": "p-bad", "status": "failed", "error": "RuntimeError: boom"})
    cols = ["point", "scene.seed", "D_over_d", *RESULT_COLUMNS, "error"]
    with open(tmp_path / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows({c: ("" if r.get(c) is None else r.get(c)) for c in cols} for r in rows)
    paths = render_report(tmp_path, name="synthetic")
    for k in ("flow", "heights", "errors"):
        assert paths[k].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = paths["markdown"].read_text()
    assert md.startswith("# Sweep `synthetic`")
    assert "| 5 | 0.9 | 1 (1 clogged) |" in md  # a point with no flow rate is listed, with dashes
    assert "`p-bad`: failed: RuntimeError: boom" in md
    # the mean error of Eq. 5 over the points, recomputed from the rows
    errs = []
    for g in aggregate(rows):
        if g["q"] is not None:
            errs.append((g["model.Q_eq5_m2_s"] - g["q"]) / g["q"])
    assert f"| arch model Eq. 5 | {len(errs)} | {100 * sum(errs) / len(errs):+.1f}% |" in md

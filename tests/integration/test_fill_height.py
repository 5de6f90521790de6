"""The discharge rate against the fill height, slot D = 5 d, the CI silo (``configs/hopper2d_ci.toml``).

Beverloo's law has no fill height in it, but in this 2D scene the rate does depend on the fill (session 34,
docs/results.md, "What the CI silo's rate follows"): it follows the pressure at the floor. That pressure
grows with the fill until the walls' friction carries the extra weight (Janssen: it saturates over the length
lambda = W / (2 mu_w K), about 0.1 m for this 0.1 m silo at mu_w = 1 and K ~ 0.5). LAMMPS on the same settled beds
shows the same rise. Two checks follow from that, each marked ``validation``:

1. Rough walls (mu_w = 1), held by reinjection (``run.reinject``), one seed, 4.8 s of discharge a fill: the rate
   at 600 discs (0.094 m of fill, ~0.9 lambda, ~40 % less floor pressure than saturated) is lower than at 2400
   (0.38 m, ~3.8 lambda) by more than 2 combined batch-means errors (over 4 seeds it was 24 % lower). From 2400
   to 3600 discs (0.57 m) the Janssen pressure grows by only ~2 % (over seeds the rate did by +1.8 +- 1.7 %, and
   the test's seed gave +4.1 +- 2.6 % with the scatter pass and +5.3 +- 3.5 % with the lane pass over 4.8 s),
   so the rate levels off. Walls that carried nothing would let it keep rising as it does on frictionless walls
   (+15 % for 600 discs from 1800 to 2400 there, so ~+25 % for these 1200). The test puts its bound midway,
   a rise under 14 % of the rate at 2400, and asserts that the rise's error is under 4 % of that rate, so that
   the bound is at least ~2.5 errors from either hypothesis. A slope that merely kept the one below saturation
   (+12-16 %) is near the bound: the test is not built to tell that one apart. Until session 51 the test was
   |z| < 2 on the rise over 1.6 s a fill: a real rise of a few % failed that on ~5-10 % of paths, and the lane
   pass's path gave z = 2.1 (+8.8 +- 4.2 %). About 3 min on this 2-core CPU (161 s). It runs the config's seed 7: at
   3600 discs these soft contacts are near their limit while the column settles, and seed 4 stopped there (a
   grain overlapped 0.4 d and the overlap guard ended the run).
2. warpdem against LAMMPS (``tools/fill_lammps.py``; skipped without Debian's ``lmp``): the same 6 settled beds
   at 600 and 2400 discs (4.7 D and 19 D), 0.6 s of discharge without reinjection each. At each fill the mean
   over the beds of warpdem's rate over LAMMPS' minus 1 is zero within the 95 % Student-t band of 6 paired
   seeds (2.571 standard errors), and that standard error is under 5 % (else the check could not fail). A
   wrong fill dependence in either code shows at one fill or the other. About 3.5 min on this CPU.
"""

from __future__ import annotations

import math
import shutil
import statistics

import pytest

from tests.integration.validation_log import gpu_first, record, run_point
from tests.unit.tools_module import load_tool

#: (particle count, name) in the 0.1 m silo with rough walls
ROUGH = ((600, "below"), (2400, "saturated"), (3600, "deeper"))
T_RUN = 4.8  # [s] of discharge with reinjection per fill (the rise's error ~3 % of the rate: the docstring)
T_STUDENT_95_5DOF = 2.571  # two-sided 95 % quantile of Student's t with 5 degrees of freedom (6 seeds)


@pytest.mark.validation
def test_the_rate_levels_off_once_the_walls_carry_the_extra_fill(device, tmp_path_factory):
    gpu_first(device)
    rows = {}
    for n, name in ROUGH:
        out = tmp_path_factory.mktemp(f"fill_{name}")
        res = run_point(
            "configs/hopper2d_ci.toml",
            [f"particles.count={n}", f"run.discharge_max_s={T_RUN}", "run.reinject=true", "run.steady_batches=8",
             "contact.wall.friction=1.0"],
            out,
            device,
        )
        fl = res.flow
        assert res.status == "time_limit" and fl.has_rate, (res.status, fl.note)
        # the error bars are informative: each below 10 % of its rate (else the test could not fail)
        assert fl.q_err_m2_s < 0.1 * fl.q_m2_s, (n, fl.q_m2_s, fl.q_err_m2_s)
        rows[name] = {"particles": n, "fill_height_m": res.config.fill_height_m, "Q_m2_s": fl.q_m2_s,
                      "Q_stderr_m2_s": fl.q_err_m2_s, "window_s": list(fl.window_s),
                      "window_events": fl.window_events, "wall_s": res.wall_s}

    def z(a: str, b: str) -> float:  # (Q_b - Q_a) / combined standard error
        ra, rb = rows[a], rows[b]
        return (rb["Q_m2_s"] - ra["Q_m2_s"]) / math.hypot(ra["Q_stderr_m2_s"], rb["Q_stderr_m2_s"])

    sat, deeper = rows["saturated"], rows["deeper"]
    rise = (deeper["Q_m2_s"] - sat["Q_m2_s"]) / sat["Q_m2_s"]  # the rise from 2400 to 3600 discs, of the rate at 2400
    rise_err = math.hypot(sat["Q_stderr_m2_s"], deeper["Q_stderr_m2_s"]) / sat["Q_m2_s"]
    zs = {"saturated_to_deeper": z("saturated", "deeper"), "below_to_saturated": z("below", "saturated"),
          "rise_saturated_to_deeper": rise, "rise_err": rise_err}
    record("fill_height", {"device": device, "wall_friction": 1.0, "runs": rows, "z": zs})
    assert zs["below_to_saturated"] > 2.0, (rows, zs)  # below saturation the rate rises with the fill
    assert rise_err < 0.04, (rows, zs)  # the errors tell a levelled rate (~+3 %) from walls that carry nothing
    assert rise < 0.14, (rows, zs)  # (~+25 %): the bound midway between them (the docstring)


@pytest.mark.validation
@pytest.mark.skipif(shutil.which("lmp") is None and shutil.which("lmp_serial") is None, reason="needs LAMMPS (lmp)")
def test_the_rate_follows_the_fill_as_in_lammps(tmp_path):
    tool = load_tool("fill_lammps")
    js = tmp_path / "fill_lammps.json"
    assert tool.main(["--n", "600", "2400", "--seeds", "1-6", "--json", str(js)]) == 0
    import json

    doc = json.loads(js.read_text())
    out = {}
    for n in (600, 2400):
        rel = [r["warpdem"]["Q_m2_s"] / r["LAMMPS"]["Q_m2_s"] - 1.0 for r in doc["rows"] if r["n"] == n]
        assert len(rel) == 6
        mean, se = statistics.fmean(rel), statistics.stdev(rel) / math.sqrt(len(rel))
        out[n] = {"mean_rel_diff": mean, "stderr": se,
                  "Q_LAMMPS_m2_s": statistics.fmean(r["LAMMPS"]["Q_m2_s"] for r in doc["rows"] if r["n"] == n),
                  "Q_warpdem_m2_s": statistics.fmean(r["warpdem"]["Q_m2_s"] for r in doc["rows"] if r["n"] == n)}
    record("fill_height_lammps", out)
    for n, o in out.items():
        assert o["stderr"] < 0.05, (n, o)
        assert abs(o["mean_rel_diff"]) < T_STUDENT_95_5DOF * o["stderr"], (n, o)

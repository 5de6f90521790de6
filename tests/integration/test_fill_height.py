"""Fill-height independence of the discharge rate (the hopper issue's check; Beverloo's law has no
fill height in it): the CI silo held at two fill heights by reinjection (``run.reinject``), the
same slot D = 5 d. Each run's steady rate has a batch-means standard error; the two rates must
agree within 2 combined standard errors (a 2-sigma test: a true difference of zero passes it
about 95 % of the time with normal errors, ~92 % with the Student t of 5 batches per rate; a
fill-height effect larger than ~3 sigma fails it).

About 40 s on this 2-core CPU for both runs (marked ``validation``); a few seconds on a GPU."""

from __future__ import annotations

import math

import pytest

from tests.integration.validation_log import gpu_first, record, run_point

#: (particle count, name): 300 discs fill the 0.1 m silo to ~47 mm (2.4 D), 600 to ~94 mm (4.7 D)
FILLS = ((300, "low"), (600, "high"))
T_RUN = 1.6  # [s] of discharge with reinjection per fill


@pytest.mark.validation
def test_fill_height_does_not_change_the_flow_rate(device, tmp_path_factory):
    gpu_first(device)
    rows = []
    for n, name in FILLS:
        out = tmp_path_factory.mktemp(f"fill_{name}")
        res = run_point(
            "configs/hopper2d_ci.toml",
            [f"particles.count={n}", f"run.discharge_max_s={T_RUN}", "run.reinject=true", "run.steady_batches=8"],
            out,
            device,
        )
        fl = res.flow
        assert res.status == "time_limit" and fl.has_rate, (res.status, fl.note)
        rows.append(
            {
                "particles": n,
                "fill_height_m": res.config.fill_height_m,
                "Q_m2_s": fl.q_m2_s,
                "Q_stderr_m2_s": fl.q_err_m2_s,
                "window_s": list(fl.window_s),
                "window_events": fl.window_events,
                "wall_s": res.wall_s,
            }
        )
    (a, b) = rows
    sigma = math.hypot(a["Q_stderr_m2_s"], b["Q_stderr_m2_s"])
    diff = b["Q_m2_s"] - a["Q_m2_s"]
    record("fill_height", {"device": device, "runs": rows, "diff_m2_s": diff, "combined_stderr_m2_s": sigma,
                           "diff_over_sigma": diff / sigma})
    assert abs(diff) < 2 * sigma, (rows, diff / sigma)
    # the error bars are informative: each below 10 % of its rate (else the test could not fail)
    assert a["Q_stderr_m2_s"] < 0.1 * a["Q_m2_s"] and b["Q_stderr_m2_s"] < 0.1 * b["Q_m2_s"]

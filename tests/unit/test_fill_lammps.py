"""tools/fill_lammps.py: the discharge rate from a run's grain counts (the codes themselves are compared by the
tool, docs/results.md). The slope must be the counts' own, in m^2/s, and the window must leave out the start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.unit.tools_module import load_tool

DT = 4e-5  # [s] a step
R = 2e-3  # [m] disc radius


def _counts(rate_per_s: float, start_rate_per_s: float, t_kink_s: float, every: int = 100, steps: int = 15000):
    """[step, grains] rows: grains leave at ``start_rate_per_s`` until ``t_kink_s``, then at ``rate_per_s``
    (floored to whole grains, as a count is)."""
    rows = []
    for s in range(0, steps + 1, every):
        t = s * DT
        left = start_rate_per_s * min(t, t_kink_s) + rate_per_s * max(0.0, t - t_kink_s)
        rows.append([s, 2400 - math.floor(left)])
    return rows


def test_the_rate_is_the_slope_after_the_skip_times_the_disc_area():
    tool = load_tool("fill_lammps")
    q = tool.rate_m2_s(_counts(450.0, 50.0, 0.1), DT, R, skip_s=0.1)
    # whole-grain counts every 4 ms over 0.5 s: the fitted slope is within ~1 grain / 0.5 s of 450 /s
    assert q == pytest.approx(450.0 * math.pi * R * R, rel=5e-3)
    # the slow start left in the window pulls the rate down: the skip matters
    assert tool.rate_m2_s(_counts(450.0, 50.0, 0.1), DT, R, skip_s=0.0) < 0.95 * q


def test_a_window_with_too_few_counts_is_refused():
    tool = load_tool("fill_lammps")
    with pytest.raises(ValueError, match="--skip"):
        tool.rate_m2_s(_counts(450.0, 450.0, 0.0, steps=300), DT, R, skip_s=0.01)


def test_the_summary_is_the_mean_and_its_standard_error():
    tool = load_tool("fill_lammps")
    m, e = tool.summary([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and e == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2)
    assert tool.summary([5.0]) == (5.0, None)


@pytest.mark.parametrize("override, key", [
    ("contact.tangential_damping_ratio=0.2", "contact.tangential_damping_ratio"),
    ("particles.thickness_m=0.5", "particles.thickness_m"),
])
def test_a_silo_that_lammps_input_cannot_express_is_refused_by_name(override, key):
    # compare_lammps' LAMMPS silo has no tangential dashpot and discs of unit length: a config with either
    # would compare different physics, so the set-up stops before it builds anything and names the key
    tool = load_tool("compare_lammps")
    with pytest.raises(SystemExit, match=key):
        tool.flowing_state(str(tool.SEED_CONFIG).replace("hopper2d_seed", "hopper2d_ci"), [override], 0.0)

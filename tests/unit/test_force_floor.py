"""tools/force_floor.py, the ladder the performance notes rest on: its minimal kernels must compute
the same forces whatever the list layout or the way partner terms are summed, or its timings
compare different work (issue 8)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.unit.tools_module import load_tool


def _floor():
    return load_tool("force_floor")


@pytest.mark.parametrize("dim", [2, 3])
def test_ladder_rungs_compute_the_same_forces(device, dim):
    """history (CSR list, partner atomics), history_ell (ELL copy of the list, atomics),
    records_ell (ELL, partner terms stored per slot and summed over reverse rows) and full_ell
    (a full ELL list: each pair evaluated in both rows, no partner writes) each run the
    same calls from the same state: forces and torques agree, to the bit between the CSR and ELL
    rungs on the CPU (same terms in the same order), and to float32 summation rounding (a few
    ulps of the largest contact force, 1e-5 relative here) for the records and full rungs and on
    CUDA."""
    ff = _floor()
    got: dict = {}
    ff.ladder(dim, 2000, device, 1, False, 1.0, False, ("history", "history_ell", "records_ell", "full_ell"),
              capture=got)
    f0, t0 = got["history"]
    assert np.abs(f0).max() > 0 and np.abs(t0).max() > 0, "contacts carry forces and torques"
    for name in ("history_ell", "records_ell", "full_ell"):
        f, t = got[name]
        if name == "history_ell" and device == "cpu":
            np.testing.assert_array_equal(f, f0)
            np.testing.assert_array_equal(t, t0)
        else:
            assert np.abs(f - f0).max() <= 1e-5 * np.abs(f0).max(), name
            assert np.abs(t - t0).max() <= 1e-5 * np.abs(t0).max(), name

"""Beverloo's slot law: the reference value and its scaling."""

from __future__ import annotations

import numpy as np
import pytest

from model.beverloo import C_DEFAULT, K_DEFAULT, beverloo_mass_flow, beverloo_slot


def test_row1_value_from_the_reference_note() -> None:
    assert (C_DEFAULT, K_DEFAULT) == (1.03, 1.5)  # the assumed defaults the docs cite
    # arch-model.md: row 1 gives 6.65e-3 m^2/s (three digits: half a unit of the last one)
    assert beverloo_slot(2.27e-3, 25e-3, 0.35) == pytest.approx(6.65e-3, abs=0.005e-3)


def test_scaling_laws_exact() -> None:
    q = beverloo_slot(2e-3, 20e-3, 0.4)
    # linear in C and (1 - eps), power 3/2 in D - k d, sqrt in g: exact up to float rounding
    assert beverloo_slot(2e-3, 20e-3, 0.4, C=2.06) == pytest.approx(2 * q, rel=1e-15)
    assert beverloo_slot(2e-3, 20e-3, 0.7) == pytest.approx(q * 0.3 / 0.6, rel=1e-15)
    assert beverloo_slot(2e-3, 20e-3, 0.4, g=4 * 9.81) == pytest.approx(2 * q, rel=1e-15)
    q2 = beverloo_slot(2e-3, 20e-3 + 17e-3, 0.4)  # D - kd from 17 mm to 34 mm
    assert q2 == pytest.approx(q * 2**1.5, rel=1e-14)
    assert beverloo_slot(2e-3, 20e-3, 0.4, k=0.0) == pytest.approx(q * (20 / 17) ** 1.5, rel=1e-14)


def test_no_opening_gives_zero_and_arrays_broadcast() -> None:
    assert beverloo_slot(2e-3, 3e-3, 0.4) == 0.0
    D = np.array([2e-3, 3e-3, 10e-3, 20e-3])
    q = beverloo_slot(2e-3, D, 0.4)
    assert q.shape == (4,) and q[0] == 0.0 and q[1] == 0.0 and np.all(q[2:] > 0)
    w = beverloo_mass_flow(2e-3, D, 0.4, 2500.0, 0.1)
    assert np.allclose(w, 2500.0 * 0.1 * q, rtol=1e-15, atol=0)  # W = rho L Q exactly


def test_bad_input_raises() -> None:
    for args in ((-1e-3, 20e-3, 0.4), (2e-3, 0.0, 0.4), (2e-3, 20e-3, 1.0), (2e-3, np.nan, 0.4)):
        with pytest.raises(ValueError):
            beverloo_slot(*args)

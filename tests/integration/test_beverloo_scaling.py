"""2D Beverloo scaling and the arch height against the aperture (``validation``; the GPU runs it:
``tools/gpu/gpu_validation.sh``).

Four flat-bottomed 2D silos with slots D/d = 6, 9, 13 and 19 (d = 4 mm, the CI scene's grains and
contacts), each W = 3 D + 10 d wide and held at a fill of 1.2 W by reinjection, so every point is
a steady state with many batches. Measured per point: the steady rate Q [m^2/s] with its
batch-means standard error, the force-chain and free-fall (acceleration) arch heights with theirs,
and the model's S0 at the measured porosity.

* Beverloo: ``Q = C phi (D - k d)^beta`` fitted (C, k, beta) by weighted least squares
  (``scipy.optimize.curve_fit``, sigma = the standard errors, absolute), with phi = 1 - porosity
  the solid fraction each run measured in its settled bed: Beverloo's law is for the mass rate
  rho_bulk sqrt(g) (D - k d)^beta, and the soft 2D beds differ in packing by up to 4 % between
  points (0.87-0.91), which the exponent would otherwise absorb. 2D theory and DEM give
  beta = 3/2 (Beverloo's slot law, dimensional analysis with a free-fall velocity sqrt(g D)).
  Measured on this CPU: beta = 1.60 +- 0.06 (k = 1.47 +- 0.36) with phi; the fit of the raw Q
  gives 1.71 +- 0.07 (k = 0.99 +- 0.40), recorded beside it as ``fit_raw``.
  Asserted: beta = 1.5 +- 0.15 (the issue's band; with four points and three parameters the fit
  has one degree of freedom, and its own 1-sigma error on beta is reported beside it).
* Arch: the force-chain and acceleration heights grow with D: every step from one D to the next
  rises or falls by less than 2 combined standard errors (monotone within the error bars), and
  over the whole range they rise by more than 2 combined standard errors (they really grow).

The numbers go to ``$WARPDEM_VALIDATION_OUT`` (tests/integration/validation_log.py). One point
(D/d = 6, 1.5 s) takes about 1 minute on this 2-core CPU; the four points with 2 s each take
~10 minutes on CPU and well under that on an H100."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.integration.validation_log import gpu_first, record, run_point

D_OVER_D = (6, 9, 13, 19)
D_GRAIN = 4.0e-3  # [m], configs/hopper2d_ci.toml
PACKING = 0.82  # settled 2D solid fraction used to size the fill (the CI scene's measured porosity ~0.15-0.18)
T_RUN = 2.0  # [s] of steady discharge per point (reinjection)
_CACHE: dict[str, list[dict]] = {}


def point_overrides(ratio: float, t_run: float = T_RUN) -> list[str]:
    """Config overrides of the CI scene for one point D/d = ``ratio``."""
    D = ratio * D_GRAIN
    W = 3 * D + 10 * D_GRAIN
    h = 1.2 * W
    n = int(round(PACKING * W * h / (math.pi * (D_GRAIN / 2) ** 2)))
    return [
        f"geometry.width_m={W}",
        f"geometry.aperture_m={D}",
        f"particles.count={n}",
        "run.reinject=true",
        f"run.discharge_max_s={t_run}",
        "run.steady_skip_start_s=0.3",
        "run.steady_batches=10",
        "run.steady_min_events=50",
        "run.settle_max_s=1.5",
    ]


def sweep(device: str, tmp_path_factory) -> list[dict]:
    """The four runs on ``device`` (once per session)."""
    if device in _CACHE:
        return _CACHE[device]
    rows = []
    for ratio in D_OVER_D:
        out = tmp_path_factory.mktemp(f"beverloo_{ratio}")
        res = run_point("configs/hopper2d_ci.toml", point_overrides(ratio), out, device)
        d = res.to_dict()
        fr, a, m = d["flow_rate"] or {}, d["arch"], d["model"]
        rows.append(
            {
                "D_over_d": ratio,
                "D_m": ratio * D_GRAIN,
                "particles": res.particles,
                "status": res.status,
                "Q_m2_s": fr.get("solid_rate"),
                "Q_stderr_m2_s": (fr.get("stderr") or {}).get("solid_rate"),
                "window_events": fr.get("window_events"),
                "force_chain_height_m": a["force_chain_height_m"],
                "force_chain_height_stderr_m": a["force_chain_height_stderr_m"],
                "accel_height_m": a["accel_height_m"],
                "accel_height_stderr_m": a["accel_height_stderr_m"],
                "model_S0_m": m["S0_m"],
                "Q_beverloo_m2_s": m["Q_beverloo"],
                "porosity": m.get("porosity"),
                "wall_s": res.wall_s,
                "device": res.device,
            }
        )
    _CACHE[device] = rows
    return rows


def fit_beverloo(
    D: np.ndarray, Q: np.ndarray, err: np.ndarray, d: float, phi: np.ndarray | None = None
) -> dict[str, float]:
    """Weighted least-squares fit of Q = C phi (D - k d)^beta (phi = solid fraction per point,
    1 if not given); C in m^(2 - beta)/s."""
    from scipy.optimize import curve_fit

    x = D / d  # fit in grain diameters, Q in units of sqrt(g) d^1.5, for conditioning
    scale = math.sqrt(9.81) * d**1.5 * (1.0 if phi is None else np.asarray(phi, dtype=float))
    y, s = Q / scale, err / scale

    def f(x, c, k, beta):
        return c * np.clip(x - k, 1e-9, None) ** beta

    p, cov = curve_fit(f, x, y, p0=(1.0, 1.5, 1.5), sigma=s, absolute_sigma=True, maxfev=20000)
    e = np.sqrt(np.diag(cov))
    return {"C_over_sqrt_g": float(p[0]), "k": float(p[1]), "beta": float(p[2]), "beta_stderr": float(e[2]),
            "k_stderr": float(e[1])}


def test_fit_recovers_a_synthetic_beverloo_law():
    # the fit itself, on exact Q = 1.1 sqrt(g) d^1.5 (D/d - 1.4)^1.5 with 2 % error bars
    d = D_GRAIN
    D = np.array(D_OVER_D, dtype=float) * d
    Q = 1.1 * math.sqrt(9.81) * d**1.5 * (D / d - 1.4) ** 1.5
    r = fit_beverloo(D, Q, 0.02 * Q, d)
    assert r["beta"] == pytest.approx(1.5, abs=1e-6) and r["k"] == pytest.approx(1.4, abs=1e-5)


@pytest.mark.validation
def test_beverloo_scaling(device, tmp_path_factory):
    gpu_first(device)
    rows = sweep(device, tmp_path_factory)
    ok = [r for r in rows if r["Q_m2_s"] is not None and r["Q_stderr_m2_s"]]
    assert len(ok) == len(D_OVER_D), [(r["D_over_d"], r["status"]) for r in rows]
    D = np.array([r["D_m"] for r in ok])
    Q = np.array([r["Q_m2_s"] for r in ok])
    err = np.array([r["Q_stderr_m2_s"] for r in ok])
    phi = np.array([1.0 - r["porosity"] for r in ok])
    fit = fit_beverloo(D, Q, err, D_GRAIN, phi)
    record("beverloo", {"device": device, "points": rows, "fit": fit, "fit_raw": fit_beverloo(D, Q, err, D_GRAIN)})
    assert 1.35 <= fit["beta"] <= 1.65, fit  # the band, beta = 1.5 +- 0.15


@pytest.mark.validation
def test_arch_vs_d_grows(device, tmp_path_factory):
    gpu_first(device)
    rows = sweep(device, tmp_path_factory)
    table = {}
    for key in ("force_chain_height", "accel_height"):
        h = np.array([np.nan if r[f"{key}_m"] is None else r[f"{key}_m"] for r in rows])
        e = np.array([np.nan if r[f"{key}_stderr_m"] is None else r[f"{key}_stderr_m"] for r in rows])
        table[key] = {"height_m": h.tolist(), "stderr_m": e.tolist()}
    record("arch_vs_d", {"device": device, "D_over_d": list(D_OVER_D), "heights": table,
                         "model_S0_m": [r["model_S0_m"] for r in rows]})
    for key, t in table.items():
        h, e = np.array(t["height_m"]), np.array(t["stderr_m"])
        assert np.all(np.isfinite(h)) and np.all(np.isfinite(e)), (key, t)
        step = np.diff(h)
        sig = np.hypot(e[1:], e[:-1])
        assert np.all(step > -2 * sig), (key, h, e)  # never falls by more than 2 sigma
        assert h[-1] - h[0] > 2 * math.hypot(e[0], e[-1]), (key, h, e)  # and grows over the range

"""``laws.window_possible``, the force pass's pre-test for the kick window of a separated pair (issue 8, change 59):
it may only say "closed" where the window laws give nothing, so the pass's results are unchanged to the bit.

Cases: random separations and v~ differences in 2D and 3D, float32 and float64, dense around the borderline
gap = |dv| dt/2 (relative offsets down to 1e-7, below float32's resolution), with every normal direction, and the
normal along dv (where |vn_d| = |dv| and the margin is all that covers the rounding)."""

import numpy as np
import pytest
import warp as wp

from warpdem.engine.laws import make_laws

_K = {}


def _kernel(dim: int, scalar):
    key = (dim, scalar)
    if key not in _K:
        laws = make_laws(dim, scalar, True, False, False, True, hertz=True)
        vec = laws.vec

        def probe(
            d: wp.array(dtype=vec), dv: wp.array(dtype=vec), rsum: wp.array(dtype=scalar), dt: scalar,
            possible: wp.array(dtype=wp.int32), frac: wp.array(dtype=scalar),
        ):
            k = wp.tid()
            dist = wp.sqrt(wp.dot(d[k], d[k]))
            possible[k] = wp.where(laws.window_possible(dist, rsum[k], dv[k], dt), 1, 0)
            # as the force pass calls the window laws: delta = rsum - dist, vn_d = dv . (d / dist)
            vn_d = wp.dot(dv[k], d[k] / dist)
            frac[k] = laws.window_fraction(rsum[k] - dist, vn_d, dt)

        _K[key] = wp.kernel(probe, module="unique", module_options={"enable_backward": False})
    return _K[key]


def _cases(dim: int, n: int, rng: np.random.Generator, dt: float):
    rsum = rng.uniform(1e-3, 2e-3, n)
    dv = rng.normal(size=(n, dim)) * rng.choice([1e-3, 1e-1, 1.0, 10.0], size=(n, 1))
    w = np.linalg.norm(dv, axis=1) * dt / 2  # the widest window: |dv| dt/2
    kind = rng.integers(0, 3, n)
    rel = np.where(kind == 0, rng.uniform(-3, 3, n), rng.choice([-1, 1], n) * 10.0 ** rng.uniform(-7, -3, n))
    gap = np.maximum(w * (1 + rel), 0.0)
    gap[kind == 2] = w[kind == 2] * (1 + rel[kind == 2])  # (around the borderline)
    u = rng.normal(size=(n, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    along = rng.random(n) < 0.5  # half of them with the normal along +-dv: |vn_d| = |dv|
    u[along] = (dv / np.linalg.norm(dv, axis=1, keepdims=True) * rng.choice([-1, 1], (n, 1)))[along]
    d = u * (rsum + np.abs(gap))[:, None]
    return d, dv, rsum


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_closed_only_where_the_window_is_closed(device, dim, precision):
    scalar = wp.float32 if precision == "float32" else wp.float64
    np_t = np.float32 if precision == "float32" else np.float64
    vt = wp.types.vector(dim, scalar)
    rng = np.random.default_rng(11 + dim)
    dt = 1e-5
    n = 200_000
    d, dv, rsum = (a.astype(np_t) for a in _cases(dim, n, rng, dt))
    possible = wp.zeros(n, dtype=wp.int32, device=device)
    frac = wp.zeros(n, dtype=scalar, device=device)
    wp.launch(_kernel(dim, scalar), dim=n, device=device, inputs=[
        wp.array(d, dtype=vt, device=device), wp.array(dv, dtype=vt, device=device),
        wp.array(rsum, dtype=scalar, device=device), scalar(dt), possible, frac,
    ])
    possible, frac = possible.numpy(), frac.numpy()
    d64, dv64 = d.astype(np.float64), dv.astype(np.float64)
    gap = np.linalg.norm(d64, axis=1) - rsum
    w = np.linalg.norm(dv64, axis=1) * dt / 2  # the widest window, |dv| dt/2
    # the claim: "closed" => no window share (for every case, separated or not)
    assert np.all(frac[possible == 0] == 0.0), int(np.sum(frac[possible == 0] != 0.0))
    # and it is a real pre-test: every pair separated by more than the widest window (plus 1e-3 for the margin,
    # and 4 ulp of rsum for the rounding of the gap at this precision) is closed by it; the borderline cases are
    # there, with both outcomes
    wide = gap > 1.001 * w + 4 * np.finfo(np_t).eps * rsum
    assert wide.sum() > 10_000 and np.all(possible[wide] == 0)
    near = np.abs(gap / np.maximum(w, 1e-300) - 1.0) < 1e-3
    assert np.sum(near & (frac > 0)) > 100 and np.sum(near & (possible == 0)) > 100

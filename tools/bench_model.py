"""Benchmark of the arch model: vectorised cases per second and the scalar call's time.

    python tools/bench_model.py [--n 100000] [--repeat 5] [--closure A] [--json out.json]

Targets (issue 2): >= 1e5 vectorised cases/s and a scalar call < 100 us. The cases are a
physical sweep: d log-uniform in [0.5, 5] mm, D/d uniform in [3, 30], phi in [15, 45] deg,
eps in [0.30, 0.45]. Times are the best of ``--repeat`` runs (wall clock, one process).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from model.arch import predict  # noqa: E402
from model.beverloo import beverloo_slot  # noqa: E402
from model.vectorized import predict_array  # noqa: E402

VECTOR_TARGET = 1e5  # cases/s
SCALAR_TARGET_US = 100.0  # microseconds per call


def cases(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    d = 10 ** rng.uniform(np.log10(0.5e-3), np.log10(5e-3), n)
    D = d * rng.uniform(3.0, 30.0, n)
    phi = rng.uniform(15.0, 45.0, n)
    eps = rng.uniform(0.30, 0.45, n)
    return d, D, phi, eps


def best_time(fn, repeat: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="vectorised cases (default 1e5)")
    ap.add_argument("--repeat", type=int, default=5, help="repeats; the best is reported")
    ap.add_argument("--scalar-calls", type=int, default=2000, help="scalar calls per repeat")
    ap.add_argument("--closure", default="A")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)

    d, D, phi, eps = cases(args.n, args.seed)
    predict_array(d[:100], D[:100], phi[:100], eps[:100], closure=args.closure)  # warm-up
    res_holder = {}

    def vec() -> None:
        res_holder["r"] = predict_array(d, D, phi, eps, closure=args.closure)

    t_vec, t_vec_all = best_time(vec, args.repeat)
    r = res_holder["r"]
    counts = np.bincount(r.status, minlength=8).tolist()
    t_bev, _ = best_time(lambda: beverloo_slot(d, D, eps), args.repeat)

    m = min(args.scalar_calls, args.n)
    row1 = (2.27e-3, 25e-3, 25.3, 0.35)

    def scalar_row1() -> None:
        for _ in range(m):
            predict(*row1, closure=args.closure)

    sd, sD, sphi, seps = (x[:m].tolist() for x in (d, D, phi, eps))

    def scalar_sweep() -> None:
        for i in range(m):
            predict(sd[i], sD[i], sphi[i], seps[i], closure=args.closure)

    t_s1, _ = best_time(scalar_row1, args.repeat)
    t_s2, _ = best_time(scalar_sweep, args.repeat)

    out = {
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
        },
        "closure": args.closure,
        "n_cases": args.n,
        "repeat": args.repeat,
        "vector_seconds_best": t_vec,
        "vector_seconds_all": t_vec_all,
        "vector_cases_per_s": args.n / t_vec,
        "vector_status_counts": counts,
        "beverloo_cases_per_s": args.n / t_bev,
        "scalar_us_row1": t_s1 / m * 1e6,
        "scalar_us_sweep": t_s2 / m * 1e6,
        "targets": {"vector_cases_per_s": VECTOR_TARGET, "scalar_us": SCALAR_TARGET_US},
    }
    out["vector_ok"] = out["vector_cases_per_s"] >= VECTOR_TARGET
    out["scalar_ok"] = max(out["scalar_us_row1"], out["scalar_us_sweep"]) < SCALAR_TARGET_US

    rows = [
        (
            "vectorised predict_array",
            f"{out['vector_cases_per_s']:.3g} cases/s",
            f">= {VECTOR_TARGET:.0e}",
            "ok" if out["vector_ok"] else "MISSED",
        ),
        ("  (1e5 cases, best of repeats)", f"{t_vec * 1e3:.1f} ms", "", ""),
        ("vectorised Beverloo", f"{out['beverloo_cases_per_s']:.3g} cases/s", "", ""),
        (
            "scalar predict, row 1",
            f"{out['scalar_us_row1']:.1f} us",
            f"< {SCALAR_TARGET_US:g} us",
            "ok" if out["scalar_us_row1"] < SCALAR_TARGET_US else "MISSED",
        ),
        (
            "scalar predict, sweep",
            f"{out['scalar_us_sweep']:.1f} us",
            f"< {SCALAR_TARGET_US:g} us",
            "ok" if out["scalar_us_sweep"] < SCALAR_TARGET_US else "MISSED",
        ),
    ]
    w = [max(len(r_[i]) for r_ in rows) for i in range(4)]
    print(
        f"arch model benchmark, closure {args.closure}, {args.n} cases, best of {args.repeat} "
        f"(python {out['machine']['python']}, numpy {out['machine']['numpy']}, "
        f"{out['machine']['cpu_count']} cpus)"
    )
    for r_ in rows:
        print("  ".join(c.ljust(w[i]) for i, c in enumerate(r_)).rstrip())
    print(
        f"status counts of the sweep (OK, NO_OPENING, OPENING_BELOW_D, TOO_FEW, NO_ROOT, S0<=0, "
        f"INVALID, NUMERICAL): {counts}"
    )
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")
    return 0 if (out["vector_ok"] and out["scalar_ok"]) else 1


if __name__ == "__main__":
    sys.exit(main())

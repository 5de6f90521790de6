"""Plot ``warpdem bench --json`` results: particle-steps/s and the fraction of the bandwidth bound against N.

    python3 tools/plot_bench.py docs/gpu_s25/s25_t/*.json docs/gpu_s25/s25_fp/*.json --out bench.png \
        --target 2=5e9 --target 3=2e9

One line per (dimension, force pass, device), N on a log axis; where a case ran more than once (several files,
``--repeat``) the best rate is drawn. ``--target DIM=RATE`` draws issue 8's target for that dimension as a dashed
line. The right panel is ``bound_fraction``: the rate over the bandwidth bound of the bytes the kernels must move
(the bench's own model, ``bytes_per_particle_step``). The flat-cost target (cost per particle-step within 20 % from
1e5 to 1e7) reads off the left panel as a horizontal line; ``--flat`` draws it: for each line, a dotted line at
0.8 of its rate at its largest N, over the N below (a point under it misses the target; :func:`flat_misses`
prints which). With three or more N a line's cost per step is fitted as t(N) = a + b N (:func:`fixed_cost_fit`:
a fixed cost a [s a step] and a cost b [s a particle-step]), and the fixed cost the target allows at the smallest N,
given b, is printed beside a: the gap between them is what no per-particle saving closes.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path


def load(paths: list[str]) -> dict[tuple[int, str, str], dict[int, dict]]:
    """Best row per (dim, force_pass, device) and N over every file (a file: ``{"meta", "results"}``)."""
    best: dict[tuple[int, str, str], dict[int, dict]] = defaultdict(dict)
    for p in paths:
        try:
            data = json.loads(Path(p).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise SystemExit(f"plot_bench: {p}: cannot read a bench JSON ({e})") from None
        rows = data.get("results") if isinstance(data, dict) else None
        if not isinstance(rows, list):
            raise SystemExit(f"plot_bench: {p}: no 'results' list (expected the output of warpdem bench --json)")
        for r in rows:
            key = (int(r["dim"]), str(r.get("force_pass", "?")), str(r["device"]))
            n = int(r["n"])
            if n not in best[key] or r["particle_steps_per_s"] > best[key][n]["particle_steps_per_s"]:
                best[key][n] = r
    return best


def parse_targets(items: list[str]) -> dict[int, float]:
    out = {}
    for it in items:
        dim, sep, val = it.partition("=")
        try:
            d, v = int(dim), float(val)
            if not sep or d not in (2, 3) or not v > 0:
                raise ValueError
        except ValueError:
            raise SystemExit(f"plot_bench: --target {it!r}: expected DIM=RATE with DIM 2 or 3 and RATE > 0") from None
        out[d] = v
    return out


#: the flat-cost target: a cost per particle-step within 20 % of the largest N's, i.e. a rate at least 0.8 of it
FLAT = 0.8


def flat_misses(best: dict[tuple[int, str, str], dict[int, dict]]) -> list[tuple[tuple[int, str, str], int, float]]:
    """The (line, N, rate over the line's rate at its largest N) of each point under :data:`FLAT`."""
    out = []
    for key, by_n in sorted(best.items()):
        top = by_n[max(by_n)]["particle_steps_per_s"]
        out += [(key, n, r["particle_steps_per_s"] / top) for n, r in sorted(by_n.items())
                if r["particle_steps_per_s"] < FLAT * top]
    return out


def fixed_cost_fit(by_n: dict[int, dict]) -> tuple[float, float, float] | None:
    """Fit a line's cost per step t(N) = N / rate = a + b N (least squares on the relative residuals, so each N
    counts alike) and return ``(a, b, a_max)``: the fixed cost a [s a step], the cost b [s a particle-step], and
    the largest fixed cost with which the smallest N N0 still runs at :data:`FLAT` of the largest N1's rate given b:
    N0 / (a + b N0) >= FLAT N1 / (a + b N1)  <=>  a <= (1 - FLAT) b N0 N1 / (FLAT N1 - N0).
    None for fewer than three N (two points fit any line exactly) or where N0 >= FLAT N1 (any a will do)."""
    import numpy as np

    if len(by_n) < 3:
        return None
    n = np.array(sorted(by_n), dtype=float)
    t = n / np.array([by_n[int(k)]["particle_steps_per_s"] for k in n])
    w = 1.0 / t  # (relative residuals: (a + b N - t) / t)
    (a, b), *_ = np.linalg.lstsq(np.stack([w, n * w], axis=1), np.ones_like(t), rcond=None)
    n0, n1 = n[0], n[-1]
    if n0 >= FLAT * n1:
        return None
    return float(a), float(b), float((1.0 - FLAT) * b * n0 * n1 / (FLAT * n1 - n0))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("files", nargs="+", help="warpdem bench --json outputs")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--target", action="append", default=[], metavar="DIM=RATE",
                   help="a target rate [particle-steps/s] for one dimension, drawn dashed (repeatable)")
    p.add_argument("--title", default="warpdem bench")
    p.add_argument("--flat", action="store_true",
                   help="draw the flat-cost target per line (0.8 x its rate at its largest N), name the points under")
    a = p.parse_args(argv)
    best = load(a.files)
    targets = parse_targets(a.target)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = {2: "tab:blue", 3: "tab:red"}
    marks = ["o", "s", "^", "v", "D", "P"]
    passes = sorted({k[1] for k in best})
    for (dim, fp, dev), by_n in sorted(best.items()):
        ns = sorted(by_n)
        rate = [by_n[n]["particle_steps_per_s"] for n in ns]
        frac = [100.0 * by_n[n]["bound_fraction"] for n in ns]
        style = {"color": colors.get(dim, "k"), "marker": marks[passes.index(fp) % len(marks)],
                 "label": f"{dim}D {fp} ({dev})"}
        ax.plot(ns, rate, **style)
        bx.plot(ns, frac, **style)
        if a.flat and len(ns) > 1:
            ax.plot([ns[0], ns[-1]], [FLAT * rate[-1]] * 2, color=style["color"], ls=":", lw=1,
                    label=f"{dim}D {fp}: {FLAT:g} x its N = {ns[-1]:.0e} rate")
    for dim, val in sorted(targets.items()):
        ax.axhline(val, color=colors.get(dim, "k"), ls="--", lw=1, label=f"{dim}D target {val:.3g}")
    ax.set(xscale="log", yscale="log", xlabel="particles N", ylabel="particle-steps / s", title=a.title)
    bx.set(xscale="log", xlabel="particles N", ylabel="% of the bandwidth bound", title="fraction of the bound")
    for x in (ax, bx):
        x.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out} ({sum(len(v) for v in best.values())} points, {len(best)} lines)")
    if a.flat:
        for (dim, fp, dev), n, ratio in flat_misses(best):
            print(f"flat cost: {dim}D {fp} ({dev}) at N = {n:.0e} runs at {ratio:.3f} of its largest N's rate "
                  f"(target >= {FLAT:g})")
        for (dim, fp, dev), by_n in sorted(best.items()):
            fit = fixed_cost_fit(by_n)
            if fit is not None:
                fa, fb, fmax = fit
                print(f"flat cost: {dim}D {fp} ({dev}) fits t(N) = {fa * 1e6:.1f} us + {fb * 1e9:.3f} ns x N a step; "
                      f"the target at N = {min(by_n):.0e} allows a fixed cost up to {fmax * 1e6:.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())

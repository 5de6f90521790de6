"""``warpdem sweep-report DIR``: plots and a Markdown page from a sweep's combined table.

Runs are grouped by (D/d, mu) (D/d = ``model.D_m / model.d_m`` rounded to 4 significant
digits, mu = tan ``model.friction_angle_deg`` rounded to 6): the repeats of one point. Per group
the DEM values are the mean over the runs that have them, with the standard error of that mean
across runs (std / sqrt(n), n >= 2) or, for a single run, the run's own batch-means standard
error; model values are the mean over the runs (they differ only through the measured porosity).

Figures (matplotlib, Agg), written into DIR:

1. ``flow_rate.png``: flow rate Q [m^2/s] vs D/d, one panel per friction: DEM with error bars,
   the arch model's Eq. 5 and Eq. 6 (closure A) and Beverloo (C = 1.03, k = 1.5).
2. ``arch_height.png``: arch height over aperture S/D vs D/d per friction: the DEM's three
   measured heights (force-chain arch, free-fall acceleration height, velocity minimum) against
   the model's S0/D.
3. ``model_error.png``: relative error (Q_pred - Q_DEM) / Q_DEM of Eq. 5, Eq. 6 and Beverloo
   over the (D/d, mu) plane.

``report.md`` lists the runs by status, the per-point table and the errors' mean and spread.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from warpdem.sweep.execute import read_json
from warpdem.sweep.table import finite, read_table

__all__ = ["aggregate", "render_report", "mean_se"]

HEIGHTS = (
    ("arch.force_chain_height_m", "arch.force_chain_height_stderr_m", "force-chain arch", "o"),
    ("arch.accel_height_m", "arch.accel_height_stderr_m", "free-fall (acceleration) height", "s"),
    ("arch.velocity_min_height_m", "arch.velocity_min_height_stderr_m", "velocity minimum", "^"),
)
PREDICTIONS = (
    ("model.Q_eq5_m2_s", "arch model Eq. 5", "-"),
    ("model.Q_eq6_m2_s", "arch model Eq. 6", "--"),
    ("model.Q_beverloo_m2_s", "Beverloo", ":"),
)


def _sig(x: float, n: int) -> float:
    return float(f"{x:.{n}g}")


def mean_se(values: list[float], own_se: list[float | None]) -> tuple[float | None, float | None]:
    """Mean and its standard error: std(ddof=1)/sqrt(n) over n >= 2 values; for one value its
    own standard error (``own_se``); (None, None) for none."""
    n = len(values)
    if n == 0:
        return None, None
    m = math.fsum(values) / n
    if n == 1:
        return m, own_se[0] if own_se and finite(own_se[0]) else None
    var = math.fsum((v - m) ** 2 for v in values) / (n - 1)
    return m, math.sqrt(var / n)


def _mean(values: list[Any]) -> float | None:
    vals = [v for v in values if finite(v)]
    return math.fsum(vals) / len(vals) if vals else None


def aggregate(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per-(D/d, mu) groups of the runs that reached the analysis (see module doc), sorted by
    mu, then D/d. Keys: D_over_d, mu, D_m, runs, statuses, q / q_se [m^2/s], the model rates,
    S0_m, each height's mean and se [m], and n_q (runs with a flow rate)."""
    groups: dict[tuple[float, float], list[dict[str, Any]]] = {}
    for r in rows:
        if not (finite(r.get("D_over_d")) and finite(r.get("model.friction_angle_deg"))):
            continue
        mu = _sig(math.tan(math.radians(r["model.friction_angle_deg"])), 6)
        groups.setdefault((_sig(r["D_over_d"], 4), mu), []).append(r)
    out = []
    for (dd, mu), rs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        g: dict[str, Any] = {"D_over_d": dd, "mu": mu, "runs": len(rs), "D_m": _mean([r["model.D_m"] for r in rs])}
        g["statuses"] = dict(Counter(r["status"] for r in rs))
        with_q = [r for r in rs if finite(r.get("flow.q_m2_s"))]
        g["n_q"] = len(with_q)
        g["q"], g["q_se"] = mean_se([r["flow.q_m2_s"] for r in with_q], [r.get("flow.q_err_m2_s") for r in with_q])
        for key, _, _ in PREDICTIONS:
            g[key] = _mean([r.get(key) for r in rs])
        g["model.S0_m"] = _mean([r.get("model.S0_m") for r in rs])
        g["model.porosity"] = _mean([r.get("model.porosity") for r in rs])
        for key, err, _, _ in HEIGHTS:
            have = [r for r in rs if finite(r.get(key))]
            g[key], g[err] = mean_se([r[key] for r in have], [r.get(err) for r in have])
        out.append(g)
    return out


def _rel(pred: float | None, dem: float | None) -> float | None:
    return (pred - dem) / dem if finite(pred) and finite(dem) and dem != 0 else None


def _panels(n: int):
    import matplotlib.pyplot as plt

    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False, sharex=True, sharey=True)
    flat = [a for row in axes for a in row]
    for a in flat[n:]:
        a.set_visible(False)
    return fig, flat[:n]


def _by_mu(groups: list[dict[str, Any]]) -> dict[float, list[dict[str, Any]]]:
    out: dict[float, list[dict[str, Any]]] = {}
    for g in groups:
        out.setdefault(g["mu"], []).append(g)
    return out


def _plot_flow(groups, path: Path) -> None:
    import matplotlib.pyplot as plt

    by_mu = _by_mu(groups)
    fig, axes = _panels(len(by_mu))
    for ax, (mu, gs) in zip(axes, by_mu.items(), strict=True):
        x = [g["D_over_d"] for g in gs]
        dem = [(g["D_over_d"], g["q"], g["q_se"] or 0.0) for g in gs if finite(g["q"])]
        if dem:
            ax.errorbar(*zip(*dem, strict=True), fmt="ko", ms=4, capsize=3, label="DEM (mean ± se over seeds)")
        for key, label, ls in PREDICTIONS:
            ys = [g[key] if finite(g[key]) else math.nan for g in gs]
            ax.plot(x, ys, ls, marker=".", label=label)
        ax.set_title(f"μ = {mu:g}")
        ax.set_xlabel("D / d")
        ax.set_ylabel("Q [m²/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("flow rate vs aperture: DEM, arch model, Beverloo")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_heights(groups, path: Path) -> None:
    import matplotlib.pyplot as plt

    by_mu = _by_mu(groups)
    fig, axes = _panels(len(by_mu))
    for ax, (mu, gs) in zip(axes, by_mu.items(), strict=True):
        for key, err, label, marker in HEIGHTS:
            pts = [
                (g["D_over_d"], g[key] / g["D_m"], (g[err] or 0.0) / g["D_m"])
                for g in gs
                if finite(g[key]) and finite(g["D_m"])
            ]
            if pts:
                ax.errorbar(*zip(*pts, strict=True), fmt=marker, ms=4, capsize=3, label=f"DEM {label}")
        s0 = [(g["D_over_d"], g["model.S0_m"] / g["D_m"]) for g in gs if finite(g["model.S0_m"]) and finite(g["D_m"])]
        if s0:
            ax.plot(*zip(*s0, strict=True), "k-", label="arch model S0 (closure A)")
        ax.set_title(f"μ = {mu:g}")
        ax.set_xlabel("D / d")
        ax.set_ylabel("S / D")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("arch height over the aperture: DEM's measured heights vs the model's S0")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_errors(groups, path: Path) -> None:
    """A heat map on the (D/d, mu) grid when the points fill at least half of it, else a scatter."""
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import TwoSlopeNorm

    errs = {key: {(g["D_over_d"], g["mu"]): _rel(g[key], g["q"]) for g in groups} for key, _, _ in PREDICTIONS}
    vals = [abs(e) for v in errs.values() for e in v.values() if e is not None]
    lim = max(vals) if vals else 1.0
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-lim, vmax=lim)
    xs = sorted({g["D_over_d"] for g in groups})
    ys = sorted({g["mu"] for g in groups})
    full_grid = len(groups) >= 0.5 * len(xs) * len(ys)  # a grid, perhaps with holes (blank cells)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.9), sharey=True)
    im = None
    for ax, (key, label, _) in zip(axes, PREDICTIONS, strict=True):
        e = errs[key]
        if full_grid:
            z = np.array([[e.get((x, y)) if e.get((x, y)) is not None else np.nan for x in xs] for y in ys])
            im = ax.imshow(z, cmap="RdBu_r", norm=norm, origin="lower", aspect="auto")
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
            cells = [(i, j, z[j, i]) for i in range(len(xs)) for j in range(len(ys)) if np.isfinite(z[j, i])]
        else:
            pts = [(x, y, v) for (x, y), v in e.items() if v is not None]
            if pts:
                px, py, pc = zip(*pts, strict=True)
                im = ax.scatter(px, py, c=pc, cmap="RdBu_r", norm=norm, s=200, marker="s", edgecolors="k")
            ax.margins(0.1)
            cells = pts
        if len(cells) <= 80:
            for x, y, v in cells:
                ink = "w" if abs(v) > 0.6 * lim else "k"
                ax.annotate(f"{100 * v:+.0f}%", (x, y), ha="center", va="center", fontsize=7, color=ink)
        ax.set_title(label)
        ax.set_xlabel("D / d")
    axes[0].set_ylabel("μ (grain friction)")
    if im is not None:
        fig.colorbar(im, ax=list(axes), label="(Q_pred − Q_DEM) / Q_DEM")
    fig.suptitle("prediction error against the DEM flow rate")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _fmt(v: Any, scale: float = 1.0, spec: str = ".3g") -> str:
    return format(v * scale, spec) if finite(v) else "-"


def _markdown(rows, groups, name: str, images: dict[str, str]) -> str:
    statuses = Counter(r.get("status") for r in rows)
    devices = Counter(r.get("device") for r in rows if r.get("device"))
    wall = math.fsum(r["wall_s"] for r in rows if finite(r.get("wall_s")))
    lines = [
        f"# Sweep `{name}`: DEM vs the free-fall arch model and Beverloo",
        "",
        f"{len(rows)} runs: "
        + ", ".join(f"{n} {s}" for s, n in sorted(statuses.items(), key=str))
        + "; devices "
        + (", ".join(f"{d} ({n})" for d, n in devices.items()) or "-")
        + f"; {wall:.0f} s of run wall time in all. {len(groups)} points (D/d, μ).",
        "",
        "DEM values: mean over the seeds with a result ± standard error of that mean (one seed: the",
        "run's batch-means error). Model and Beverloo at each run's measured bed porosity (mean over",
        "seeds). Errors: (Q_pred − Q_DEM) / Q_DEM.",
        "",
        "| D/d | μ | runs (status) | porosity | Q DEM [1e-3 m²/s] | Eq. 5 | Eq. 6 | Beverloo "
        "| err Eq. 5 | err Eq. 6 | err Bev. | S_arch/D DEM | S_ff/D DEM | S_vmin/D DEM | S0/D model |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in groups:
        st = ", ".join(f"{n} {s}" for s, n in sorted(g["statuses"].items()))
        q = f"{_fmt(g['q'], 1e3)} ± {_fmt(g['q_se'], 1e3, '.2g')}" if finite(g["q"]) else "-"
        preds = [_fmt(g[k], 1e3) for k, _, _ in PREDICTIONS]
        errs = [
            _fmt(_rel(g[k], g["q"]), 100, "+.1f") + ("%" if finite(_rel(g[k], g["q"])) else "") for k, *_ in PREDICTIONS
        ]
        hs = []
        for key, err, _, _ in HEIGHTS:
            if finite(g[key]) and finite(g["D_m"]):
                hs.append(f"{g[key] / g['D_m']:.3f} ± {_fmt((g[err] or 0.0) / g['D_m'], 1, '.2f')}")
            else:
                hs.append("-")
        s0 = _fmt(g["model.S0_m"] / g["D_m"], 1, ".3f") if finite(g["model.S0_m"]) and finite(g["D_m"]) else "-"
        lines.append(
            f"| {g['D_over_d']:g} | {g['mu']:g} | {g['runs']} ({st}) | {_fmt(g['model.porosity'])} | {q} | "
            + " | ".join(preds)
            + " | "
            + " | ".join(errs)
            + " | "
            + " | ".join(hs)
            + f" | {s0} |"
        )
    lines += ["", "## Model error over the sweep", ""]
    lines.append("| prediction | points | mean error | mean abs. error | min | max |")
    lines.append("|---|---|---|---|---|---|")
    for key, label, _ in PREDICTIONS:
        e = [x for x in (_rel(g[key], g["q"]) for g in groups) if x is not None]
        if e:
            lines.append(
                f"| {label} | {len(e)} | {100 * math.fsum(e) / len(e):+.1f}% | "
                f"{100 * math.fsum(map(abs, e)) / len(e):.1f}% | {100 * min(e):+.1f}% | {100 * max(e):+.1f}% |"
            )
        else:
            lines.append(f"| {label} | 0 | - | - | - | - |")
    failed = [r for r in rows if r.get("status") not in ("drained", "clogged", "time_limit")]
    if failed:
        lines += ["", "## Runs without a result", ""]
        lines += [f"- `{r['point']}`: {r.get('status')}: {r.get('error') or ''}" for r in failed]
    lines += ["", "## Figures", ""]
    lines += [f"![{title}]({fname})" for title, fname in images.items()]
    return "\n".join(lines) + "\n"


def render_report(out_dir: str | Path, *, name: str | None = None) -> dict[str, Path]:
    """Render the three figures and ``report.md`` into ``out_dir`` from its ``sweep.csv``."""
    import matplotlib

    matplotlib.use("Agg")
    out = Path(out_dir)
    rows = read_table(out / "sweep.csv")
    groups = aggregate(rows)
    paths: dict[str, Path] = {}
    images: dict[str, str] = {}
    if groups:
        for key, fname, title, fn in (
            ("flow", "flow_rate.png", "flow rate vs D/d", _plot_flow),
            ("heights", "arch_height.png", "arch height S/D vs D/d", _plot_heights),
            ("errors", "model_error.png", "model error over (D/d, mu)", _plot_errors),
        ):
            fn(groups, out / fname)
            paths[key] = out / fname
            images[title] = fname
    md = out / "report.md"
    if name is None:
        meta = read_json(out / "sweep.json")
        name = meta.get("name") if isinstance(meta, dict) else None
    md.write_text(_markdown(rows, groups, name or out.name, images))
    paths["markdown"] = md
    return paths


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep-report", help="plots and a Markdown page from a sweep's table", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("dir", help="the sweep directory (holding sweep.csv)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    out = Path(args.dir)
    if not (out / "sweep.csv").is_file():
        print(f"warpdem sweep-report: {out / 'sweep.csv'}: no sweep table (run warpdem sweep first)", file=sys.stderr)
        return 2
    paths = render_report(out)
    for k, v in paths.items():
        print(f"{k}: {v}")
    return 0

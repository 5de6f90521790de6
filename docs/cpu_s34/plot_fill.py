"""The CI silo's rate against its fill at three wall frictions (session 34, docs/results.md), with the LAMMPS
cross-check: docs/img/fill_height_s34.png.

    python3 docs/cpu_s34/plot_fill.py
"""

import glob
import json
import math
import os
import statistics

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..", "..")


def series() -> dict[str, list[tuple[float, float, float]]]:
    """{label: [(H [m], mean Q [m^2/s], standard error)]} of the 0.1 m silo's runs that reached the time limit."""
    by: dict[tuple[str, float], list[float]] = {}
    files = glob.glob(os.path.join(HERE, "fc_*.json")) + [os.path.join(ROOT, "docs", "cpu_s33", "ab_removal.json")]
    for f in files:
        doc = json.load(open(f))
        for r in doc["runs"] if isinstance(doc, dict) else doc:  # (session 33's A/B: both modes, as in its table)
            sets = r.get("sets", [])
            if r.get("poly") or any(s.startswith("geometry.") for s in sets) or r["status"] != "time_limit":
                continue
            mu = next((s.split("=")[1] for s in sets if s.startswith("contact.wall.friction")), "0.5")
            h = r.get("fill_height_m") or float(r["n"]) * math.pi * 0.002**2 / (0.8 * 0.1)
            by.setdefault((mu, round(h, 4)), []).append(r["Q_m2_s"])
    out: dict[str, list[tuple[float, float, float]]] = {}
    for (mu, h), q in sorted(by.items()):
        se = statistics.stdev(q) / math.sqrt(len(q)) if len(q) > 1 else 0.0
        out.setdefault(mu, []).append((h, statistics.fmean(q), se))
    return out


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for mu, pts in series().items():
        h, q, e = zip(*pts, strict=True)
        ax.errorbar(h, [x * 1e3 for x in q], yerr=[x * 1e3 for x in e], marker="o", capsize=3,
                    label=f"warpdem, reinjected, wall friction {mu}")
    lam = json.load(open(os.path.join(HERE, "fill_lammps.json")))
    for code, m in (("LAMMPS", "s"), ("warpdem", "^")):
        pts = []
        for n in sorted({r["n"] for r in lam["rows"]}):
            q = [r[code]["Q_m2_s"] for r in lam["rows"] if r["n"] == n]
            se = statistics.stdev(q) / math.sqrt(len(q))
            pts.append((n * math.pi * 0.002**2 / (0.8 * 0.1), statistics.fmean(q), se))
        h, q, e = zip(*pts, strict=True)
        ax.errorbar(h, [x * 1e3 for x in q], yerr=[x * 1e3 for x in e], marker=m, ls="none", capsize=3, ms=8,
                    mfc="none", label=f"{code}, same beds, 0.6 s draining (wall friction 0.5)")
    ax.set_xlabel("fill height H above the floor [m]")
    ax.set_ylabel("discharge rate Q [1e-3 m$^2$/s]")
    ax.set_title("CI silo (W = 0.1 m, D = 5 d): the rate follows the floor pressure", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = os.path.join(ROOT, "docs", "img", "fill_height_s34.png")
    fig.savefig(out, dpi=120)
    print("wrote", os.path.normpath(out))


if __name__ == "__main__":
    main()

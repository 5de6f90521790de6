"""The step benchmark on several source trees, interleaved in one process tree: which commit made it slower?

Two steps, because the GPU machine gets a copy of the working tree without ``.git``:

    python3 tools/ab_trees.py prepare 1a768f9 540c345          # here: _ab/<commit>/warpdem (git archive)
    python3 tools/ab_trees.py run --rounds 2 -- --device cuda:0 --dim 2 --n 1000000 --steps 400

``prepare`` writes each commit's ``warpdem/`` into ``_ab/<commit>/`` (untracked and not ignored, so it
travels with the working tree to the device machine; remove it with ``rm -r _ab`` when done). ``run``
runs ``python3 -m warpdem bench <args> --json`` in every prepared tree and in this one ("this"), one
after another, for ``--rounds`` rounds (A B C A B C ...: the machine's drift falls on every tree
alike), each in a fresh process whose ``PYTHONPATH`` starts with that tree (``PYTHONPATH`` entries
already set, e.g. the GPU machine's warp, follow it). It prints one row per tree and case with the
best and the median rate over the rounds, and writes them with every run's rows to ``--json``.
Environment variables given with ``--env NAME=VALUE`` apply to every run (e.g. WARPDEM_PACKED_ACC=0).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
AB = ROOT / "_ab"


def prepare(commits: list[str]) -> None:
    for c in commits:
        dest = AB / c
        if dest.exists():
            raise SystemExit(f"ab_trees: {dest} exists (remove it first)")
        dest.mkdir(parents=True)
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", c, "warpdem"], capture_output=True, check=False)
        if arch.returncode != 0:
            dest.rmdir()
            raise SystemExit(f"ab_trees: git archive {c} failed: {arch.stderr.decode()[-500:]}")
        subprocess.run(["tar", "-x", "-C", str(dest)], input=arch.stdout, check=True)
        print(f"prepared {dest}")


def one(tree: Path, bench_args: list[str], env: dict[str, str]) -> list[dict]:
    """The bench's JSON rows of one run in ``tree`` (its warpdem first on the path)."""
    with tempfile.TemporaryDirectory(prefix="ab_") as tmp:
        out = Path(tmp) / "bench.json"
        path = os.pathsep.join([str(tree)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
        e = dict(os.environ, **env, PYTHONPATH=path)
        p = subprocess.run([sys.executable, "-m", "warpdem", "bench", *bench_args, "--json", str(out)],
                           cwd=tree, env=e, capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"ab_trees: the bench failed in {tree}:\n{p.stderr[-2000:]}")
        return json.loads(out.read_text())["results"]


def run(args: argparse.Namespace) -> int:
    trees = sorted(d for d in AB.iterdir() if (d / "warpdem").is_dir()) if AB.is_dir() else []
    if not trees:
        raise SystemExit("ab_trees: no prepared tree under _ab/ (run 'prepare' first)")
    if args.trees:
        missing = sorted(set(args.trees) - {d.name for d in trees})
        if missing:
            have = " ".join(d.name for d in trees)
            raise SystemExit(f"ab_trees: --trees {' '.join(missing)}: not prepared (have: {have})")
        trees = [d for d in trees if d.name in args.trees]
    named = [(d.name, d) for d in trees] + [("this", ROOT)]
    env = {}
    for item in args.env:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise SystemExit(f"ab_trees: --env wants NAME=VALUE, got {item!r}")
        env[name] = value
    runs = []
    for r in range(args.rounds):
        for name, tree in named:
            for row in one(tree, args.bench, env):
                runs.append({"tree": name, "round": r, **row})
                print(f"round {r} {name:>10s} dim {row['dim']} n {row['n']:>9d} {row['particle_steps_per_s']:.4g}",
                      flush=True)
    print(f"\n{'tree':>10s} {'dim':>3s} {'n':>9s} {'best p-steps/s':>15s} {'median':>10s} {'vs this (median)':>17s}")
    summary = []
    cases = sorted({(x["dim"], x["n"]) for x in runs})
    for dim, n in cases:
        med = {name: statistics.median(x["particle_steps_per_s"] for x in runs
                                        if x["tree"] == name and (x["dim"], x["n"]) == (dim, n)) for name, _ in named}
        for name, _ in named:
            rates = [x["particle_steps_per_s"] for x in runs if x["tree"] == name and (x["dim"], x["n"]) == (dim, n)]
            row = {"tree": name, "dim": dim, "n": n, "best": max(rates), "median": med[name],
                   "over_this": med[name] / med["this"]}
            summary.append(row)
            print(f"{name:>10s} {dim:>3d} {n:>9d} {row['best']:>15.4g} {row['median']:>10.4g} "
                  f"{row['over_this']:>17.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"bench_args": args.bench, "env": env, "summary": summary,
                                               "runs": runs}, indent=2))
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prepare", help="write each commit's warpdem/ into _ab/<commit>/")
    p.add_argument("commits", nargs="+")
    r = sub.add_parser("run", help="the bench in every prepared tree and this one, interleaved")
    r.add_argument("--rounds", type=int, default=2)
    r.add_argument("--env", action="append", default=[], help="NAME=VALUE for every run (repeatable)")
    r.add_argument("--json", help="write the summary and every run's rows here")
    r.add_argument("--trees", nargs="+", metavar="COMMIT", help="only these prepared trees (default: all of _ab/)")
    r.add_argument("bench", nargs=argparse.REMAINDER, help="after --: the arguments of 'warpdem bench'")
    a = ap.parse_args(argv)
    if a.cmd == "prepare":
        prepare(a.commits)
        return 0
    if a.bench[:1] == ["--"]:
        a.bench = a.bench[1:]
    if a.rounds < 1:
        raise SystemExit(f"ab_trees: --rounds must be >= 1, got {a.rounds}")
    return run(a)


if __name__ == "__main__":
    sys.exit(main())

"""warpdem vs LAMMPS on the CPU, side by side in one run, on the same 2D granular packing.

Both codes get the same discs (d = 2.27 mm, rho = 2580 kg/m^3, mass per unit thickness
pi r^2 rho, disc inertia), the same Hookean contact with tangential history (kn = kt = 1e5
N/m, normal viscous damping ratio zeta = 0.1, no tangential dashpot, mu = 0.5), the same
floor wall with the same law, gravity, periodic x, the same time step and skin, and the same
number of steps from the same dense lattice (the settled-bed benchmark of ``warpdem bench``).
LAMMPS: Debian's ``lmp`` (``apt-get install lammps``), ``pair_style gran/hooke/history``,
``fix wall/gran``, ``fix nve/sphere disc``, ``fix enforce2d``, one MPI rank, one thread.
warpdem: the CPU backend (one thread: Warp's CPU kernels are serial loops).

LAMMPS' gamma_n is per unit effective mass (F = m_eff gamma_n v_n), so
gamma_n = 2 zeta sqrt(kn / m_eff), with m_eff = m/2 between equal discs and m at the wall.

    python tools/compare_lammps.py --n 10000 --steps 2000 [--threads 1 2] [--lammps-ranks 1 2] [--json out.json]

warpdem's ``--threads`` (``numerics.cpu_threads``) splits the force pass over threads; LAMMPS'
``--lammps-ranks`` runs ``mpirun -np R lmp``. Every rate is also given over LAMMPS on one rank.

This compares the step on a settled bed, not the whole hopper discharge (the slot and gate
walls of the hopper have no one-line LAMMPS equivalent); state that when quoting it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

D = 2.27e-3
RHO = 2580.0
KN = KT = 1e5
ZETA = 0.1
MU = 0.5


def lammps_input(pos: np.ndarray, lo, hi, dt: float, steps: int, skin: float, workdir: str) -> str:
    r = D / 2
    m = RHO * math.pi * r * r
    gn_pair = 2 * ZETA * math.sqrt(KN / (m / 2))
    gn_wall = 2 * ZETA * math.sqrt(KN / m)
    data = os.path.join(workdir, "data.lmp")
    with open(data, "w") as fh:
        fh.write("warpdem comparison packing\n\n")
        fh.write(f"{len(pos)} atoms\n1 atom types\n\n")
        fh.write(f"{lo[0]:.17g} {hi[0]:.17g} xlo xhi\n{lo[1]:.17g} {hi[1]:.17g} ylo yhi\n-0.5 0.5 zlo zhi\n\n")
        fh.write("Atoms # sphere\n\n")
        for k, (x, y) in enumerate(pos, 1):
            fh.write(f"{k} 1 {D:.17g} {RHO:.17g} {x:.17g} {y:.17g} 0.0\n")
    return f"""units si
dimension 2
boundary p f p
atom_style sphere
atom_modify map array
comm_modify vel yes
read_data {data}
set type 1 density/disc {RHO}
velocity all set 0.0 0.0 0.0
pair_style gran/hooke/history {KN} {KT} {gn_pair:.17g} 0.0 {MU} 0
pair_coeff * *
fix integ all nve/sphere disc
fix grav all gravity 9.81 vector 0 -1 0
fix floor all wall/gran hooke/history {KN} {KT} {gn_wall:.17g} 0.0 {MU} 0 yplane 0.0 NULL
fix twod all enforce2d
neighbor {skin:.17g} bin
neigh_modify delay 0 every 1 check yes
timestep {dt:.17g}
thermo 1000
run {steps}
"""


def run_lammps(pos, lo, hi, dt, steps, skin, ranks: int = 1) -> dict:
    exe = shutil.which("lmp") or shutil.which("lmp_serial")
    if exe is None:
        raise SystemExit("LAMMPS not found: apt-get install lammps (provides lmp)")
    with tempfile.TemporaryDirectory() as wd:
        inp = os.path.join(wd, "in.lmp")
        with open(inp, "w") as fh:
            fh.write(lammps_input(pos, lo, hi, dt, steps, skin, wd))
        env = dict(os.environ, OMP_NUM_THREADS="1")
        t0 = time.perf_counter()
        cmd = [exe, "-in", inp, "-log", "none", "-echo", "none"]
        if ranks > 1:  # MPI domain decomposition (Debian's lmp is built with MPI)
            mpirun = shutil.which("mpirun")
            if mpirun is None:
                raise SystemExit("--lammps-ranks > 1 needs mpirun")
            cmd = [mpirun, "--allow-run-as-root", "--oversubscribe", "-np", str(ranks), *cmd]
        out = subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            env=env,
            cwd=wd,
            check=False,
        )
        wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"LAMMPS failed:\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    m = re.search(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", out.stdout)
    if not m:
        raise SystemExit(f"could not parse LAMMPS output:\n{out.stdout[-2000:]}")
    loop = float(m.group(1))
    n = int(m.group(4))
    ver = re.search(r"LAMMPS \((.*?)\)", out.stdout)
    return {
        "code": "LAMMPS",
        "label": f"LAMMPS {ranks} rank{'s' if ranks > 1 else ''}",
        "ranks": ranks,
        "version": ver.group(1) if ver else "?",
        "n": n,
        "steps": steps,
        "loop_s": loop,
        "process_wall_s": wall,
        "particle_steps_per_s": n * steps / loop,
    }


def run_warpdem(pos, lo, hi, dt, steps, skin, precision: str, threads: int = 1, force_pass: str | None = None) -> dict:
    import warp as wp

    from warpdem.engine import LinearContact, Scene, Simulation
    from warpdem.walls import Domain, Segment

    wp.config.log_level = wp.LOG_WARNING
    n = len(pos)
    scene = Scene(
        dim=2,
        radius=np.full(n, D / 2),
        density=RHO,
        contact=LinearContact(kn=KN, kt=KT, damping_ratio=ZETA, friction=MU),
        domain=Domain(lo=lo, hi=hi, periodic=(True, False)),
        walls=(Segment([lo[0] - 1.0, 0.0], [hi[0] + 1.0, 0.0], name="floor"),),
    )
    sim = Simulation(
        scene, pos, device="cpu", precision=precision, dt=dt, skin=skin, track_energy=False, cpu_threads=threads,
        force_pass=force_pass,
    )
    sim.advance(2)  # compile and first rebuild outside the timing
    t0 = time.perf_counter()
    sim.advance(steps)
    loop = time.perf_counter() - t0
    return {
        "code": "warpdem",
        "label": f"warpdem {precision} {threads} thread{'s' if threads > 1 else ''}"
        + ("" if force_pass is None else f" {force_pass}"),
        "threads": threads,
        "force_pass": sim.force_pass,
        "version": wp.__version__,
        "n": sim.n,
        "steps": steps,
        "loop_s": loop,
        "precision": precision,
        "particle_steps_per_s": sim.n * steps / loop,
        "rebuilds": sim.rebuild_count,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, nargs="+", default=[10000])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument(
        "--precision",
        default="float64",
        choices=("float32", "float64"),
        help="warpdem precision (LAMMPS is double precision)",
    )
    p.add_argument(
        "--threads", type=int, nargs="+", default=[1], help="warpdem CPU threads (numerics.cpu_threads), each timed"
    )
    p.add_argument("--lammps-ranks", type=int, nargs="+", default=[1], help="LAMMPS MPI ranks, each timed")
    p.add_argument(
        "--force-pass", nargs="+", default=[None], choices=("scatter", "pairs", "full"),
        help="warpdem force pass(es), each timed (default: the Simulation's; CPU threads need scatter)",
    )
    p.add_argument("--json", metavar="FILE")
    a = p.parse_args(argv)
    from warpdem.bench import lattice

    rows = []
    print(f"{'n':>8} {'steps':>6} {'code':>36} {'loop s':>8} {'particle-steps/s':>17} {'vs LAMMPS 1 rank':>16}")
    for n in a.n:
        pos, lo, hi = lattice(2, n, D / 2)
        m = RHO * math.pi * (D / 2) ** 2
        dt = 0.05 * 2.0 / math.sqrt(2 * KT * 3.0 / m)  # warpdem's default: 0.05 of its stability limit
        skin = 0.2 * D
        # interleaved, LAMMPS first: every code sees the same machine load
        runs = [run_lammps(pos, lo, hi, dt, a.steps, skin, r) for r in sorted(set(a.lammps_ranks) | {1})]
        runs += [run_warpdem(pos, lo, hi, dt, a.steps, skin, a.precision, t, fp)
                 for fp in a.force_pass for t in a.threads if t == 1 or fp in (None, "scatter")]
        base = runs[0]["particle_steps_per_s"]
        for r in runs:
            r["ratio_over_lammps_1_rank"] = r["particle_steps_per_s"] / base
            print(
                f"{r['n']:>8} {r['steps']:>6} {r['label']:>36} {r['loop_s']:>8.3f} {r['particle_steps_per_s']:>17.4g}"
                f" {r['ratio_over_lammps_1_rank']:>16.2f}"
            )
        wd1 = next((r for r in runs if r["code"] == "warpdem"), None)
        rows.append(
            {
                "n": n,
                "dt_s": dt,
                "skin_m": skin,
                "runs": runs,
                "lammps": runs[0],
                "warpdem": wd1,
                "ratio_warpdem_over_lammps": None if wd1 is None else wd1["ratio_over_lammps_1_rank"],
            }
        )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())

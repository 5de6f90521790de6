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

``--scene bed`` (the default) compares the step on that settled bed. ``--scene hopper`` compares the
seed hopper's discharge itself (``configs/hopper2d_seed.toml``: 12,000 discs of 2.27 mm, a 0.2 m silo,
a 25 mm slot, kn = kt = 1e5 N/m, zeta = 0.1, mu = 0.5 on grains and walls, its dt and skin). warpdem
fills the silo, settles it, opens the gate and lets it flow for ``--flow-s`` seconds (once; the state
is kept in ``--state``, an .npz, and reused). Both codes then start from that state (positions,
velocities, spins; tangential springs at zero in both) and run ``--steps`` steps of the discharge: side
walls at x = +-0.1 m (LAMMPS ``wall/gran ... xplane``), the floor either side of the slot (warpdem's two
segments; LAMMPS two ``wall/gran/region`` blocks 1e-5 m thick, ``side out``), grains leaving below the
drop zone removed (LAMMPS: a fixed boundary, lost atoms ignored). The rate is particle-steps
(the count at the start of every 100 steps, summed) per second of the loop, since grains leave as it
runs. Two differences to state with it: warpdem clips the normal force at zero (the seed config's
``clip_normal``; LAMMPS' Hookean pair does not), and warpdem runs as the seed run does (its crossing
gauge at the slot, energy books with ``--books on``), LAMMPS with nothing but the step.

    python tools/compare_lammps.py --scene hopper --steps 10000 --threads 1 2 [--state hopper_state.npz]
        [--lammps-ranks 1 2] [--rounds 5]

``--rounds R`` (hopper) repeats the whole comparison R times, LAMMPS first in each, and gives each warpdem
variant's ratio to its own round's LAMMPS, then the ratios' median, range and the count at or above 2x. This
VM's speed drifts by 25 % or more within minutes, so one round tells little.

``--lammps-ranks`` works on both scenes (LAMMPS' own domain decomposition of the silo on the hopper).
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


LOOP_RE = r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms"


def _run_lmp(write_input, ranks: int = 1) -> tuple[str, float, re.Match]:
    """Run Debian's ``lmp`` on the input ``write_input(workdir)`` returns (one thread a rank; MPI for
    ``ranks`` > 1) in a scratch directory: (stdout, process wall time [s], the match of its loop-time line)."""
    exe = shutil.which("lmp") or shutil.which("lmp_serial")
    if exe is None:
        raise SystemExit("LAMMPS not found: apt-get install lammps (provides lmp)")
    with tempfile.TemporaryDirectory() as wd:
        inp = os.path.join(wd, "in.lmp")
        with open(inp, "w") as fh:
            fh.write(write_input(wd))
        cmd = [exe, "-in", inp, "-log", "none", "-echo", "none"]
        if ranks > 1:  # MPI domain decomposition (Debian's lmp is built with MPI)
            mpirun = shutil.which("mpirun")
            if mpirun is None:
                raise SystemExit("--lammps-ranks > 1 needs mpirun")
            cmd = [mpirun, "--allow-run-as-root", "--oversubscribe", "-np", str(ranks), *cmd]
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"), cwd=wd,
                             check=False)
        wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"LAMMPS failed:\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    m = re.search(LOOP_RE, out.stdout)
    if not m:
        raise SystemExit(f"could not parse LAMMPS output:\n{out.stdout[-2000:]}")
    return out.stdout, wall, m


def run_lammps(pos, lo, hi, dt, steps, skin, ranks: int = 1) -> dict:
    stdout, wall, m = _run_lmp(lambda wd: lammps_input(pos, lo, hi, dt, steps, skin, wd), ranks)
    loop = float(m.group(1))
    n = int(m.group(4))
    ver = re.search(r"LAMMPS \((.*?)\)", stdout)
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
    if force_pass is None:  # the pass a run takes for this scene (the lane pass in float32)
        from warpdem.run import auto_force_pass

        force_pass = auto_force_pass(scene, "cpu", precision, False, threads)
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
        "label": f"warpdem {precision} {threads} thread{'s' if threads > 1 else ''} {sim.force_pass}",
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


# ------------------------------------------------------------------ the seed hopper's discharge
SEED_CONFIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "configs", "hopper2d_seed.toml")
FLOOR_THICKNESS_M = 1e-5  # LAMMPS' floor blocks: thin, so a grain in the slot meets their corner, not a face


def _law(st: dict, wall: bool) -> tuple[float, float, float, float]:
    """(kn [N/m], kt [N/m], zeta, mu) of the grains' or the walls' linear law in a state (the seed's constants
    in a state that does not carry them)."""
    pre = "wall_" if wall else ""
    return tuple(float(st.get(pre + k, v)) for k, v in (("kn_N_m", KN), ("kt_N_m", KT), ("zeta", ZETA), ("mu", MU)))


def flowing_state(config: str, overrides: list[str], flow_s: float) -> dict:
    """A 2D silo config (linear law, monodisperse discs) filled, settled by the run's rule (kinetic + rotational
    energy under its limit, or ``run.settle_max_s``), gate opened and ``flow_s`` [s] of discharge, on the CPU:
    positions, velocities, spins, radii, the time step and skin, the silo's geometry and both laws."""
    from warpdem.config import load_config
    from warpdem.run import _settle_limit, build_simulation

    cfg = load_config(config, ["output.progress=false", "output.dir=" + tempfile.mkdtemp(), *overrides])
    c, w = cfg.contact, cfg.contact.wall
    if cfg.dim != 2 or c.model != "linear" or w.kn_N_m is None:
        raise SystemExit(f"{config}: LAMMPS gets 2D discs with the linear law only (dim {cfg.dim}, model {c.model})")
    extras = {"contact.tangential_damping_ratio": c.tangential_damping_ratio, "contact.local_damping": c.local_damping,
              "contact.rolling_friction": c.rolling_friction, "contact.wall.tangential_damping_ratio":
              w.tangential_damping_ratio, "contact.wall.rolling_friction": w.rolling_friction}
    extras = {k: v for k, v in extras.items() if v} | (
        {"particles.thickness_m": cfg.particles.thickness_m} if cfg.particles.thickness_m != 1.0 else {})
    if extras:  # LAMMPS' input here has no tangential dashpot, local damping or rolling, and discs of unit length
        raise SystemExit(f"{config}: LAMMPS' silo here has none of {extras} (allowed: 0, and thickness_m = 1)")
    sim, geom = build_simulation(cfg, device="cpu")
    if np.ptp(sim.radii()) > 0:
        raise SystemExit(f"{config}: LAMMPS' damping here is for one disc size "
                         f"(radii {np.ptp(sim.radii()):.3g} m apart)")
    limit = _settle_limit(cfg, sim)
    t0 = time.perf_counter()
    chunk = max(1, int(round(0.05 / sim.dt)))
    while True:
        sim.advance(chunk, store=True)
        dg = sim.diagnostics()
        ke = dg["kinetic_energy_J"] + dg["rotational_energy_J"]
        print(f"\r  settling: t = {sim.time:.3f} s, KE {ke:.3g} J (limit {limit:.3g} J), "
              f"{time.perf_counter() - t0:.0f} s", end="", flush=True)
        if ke < limit or sim.time >= cfg.run.settle_max_s:
            break
    sim.set_wall_active("gate", False)
    t_open = sim.time
    while sim.time < t_open + flow_s - 0.5 * sim.dt:
        sim.advance(chunk)
        print(f"\r  discharging: {sim.time - t_open:.3f} of {flow_s} s, {sim.n} grains, "
              f"{time.perf_counter() - t0:.0f} s        ", end="", flush=True)
    print()
    g = cfg.geometry
    return {
        "position": sim.positions(), "velocity": sim.velocities(), "spin": sim.spins(),
        "radius": sim.radii(), "dt_s": np.float64(sim.dt), "skin_m": np.float64(sim.skin),
        "t_s": np.float64(sim.time), "t_open_s": np.float64(t_open),
        "lo": np.asarray(geom.domain.lo, float), "hi": np.asarray(geom.domain.hi, float),
        "half_width_m": np.float64(0.5 * g.width_m), "slot_center_m": np.float64(g.orifice_offset_m),
        "slot_half_m": np.float64(0.5 * g.aperture_m), "precision": np.str_(cfg.numerics.precision),
        "flow_s": np.float64(flow_s), "config": np.str_(config), "overrides": np.array(overrides, dtype=str),
        "rho_kg_m3": np.float64(cfg.particles.density_kg_m3),
        "kn_N_m": np.float64(c.kn_N_m), "kt_N_m": np.float64(c.kt_N_m), "zeta": np.float64(c.damping_ratio),
        "mu": np.float64(cfg.material.friction), "wall_kn_N_m": np.float64(w.kn_N_m),
        "wall_kt_N_m": np.float64(w.kt_N_m), "wall_zeta": np.float64(w.damping_ratio),
        "wall_mu": np.float64(w.friction),
    }


def hopper_state(path: str, flow_s: float) -> dict:
    """The seed hopper flowing (``flowing_state`` of the seed config, on both cores: its ``cpu_threads = 0``).
    Kept in ``path`` (.npz) with the config's SHA-256 and ``flow_s``, and read back if both match (else made
    again: a changed seed config or flow time is never compared from an old state)."""
    import hashlib

    with open(SEED_CONFIG, "rb") as fh:
        sha = hashlib.sha256(fh.read()).hexdigest()
    # (made first: a missing folder would otherwise lose the minutes of filling and settling at the save)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    if os.path.exists(path):
        st = dict(np.load(path))
        if str(st.get("config_sha256", "")) == sha and float(st.get("flow_s", -1.0)) == flow_s:
            print(f"hopper state from {path}: {len(st['radius'])} grains at t = {float(st['t_s']):.4g} s "
                  f"({float(st['t_s'] - st['t_open_s']):.3g} s after the gate opened)")
            return st
        print(f"hopper state {path} is of another seed config or --flow-s: made again")
    st = flowing_state(SEED_CONFIG, [], flow_s)
    st["config_sha256"] = np.str_(sha)
    np.savez(path, **st)
    print(f"hopper state -> {path}: {len(st['radius'])} grains at t = {float(st['t_s']):.4g} s")
    return st


def lammps_hopper_input(st: dict, steps: int, workdir: str, thermo: int = 100) -> str:
    pos, vel, spin, rad = st["position"], st["velocity"], st["spin"], st["radius"]
    lo, hi = st["lo"], st["hi"]
    hw, xc, a = float(st["half_width_m"]), float(st["slot_center_m"]), float(st["slot_half_m"])
    rho = float(st.get("rho_kg_m3", RHO))
    (kn, kt, zeta, mu), (wkn, wkt, wzeta, wmu) = _law(st, False), _law(st, True)
    m = rho * math.pi * float(rad.mean()) ** 2
    gn_pair = 2 * zeta * math.sqrt(kn / (m / 2))  # per unit effective mass (monodisperse: m_eff = m/2)
    gn_wall = 2 * wzeta * math.sqrt(wkn / m)
    data = os.path.join(workdir, "data.lmp")
    with open(data, "w") as fh:
        fh.write(f"warpdem silo, discharging\n\n{len(pos)} atoms\n1 atom types\n\n")
        fh.write(f"{lo[0]:.17g} {hi[0]:.17g} xlo xhi\n{lo[1]:.17g} {hi[1]:.17g} ylo yhi\n-0.5 0.5 zlo zhi\n\n")
        fh.write("Atoms # sphere\n\n")
        for k, ((x, y), r) in enumerate(zip(pos, rad, strict=True), 1):
            fh.write(f"{k} 1 {2 * r:.17g} {rho:.17g} {x:.17g} {y:.17g} 0.0\n")
        fh.write("\nVelocities\n\n")
        for k, ((vx, vy), w) in enumerate(zip(vel, np.ravel(spin), strict=True), 1):
            fh.write(f"{k} {vx:.17g} {vy:.17g} 0.0 0.0 0.0 {w:.17g}\n")
    law = f"hooke/history {wkn} {wkt} {gn_wall:.17g} 0.0 {wmu} 0"
    return f"""units si
dimension 2
boundary f f p
atom_style sphere
atom_modify map array
comm_modify vel yes
read_data {data}
set type 1 density/disc {rho}
pair_style gran/hooke/history {kn} {kt} {gn_pair:.17g} 0.0 {mu} 0
pair_coeff * *
fix integ all nve/sphere disc
fix grav all gravity 9.81 vector 0 -1 0
fix sides all wall/gran {law} xplane {-hw:.17g} {hw:.17g}
region floor_left block {lo[0] - 1:.17g} {xc - a:.17g} {-FLOOR_THICKNESS_M} 0 -0.5 0.5 side out units box
region floor_right block {xc + a:.17g} {hi[0] + 1:.17g} {-FLOOR_THICKNESS_M} 0 -0.5 0.5 side out units box
fix floor_l all wall/gran/region {law} region floor_left
fix floor_r all wall/gran/region {law} region floor_right
fix twod all enforce2d
neighbor {float(st["skin_m"]):.17g} bin
neigh_modify delay 0 every 1 check yes
timestep {float(st["dt_s"]):.17g}
thermo_style custom step atoms
thermo_modify lost ignore
thermo {thermo}
run {steps}
"""


def run_lammps_hopper(st: dict, steps: int, ranks: int = 1, thermo: int = 100) -> dict:
    """LAMMPS on the state's silo for ``steps`` steps; the grain count every ``thermo`` steps in ``counts``
    ([step, grains] rows, step 0 first)."""
    stdout, _, m = _run_lmp(lambda wd: lammps_hopper_input(st, steps, wd, thermo), ranks)
    rows = re.findall(r"^\s*(\d+)\s+(\d+)\s*$", stdout, flags=re.M)  # thermo: step, atoms
    if not rows:
        raise SystemExit(f"no thermo rows in the LAMMPS output:\n{stdout[-2000:]}")
    counts = {int(s): int(n) for s, n in rows}
    ps = sum(counts[s] * min(thermo, steps - s) for s in sorted(counts) if s < steps)
    loop = float(m.group(1))
    return {"code": "LAMMPS", "label": f"LAMMPS {ranks} rank{'s' if ranks > 1 else ''}", "ranks": ranks,
            "n_start": len(st["radius"]),
            "n_end": int(m.group(4)), "steps": steps, "loop_s": loop, "particle_steps": ps,
            "particle_steps_per_s": ps / loop, "counts": sorted([s_, n] for s_, n in counts.items())}


def run_warpdem_hopper(st: dict, steps: int, threads: int, books: bool, every: int = 100,
                       force_pass: str | None = None) -> dict:
    """warpdem on the state's silo (the state's config, the seed's if it names none: its scene without the gate,
    its gauge) for 2 untimed steps and ``steps`` timed ones; the grain count every ``every`` steps in
    ``counts`` ([step, grains] rows, counting the untimed two). ``force_pass`` None: the pass ``warpdem run``
    picks for the config (``numerics.force_pass = "auto"``: the lane pass on the CPU where it covers the scene),
    so the default compares the discharge as a seed run steps it (before session 50 it took the Simulation's
    default, the scatter pass: 1.34-1.42x LAMMPS where the run's lane pass gives 2.2-2.4x)."""
    import dataclasses

    import warp as wp

    from warpdem.config import load_config
    from warpdem.run import _force_pass, build_simulation

    wp.config.log_level = wp.LOG_WARNING
    cfg = load_config(str(st.get("config", SEED_CONFIG)), ["output.progress=false", "output.dir=" + tempfile.mkdtemp(),
                                                           *(str(o) for o in st.get("overrides", ()))])
    proto, _ = build_simulation(cfg, device="cpu")  # the run's scene, gauge and numerics
    scene = dataclasses.replace(proto.scene, radius=np.asarray(st["radius"], float),
                                walls=tuple(w for w in proto.scene.walls if w.name != "gate"))
    from warpdem.engine import Simulation

    if force_pass is None:  # (the run's rule, with this variant's books, threads and the state's precision)
        num = dataclasses.replace(cfg.numerics, cpu_threads=threads, precision=str(st["precision"]))
        force_pass = _force_pass(num, scene, "cpu", books)
    sim = Simulation(scene, st["position"], st["velocity"], np.ravel(st["spin"]), device="cpu",
                     precision=str(st["precision"]), dt=float(st["dt_s"]), skin=float(st["skin_m"]),
                     gauge=proto.gauge, track_energy=books, cpu_threads=threads, force_pass=force_pass)
    del proto
    sim.advance(2)  # compile and first rebuild outside the timing
    ps = 0
    counts = [[2, sim.n]]
    t0 = time.perf_counter()
    for s in range(0, steps, every):
        k = min(every, steps - s)
        ps += sim.n * k
        sim.advance(k)
        counts.append([2 + s + k, sim.n])
    loop = time.perf_counter() - t0
    return {"code": "warpdem", "label": f"warpdem {st['precision']} {threads} thread{'s' if threads > 1 else ''}"
            f", books {'on' if books else 'off'}, {sim.force_pass}",
            "threads": threads, "books": books, "force_pass": sim.force_pass, "version": wp.__version__,
            "n_start": len(st["radius"]), "n_end": sim.n, "steps": steps, "loop_s": loop, "particle_steps": ps,
            "particle_steps_per_s": ps / loop, "rebuilds": sim.rebuild_count, "counts": counts}


def round_summary(runs: list[dict], target: float = 2.0) -> list[dict]:
    """Per warpdem label over the rounds: the ratios to the same round's LAMMPS on one rank, their median, range
    and how many reach ``target``."""
    out = []
    for label in dict.fromkeys(r["label"] for r in runs if r["code"] == "warpdem"):
        ratios = [r["ratio_over_lammps_1_rank"] for r in runs if r["label"] == label]
        out.append({"label": label, "rounds": len(ratios), "ratios": ratios, "median": float(np.median(ratios)),
                    "min": min(ratios), "max": max(ratios), "target": target,
                    "at_or_above_target": sum(x >= target for x in ratios)})
    return out


def main_hopper(a) -> int:
    st = hopper_state(a.state, a.flow_s)
    print(f"{'round':>5} {'code':>36} {'grains':>13} {'steps':>6} {'loop s':>8} {'particle-steps/s':>17}"
          f" {'vs LAMMPS 1 rank':>16}")
    runs = []
    for k in range(a.rounds):  # each round: LAMMPS first, then every warpdem variant, under the same load
        rnd = [run_lammps_hopper(st, a.steps, r) for r in sorted(set(a.lammps_ranks) | {1})]
        rnd += [run_warpdem_hopper(st, a.steps, t, b == "on", force_pass=fp) for b in a.books for t in a.threads
                for fp in a.force_pass]
        base = rnd[0]["particle_steps_per_s"]
        for r in rnd:
            r["round"] = k + 1
            r["ratio_over_lammps_1_rank"] = r["particle_steps_per_s"] / base
            print(f"{k + 1:>5} {r['label']:>36} {r['n_start']:>6}-{r['n_end']:<6} {r['steps']:>6} {r['loop_s']:>8.3f}"
                  f" {r['particle_steps_per_s']:>17.4g} {r['ratio_over_lammps_1_rank']:>16.2f}", flush=True)
        runs += rnd
    summary = round_summary(runs)
    if a.rounds > 1:
        print(f"\n{'code':>36} {'rounds':>6} {'median':>7} {'min':>6} {'max':>6} {'>= 2x':>6}  (vs LAMMPS 1 rank)")
        for row in summary:
            print(f"{row['label']:>36} {row['rounds']:>6} {row['median']:>7.2f} {row['min']:>6.2f} {row['max']:>6.2f}"
                  f" {row['at_or_above_target']:>6}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"scene": "hopper", "state": os.path.abspath(a.state), "t_s": float(st["t_s"]),
                       "t_open_s": float(st["t_open_s"]), "dt_s": float(st["dt_s"]), "skin_m": float(st["skin_m"]),
                       "rounds": a.rounds, "runs": runs, "summary": summary}, fh, indent=1)
    return 0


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
        "--force-pass", nargs="+", default=[None], choices=("scatter", "pairs", "full", "lanes"),
        help="warpdem force pass(es), each timed (default: the pass a run picks, the lane pass where it covers the "
             "scene; CPU threads need scatter or lanes)",
    )
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--scene", choices=("bed", "hopper"), default="bed",
                   help="bed: the settled-bed step (default); hopper: the seed hopper's discharge")
    p.add_argument("--state", default="hopper_state.npz",
                   help="hopper: the flowing state (.npz), made if missing and reused [default: %(default)s]")
    p.add_argument("--flow-s", type=float, default=1.0,
                   help="hopper: discharge time before the state is taken [s] (default %(default)s)")
    p.add_argument("--books", nargs="+", choices=("on", "off"), default=["on"],
                   help="hopper: warpdem's energy books, each timed (the seed run has them on)")
    p.add_argument("--rounds", type=int, default=1,
                   help="hopper: rounds, each timing LAMMPS and then every warpdem variant; with more than one, "
                        "the ratios' median and range (default %(default)s)")
    a = p.parse_args(argv)
    if a.rounds < 1:
        p.error(f"--rounds must be >= 1, got {a.rounds}")
    if a.steps < 1:
        p.error(f"--steps must be >= 1, got {a.steps}")
    if a.json:  # (its folder made before the rounds, not after them: a long run's rows are not lost to a path)
        try:
            os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        except OSError as e:
            p.error(f"--json {a.json!r}: cannot make its folder ({e})")
    if a.scene == "hopper":
        if a.flow_s < 0:
            p.error(f"--flow-s must be >= 0 s, got {a.flow_s}")
        return main_hopper(a)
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
                 for fp in a.force_pass for t in a.threads if t == 1 or fp in (None, "scatter", "lanes")]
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

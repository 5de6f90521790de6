"""The Simulation: owns the device state, the contact lists and the step schedule.

One step (``advance``), in order:

1. switch off walls whose ``open_at`` has passed (and force a neighbour rebuild);
2. ``integrate``: leapfrog kick-drift with the forces of the previous step
   (v_{n+1/2} = v_{n-1/2} + dt a_n, x_{n+1} = x_n + dt v_{n+1/2}); flags particles that
   left the domain and displacements beyond skin/2; counts gauge crossings;
3. if flagged: neighbour rebuild (wrap periodic axes, sort particles by cell, compact out
   removed particles into the books, rebuild the pair and wall lists by count - scan -
   fill, carrying tangential history over);
4. ``forces``: contact forces at x_{n+1} (the ``store`` variant on output steps also
   writes per-contact overlap/forces/normals, wall reactions and elastic energy).

The integrator is second order in dt, dashpots included: they see an O(dt^2) estimate of
v_{n+1} (v_{n+1/2} + dt/2 a_n) instead of v_{n+1/2}, and a contact whose overlap starts or
ends inside a step gets the dashpot impulse of the part of the step it exists (see
:mod:`warpdem.engine.laws`; the explicit estimate lowers the stable dt of strongly damped
contacts, ``dt_damped_limit``, checked like the undamped limit; a dt above the stable step of
a close-packed crystal's collective modes is warned about). Velocities reported by
:meth:`velocities`, frames and diagnostics are synchronised: v_n = v_{n-1/2} + dt/2 a_n.

Arrays returned to the host are numpy, SI units; see :class:`warpdem.frame.Frame`.
"""

from __future__ import annotations

import ctypes
import math
import operator
import os
import warnings
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

from warpdem.engine import kernels as _kernels
from warpdem.engine.kernels import build_kernels, vec8f
from warpdem.engine.scene import Features, Scene, SceneError, acc_layout
from warpdem.frame import Frame
from warpdem.walls import Cylinder, HoledPlane, Plane, Rect, Segment

#: per (kernel, argument types) the ctypes struct class of its packed arguments and the field names (_cpu_call)
_ARGS_STRUCTS: dict[tuple, tuple[type, list[str]]] = {}


def _cpu_call(cmd: wp.Launch):
    """A recorded CPU launch as a direct call of the kernel's entry point, its ctypes argument
    struct packed once. ``Launch.launch`` packs that struct from the parameters on every call:
    21.5 us for the force kernel's 82 arguments on the 2-core VM, against 0.4 us for the call
    itself (3 % of a 12,000-disc serial step, ~10 % of a threaded one, whose several launches a
    step all hold the GIL while packing). Only for launches whose parameters do not change after
    recording. Reads the Launch's recorded ``params`` and ``hooks`` (Warp 1.19); where Warp lays
    them out otherwise, the plain ``launch``."""

    try:
        params, fwd, args_spec = cmd.params, cmd.hooks.forward, cmd.kernel.adj.args
        if cmd.adjoint or cmd.block_dim > 1 or fwd is None or len(params) != len(args_spec) + 1:
            return cmd.launch
        types = tuple(map(type, params[1:]))
        struct, labels = _ARGS_STRUCTS.get((cmd.kernel, types), (None, None))
        if struct is None:  # (a ctypes Structure class of ~90 fields costs ~0.3 ms to make: once per kernel)
            labels = [a.label for a in args_spec]
            struct = type("WarpdemArgs", (ctypes.Structure,), {"_fields_": list(zip(labels, types, strict=True))})
            _ARGS_STRUCTS[(cmd.kernel, types)] = struct, labels
        packed = struct()
        for label, value in zip(labels, params[1:], strict=True):
            setattr(packed, label, value)
    except (AttributeError, TypeError):
        return cmd.launch
    bounds, ref = ctypes.byref(params[0]), ctypes.byref(packed)

    def call() -> None:
        fwd(bounds, ref)

    call.launch = cmd  # keeps the module and the arrays the struct points to alive
    call.args = packed  # (and the struct itself)
    call.labels, call.bounds = labels, params[0]  # (for _retarget_call)
    # the entry point and its two arguments as addresses, for a call from native code (cpu_team)
    call.native = (ctypes.cast(fwd, ctypes.c_void_p).value, ctypes.addressof(params[0]), ctypes.addressof(packed))
    return call


def _retarget_call(cmd: wp.Launch, changed: list[int], dim: int | None) -> bool:
    """Set the parameters at the indices ``changed`` (from ``cmd.params``, set there already) and the launch size
    ``dim`` (None: unchanged) on ``cmd``'s direct call (:func:`_cpu_call`) in place: its struct and its bounds are
    the objects the call (and a CPU team's section, by address) holds, so they stay. Packing the call again took
    ~15 us of a pooled rebuild launch whose row count changed, most of its cost (change 112). False where ``cmd``
    has no direct call of that kind (the caller drops it)."""
    call = cmd.__dict__.get("call")
    if not hasattr(call, "labels"):
        return False
    for i in changed:
        setattr(call.args, call.labels[i], cmd.params[i + 1])
    if dim is not None:
        bounds = call.bounds
        if len(bounds.shape) == 1 and bounds.coord_mult == 1 and cmd.params[0] is bounds and 0 <= dim < 2**31:
            bounds.shape[0] = bounds.size = dim  # (a 1D launch: what set_dim would make, ~5 us less)
            return True
        cmd.set_dim(dim)
        new = cmd.params[0]
        if type(new) is not type(bounds):
            return False
        ctypes.memmove(ctypes.addressof(bounds), ctypes.addressof(new), ctypes.sizeof(bounds))
        cmd.params[0] = cmd.bounds = bounds
    return True


def _arg_key(a: Any) -> Any:
    """A hashable stand-in for a kernel's value argument (arrays are keyed by identity and integers
    set, see :meth:`Simulation._pool_spec`): a number or Warp scalar by its value, a Warp vector or
    matrix (a ctypes array) by its bytes (its type is fixed by the kernel's signature at that
    position; ``bytes`` takes 0.09 us where ``tuple`` took 1.6 us, ~17 vectors per rebuild)."""
    if isinstance(a, int | float | np.integer | np.floating):
        return a
    value = getattr(a, "value", None)
    if value is not None:
        return value
    if isinstance(a, ctypes.Array):
        return bytes(a)
    return tuple(a)


def _cpu_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


#: the force passes ``Simulation(force_pass=...)`` accepts (see its docstring)
FORCE_PASSES = ("scatter", "gather", "pairs", "records", "full", "lanes")
#: the lane pass's list_sort: rows per window of the sliced list ordered by their pair counts (change 103: the 3D
#: orifice silo's half list, its rows 5.8 +- 4.2 pairs, padded x2.09 in slices of 8 rows as they come, x1.16 so)
LANE_SORT = 64


def _keep(cache: dict, key: Any, entry: Any, limit: int) -> Any:
    """Put a captured graph's ``entry`` into ``cache`` under ``key``, first dropping the oldest while ``limit``
    are kept; returns the entry."""
    while len(cache) >= limit:
        cache.pop(next(iter(cache)))
    cache[key] = entry
    return entry


def _wave_fit(dev, dim: int, rows: int, packed: int, track_energy: bool, force_pass: str) -> int:
    """The plain force pass's register cap under ``WARPDEM_WAVE_FIT=1`` (change 101; 0 otherwise): on CUDA, for
    the 2D packed scatter pass with the energy books in blocks of 128, whose 123 registers the rule in
    :func:`warpdem.engine.kernels.wave_fit_cap` was worked out for; ``dev`` the Warp device (``is_cuda``,
    ``sm_count``), ``rows`` the scene's count."""
    if os.environ.get("WARPDEM_WAVE_FIT", "") != "1":
        return 0
    block = os.environ.get("WARPDEM_FORCES_BLOCK_DIM", "") or str(_kernels.FORCES_BLOCK)
    if not dev.is_cuda or dim != 2 or not packed or not track_energy or force_pass != "scatter":
        return 0
    if block != str(_kernels.FORCES_BLOCK) or os.environ.get("WARPDEM_PACKED_STATE", "") == "1":
        return 0
    return _kernels.wave_fit_cap(int(rows), int(dev.sm_count))


class SimulationError(RuntimeError):
    """The run cannot continue (NaN/inf, buffer overflow that cannot be grown, ...)."""


@dataclass(frozen=True)
class Gauge:
    """Counts particles crossing the plane x[axis] = level downwards (from >= level to
    < level) while inside [lo, hi] along the other axes [m]. Used for discharge rates.

    ``radius`` [m] (optional, a circular opening): a crossing also needs the distance from
    ``center`` [m] (a point, ``dim`` numbers; its ``axis`` entry is ignored) over the axes other
    than ``axis`` to be <= radius (a runtime check, no extra kernel variant)."""

    axis: int
    level: float
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    radius: float | None = None
    center: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.radius is not None:
            if not (math.isfinite(self.radius) and self.radius >= 0):
                raise ValueError(f"Gauge.radius must be a finite length >= 0 m, got {self.radius!r}")
            if self.center is None:
                raise ValueError("Gauge.radius needs Gauge.center")


def lanes_refusals(scene, precision: str, track_energy: bool, cpu_threads, list_lanes) -> list[str]:
    """What of a scene and run the lane pass (force_pass "lanes") does not cover (empty: it covers them)."""
    from warpdem.engine.scene import LinearContact

    why = []
    if precision != "float32":
        why.append(f"precision = {precision!r} (float32 only)")
    if not isinstance(scene.contact, LinearContact):
        why.append(f"contact = {type(scene.contact).__name__} (the linear law only)")
    if scene.rolling:
        why.append("rolling resistance")
    if list_lanes not in (None, 8):
        why.append(f"list_lanes = {list_lanes!r} (it takes a sliced list of 8 lanes)")
    return why


def _check_lanes(scene, precision: str, track_energy: bool, cpu_threads, list_lanes) -> None:
    """Refuse a scene the lane pass does not cover, naming what it asks for."""
    why = lanes_refusals(scene, precision, track_energy, cpu_threads, list_lanes)
    if why:
        raise SceneError("force_pass 'lanes' does not cover: " + "; ".join(why))


def _refuse_coincident(x: np.ndarray, ids, what: str, exc: type[Exception] = SceneError) -> None:
    """Refuse particles whose centres coincide exactly in the run precision: their contact
    has no normal, so the force pass could only skip it (no force, no overlap seen)."""
    if x.shape[0] < 2:
        return
    order = np.lexsort(x.T[::-1])
    xs = x[order]
    same = np.flatnonzero(np.all(xs[1:] == xs[:-1], axis=1))
    if same.size:
        a, b = order[same[0]], order[same[0] + 1]
        ida, idb = (a, b) if ids is None else (np.asarray(ids).reshape(-1)[a], np.asarray(ids).reshape(-1)[b])
        raise exc(
            f"{what}: particles {int(ida)} and {int(idb)} have the same centre {xs[same[0]].tolist()} "
            f"({same.size} coincident pair(s)); a contact needs distinct centres"
        )


def _np_scalar(precision: str):
    return np.float64 if precision == "float64" else np.float32


class Simulation:
    """A DEM run on one Warp device.

    Parameters
    ----------
    scene: the static description (radii, materials, walls, domain, gravity).
    positions: initial centres [m], shape (n, dim).
    velocities: initial velocities [m/s], shape (n, dim); default zero.
    spins: initial angular velocities [rad/s], shape (n,) in 2D, (n, 3) in 3D.
    device: Warp device, ``"cpu"`` or ``"cuda:0"``.
    precision: ``"float32"`` (default) or ``"float64"`` for positions, velocities, forces.
    dt: time step [s]; default ``dt_fraction * scene.critical_time_step()``. A dt above the
        critical step is refused (``SceneError`` naming the limit) unless
        ``allow_unstable_dt`` is set (stability studies).
    skin: Verlet skin [m]; default a quarter of the smallest diameter.
    ids: particle ids, shape (n,) int; default 0..n-1.
    gauge: optional :class:`Gauge` for crossing counts.
    track_energy: book the energy dissipated by damping and friction (every step).
    max_overlap_warn: warn when the largest overlap exceeds this fraction of the smaller
        diameter at a diagnostics step (too soft, or dt too large).
    max_overlap_error: stop the run (SimulationError, last good state written) at the first
        step where a contact overlaps more than this fraction of the smaller diameter
        (default 0.4; a two-sided wall's overlap cannot exceed half a diameter, where the centre
        crosses it, so the default sits below that); checked every step, at the same host sync
        as the rebuild flag. None: no guard.
    state_dir: where the last good state is written when a NaN/inf stops the run.
    graphs: run steps between neighbour rebuilds as captured graphs of ``graph_block``
        steps with a device-side rebuild test; the same launches in the same order as one by
        one. Off by default: measured on the H100 it gained nothing at 1e6 discs and lost
        badly at 12k (a capture per new particle count; see docs/performance.md).
    sync_every: steps per host read of the rebuild flag without graphs (default 1; see
        :meth:`_run_block`): a block of up to K steps is launched with nothing read back.
    rebuild_every: force a neighbour rebuild at every step that is a multiple of K, on top of
        the displacement test (default 0: off; LAMMPS's ``neigh_modify every K check no``). Tested on
        the device inside blocks, as the displacement test is, so it costs no host read; the bench
        uses it (``--rebuild-every``) to stand for a flowing hopper's rebuilds where they fall in a block.
    deterministic: Warp's deterministic mode for the kernels (True = ``"run_to_run"``, or
        ``"gpu_to_gpu"``): float atomics reduced in a fixed order, so CUDA reruns are bit-identical
        (CPU runs always are); costs time on CUDA, see docs/restart.md and
        :mod:`warpdem.engine.checkpoint`.
    force_pass: default (``None``; env ``WARPDEM_FORCE_PASS`` overrides it): ``"scatter"`` on both
        devices in 2D and 3D (3D on an H200, side by side: 1.26x the full pass at 2e4 spheres, 1.04x at
        1e5, 1.05x at 1e6, 1.04x at 4e6, with 23 % less memory; 2D on CUDA: a tie at 1e6; the CPU:
        full is 0.55x; docs/performance.md, change 68. Through session 25 the 3D CUDA default was
        the full pass, measured 1.27x at 1e6 before the scatter pass's packed accumulators, change 45).
        ``"scatter"`` computes each pair once from its owner's thread and adds to the partner with
        float atomics;
        ``"gather"`` has each particle's thread sum every pair it takes part in (its half-list row
        and a reverse row built at each rebuild), each pair evaluated from the owner's side by
        both threads so the two forces are exact negatives: no float atomics, twice the pair
        arithmetic (meant for CUDA, where the atomics bound the 3D pass; slower on CPU, where
        atomics are plain adds; docs/performance.md, change 4). Graph blocks are off with it.
        ``"pairs"``: one thread per half-list pair (atomics to both particles), then the wall
        contacts per particle; measured slower than "scatter" on an H200 (0.67-0.74x) and on the
        CPU (docs/performance.md, change 8); kept for measurement. ``"records"``: the scatter
        pass with the partner's terms (force, torque, the books' dissipative forces) written once
        per half-list slot instead of added with float atomics, then a per-particle pass sums them
        over the reverse rows (built at each rebuild, in slot order): no float atomics in the pair
        terms, each pair evaluated once, and a fixed summation order (bit-reproducible on CUDA);
        for CUDA, where the 3D pass is bound by its float atomics (docs/performance.md, change 17).
        ``"full"``: a full pair list (each pair in both particles' rows, the owner's slots first,
        each row with its own copy of the pair's springs); every thread evaluates all its pairs
        from the owner's side, as the gather pass does, and writes only its own row: no float
        atomics, no records, no reverse rows; twice the pair arithmetic and list (docs/performance.md,
        change 19). ``contacts()``, the stores and the pair count see the owned slots only.
        ``"lanes"`` (2D or 3D, float32, the linear law without rolling resistance; with the energy books,
        walls at rest; on the CPU threads over window-aligned blocks): the scatter pass's pair terms for eight
        rows at once, a row a lane of 256-bit vectors (:mod:`warpdem.engine.lanes`), over a sliced list
        of 8 lanes (its rows ordered by count in windows of ``list_sort`` = 64), a slice's k-th contacts
        skipped where none of the eight touches, holds a spring or may get the kick window's dashpot, then
        the wall contacts per particle (``forces_walls``); output steps take the
        scatter pass. The same law operation for operation, the sums in another order
        (tests/verification/test_lanes.py); for the CPU, where Warp's kernels are scalar loops
        (docs/performance.md, change 102).
    cpu_threads: threads for the CPU backend's per-step force pass (default 1; 0: one per core
        this process may use); ignored on CUDA. Blocks of rows in cell order, in two phases so
        no two threads write the same particle; bit-reproducible for a given count (see
        :meth:`_init_threads`).
    books: how the scatter pass books the partner's half of the dissipation books (track_energy):
        ``"atomic"`` (default; env ``WARPDEM_BOOKS`` overrides it) scatters it to the partner's
        fd, fdt with float atomics for the next ``integrate`` (the torque's half is tq's: every
        contact torque is dissipative); ``"contact"`` keeps it in the pair's slot and the owner
        books it in the next force pass (no float atomics for the books: 4 fewer per pair in 2D, 6
        in 3D; +20 B / +36 B of records per pair, and a per-particle own-side torque tdt). The same sums in
        another order (tests/verification/test_force_pass.py). Measured slower on both devices
        ("contact" / "atomic": 0.95 on the 2-core CPU, 0.91 (2D) and 0.95 (3D) on an H200:
        docs/performance.md, change 6); kept for measurement on other hardware. The gather and
        pair passes need neither.
    list_lanes: the pair list's layout: 1 = CSR (each row's slots contiguous); L > 1 = sliced
        ELL, slices of L rows where slot k of row i sits at the slice's start + L k + its lane,
        so the k-th slots of a CUDA warp's rows are contiguous and per-slot writes (the
        tangential springs, the per-contact stores and records) coalesce; costs padding up to L
        x the longest row per slice. Default (``None``; env ``WARPDEM_LIST_LANES`` overrides it):
        32 for 3D scenes on CUDA with the scatter, records or full pass (H100, 1e6 spheres: force pass
        1054 -> 910 µs, bench 1.10x), else 1 (2D on the H100: 0.98x; the CPU gains nothing from
        coalescing). Needs cpu_threads = 1 and the scatter, records or full pass.
    list_sort: a sliced list's rows ordered by their pair counts in windows of this many rows (a multiple
        of list_lanes; 0 = as they come), so the rows of a slice are of about one length and the slices
        carry little padding: row i's slots stay at start[i] + L k, and ``pair_rows[s L + l]`` is the row in
        lane l of slice s. Default (``None``): :data:`LANE_SORT` (64) with the lane pass, whose cost is the
        slots (the 3D orifice silo's half list: padding x2.09 -> x1.16), else 0 (env ``WARPDEM_LIST_SORT``
        for a sliced list); the scatter pass reads any order.
    capture_rebuild: run the neighbour rebuild up to its one host sync (finite check, sort, reorder,
        the lists' count passes and scans) as a captured graph over the capacity, one per set of
        double buffers, replayed by one launch (see :meth:`_rebuild_captured`). Default (``None``;
        env ``WARPDEM_CAPTURE_REBUILD`` = 0 / 1 overrides it): on for CUDA, where the ~20 launches
        one by one cost the host ~1.3 ms per rebuild (docs/performance.md, change 33), off on the
        CPU (no gain measured there). Results are bit-identical either way
        (tests/verification/test_rebuild_capture.py). Off whatever is asked with cpu_threads > 1,
        the contact books or moving walls.
    capture_blocks: deferred-sync blocks (``sync_every`` > 1) as captured graphs of 2^k steps
        (:meth:`_block_graph`). Default (``None``; env ``WARPDEM_CAPTURE_BLOCKS`` = 0 / 1): on for CUDA.
        Off with cpu_threads > 1.
    queue_blocks: keep one deferred-sync block queued on the device ahead of the host's read of the
        last one (:meth:`_run_queued`), so that the GPU runs the next block while the host reads the
        status, drains the gauge and plans. A block queued behind one that needs a neighbour rebuild
        does nothing (that block zeroed the live count on the device) and costs only its launches.
        Default (``None``; env ``WARPDEM_QUEUE_BLOCKS`` = 0 / 1): on for CUDA. Results are bit-identical
        either way (tests/verification/test_queued_blocks.py). Off with ``graphs`` or cpu_threads > 1.
    defer_rebuild: with ``queue_blocks``, launch the neighbour rebuild whole, with no host sync, and
        read its status back with the next block's (:meth:`_rebuild_deferred`): the host queues the
        rebuild, the step's force pass and the next block while the device runs them. A list that
        outgrew its arrays stops the device until the host has grown and filled it. Default (``None``;
        env ``WARPDEM_DEFER_REBUILD`` = 0 / 1): on where the blocks are queued, with the scatter or full
        pass and without the contact books or moving walls. Results are bit-identical either way.
    capture_tail: with ``defer_rebuild`` and ``capture_rebuild``, the deferred rebuild's
        tail (``guard_lists``, the fill passes, the step's force pass) as one captured graph per buffer
        set (:meth:`_tail_graph`). Default (``None``; env ``WARPDEM_CAPTURE_TAIL`` = 0 / 1): on wherever
        the rebuild is deferred and captured, on a CSR list (the seed hopper on an H200: 63.6 -> 53.8 us a
        step, issue 8 session 15) and on a sliced list (change 73; on an H100, session 31, with the
        speculative rebuild it allows: 3D 1.04-1.09x at 1e5 spheres, 1.007x at 1e6). Results are
        bit-identical either way.
    speculate_rebuild: with ``capture_tail`` on CUDA, queue the neighbour rebuild (its count part, tail and
        the step's force pass, one captured graph) behind a queued block that is expected to stop for it,
        under a device-side condition (the rebuild flag), before the host waits for that block: the device
        rebuilds while the host reads the block's status, instead of idling until the host has read it
        and launched the rebuild (:meth:`_speculate_rebuild`). The same launches in the same order.
        Default (``None``; env ``WARPDEM_SPECULATE_REBUILD`` = 0 / 1 overrides it): on wherever it applies
        (session 28, H100: the seed hopper 41.3 -> 35.3 us a step; the 2D bench 1.03x at 12k, 1.05x at 1e5).
    queue_output: with ``defer_rebuild`` and the fused tick, an advance's last step is queued as a block's
        step is (:meth:`_last_queued`, change 91): its force pass stops it on the device when it needs a
        rebuild or a particle left the domain, the rebuild is queued behind it under that flag (CUDA,
        speculating), and with ``store`` the finite check and the diagnostics' sums are queued behind that,
        all read back by one wait instead of the four reads (and the host's launches between them) of the
        step run one by one. :meth:`diagnostics` then reads nothing. Default (``None``; env
        ``WARPDEM_QUEUE_OUTPUT`` = 0 / 1 overrides it): on wherever it applies. Results are bit-identical
        either way (tests/verification/test_queued_output.py).
    packed_acc: keep each particle's force, dissipative forces and torque in one packed record
        (``f``, ``fd``, ``fdt``, ``tq`` are strided views of ``_acc``), so that the scatter pass adds a
        pair's partner terms and its owner's sums with 128-bit vector reductions (``red.global.add.v4.f32``
        on sm_90: one transaction for four floats; the record: scene.acc_layout). Float32, the scatter pass
        (2D, or 3D asked for with force_pass="scatter"; the full pass adds no atomics), no
        rolling resistance (whose two torque terms would be summed in another order) and not in Warp's
        deterministic mode (the reductions bypass it). With the contact books (``books="contact"``) only where
        asked for (True, or the env at 1; change 87: 0.63x the atomic books on an H200 at 2D 1e6, so not a
        default): the record then holds the force and torque alone, one vector reduction a pair, and fd, fdt,
        tdt stay arrays of their own, i's side of the books stored by its thread. With the packed records on
        CUDA a pair's partner terms for a row 1-3 rows on in the same warp are handed over in shared memory
        and added with that row's own sums (``Features.warp_merge``, change 88: 1.04-1.05x on an H200; env
        ``WARPDEM_WARP_MERGE`` = 0 turns it off, 1 builds it on the CPU too, where it is the plain pass).
        ``WARPDEM_PACKED_STATE=1`` (2D float32; change 89, not yet measured on a GPU): x, rad and inv_m are
        views of one 16-byte record a particle, and with damping v and vd of another, which the force pass
        reads by one load each.
        Default (``None``; env ``WARPDEM_PACKED_ACC`` = 0 / 1):
        on CUDA (H100, 1e6 particles with the books: the force pass ~35 µs a step faster in 2D and ~500 µs
        in 3D with force_pass="scatter"; the seed hopper even: docs/performance.md, change 45), off on the CPU
        (2-5 % slower there: its sums are plain adds either way). Results are bit-identical either way on
        the CPU (tests/verification/test_packed_acc.py).
    """

    #: the displacement bound's threshold (change 97) as a fraction of skin/2: a row whose bound passes it tests
    #: its displacement against x_ref. Below 1 against float rounding; a negative value has every row test (the
    #: bound's kernels with the test of every row: tests/verification/test_disp_bound.py compares the two on CUDA,
    #: where a kernel variant without the bound may round differently)
    _disp_frac: float = 1.0 - 1e-5

    def __init__(
        self,
        scene: Scene,
        positions: np.ndarray,
        velocities: np.ndarray | None = None,
        spins: np.ndarray | None = None,
        *,
        device: str = "cpu",
        precision: str = "float32",
        dt: float | None = None,
        dt_fraction: float = 0.05,
        skin: float | None = None,
        ids: np.ndarray | None = None,
        gauge: Gauge | None = None,
        track_energy: bool = True,
        max_overlap_warn: float = 0.05,
        max_overlap_error: float | None = 0.4,
        state_dir: str | os.PathLike | None = None,
        allow_unstable_dt: bool = False,
        graphs: bool | None = None,
        graph_block: int = 32,
        sync_every: int = 1,
        rebuild_every: int = 0,
        deterministic: bool | str = False,
        force_pass: str | None = None,
        cpu_threads: int = 1,
        books: str | None = None,
        list_lanes: int | None = None,
        list_sort: int | None = None,
        capture_rebuild: bool | None = None,
        capture_blocks: bool | None = None,
        queue_blocks: bool | None = None,
        defer_rebuild: bool | None = None,
        capture_tail: bool | None = None,
        speculate_rebuild: bool | None = None,
        packed_acc: bool | None = None,
        queue_output: bool | None = None,
    ) -> None:
        self.scene = scene
        self.dim = d = scene.dim
        n = scene.count
        x0 = np.asarray(positions, dtype=np.float64).reshape(n, d) if n else np.zeros((0, d))
        if not np.all(np.isfinite(x0)):
            raise SceneError("positions must be finite")
        _refuse_coincident(x0.astype(_np_scalar(precision)), ids, "positions")
        if books is None:
            books = os.environ.get("WARPDEM_BOOKS", "") or "atomic"
        if books not in ("contact", "atomic"):
            raise SceneError(f"books must be 'contact' or 'atomic', got {books!r}")
        if force_pass is None:
            force_pass = os.environ.get("WARPDEM_FORCE_PASS", "") or "scatter"
        if force_pass not in FORCE_PASSES:
            raise SceneError(f"force_pass must be one of {', '.join(map(repr, FORCE_PASSES))}, got {force_pass!r}")
        self.books = books
        if force_pass == "lanes":
            _check_lanes(scene, precision, track_energy, cpu_threads, list_lanes)
            list_lanes = 8
        if list_lanes is None:
            env = os.environ.get("WARPDEM_LIST_LANES", "")
            sliced = d == 3 and wp.get_device(device).is_cuda and force_pass in ("scatter", "records", "full")
            list_lanes = int(env) if env else (32 if sliced and cpu_threads == 1 else 1)
        if isinstance(list_lanes, bool) or not isinstance(list_lanes, (int, np.integer)) or list_lanes < 1:
            raise SceneError(
                f"list_lanes must be an integer >= 1 (rows per slice of the pair list), got {list_lanes!r}"
            )
        if list_lanes > 1 and force_pass in ("gather", "pairs"):
            raise SceneError(f"list_lanes = {list_lanes} (sliced ELL pair list) works with force_pass 'scatter', "
                             f"'records' or 'full', not {force_pass!r}")
        if force_pass == "full" and cpu_threads != 1:  # (its search adds the owned pairs with a plain add on CPU)
            raise SceneError(f"force_pass 'full' needs cpu_threads = 1 (the full pass has no CPU-thread plan and is "
                             f"slower than 'scatter' on the CPU), got {cpu_threads!r}")
        if list_lanes > 1 and cpu_threads != 1 and force_pass != "lanes":
            raise SceneError(
                f"list_lanes = {list_lanes} (sliced ELL pair list) needs cpu_threads = 1, got {cpu_threads!r}"
            )
        self.list_lanes = int(list_lanes)
        if list_sort is None:  # (the lane pass: windows of 64 rows, change 103; WARPDEM_LIST_SORT for the others)
            env = os.environ.get("WARPDEM_LIST_SORT", "")
            list_sort = LANE_SORT if force_pass == "lanes" else (int(env) if env and list_lanes > 1 else 0)
        if isinstance(list_sort, bool) or not isinstance(list_sort, (int, np.integer)) or list_sort < 0 or (
            list_sort > 0 and (list_lanes == 1 or list_sort % list_lanes != 0)
        ):
            raise SceneError(
                f"list_sort must be 0 or, with a sliced list (list_lanes = {list_lanes} here, > 1 needed), a multiple "
                f"of list_lanes (rows per window ordered by their pair counts), got {list_sort!r}"
            )
        self.list_sort = int(list_sort)
        asked = packed_acc is not None
        if packed_acc is None:  # (default on CUDA: measured in docs/performance.md, change 45)
            env = os.environ.get("WARPDEM_PACKED_ACC", "")
            asked = env in ("0", "1")
            packed_acc = env == "1" if asked else wp.get_device(device).is_cuda
        packed = 0  # (not in Warp's deterministic mode: the vector reductions are plain float atomics)
        from warpdem.engine.checkpoint import deterministic_mode

        cbooks = books == "contact" and track_energy and force_pass == "scatter"
        # (the contact books on packed records, change 87: only where asked for, not yet measured on a GPU)
        if packed_acc and precision == "float32" and force_pass == "scatter" and not scene.rolling and (
            asked or not cbooks
        ) and deterministic_mode(deterministic) is None:
            packed = acc_layout(d, track_energy and not cbooks, scene.friction)[1]
        self.packed_acc = packed > 0
        self.features = Features.of(
            scene,
            precision,
            gauge=gauge is not None,
            track_energy=track_energy,
            contact_books=books == "contact" and force_pass == "scatter",
            list_lanes=self.list_lanes,
            list_sort=self.list_sort,
            full_list=force_pass == "full",
            packed=packed,
            first_partner=force_pass != "gather",
            # (the scatter pass alone; WARPDEM_BOOKS_IN_INTEGRATE=0: the force pass books the first half of the
            # work per contact, as before change 64)
            books_in_integrate=force_pass == "lanes" or force_pass == "scatter"
            and os.environ.get("WARPDEM_BOOKS_IN_INTEGRATE", "1") != "0",
            # (change 88: on CUDA by default; WARPDEM_WARP_MERGE=0 off, =1 also on the CPU, where it is the plain
            # packed pass, bit for bit)
            warp_merge={"0": False, "1": True}.get(os.environ.get("WARPDEM_WARP_MERGE", ""),
                                                   wp.get_device(device).is_cuda),
            # (change 89: asked for by WARPDEM_PACKED_STATE=1, 2D float32; 0.979-0.985x on an H200, session 41)
            packed_state=os.environ.get("WARPDEM_PACKED_STATE", "") == "1",
            # (change 97: asked for by WARPDEM_DISP_BOUND=1. Opt-in: it saves the x_ref load, 1.8 % at 2D 1e6 on an
            # H100 (session 43); its layouts 1-3 cost more, 0.90x at best on an H200 (session 44); layout 4, a slot
            # a warp, is not yet measured. On the CPU a slot a row: no gain, for the tests)
            disp_bound=os.environ.get("WARPDEM_DISP_BOUND", "") == "1",
            # (change 99: the same lists and springs, by default; 1.011-1.014x at 2D 1e6 on an H200, session 45;
            # WARPDEM_REMAP_BREAK=0 reads the whole row, as before)
            remap_break=os.environ.get("WARPDEM_REMAP_BREAK", "1") != "0",
            # (change 100: asked for by WARPDEM_SPLIT_SEARCH=1; the same lists, not yet measured on a GPU)
            split_search=os.environ.get("WARPDEM_SPLIT_SEARCH", "") == "1",
            # (change 101: asked for by WARPDEM_WAVE_FIT=1; the register cap that runs the rows in fewer waves)
            forces_cap=_wave_fit(wp.get_device(device), d, n, packed, track_energy, force_pass),
            # (change 108: integrate writes the lane pass's records on the CPU; WARPDEM_LANE_PACK=0 leaves them to
            # the lane pass's own packing pass, as before)
            lane_pack=force_pass == "lanes" and not wp.get_device(device).is_cuda
            and os.environ.get("WARPDEM_LANE_PACK", "1") != "0",
            # (change 109: the CPU lane pass's walls-only pass over the rows with wall candidates; WARPDEM_WALL_ROWS=0
            # launches it over every row, as before)
            wall_rows=force_pass == "lanes" and not wp.get_device(device).is_cuda
            and os.environ.get("WARPDEM_WALL_ROWS", "1") != "0",
        )
        self._lanes_fresh = None  # x.ptr of the state integrate packed into the lane records (change 108)
        self._wrows_m = None  # rows in _wrows, the walls-only pass's (change 109); None: made at its next pass
        self.deterministic, self.k = self._select_kernels(deterministic)  # mode: None (off) or Warp's
        self.device = wp.get_device(device)
        self.precision = precision
        self._np = _np_scalar(precision)
        self.launched: Counter[str] = Counter()
        self.max_overlap_warn = float(max_overlap_warn)
        if max_overlap_error is not None and not (float(max_overlap_error) > 0.0):
            raise SceneError(f"max_overlap_error must be > 0 (a fraction of d) or None, got {max_overlap_error!r}")
        self.max_overlap_error = None if max_overlap_error is None else float(max_overlap_error)
        self._overlap_lim = 1e30 if max_overlap_error is None else float(max_overlap_error)
        self.state_dir = state_dir
        self.graphs = False if graphs is None else bool(graphs)  # opt-in: see docs/performance.md
        if self.features.moving_walls:
            self.graphs = False  # the force pass takes the time per step and walls trigger rebuilds (host)
        if int(graph_block) < 1:
            raise SceneError(f"graph_block must be >= 1, got {graph_block!r}")
        self.graph_block = int(graph_block)
        if isinstance(sync_every, bool) or not isinstance(sync_every, (int, np.integer)) or sync_every < 1:
            raise SceneError(f"sync_every must be an integer >= 1 (steps per host sync), got {sync_every!r}")
        self.sync_every = int(sync_every)
        if isinstance(rebuild_every, bool) or not isinstance(rebuild_every, (int, np.integer)) or rebuild_every < 0:
            raise SceneError(
                f"rebuild_every must be an integer >= 0 (steps between forced neighbour rebuilds; 0: off), "
                f"got {rebuild_every!r}"
            )
        self.rebuild_every = int(rebuild_every)
        if self.features.moving_walls:
            self.sync_every = 1  # the force pass takes the time of each step from the host
        self.force_pass = force_pass
        if force_pass == "gather":
            self.graphs = False  # the history buffers swap on the host after every force pass
            self.sync_every = 1
        self._init_threads(cpu_threads)
        # the neighbour rebuild up to its host sync as a captured graph (see _rebuild_captured): default on
        # CUDA; env WARPDEM_CAPTURE_REBUILD (0 / 1) overrides the default. Not with the CPU threads (their
        # searches are direct calls), the contact books (flushed on the host first) or moving walls (the
        # search takes the time from the host)
        if capture_rebuild is None:
            env = os.environ.get("WARPDEM_CAPTURE_REBUILD", "")
            capture_rebuild = env == "1" if env in ("0", "1") else self.device.is_cuda
        self.capture_rebuild = (
            bool(capture_rebuild) and self._pool is None and not self.features.contact_books
            and not self.features.moving_walls
        )
        # deferred-sync blocks (sync_every > 1) as captured graphs (see _block_graph): default on CUDA; env
        # WARPDEM_CAPTURE_BLOCKS (0 / 1) overrides it. Not with the CPU threads (a capture runs the serial pass)
        if capture_blocks is None:
            env = os.environ.get("WARPDEM_CAPTURE_BLOCKS", "")
            capture_blocks = env == "1" if env in ("0", "1") else self.device.is_cuda
        self.capture_blocks = bool(capture_blocks) and self._pool is None
        # a deferred-sync step's tick (count the step, stop the block for a rebuild) done by its force pass instead
        # of a launch of its own (change 74): the scatter and full passes, one launch over all rows (not the CPU
        # threads, whose blocks run side by side). Default on: tested bit for bit on the CPU; on an H100 (session 31)
        # its CUDA tests pass and it is 1.00-1.03x on the 2D bench, 1.015x a step on the seed hopper; env
        # WARPDEM_FUSED_TICK (0 / 1) overrides the default
        fuse = os.environ.get("WARPDEM_FUSED_TICK", "") != "0"
        self._fuse_tick = fuse and self._pool is None and force_pass in ("scatter", "full")
        # one deferred block queued ahead of the host's read (see _run_queued): default on CUDA; env
        # WARPDEM_QUEUE_BLOCKS (0 / 1) overrides it
        if queue_blocks is None:
            env = os.environ.get("WARPDEM_QUEUE_BLOCKS", "")
            queue_blocks = env == "1" if env in ("0", "1") else self.device.is_cuda
        self.queue_blocks = bool(queue_blocks) and self._pool is None and not self.graphs
        # with queued blocks, the neighbour rebuild read back with the next block (see _rebuild_deferred):
        # default on where the blocks are queued; env WARPDEM_DEFER_REBUILD (0 / 1) overrides it. Only with
        # the scatter and full passes (the others build more on the host from the lists' totals)
        if defer_rebuild is None:
            env = os.environ.get("WARPDEM_DEFER_REBUILD", "")
            defer_rebuild = env == "1" if env in ("0", "1") else True
        self.defer_rebuild = (
            bool(defer_rebuild) and self.queue_blocks and force_pass in ("scatter", "full")
            and not self.features.contact_books and not self.features.moving_walls
        )
        self.list_regrows = 0  # deferred rebuilds whose lists outgrew their arrays (grown, filled again)
        # the deferred rebuild's tail as a captured graph (see _tail_graph): default on where the rebuild
        # is deferred and captured; env WARPDEM_CAPTURE_TAIL (0 / 1) overrides it
        # (a sliced list's tail too since change 73, on CUDA by default since it ran there in session 31)
        if capture_tail is None:
            capture_tail = os.environ.get("WARPDEM_CAPTURE_TAIL", "") != "0"
        self.capture_tail = bool(capture_tail) and self.defer_rebuild and self.capture_rebuild
        self._tail_seeded = False  # the first tail runs eagerly: its kernels load outside any capture
        # the rebuild queued under a device-side condition behind a block expected to stop for it (see
        # _speculate_rebuild): on by default (CUDA with the captured tail); env WARPDEM_SPECULATE_REBUILD (0 / 1)
        if speculate_rebuild is None:
            speculate_rebuild = os.environ.get("WARPDEM_SPECULATE_REBUILD", "") != "0"
        self.speculate_rebuild = bool(speculate_rebuild) and self.capture_tail and self.device.is_cuda
        self.speculated_rebuilds = 0  # rebuilds run from a speculative graph (the block stopped for one)
        # an advance's last step and its output queued, read back by one wait (see _last_queued): on by default
        # wherever it applies; env WARPDEM_QUEUE_OUTPUT (0 / 1) overrides it
        if queue_output is None:
            env = os.environ.get("WARPDEM_QUEUE_OUTPUT", "")
            queue_output = env == "1" if env in ("0", "1") else True
        self.queue_output = bool(queue_output) and self.defer_rebuild and self._fuse_tick
        self._out_snap: tuple | None = None  # its read-back (made at first use): status, finite check, sums, event
        self.queued_outputs = 0  # advances whose last step and output came back by one wait
        self.queued_stops = 0  # queued last steps that stopped for a rebuild (forced, displacement or removal)
        self.output_captures = 0  # graphs of the queued output captured (see _output_graph)
        self._snaps: list[tuple] | None = None  # the queued blocks' two read-back slots (made at first use)
        self._step_dev_at = -1  # the step count the device's counter is known to hold (-1: not known)
        self.queued_blocks = 0  # blocks launched while the one before was not read yet

        # ---- time step
        self.dt_critical = scene.critical_time_step()
        if dt is None:
            if not (0.0 < dt_fraction <= 1.0):
                raise SceneError(f"dt_fraction must be in (0, 1], got {dt_fraction!r}")
            dt = dt_fraction * self.dt_critical if math.isfinite(self.dt_critical) else 1e-4
        if not (math.isfinite(dt) and dt > 0):
            raise SceneError(f"dt must be a positive time in s, got {dt!r}")
        if dt > self.dt_critical and not allow_unstable_dt:
            raise SceneError(
                f"dt = {dt:.4g} s exceeds the stability limit {self.dt_critical:.4g} s "
                f"(2/omega_max of the stiffest contact on the lightest particle); use dt <= that"
            )
        self.dt_damped_limit = scene.damped_time_step_limit()
        if dt > self.dt_damped_limit and not allow_unstable_dt:
            raise SceneError(
                f"dt = {dt:.4g} s exceeds the stability limit {self.dt_damped_limit:.4g} s of the damped "
                f"contacts (leapfrog with the dashpot scheme: omega0 dt <= stable_omega_dt(zeta), "
                f"warpdem.engine.laws); use dt <= that"
            )
        packed_limit = scene.damped_time_step_limit(packed=True)
        if dt > packed_limit:  # accepted: a loose flow is stable; a settled packing is not
            warnings.warn(
                f"dt = {dt:.4g} s exceeds {packed_limit:.4g} s, the stable step of the damped normal modes of a "
                f"close-packed region (Scene.damped_time_step_limit(packed=True)): a settled packing may chatter "
                f"(contact and wall forces alternating step by step, not seen by the kinetic energy)",
                RuntimeWarning,
                stacklevel=2,
            )
        self.dt = float(dt)

        # ---- neighbour grid
        dom = scene.domain
        rmin = float(scene.radius.min()) if n else 1.0
        rmax = float(scene.radius.max()) if n else 1.0
        self._r_max = rmax  # (a full list's search reaches r_i + r_max + skin)
        # the smallest radius on the device, in the run's precision (pair_search: its rows skip the cells before
        # their own, change 75; lowered in place by add_particles, so a captured rebuild stays valid). Env
        # WARPDEM_SEARCH_SKIP=0 puts 0 there: no row skips (the same lists; for measurements)
        self._r_min = rmin
        self._search_skip = os.environ.get("WARPDEM_SEARCH_SKIP", "") != "0"
        # the pair count pass without a branch on the distance test (change 79): on the CPU; env
        # WARPDEM_COUNT_EVERY = 0 / 1 overrides it (the same lists; for measurements on CUDA)
        env = os.environ.get("WARPDEM_COUNT_EVERY", "")
        self._count_every = int(env != "0") if env else int(self.device.is_cpu)
        # a particle that leaves the domain is removed at the next rebuild, frozen and out of every contact until
        # then (change 80); env WARPDEM_REMOVE_AT_ONCE=1 flags a rebuild for it at once, as before (measurements)
        self._remove_now = int(os.environ.get("WARPDEM_REMOVE_AT_ONCE", "") == "1")
        self._r_min_dev = wp.array(np.array([rmin if self._search_skip else 0.0], dtype=_np_scalar(precision)),
                                   device=device)
        self.skin = float(skin) if skin is not None else 0.5 * rmin
        if not (math.isfinite(self.skin) and self.skin > 0):
            raise SceneError(f"skin must be a positive length in m, got {skin!r}")
        box = dom.hi - dom.lo
        cell = 2.0 * rmin + self.skin
        dims = np.ones(3, dtype=np.int64)
        csize = np.empty(d)
        for a in range(d):
            if dom.periodic[a]:
                reach = 2.0 * (2.0 * rmax + self.skin)
                if box[a] <= reach:
                    raise SceneError(
                        f"periodic axis {a}: domain length {box[a]:.4g} m must exceed twice the "
                        f"interaction reach 2*(2 r_max + skin) = {reach:.4g} m"
                    )
                dims[a] = max(1, int(box[a] // cell))
                csize[a] = box[a] / dims[a]
            else:
                dims[a] = max(1, int(math.ceil(box[a] / cell)))
                csize[a] = cell
        n_cells = int(np.prod(dims))
        if n_cells > 2**31 - 2:
            raise SceneError(f"neighbour grid of {n_cells} cells is too large for int32 indices")
        self._dims = wp.vec3i(*[int(v) for v in dims])
        self._n_cells = n_cells
        # the sort keys lie in [0, n_cells] (n_cells: a removed particle): the radix sort need only
        # look at that many low bits (CUB: one pass per 8 bits; the seed hopper's 14 bits take 2 of 4)
        self._key_bits = max(1, n_cells.bit_length())
        self._inv_cell = self.k.vec(*(1.0 / csize))
        self._lo = self.k.vec(*dom.lo)
        self._hi = self.k.vec(*dom.hi)
        self._box = self.k.vec(*box)
        self._gravity = self.k.vec(*scene.gravity)

        # ---- books
        self.time = 0.0
        self.step_count = 0
        self.rebuild_count = 0
        self.removed_ids: list[np.ndarray] = []
        self.removed_steps: list[np.ndarray] = []
        self.removed_count = 0
        self.removed_mass = 0.0
        self.removed_energy = 0.0  # kinetic + gravitational energy carried out [J]
        self.max_overlap_seen = 0.0  # largest max-overlap / d seen at a diagnostics step
        self._overlap_warned = False
        self.injected_energy = 0.0  # kinetic + gravitational energy brought in by add_particles [J]
        self.injected_count = 0
        self._removed_dissipation = np.zeros(2)  # damping, friction books of removed particles
        self._events_pid: list[np.ndarray] = []
        self._events_step: list[np.ndarray] = []
        self._stored_step = -1
        self._lg_step, self._lg_time, self._lg_n = 0, 0.0, -1  # the last good state's step, time, rows (-1: none)

        self._synced = False  # _sync has run on the current state
        self.block_dim = 256  # threads per block of the CUDA launches (Warp's, unless WARPDEM_BLOCK_DIM)
        self._bd: dict[str, int] = {}
        self._bd_forces: dict[str, int] = {}
        with wp.ScopedDevice(self.device):
            self._alloc_particles(scene, x0, velocities, spins, ids)
            self.block_dim = self._pick_block_dim()
            # (passed to CUDA launches only when asked for: a block size is a module variant of its own)
            self._bd = {"block_dim": self.block_dim} if self.device.is_cuda and self.block_dim != 256 else {}
            # the force passes in blocks of 128 on CUDA (2D scatter with change 64's 96 registers: 20 warps an SM
            # instead of 16; session 24, docs/performance.md, change 65); WARPDEM_FORCES_BLOCK_DIM overrides it
            # (0: the other launches' block)
            fb = self._pick_block_dim("WARPDEM_FORCES_BLOCK_DIM") if self.device.is_cuda else 0
            self._bd_forces = {"block_dim": fb} if fb and fb != self.block_dim else self._bd
            self._alloc_walls(scene)
            self._alloc_gauge(gauge)
            self._alloc_contacts()
            self._rebuild()
            self._forces(store=True)
            self._check_finite("start")  # also keeps the initial state as the last good one
            # leapfrog start: v_{-1/2} = v_0 - dt/2 a_0
            self._launch(
                "kick",
                [
                    self.n,
                    self.v,
                    self.w,
                    self.f,
                    self.tq,
                    self.inv_m,
                    self.inv_i,
                    self._gravity,
                    self.k.scalar(-0.5 * self.dt),
                ],
            )

    # ================================================================== allocation
    def __setattr__(self, name: str, value: Any) -> None:
        # every device array set on the simulation (allocated, grown, a double buffer swapped) counts one
        # generation up, so that the arrays' identity key of the captured graphs is made again only then
        # (:meth:`_arrays_key`)
        if isinstance(value, wp.array):
            object.__setattr__(self, "_agen", self.__dict__.get("_agen", 0) + 1)
        object.__setattr__(self, name, value)

    def _arrays_key(self) -> tuple:
        """The (pointer, shape) of every device array the simulation holds, less :attr:`_RB_UNKEYED`: the
        key of the captured rebuilds and blocks. Made again only when an array was set since the last
        call (the generation :meth:`__setattr__` counts): ~30-40 us of host time for ~130 arrays, paid
        at each deferred block before (issue 8, session 14)."""
        d = self.__dict__
        if d.get("_akey_gen") != d["_agen"]:
            key = tuple((a.ptr, a.shape) for name, a in d.items()
                        if isinstance(a, wp.array) and name not in self._RB_UNKEYED)
            object.__setattr__(self, "_akey", key)
            object.__setattr__(self, "_akey_gen", d["_agen"])
        return d["_akey"]

    def _arr(self, data, dtype):
        return wp.array(data, dtype=dtype, device=self.device)

    def _empty(self, dtype):
        return wp.empty(0, dtype=dtype, device=self.device)

    def _alloc_particles(self, scene: Scene, x0, velocities, spins, ids) -> None:
        k, n, d = self.k, scene.count, self.dim
        self.n = n
        f = self.features
        cap = max(n, 1)
        vel = np.zeros((n, d)) if velocities is None else np.asarray(velocities, dtype=np.float64).reshape(n, d)
        pid = np.arange(n, dtype=np.int32) if ids is None else np.asarray(ids, dtype=np.int32).reshape(n)
        inv_m0, inv_i0 = self._inverse_masses(scene.radius)

        def two(data, dtype):
            a = self._arr(data, dtype) if n else wp.zeros(cap, dtype=dtype)
            return a, wp.empty_like(a)

        if f.packed_state:  # x, rad, inv_m (and v, vd): views of the records [x, r, 1/m], [v, v~] (change 89)
            rec = np.zeros((cap, 4), dtype=np.float32)
            rec[:n, :2], rec[:n, 2], rec[:n, 3] = x0, scene.radius, inv_m0
            self._xs, self._xs2 = self._arr(rec, wp.vec4f), wp.zeros(cap, dtype=wp.vec4f)
            if f.damping:  # (v~ starts as v: see below)
                rec = np.zeros((cap, 4), dtype=np.float32)
                rec[:n, :2] = rec[:n, 2:] = vel
                self._vs, self._vs2 = self._arr(rec, wp.vec4f), wp.zeros(cap, dtype=wp.vec4f)
            self._state_views()
        else:
            self.x, self.x2 = two(x0.astype(self._np), k.vec)
            self.rad, self.rad2 = two(scene.radius.astype(self._np), k.scalar)
            self.inv_m, self.inv_m2 = two(inv_m0, k.scalar)
        if not (f.packed_state and f.damping):
            self.v, self.v2 = two(vel.astype(self._np), k.vec)
        self.pid, self.pid2 = two(pid, wp.int32)
        self.f = wp.zeros(cap, dtype=k.vec)
        self.x_ref = wp.zeros(cap, dtype=k.vec)
        # the displacement bound's slots (change 97: a warp's rows' bound on CUDA, a row's on the CPU, float32 bits;
        # zeroed with x_ref's reset at every rebuild, see integrate); empty without the bound
        on = self.features.disp_bound
        self._dslots = wp.zeros(cap, dtype=wp.uint32) if on else self._empty(wp.uint32)
        self.dead = wp.zeros(cap, dtype=wp.int32)
        if f.spin:
            if spins is None:
                w0 = np.zeros(n) if d == 2 else np.zeros((n, 3))
            else:
                w0 = np.asarray(spins, dtype=np.float64).reshape((n,) if d == 2 else (n, 3))
            self.w, self.w2 = two(w0.astype(self._np), k.spin_t)
            self.tq = wp.zeros(cap, dtype=k.spin_t)
            self.inv_i, self.inv_i2 = two(inv_i0, k.scalar)
            self.w_sync = wp.zeros(cap, dtype=k.spin_t)
        else:
            self.w = self.w2 = self.tq = self.w_sync = self._empty(k.spin_t)
            self.inv_i = self.inv_i2 = self._empty(k.scalar)
        if f.track_energy:
            self.e_damp, self.e_damp2 = two(np.zeros(n), wp.float64)
            self.fd = wp.zeros(cap, dtype=k.vec)  # dissipative forces booked at the next integrate
            if f.friction:
                self.e_fric, self.e_fric2 = two(np.zeros(n), wp.float64)
                self.fdt = wp.zeros(cap, dtype=k.vec)
                # the books' torque is tq itself (integrate); only the contact books keep i's own side
                self.tdt = wp.zeros(cap, dtype=k.spin_t) if f.contact_books else self._empty(k.spin_t)
            else:
                self.e_fric = self.e_fric2 = self._empty(wp.float64)
                self.fdt, self.tdt = self._empty(k.vec), self._empty(k.spin_t)
        else:
            self.e_damp = self.e_damp2 = self.e_fric = self.e_fric2 = self._empty(wp.float64)
            self.fd = self.fdt = self._empty(k.vec)
            self.tdt = self._empty(k.spin_t)
        # dashpot velocity estimates v~_{n+1} (written by integrate; v_0 for the first forces)
        if f.damping:
            if not f.packed_state:
                self.vd, self.vd2 = two(vel.astype(self._np), k.vec)
        else:
            self.vd = self.vd2 = self._empty(k.vec)
        if f.dashpot3:  # a_{n-1} for the third-order dashpot estimate; a free particle's at the start
            a0 = np.broadcast_to(np.asarray(scene.gravity, dtype=self._np), vel.shape)
            self.ap, self.ap2 = two(np.ascontiguousarray(a0), k.vec)
        else:
            self.ap = self.ap2 = self._empty(k.vec)
        if f.damping and f.tangential_damping:
            self.wd, self.wd2 = two(w0.astype(self._np), k.spin_t)
        else:
            self.wd = self.wd2 = self._empty(k.spin_t)
        self._acc = wp.zeros(cap * f.packed // 4, dtype=wp.vec4f)  # (0 rows when not packed)
        self._acc_views()
        self._no_rec = self._empty(vec8f)  # (integrate's lane records where it writes none: _no_records)
        self._no_rows = self._empty(wp.int32)  # (the force pass's row list where it takes none, change 109)
        self._wrows = self._empty(wp.int32)  # (the walls-only pass's rows, grown by _wall_rows)
        self._wrows_t: list = []  # (their split over the CPU threads, change 110: _walls_tail)
        self.v_sync = wp.zeros(cap, dtype=k.vec)
        self.cell_sort = self._pick_cell_sort(cap)
        if self.cell_sort == "count":  # (see _pick_cell_sort; the cell bounds are views of the offsets)
            m = self._n_cells + cap + 1
            self._keys = wp.zeros(cap, dtype=wp.int32)
            self._vals = wp.zeros(cap, dtype=wp.int32)  # (the permutation: old row of each new row)
            self._rank = wp.zeros(cap, dtype=wp.int32)
            self._cell_cnt = wp.zeros(m, dtype=wp.int32)
            self._cell_off = wp.zeros(m, dtype=wp.int32)
            self._cell_start, self._cell_end = self._cell_off, self._cell_off[1:]
        else:  # (CUB's radix sort: keys and values twice the rows, its double buffers)
            self._keys = wp.zeros(2 * cap, dtype=wp.int32)
            self._vals = wp.zeros(2 * cap, dtype=wp.int32)
            self._cell_start = wp.zeros(self._n_cells, dtype=wp.int32)
            self._cell_end = wp.zeros(self._n_cells, dtype=wp.int32)
        # the per-step status on the device, read back by one copy (not two or three: docs/performance.md,
        # change 25): [step count, rebuild flag, removal flag, overlap row + 1], and views of it: _step_dev
        # (device copy of step_count: gauge stamps, blocks), _flags, _overlap_row (the overlap guard: row + 1
        # of an offender, 0 = none)
        self._status_dev = wp.zeros(4, dtype=wp.int32)
        self._status_views()
        self._n_dev = wp.zeros(1, dtype=wp.int32)  # the live count n on the device (captured blocks)
        self._go = wp.ones(1, dtype=wp.int32)  # captured blocks: 1 while the block's steps may run
        self._status_host = wp.zeros(4, dtype=wp.int32, device="cpu", pinned=self.device.is_cuda)
        self._status_host_np = self._status_host.numpy()  # its numpy view, made once (as _status_np, change 83)
        self._graphs: dict[tuple, Any] = {}
        self._capturing = False
        self._deferred = False  # inside a deferred-sync block (see _run_block)
        # step counts of the last rebuilds, oldest first (-1: none yet): where the next is due (_block_limit)
        self._rb_marks = np.full(self.REBUILD_MARKS, -1, dtype=np.int64)
        self.graph_captures = 0
        # walls switched off since the last rebuild, with the energy books (their contacts are booked there; an
        # array: a checkpoint keeps it)
        self._walls_off = np.zeros(0, dtype=np.int64)
        self._hot: dict[str, Any] = {}  # recorded launches (and the CPU threads' sections over them)
        self._launch_pool: dict[str, dict[tuple, wp.Launch]] = {}  # see _pooled_launch
        self._pool_scalars: dict[str, tuple[int, ...]] = {}  # per kernel its non-array arguments (_search_call)
        self._pool_specs: dict[str, tuple[Any, tuple[int, ...], tuple[int, ...]]] = {}  # see _pool_spec
        self._bad = wp.zeros(3, dtype=wp.int32)  # _check_finite: [first non-finite row, first too-fast row, rows]
        # the rebuild's one read-back: [first non-finite row, first too-fast row, live count, pair total,
        # wall-contact total, pair count, rows in use], and views of it the rebuild's kernels write into
        # or read (sliced ELL: [3] is the pair list's slot total, [5] its pair count). All set to the
        # host's row count n before each rebuild: [6] keeps it, which the rebuild's kernels read (a
        # captured rebuild launches over the capacity, see _rebuild)
        self._rb_status = wp.zeros(7, dtype=wp.int32)
        self._rb_bad, self._rb_alive = self._rb_status[0:2], self._rb_status[2:3]
        self._rb_pairs, self._rb_rows = self._rb_status[5:6], self._rb_status[6:7]
        self._rb_host = wp.zeros(7, dtype=wp.int32, device="cpu", pinned=self.device.is_cuda)
        # a deferred rebuild (defer_rebuild): the device's stop (guard_lists) and the read-back of both,
        # with an event behind the copies (made at first use); the rebuild waiting to be finished
        self._guard = wp.zeros(1, dtype=wp.int32)
        self._rb_snap: tuple | None = None
        self._rb_table: wp.array | None = None  # pack_rebuild's table (made at the first deferred rebuild)
        self._rb_pending: tuple | None = None
        self._tail_graphs: dict[tuple, tuple] = {}  # captured deferred-rebuild tails (see _tail_graph)
        self._rb_graphs: dict[tuple, tuple] = {}  # captured rebuilds (see _rebuild_captured)
        self._block_graphs: dict[tuple, Any] = {}  # captured deferred blocks (see _block_graph)
        self._spec_graphs: dict[tuple, tuple] = {}  # conditional rebuilds (see _speculate_rebuild)
        self._out_graphs: dict[tuple, tuple] = {}  # a queued output under the live count (see _output_graph)
        self._conditional = False  # capturing a conditional body: no allocations (the list scans by scan.py)
        self._scan_sums: list = []  # scan.py's scratch (made before the conditional capture)
        self._rb_seeded = False
        self.rebuild_captures = 0
        self._removed_rows = wp.zeros((0, 1), dtype=wp.float64)  # pack_removed's table (grown at use)
        self._diag = wp.zeros(8, dtype=wp.float64)
        self._diag_np: np.ndarray | None = None  # _diag as read back with a queued output (see _last_queued)
        # particle_energy's rows in use where the host knows them: every row below n (a queued output passes the
        # live count on the device)
        self._all_rows = wp.full(1, 2**31 - 1, dtype=wp.int32)
        # (8, cap) per-particle diagnostics, a column a particle (change 92), allocated at first use
        self._pdiag: wp.array | None = None
        self._pdiag_none = wp.zeros((8, 0), dtype=wp.float64)
        self._reduce_bufs: dict[int, list[wp.array]] = {}
        self._counts = wp.zeros(cap + 1, dtype=wp.int32)  # the pair search's row counts (read again by its fill)
        self._wcounts = wp.zeros(cap + 1, dtype=wp.int32) if self.features.walls else self._empty(wp.int32)
        self._memo = self._empty(wp.int32)  # the pair search's memo (MEMO_WIDTH; grown at the first rebuild)

    #: the counting sort's scan runs over every cell and every row: it is the default while the grid has at most
    #: this many cells a row (a sparse grid, such as a tall silo's empty cells, leaves CUB's radix sort of the rows)
    CELL_SORT_MAX_RATIO = 4

    def _pick_cell_sort(self, cap: int) -> str:
        """How the rebuild sorts the rows by cell: "count" (:meth:`_rebuild_count`'s counting sort: an integer
        atomic a row for its place in its cell, one scan over the cells and rows, a scatter, each cell's few rows
        put back in their old order; it gives the cell bounds too) or "radix" (CUB's radix sort of the keys, then
        ``cell_bounds``). Both give the same permutation, row for row. Env ``WARPDEM_CELL_SORT`` = count / radix
        overrides the default: "count" while the grid has at most :attr:`CELL_SORT_MAX_RATIO` cells a row. In Warp's
        deterministic mode always "radix" (that mode compiles no kernel that both adds to an array atomically and
        writes it, as ``cell_keys_count`` does)."""
        env = os.environ.get("WARPDEM_CELL_SORT", "")
        if env and env not in ("count", "radix"):
            raise SceneError(f"WARPDEM_CELL_SORT must be 'count' or 'radix' (or unset), got {env!r}")
        if self.deterministic is not None:
            return "radix"
        if env:
            return env
        return "count" if self._n_cells <= self.CELL_SORT_MAX_RATIO * cap else "radix"

    def _acc_fields(self) -> tuple[tuple[str, int, Any], ...]:
        """The packed accumulator record's fields: (name, float offset, dtype); none when not packed."""
        f, k = self.features, self.k
        if not f.packed:
            return ()
        lay, _ = acc_layout(self.dim, f.track_energy and not f.contact_books, f.friction)
        return tuple((name, off, k.spin_t if name == "tq" else k.vec) for name, (off, _w) in lay.items())

    #: the views of the packed particle state (change 89): name, float offset in the record, base array, and
    #: whether the field is a vector (else a scalar); the second record only with damping
    _STATE_VIEWS = (("x", 0, "_xs", True), ("rad", 2, "_xs", False), ("inv_m", 3, "_xs", False),
                    ("x2", 0, "_xs2", True), ("rad2", 2, "_xs2", False), ("inv_m2", 3, "_xs2", False),
                    ("v", 0, "_vs", True), ("vd", 2, "_vs", True), ("v2", 0, "_vs2", True), ("vd2", 2, "_vs2", True))

    def _state_spec(self) -> tuple[tuple[str, int, str, bool], ...]:
        """The views of the packed particle state this Simulation has (none without it)."""
        f = self.features
        if not f.packed_state:
            return ()
        return tuple(e for e in self._STATE_VIEWS if f.damping or not e[2].startswith("_vs"))

    def _state_fields(self) -> tuple[str, ...]:
        """The arrays that are views of the packed particle state (none without it)."""
        return tuple(e[0] for e in self._state_spec())

    def _state_views(self) -> None:
        """Point x, rad, inv_m (and their rebuild buffers x2, rad2, inv_m2) at their fields of the records
        ``_xs`` (``_xs2``), 16 bytes a particle, and with damping v, vd (v2, vd2) at those of ``_vs``
        (``_vs2``): strided views, which every kernel and host read takes as before, while the force pass reads
        each record whole (kernels.load_xr). A restore writes into the views (checkpoint.restore)."""
        k = self.k
        for name, off, base, is_vec in self._state_spec():
            b = getattr(self, base)
            setattr(self, name, wp.array(ptr=b.ptr + 4 * off, dtype=k.vec if is_vec else k.scalar,
                                         shape=(b.shape[0],), strides=(16,), device=self.device))

    def _acc_views(self) -> None:
        """Point f, fd, fdt and tq (those the layout packs) at their fields of ``_acc`` (strided views:
        every kernel and host read takes them as before). Made again after a restore, which puts back
        ``_acc`` alone (the views are not saved: checkpoint._device_arrays)."""
        cap, stride = self.x.shape[0], 4 * self.features.packed
        for name, off, dtype in self._acc_fields():
            setattr(self, name, wp.array(ptr=self._acc.ptr + 4 * off, dtype=dtype, shape=(cap,), strides=(stride,),
                                         device=self.device))

    def _alloc_walls(self, scene: Scene) -> None:
        k = self.k
        segs = [w for w in scene.walls if isinstance(w, Segment)]
        pls = [w for w in scene.walls if isinstance(w, Plane)]
        rcs = [w for w in scene.walls if isinstance(w, Rect)]
        hps = [w for w in scene.walls if isinstance(w, HoledPlane)]
        cys = [w for w in scene.walls if isinstance(w, Cylinder)]
        self.walls = segs + pls + rcs + hps + cys  # wall code = index in this list
        self.n_seg, self.n_pl, self.n_rc, self.n_hp = len(segs), len(pls), len(rcs), len(hps)
        nw = len(self.walls)

        def varr(rows):
            return (
                self._arr(np.asarray(rows, dtype=self._np).reshape(-1, self.dim), k.vec) if rows else self._empty(k.vec)
            )

        self.seg_a = varr([w.p0 for w in segs])
        self.seg_b = varr([w.p1 for w in segs])
        self.pl_p = varr([w.point for w in pls])
        self.pl_n = varr([w.normal for w in pls])
        self.rc_c = varr([w.center for w in rcs])
        self.rc_u = varr([w.half_u for w in rcs])
        self.rc_v = varr([w.half_v for w in rcs])
        self.hp_p = varr([w.point for w in hps])
        self.hp_n = varr([w.normal for w in hps])
        a = [w.hole_radius_m for w in hps]
        self.hp_a = self._arr(np.asarray(a, dtype=self._np), k.scalar) if a else self._empty(k.scalar)
        # cylinders (drums; 2D circles): a point of the axis, its direction (3D only), the radius
        self.cy_p = varr([w.point for w in cys])
        self.cy_a = varr([w.axis for w in cys]) if self.dim == 3 else self._empty(k.vec)
        rr = [w.radius_m for w in cys]
        self.cy_r = self._arr(np.asarray(rr, dtype=self._np), k.scalar) if rr else self._empty(k.scalar)
        # per wall: linear (kn, kt, zeta_n, zeta_t, mu) or Hertz (E*, G*, gamma, zeta_t, mu), see Scene.wall_params
        params = [scene.wall_params(w) for w in self.walls]
        self._pair_params = scene.pair_params()  # the same five numbers for particle-particle contacts

        def sarr(vals):
            return self._arr(np.asarray(vals, dtype=self._np), k.scalar) if vals else self._empty(k.scalar)

        self.w_kn = sarr([p[0] for p in params])
        self.w_kt = sarr([p[1] for p in params])
        self.w_zn = sarr([p[2] for p in params])
        self.w_zt = sarr([p[3] for p in params])
        self.w_mu = sarr([p[4] for p in params])
        self.w_mur = sarr([scene.wall_contact(w).rolling_friction for w in self.walls]) if scene.rolling else (
            self._empty(k.scalar)
        )
        # moving walls (walls.Motion): velocity, amplitude, angular frequency per wall; the work book
        self._motions = [w.motion for w in self.walls]
        if self.features.moving_walls:
            zero = (0.0,) * self.dim
            self.w_vel = varr([m.velocity_m_s if m else zero for m in self._motions])
            self.w_amp = varr([m.amplitude_m if m else zero for m in self._motions])
            self.w_om = sarr([m.omega if m else 0.0 for m in self._motions])
        else:
            self.w_vel = self.w_amp = self._empty(k.vec)
            self.w_om = self._empty(k.scalar)
        # rotating walls (walls.Rotation): angular velocity per wall [rad/s] (3D: omega axis) and an axis point
        if self.features.rotating_walls:
            rots = [w.rotation for w in self.walls]
            if self.dim == 2:
                self.w_rot = sarr([r.omega_rad_s if r else 0.0 for r in rots])
            else:
                self.w_rot = varr([r.angular_velocity if r else (0.0, 0.0, 0.0) for r in rots])
            self.w_rax = varr([r.axis_point_m if r else (0.0,) * self.dim for r in rots])
        else:
            self.w_rot = self._empty(k.spin_t)
            self.w_rax = self._empty(k.vec)
        self.wall_work = wp.zeros(1, dtype=wp.float64) if self.features.wall_work else self._empty(wp.float64)
        self._wall_u_ref = np.zeros((nw, self.dim))  # wall displacements at the last neighbour rebuild [m]
        self._wall_active_host = np.ones(max(nw, 0), dtype=np.int32)
        self.w_active = self._arr(self._wall_active_host, wp.int32) if nw else self._empty(wp.int32)
        self.wall_force = wp.zeros(nw, dtype=k.vec) if nw else self._empty(k.vec)

    def _alloc_gauge(self, gauge: Gauge | None) -> None:
        k, d = self.k, self.dim
        self.gauge = gauge
        if gauge is None:
            self._g = (0, k.scalar(0.0), k.vec(), k.vec(), k.vec(), k.scalar(-1.0))
            self.ev_pid = self.ev_step = self.ev_count = self._ev_host = self._empty(wp.int32)
            self._ev_blocks, self._ev_seg, self._ev_keep = 1, 0, 0
            return
        lo = np.full(d, -np.inf)
        hi = np.full(d, np.inf)
        lo[: len(gauge.lo)] = gauge.lo
        hi[: len(gauge.hi)] = gauge.hi
        big = np.finfo(self._np).max
        self._g = (
            int(gauge.axis),
            k.scalar(gauge.level),
            k.vec(*np.clip(lo, -big, big)),
            k.vec(*np.clip(hi, -big, big)),
            k.vec(*(np.zeros(d) if gauge.center is None else np.asarray(gauge.center, dtype=np.float64)[:d])),
            k.scalar(-1.0 if gauge.radius is None else float(gauge.radius) ** 2),
        )
        self._alloc_events()

    def _alloc_events(self) -> None:
        """The gauge's event buffers: one segment of max(1024, 2 n) slots per integrate block (one
        block unless the CPU threads split integrate). A deferred-sync block's status read brings
        the segments' counts back in the same sync (``_ev_host``, CUDA), and the events are read
        only when fewer than ``_ev_keep`` = n slots are left: every row can then record one more
        crossing before the next read (a full segment stops the run at the next drain, naming the
        overflow). Stepping one by one drains at every rebuild, as before."""
        self._ev_blocks = self.cpu_threads if self._pool is not None else 1
        self._ev_seg = max(1024, 2 * self.scene.count)
        self._ev_keep = self.scene.count
        cap = self._ev_blocks * self._ev_seg
        self.ev_pid = wp.zeros(cap, dtype=wp.int32, device=self.device)
        self.ev_step = wp.zeros(cap, dtype=wp.int32, device=self.device)
        self.ev_count = wp.zeros(self._ev_blocks, dtype=wp.int32, device=self.device)
        self._ev_host = wp.zeros(self._ev_blocks, dtype=wp.int32, device="cpu", pinned=self.device.is_cuda)

    def _alloc_contacts(self) -> None:
        k = self.k
        cap = max(self.n + 1, 1)
        self.pair_start = wp.zeros(cap, dtype=wp.int32)
        self.old_pair_start = wp.zeros(cap, dtype=wp.int32)
        # sliced ELL (list_lanes L > 1): the row counts of the list and the old one; per slice its slots and start
        sl = self.list_lanes > 1
        self.pair_cnt = wp.zeros(cap, dtype=wp.int32) if sl else self._empty(wp.int32)
        self.old_pair_cnt = wp.zeros(cap, dtype=wp.int32) if sl else self._empty(wp.int32)
        n_sl = cap // self.list_lanes + 2
        self._sell_w = wp.zeros(n_sl, dtype=wp.int32) if sl else self._empty(wp.int32)
        self._sell_start = wp.zeros(n_sl, dtype=wp.int32) if sl else self._empty(wp.int32)
        # (list_sort: per position of the sliced list its row, the rows of each window ordered by count; change 103)
        self.pair_rows = wp.zeros(cap, dtype=wp.int32) if self.list_sort else self._empty(wp.int32)
        # full list (force_pass "full"): the owned slots per row (the first ones) of the list and the old one
        fl = self.features.full_list
        self.pair_ocnt = wp.zeros(cap, dtype=wp.int32) if fl else self._empty(wp.int32)
        self.old_pair_ocnt = wp.zeros(cap, dtype=wp.int32) if fl else self._empty(wp.int32)
        self._sell_total = wp.zeros(1, dtype=wp.int32) if fl and sl else self._empty(wp.int32)
        self.pj = wp.zeros(0, dtype=wp.int32)
        self.old_pj = wp.zeros(0, dtype=wp.int32)
        # per row the first slot's partner (written by the fill pass; not double-buffered: nothing reads the old)
        self.pair_first = wp.zeros(cap, dtype=wp.int32) if self.features.first_partner else self._empty(wp.int32)
        fr = self.features.friction
        self.hist = wp.zeros(0, dtype=k.vec) if fr else self._empty(k.vec)
        self.old_hist = wp.zeros(0, dtype=k.vec) if fr else self._empty(k.vec)
        self.n_pairs = 0
        self._n_old = 0
        self.wall_start = wp.zeros(cap, dtype=wp.int32)
        self.old_wall_start = wp.zeros(cap, dtype=wp.int32)
        self.cw = wp.zeros(0, dtype=wp.int32)
        self.old_cw = wp.zeros(0, dtype=wp.int32)
        self.whist = wp.zeros(0, dtype=k.vec) if fr else self._empty(k.vec)
        self.old_whist = wp.zeros(0, dtype=k.vec) if fr else self._empty(k.vec)
        # EPSD rolling springs [rad] per pair / wall contact (Features.epsd), carried like hist
        ep = self.features.epsd
        for name in ("rhist", "old_rhist", "wrhist", "old_wrhist"):
            setattr(self, name, wp.zeros(0, dtype=k.spin_t) if ep else self._empty(k.spin_t))
        self.n_wall_contacts = 0
        # gather pass: reverse CSR of the half list (slots and owners per partner) and the
        # histories' next buffers (swapped with hist / rhist after every force pass)
        g = self.force_pass in ("gather", "records")
        i32 = wp.int32
        self.rev_start = wp.zeros(cap, dtype=i32) if g else self._empty(i32)
        self._rev_cursor = wp.zeros(cap, dtype=i32) if g else self._empty(i32)
        self.rev_c = self._empty(i32)
        self.rev_o = self._empty(i32)
        self.hist_next = self._empty(k.vec)
        self.rhist_next = self._empty(k.spin_t)
        self._hist_parity = 0
        # records pass: per half-list slot the partner's force, torque and books' dissipative forces
        rec = self.force_pass == "records"
        self.rec_f = wp.zeros(0, dtype=k.vec) if rec else self._empty(k.vec)
        self.rec_t = wp.zeros(0, dtype=k.spin_t) if rec and fr else self._empty(k.spin_t)
        tb = rec and self.features.track_energy
        self.rec_fd = wp.zeros(0, dtype=k.vec) if tb else self._empty(k.vec)
        self.rec_fdt = wp.zeros(0, dtype=k.vec) if tb and fr else self._empty(k.vec)
        # pair-parallel pass: the owner row of every half-list slot
        self.pown = wp.zeros(0, dtype=i32) if self.force_pass == "pairs" else self._empty(i32)
        # contact books: per half-list slot the records of the partner's half of the books (book_flush)
        cb = self.features.contact_books
        self.bk_f = wp.zeros(0, dtype=k.vec) if cb else self._empty(k.vec)
        self.bk_t = wp.zeros(0, dtype=k.vec) if cb and fr else self._empty(k.vec)
        self.bk_q = wp.zeros(0, dtype=k.spin_t) if cb and fr else self._empty(k.spin_t)
        self._store: dict[str, wp.array] | None = None
        e = self._empty
        self._no_store = {
            key: e(k.vec if key.endswith(("_ft", "_nrm")) else k.scalar)
            for key in ("c_delta", "c_fn", "c_ft", "c_nrm", "cw_delta", "cw_fn", "cw_ft", "cw_nrm")
        }

    # ================================================================== launching
    def _pick_block_dim(self, var: str = "WARPDEM_BLOCK_DIM") -> int:
        """Threads per block of the CUDA launches: Warp's 256, or env ``WARPDEM_BLOCK_DIM`` (32 .. 1024, a
        multiple of 32; 0: Warp's) for measurements. Fewer threads per block for small scenes gained
        nothing measurable on an H100 (12,000 discs at 32, 1e5 at 128; 1e6 at 128 and 512 against 256:
        docs/performance.md, session 15), so nothing else sets it. ``var="WARPDEM_FORCES_BLOCK_DIM"``: the
        force passes' own, 128 unless set (0: as the others; session 24, change 65)."""
        env = os.environ.get(var, "0" if var == "WARPDEM_BLOCK_DIM" else str(_kernels.FORCES_BLOCK))
        try:
            forced = int(env)
        except ValueError:
            forced = -1
        if forced != 0 and not (32 <= forced <= 1024 and forced % 32 == 0):
            raise SimulationError(f"{var} = {env!r}: allowed 0 (Warp's 256) or 32 .. 1024, a multiple of 32")
        return forced or (256 if var == "WARPDEM_BLOCK_DIM" else 0)

    def _launch(self, name: str, inputs: list, dim: int | None = None) -> None:
        """Launch a kernel of the rebuild or an output step from the launch pool (the same arrays and
        values recorded before: no argument packing, which costs the rebuild's ~10 launches much of
        its host time), else recorded now. On the CPU the pooled launch is a direct call
        (:func:`_cpu_call`), set in place where its row count changed (:attr:`RETARGET`): packed again
        instead, it made the CI scene's rebuild slower than plain launches (955 / 886 us against 815 /
        789 us per rebuild), so with RETARGET off the CPU launches plainly, as before change 113. With it,
        the seed hopper's rebuild took 3.6 ms against 4.4 ms on two threads (session 54)."""
        n = self.n if dim is None else dim
        if n <= 0:
            return
        pool = (self.device.is_cuda or self.RETARGET) if self.POOL_ONCE is None else self.POOL_ONCE
        if self.LAUNCH_POOL > 0 and pool and not self._capturing:
            cmd = self._pooled_launch(name, name + "@once", inputs, n, False)
            getattr(cmd, "call", cmd.launch)()
        else:
            wp.launch(getattr(self.k, name), dim=n, inputs=inputs, device=self.device,
                      **(self._bd_forces if name.startswith("forces") else self._bd))
        self.launched[name] += 1

    def _launch_hot(self, name: str, make_inputs, dim: int | None = None, key: str | None = None, **params) -> None:
        """Launch a per-step kernel from a recorded command (argument packing done once per
        neighbour rebuild instead of every step); ``params`` are updated by name; ``key``: the
        recorded command's name when one kernel has several (default ``name``)."""
        if self.n <= 0:
            return
        key = name if key is None else key
        cmd = self._hot.get(key)
        if cmd is None:
            cmd = self._pooled_launch(name, key, make_inputs(), self.n if dim is None else dim, bool(params))
            self._hot[key] = cmd
        for pname, value in params.items():
            cmd.set_param_by_name(pname, value)
        # (a capture must see Launch.launch: the direct call would bypass its recording)
        (cmd.launch if self._capturing else getattr(cmd, "call", cmd.launch))()
        self.launched[name] += 1

    #: the rebuild's and output steps' launches from the pool too: None = on CUDA, and on the CPU with
    #: :attr:`RETARGET` (change 113; see _launch)
    POOL_ONCE: bool | None = None

    #: a pooled CPU launch whose integers or size changed keeps its direct call, set in place (change 112;
    #: WARPDEM_RETARGET=0: packed again, as before)
    RETARGET = os.environ.get("WARPDEM_RETARGET", "1") != "0"

    #: recorded launches kept per kernel across neighbour rebuilds (0: off, re-record after each)
    LAUNCH_POOL = int(os.environ.get("WARPDEM_LAUNCH_POOL", "4"))

    def _pooled_launch(
        self, name: str, key: str, inputs: list, dim: int, has_params: bool, set_values: bool = False
    ) -> wp.Launch:
        """The recorded launch of ``name`` for these inputs: from the pool when one was recorded
        with the same arrays (pointer and shape) and values, else a new recording (Warp packs the
        ~90 arguments of the force kernel in ~250 us of host time, a rebuild's largest host cost).

        A rebuild swaps the double buffers, so the per-step launches alternate between two sets
        of arrays; the integer arguments (row counts, the old list's rows, the search's mode) and
        the launch size may differ and are set on the pooled launch (``set_param_at_index``,
        ``set_dim``): a hopper's count changes at most rebuilds while it drains, and keying the
        searches by it packed them again each time. Keeping a launch keeps its arrays alive: at
        most :attr:`LAUNCH_POOL` per key, oldest out first."""
        pool = self._launch_pool.setdefault(key, {})
        arrays, values, ints = self._pool_spec(name)
        if set_values:  # (keyed by the arrays alone, every other argument set)
            sets = self._pool_scalars.get(name)
            if sets is None:
                sets = self._pool_scalars[name] = tuple(sorted(values + ints))
            pkey = tuple(map(id, arrays(inputs)))
        else:
            sets = ints
            pkey = (tuple(map(id, arrays(inputs))), tuple([_arg_key(inputs[i]) for i in values]))
        ivals = tuple([_arg_key(inputs[i]) for i in sets])
        cmd = pool.get(pkey) if self.LAUNCH_POOL > 0 and not has_params else None
        if cmd is None:
            cmd = wp.launch(getattr(self.k, name), dim=dim, inputs=inputs, device=self.device, record_cmd=True,
                            **(self._bd_forces if name.startswith("forces") else self._bd))
            cmd.ints_dim = (ivals, dim)
            if self.LAUNCH_POOL > 0 and not has_params:
                pool[pkey] = cmd
                while len(pool) > self.LAUNCH_POOL:
                    pool.pop(next(iter(pool)))
        elif cmd.ints_dim != (ivals, dim):
            old_ivals, old_dim = cmd.ints_dim
            changed = [i for i, v, v0 in zip(sets, ivals, old_ivals, strict=True) if v != v0]
            for i in changed:
                cmd.set_param_at_index(i, inputs[i])
            cmd.ints_dim = (ivals, dim)
            if not (self.RETARGET and _retarget_call(cmd, changed, dim if dim != old_dim else None)):
                if dim != old_dim:
                    cmd.set_dim(dim)
                cmd.__dict__.pop("call", None)
        if self.device.is_cpu and not has_params and not hasattr(cmd, "call"):
            cmd.call = _cpu_call(cmd)
        return cmd

    def _search_call(self, name: str, key: str, inputs: list, dim: int):
        """The direct call (:func:`_cpu_call`) of a rebuild search's block: a recorded launch from the pool, keyed
        by its arrays only (a block's row range, the old list's rows and the search's mode change at most
        rebuilds, and ``t_now`` at every one; they are set on the pooled launch, not keyed). Recording afresh
        packed ~45 arguments per launch: ~0.57 ms of host time per rebuild for the hopper's 8 block launches on two
        threads, and their direct calls ~0.15 ms more (session 32, change 77)."""
        return self._pooled_launch(name, key, inputs, dim, False, set_values=True).call

    def _pool_spec(self, name: str) -> tuple[Any, tuple[int, ...], tuple[int, ...]]:
        """For the launch pool of kernel ``name``: a getter of its array arguments (keyed by
        identity: a pooled launch holds its argument list, so an id in a pooled key is that array,
        alive, with its pointer and shape), the positions of its other value arguments (floats,
        vectors: keyed by value) and of its integer ones (set on the pooled launch, not keyed).
        The kernel's signature fixes which is which; keying all ~180 arguments of a rebuild one by
        one by value cost ~90 us of host time per rebuild (CPU proxy, issue 8)."""
        spec = self._pool_specs.get(name)
        if spec is None:
            args = getattr(self.k, name).adj.args
            arr = tuple(i for i, a in enumerate(args) if wp.types.is_array(a.type))
            ints = tuple(i for i, a in enumerate(args) if a.type in (int, wp.int32))
            values = tuple(i for i in range(len(args)) if i not in arr and i not in ints)
            if len(arr) == 1:
                i0 = arr[0]
                spec = (lambda inputs: (inputs[i0],), values, ints)
            else:
                spec = (operator.itemgetter(*arr) if arr else (lambda inputs: ()), values, ints)
            self._pool_specs[name] = spec
        return spec

    # ================================================================== CPU threads
    def _init_threads(self, cpu_threads: int) -> None:
        """``cpu_threads`` worker threads for the CPU force pass (Warp's CPU kernels are serial
        loops; a launch releases the GIL, so launches over disjoint row ranges run in parallel).

        The scatter pass writes to the partners j of every row i, and |j - i| <= span (the
        largest over the half list, rows in cell order). At every neighbour rebuild the rows
        are cut into one block per thread (balanced by pairs), each longer than 4 span (the end blocks 2 span). Each
        thread runs its block in one section, in row order; the rows within span of a cut whose
        writes meet the next block's first rows wait for those rows to be done, through a signal
        between the two threads (:meth:`_plan_chunks`). The threads are a
        :class:`~warpdem.engine.cpu_team.CpuTeam`: workers that spin in native code for their next
        kernel call, ~3-5 us a hand-off on the 2-core VM against ~70 us through
        ``concurrent.futures`` (docs/performance.md, change 56). No particle is written by two
        threads at once, and each particle's sums are added in one order, so a run is
        bit-reproducible for a given thread count (it differs from one thread only in the order
        of some force sums, at rounding level).
        Used for the per-step scatter pass; output-step passes (the wall reactions sum over
        particles), the gather pass and captured blocks run serially, as does a list whose span leaves
        no room for the blocks (a scene periodic along the cell order's slowest axis, or too few rows).
        With moving or rotating walls thread t >= 1 books its wall work into a slot of its own, folded into
        the wall-work book after each threaded pass in thread order (change 105). ``integrate`` runs in
        T equal row blocks (it writes only its own rows; the gauge's events go to one buffer
        segment per block, drained in row order, so the crossings are the serial ones). In the
        neighbour rebuild the pair and wall searches (count and fill) run in T equal row blocks
        (:meth:`_search_blocks`, the wall search only from as many rows as integrate); the sort,
        the scans and the reorder stay serial."""
        if isinstance(cpu_threads, bool) or not isinstance(cpu_threads, (int, np.integer)) or cpu_threads < 0:
            raise SceneError(f"cpu_threads must be an integer >= 1 (0: one per CPU core), got {cpu_threads!r}")
        threads = int(cpu_threads) or _cpu_cores()
        self.cpu_threads = threads if self.device.is_cpu else 1
        self._pool = None
        self._chunks: list[list[tuple]] | None = None  # the force pass's programs, one per thread (_plan_chunks)
        self._rows: list[tuple[int, int]] | None = None  # integrate's blocks (no shared writes)
        # the wall-work book on the threads: thread 0 adds to wall_work, thread t >= 1 to its slot t - 1 of
        # _ww_slots (one float64 a thread, a 64-byte line apart), folded into wall_work after each threaded force
        # pass in thread order (_fold_wall_work): the same sums for a given thread count, and no two threads add
        # to one word
        self._ww_slots = None
        self._span = None  # (threads) the list's largest |j - i|, by ``list_span`` at each plan
        if self.cpu_threads > 1:
            from warpdem.engine.cpu_team import CpuTeam

            # (a slot a block of the threads, 64 bytes apart: list_span runs on them, change 111)
            self._span = wp.zeros(self.SPAN_STRIDE * self.cpu_threads, dtype=wp.int32, device=self.device)

            if self.features.wall_work:
                self._ww_slots = wp.zeros(8 * (self.cpu_threads - 1), dtype=wp.float64, device=self.device)
                self._ww_np = self._ww_slots.numpy().reshape(-1, 8)

            self._pool = CpuTeam(self.cpu_threads - 1)

    def _plan_chunks(self) -> list[list[tuple]] | None:
        """The threaded force pass's programs (see :meth:`_init_threads`), one per thread: steps
        ``("rows", a, b)`` (the pass over rows [a, b)), ``("signal", k)`` and ``("wait", k)``
        (:meth:`CpuTeam.run_ops`); or None (serial).

        Rows (cell order) are cut into T blocks [lo_k, hi_k) balanced by pairs. The scatter pass
        writes to the partners j of a row i, |j - i| <= span. Thread k runs its block in order:
        its first 2 span rows ("near": their writes reach down to lo_k - span), signal k, the
        rows up to hi_k - 2 span, then, after thread k + 1's signal, its last 2 span rows (the
        "zone" of the cut hi_k - span: writes within [hi_k - 3 span, hi_k + span)). The near
        rows of block k + 1 are the only rows of another thread whose writes meet the zone's, and
        they are done by then; every other pair of concurrent steps writes disjoint rows (blocks
        longer than 4 span + 1; the first and the last block, with no near rows or no zone, longer
        than 2 span + 1). A particle written by two steps is thus always written in the
        same order: a run is bit-reproducible for a given T."""
        n = self.n
        if n < 2:
            return None
        lanes = self.force_pass == "lanes"  # (a slice of 8 rows a thread: every cut on a slice's edge)
        if self.list_lanes > 1:  # sliced list: row i's slot k at start[i] + L k
            counts = self.pair_cnt.numpy()[:n].astype(np.int64)
        else:
            counts = np.diff(self.pair_start.numpy()[: n + 1].astype(np.int64))
        # the largest |j - i| over the list, by a kernel (numpy over every pair took ~0.35-0.6 ms a rebuild of the
        # 12k-disc hopper, ~1.5 % of its run; session 50)
        self._span.zero_()
        self._launch_split("list_span", [n, 0, self.pair_start, self.pair_cnt, self.pj, self.list_lanes, self._span, 0],
                           n, lambda k, inputs: inputs[:-1] + [self.SPAN_STRIDE * k])
        span = int(self._span.numpy().max())
        cum = np.cumsum(counts + 1)  # work per row: its pairs and its own terms
        q = max(8, self.list_sort) if lanes else 1  # (a sorted list: every cut on a window's edge too)

        def up(r: int) -> int:
            return min(n, -(-r // q) * q)

        for t in range(self.cpu_threads, 1, -1):
            cuts = np.searchsorted(cum, cum[-1] * np.arange(1, t) / t)
            bounds = [0, *(up(int(c)) for c in cuts), n]
            # a block holds its near rows (all but the first) and its zone (all but the last), 2 span each, apart:
            # the end blocks need only one of the two (with two threads 3D 12k spheres now split; change 67)
            need = [2 * span * ((k > 0) + (k < t - 1)) + 1 for k in range(t)]
            if all(hi - lo > m for lo, hi, m in zip(bounds[:-1], bounds[1:], need, strict=True)):
                programs = []
                for k in range(t):
                    lo, hi = bounds[k], bounds[k + 1]
                    near = up(lo + 2 * span) if k > 0 else lo  # (the lane pass: slice edges, the margins wider)
                    zone = (hi - 2 * span) // q * q if k < t - 1 else hi
                    if near > zone:
                        break
                    prog = [("rows", lo, near), ("signal", k)] if k > 0 else []
                    prog.append(("rows", near, zone))
                    if k < t - 1:
                        prog += [("wait", k + 1), ("rows", zone, hi)]
                    programs.append([p for p in prog if p[0] != "rows" or p[2] > p[1]])
                if len(programs) == t and self._plan_speedup(programs, cum) >= self.FORCES_MIN_SPEEDUP:
                    return programs
        return None

    #: the threaded force pass's plan is used only where its predicted speedup (:meth:`_plan_speedup`) is at
    #: least this: a cut with blocks under 4 span makes the zone wait for the next block's near rows (3D, 3,000
    #: spheres, 2 threads: predicted 1.23x, measured 0.86x on the 2-core VM; 12,000: predicted 1.99x, measured
    #: 1.61x; change 67)
    FORCES_MIN_SPEEDUP = 1.4

    @staticmethod
    def _plan_speedup(programs: list[list[tuple]], cum: np.ndarray) -> float:
        """The threaded force pass's predicted speedup over one thread: the work (``cum``: the running sum of
        each row's pairs + 1) over the longest program, where a ``wait`` holds its thread until the signal's
        time (each thread signals after its first rows, before any wait, so the signal times come first)."""

        def work(a: int, b: int) -> float:
            return float(cum[b - 1] - (cum[a - 1] if a > 0 else 0))

        sig = {}
        for prog in programs:
            t = 0.0
            for op in prog:
                if op[0] == "rows":
                    t += work(op[1], op[2])
                elif op[0] == "signal":
                    sig[op[1]] = t
                    break
        finish = 0.0
        for prog in programs:
            t = 0.0
            for op in prog:
                if op[0] == "rows":
                    t += work(op[1], op[2])
                elif op[0] == "wait":
                    t = max(t, sig[op[1]])
            finish = max(finish, t)
        return float(cum[-1]) / finish if finish > 0 else 1.0

    #: ``integrate`` is split over the threads only from this many rows per thread: it costs
    #: ~8 ns a row on the 2-core VM and a hand-off to a spinning worker ~3 us (CpuTeam); with
    #: ``concurrent.futures`` (~70 us a wake-up) 25,000 was the break-even.
    INTEGRATE_ROWS_PER_THREAD = 2_000

    def _plan_rows(self) -> list[tuple[int, int]] | None:
        """``integrate``'s blocks: equal row ranges, one per thread (it writes only its own rows;
        the gauge's events go to the block's own segment, drained in row order); None (serial)
        below :attr:`INTEGRATE_ROWS_PER_THREAD` rows per thread."""
        n, t = self.n, self.cpu_threads
        if n < max(2, self.INTEGRATE_ROWS_PER_THREAD) * t:
            return None
        cuts = [k * n // t for k in range(t + 1)]
        return [(cuts[k], cuts[k + 1]) for k in range(t)]

    #: the neighbour rebuild's pair search is split over the threads from this many rows per
    #: thread (~0.15 us a row and pass on the 2-core VM against ~3 us per hand-off); the
    #: wall search (~8 ns a row) from :attr:`INTEGRATE_ROWS_PER_THREAD`, as integrate
    SEARCH_ROWS_PER_THREAD = 2_000

    def _search_blocks(self, kernel: str = "pair_search") -> list[tuple[int, int]] | None:
        """Equal row blocks, one per thread, for a rebuild search (count and fill: every row
        writes only its own count and its own slots, so any split gives the serial list); None
        (serial) without threads or below the kernel's rows per thread."""
        n, t = self.n, self.cpu_threads
        rows = self.SEARCH_ROWS_PER_THREAD if kernel == "pair_search" else self.INTEGRATE_ROWS_PER_THREAD
        if self._pool is None or n < max(2, rows) * t:
            return None
        cuts = [k * n // t for k in range(t + 1)]
        return [(cuts[k], cuts[k + 1]) for k in range(t)]

    def _range_launch(self, name: str, ckey: str, a: int, b: int, make_inputs, fixed: dict | None = None,
                      has_params: bool = False, per_thread: int = 1):
        """The recorded launch of kernel ``name`` (signature (n, i0, ...)) over rows [a, b),
        cached under ``ckey`` until the next rebuild and kept in the launch pool across rebuilds
        (:meth:`_pooled_launch`: the rows a, b are integers, set on the pooled launch; recording the
        force kernel's ~90 arguments again cost ~0.9 ms of host time per block and rebuild, ~5 % of a
        12k step on two threads, while the other thread waits); ``fixed`` parameters are set once
        here, ``has_params``: the caller sets parameters every launch (not pooled). The caller adds
        the direct call, :func:`_cpu_call`, where no parameter changes afterwards. ``per_thread``: rows a
        thread takes (the lane pass: 8)."""
        cmd = self._hot.get(ckey)
        if cmd is None:
            inputs = make_inputs()
            inputs[0], inputs[1] = b, a
            dim = -(-(b - a) // per_thread)
            if has_params:
                cmd = wp.launch(getattr(self.k, name), dim=dim, inputs=inputs, device=self.device, record_cmd=True)
            else:
                cmd = self._pooled_launch(name, ckey, inputs, dim, False)
            if fixed:
                for pname, value in fixed.items():
                    cmd.set_param_by_name(pname, value)
                cmd.__dict__.pop("call", None)  # (packed before they were set)
            self._hot[ckey] = cmd
        return cmd

    #: change 114 on (the pair search visits a run of cells along x as one range of rows where the counting sort
    #: made the cell bounds); WARPDEM_SEARCH_RUNS=0: cell by cell, as before
    SEARCH_RUNS = os.environ.get("WARPDEM_SEARCH_RUNS", "1") != "0"

    #: list_span's slots (int32) a thread's block apart: one 64-byte line each
    SPAN_STRIDE = 16

    def _launch_split(self, name: str, inputs: list, rows: int, block_inputs=None) -> None:
        """A rebuild kernel of signature (n, i0, ...) whose rows write only their own outputs (``inputs``: n = rows,
        i0 = 0), over equal row blocks on the CPU threads (change 111: the gather into cell order and list_span ran
        on one thread, ~6 % of a rebuild of the seed hopper on two); as one launch on CUDA, in a capture, without the
        threads or below :attr:`INTEGRATE_ROWS_PER_THREAD` rows a thread. ``block_inputs(k, inputs)``: block k's
        inputs, made from the shared ones (an output slot of its own)."""
        t = self.cpu_threads
        if self._pool is None or self._capturing or rows < max(1, self.INTEGRATE_ROWS_PER_THREAD) * t \
                or not self.SPLIT_REBUILD:
            self._launch(name, inputs if block_inputs is None else block_inputs(0, inputs), dim=rows)
            return
        cuts = [k * rows // t for k in range(t + 1)]
        calls = []
        for k in range(t):
            a, b = cuts[k], cuts[k + 1]
            inp = [b, a] + inputs[2:]
            if block_inputs is not None:
                inp = block_inputs(k, inp)
            calls.append(self._search_call(name, f"{name}@split.{k}", inp, b - a))
        self._run_parallel(calls)
        self.launched[name] += 1

    #: change 111 on (the rebuild's gather and list_span on the CPU threads); WARPDEM_SPLIT_REBUILD=0: one thread
    SPLIT_REBUILD = os.environ.get("WARPDEM_SPLIT_REBUILD", "1") != "0"

    def _run_parallel(self, calls: list) -> None:
        """``calls[1:]`` on the team's workers and ``calls[0]`` on this thread; returns when all are done."""
        self._pool.run(calls)

    def _launch_rows(self, name: str, make_inputs) -> None:
        """``integrate`` over :attr:`_rows`, block k on thread k (block k records its gauge events
        in segment k)."""
        sec = self._hot.get(f"{name}@sec")
        if sec is None:
            calls = []
            for c, (a, b) in enumerate(self._rows):
                cmd = self._range_launch(name, f"{name}@{c}", a, b, make_inputs, {"ev_blk": c} if self.gauge else None)
                if not hasattr(cmd, "call"):
                    cmd.call = _cpu_call(cmd)
                calls.append(cmd.call)
            sec = self._hot[f"{name}@sec"] = self._pool.section([[("call", c)] for c in calls])
        self._pool.run_section(sec)
        self.launched[name] += 1

    def _thread_inputs(self, make_inputs, t: int):
        """``make_inputs`` for CPU thread ``t``: thread t >= 1 books its wall work into its own slot of
        :attr:`_ww_slots` (see _init_threads)."""
        if t == 0 or self._ww_slots is None:
            return make_inputs

        def inputs():
            slot = self._ww_slots[8 * (t - 1):8 * (t - 1) + 1]
            return [slot if a is self.wall_work else a for a in make_inputs()]

        return inputs

    def _launch_chunked(self, name: str, make_inputs, key: str | None = None, per_thread: int = 1, tail=None,
                        **params) -> None:
        """A per-step kernel with signature (n, i0, ...) over the programs of :attr:`_chunks`, one
        per thread (program 0 on this thread); ``params`` are set by name every step; ``per_thread``: rows a
        kernel thread takes. ``tail``: (kernel name, a function of the thread t giving the ops thread t runs after
        its rows), run in the same section (the lane pass's walls, change 110)."""
        sec = None if params else self._hot.get(f"{name}@sec")
        if sec is not None:
            self._pool.run_section(sec)
            self._fold_wall_work()
            self.launched[name] += 1
            if tail is not None:
                self.launched[tail[0]] += 1
            return
        programs = []
        for t, plan in enumerate(self._chunks):
            prog = []
            inputs_t = self._thread_inputs(make_inputs, t)
            for i, step in enumerate(plan):
                if step[0] != "rows":
                    prog.append(step)
                    continue
                cmd = self._range_launch(
                    name, f"{name}@{t}.{i}", step[1], step[2], inputs_t, has_params=bool(params),
                    per_thread=per_thread,
                )
                for pname, value in params.items():
                    cmd.set_param_by_name(pname, value)
                if not params and not hasattr(cmd, "call"):
                    cmd.call = _cpu_call(cmd)
                prog.append(("call", getattr(cmd, "call", cmd.launch)))
            if tail is not None:
                prog += tail[1](t)
            programs.append(prog)
        sec = self._pool.section(programs)
        if not params:  # (kept with the recorded launches: dropped with them)
            self._hot[f"{name}@sec"] = sec
        self._pool.run_section(sec)
        self._fold_wall_work()
        self.launched[name] += 1
        if tail is not None:
            self.launched[tail[0]] += 1

    def _fold_wall_work(self) -> None:
        """The threads' wall-work slots added to wall_work in thread order and zeroed (a threaded force pass's
        end; nothing without moving or rotating walls or threads). On the CPU the arrays are host memory: numpy
        views, no copies."""
        if self._ww_slots is not None:
            ww = self._ww_np
            if ww[:, 0].any():
                if getattr(self, "_wwt", (None,))[0] is not self.wall_work:  # (a numpy view made once an array)
                    self._wwt = (self.wall_work, self.wall_work.numpy())
                tot = self._wwt[1]
                for t in range(ww.shape[0]):
                    tot[0] += ww[t, 0]
                ww[:, 0] = 0.0

    def _status_views(self) -> None:
        """_step_dev, _flags and _overlap_row as views of _status_dev (made again after a restore,
        which puts their saved values back into _status_dev first)."""
        self._step_dev, self._flags, self._overlap_row = (
            self._status_dev[0:1], self._status_dev[1:3], self._status_dev[3:4]
        )
        # on the CPU the host reads the status through one numpy view, made here: making it again at every
        # step's read (wp.array.numpy) took ~14 us of the seed hopper's ~1 ms step (session 36, change 82)
        self._status_np = None if self.device.is_cuda else self._status_dev.numpy()

    def _set_step_dev(self, step: int) -> None:
        """The step counter on the device (``_step_dev``) = ``step``: on the CPU a store through the status's numpy
        view (~0.3 us; ``fill_`` took ~5.5 us, 0.6-1 % of the seed hopper's step with its gauge, session 54)."""
        if self._status_np is not None:
            self._status_np[0] = step
        else:
            self._step_dev.fill_(step)

    def _read_status(self, events: bool = False) -> np.ndarray:
        """_status_dev on the host (a view on the CPU; on CUDA one copy into pinned memory and a sync);
        stops the run when the overlap guard is set. ``events``: on CUDA the gauge's event counts
        come back into ``_ev_host`` in the same sync (a deferred block's read, see _alloc_events)."""
        if self.device.is_cuda:
            wp.copy(self._status_host, self._status_dev)
            if events and self.gauge is not None:
                wp.copy(self._ev_host, self.ev_count)
            wp.synchronize_device(self.device)
            h = self._status_host_np
        else:
            h = self._status_np
        if h[3]:
            self._overlap_failure(int(h[3]) - 1)
        return h

    def _read_flag(self, removal: bool = False) -> int:
        """flags[0] (rebuild needed) on the host, or with ``removal`` also flags[1] (a particle left the
        domain since the last rebuild: integrate); the overlap guard's row comes back with it (same copy)
        and stops the run when set."""
        h = self._read_status()
        return int(h[1] or (removal and h[2]))

    def _overlap_failure(self, row: int) -> None:
        """Stop: a contact overlaps more than ``max_overlap_error`` of the smaller diameter (the
        centres are about to pass through each other or through a wall: too soft for the speed)."""
        self._overlap_row.zero_()
        pid = int(self.pid.numpy()[row]) if 0 <= row < self.n else -1
        path = self._write_last_good()
        raise SimulationError(
            f"particle id {pid} overlaps a neighbour or a wall by more than {self.max_overlap_error:g} of the "
            f"smaller diameter at step {self.step_count} (t = {self.time:.6g} s): the contact is too soft for the "
            "impact speed (the centres would pass through each other or through the wall); stiffen the contact "
            "(kn), lower the speeds, or raise max_overlap_error (None: no guard); last good state "
            + (f"written to {path}" if path else "not available (no output step passed yet)")
        )

    # ================================================================== neighbour rebuild
    def _rebuild(self) -> None:
        """Neighbour rebuild: sort into cell order, search the pair and wall lists (history carried
        over). One host sync, between the lists' count pass and their fill pass: the finite check,
        the live count and both list totals land in ``_rb_status`` and come back together (issue 8:
        each read-back idles the GPU while the host catches up). With :attr:`capture_rebuild` the part
        before the sync is a captured graph (:meth:`_rebuild_captured`)."""
        n = self.n
        self._lanes_fresh = None  # (the rows are reordered: the lane pass packs its records again, change 108)
        self._wrows_m = None  # (a new wall list: the walls-only pass's rows made again, change 109)
        if self._walls_off.size:
            self._book_walls_off()
        if n > 0 and self.capture_rebuild:
            st, fills = self._rebuild_captured()
        else:
            if self.features.contact_books and self.n_pairs:  # the partner's half of the last step's books
                self._launch(
                    "book_flush",
                    [n, self.pair_start, self.pj, self.v, self.w, self.k.scalar(self.dt), self.bk_f, self.bk_t,
                     self.bk_q, self.e_damp, self.e_fric, self.pair_cnt],
                )
            self._rb_status.fill_(n)
            fills = self._rebuild_count(n)
            st = (0,) * 7
            if n > 0:
                wp.copy(self._rb_host, self._rb_status)
                wp.synchronize_device(self.device)
                st = [int(a) for a in self._rb_host.numpy()]
        self._rebuild_fill(n, st, *fills)

    def _rebuild_count(self, rows: int):
        """The rebuild up to its host sync, over ``rows`` rows (the live count ``n``, or the capacity in a
        captured rebuild: rows from ``_rb_rows[0]`` = n on are free and sorted last; the kernels past the
        sort skip the rows from the new live count on). Every launch here takes its arrays and values from
        the state at the call (no host reads), so that it can be captured. Returns the lists' fill calls."""
        k, f = self.k, self.features
        if rows > 0 and f.track_energy and not all(f.periodic) and self._cut_due():
            # the contacts cut by a particle that left the domain at the last step, booked (no force pass saw it)
            kn, kt, _, _, _ = self._pair_params
            self._launch(
                "cut_books",
                [rows, self._rb_rows, self._flags, self.x, self.v, self.rad, self._box, k.scalar(self.dt),
                 k.scalar(kn), k.scalar(kt), k.scalar(self.scene.contact.rolling_friction), self.pair_start, self.pj,
                 self.pair_cnt, self.pair_ocnt, self.hist, self.rhist, self.wall_start, self.cw, self.whist,
                 self.wrhist, self.w_active, self.w_kn, self.w_kt, self.w_mur, *self._wall_geometry(),
                 k.scalar(self.time if f.moving_walls else 0.0), self.w_vel, self.w_amp, self.w_om, self.e_damp],
                dim=rows,
            )
        # Rows are reordered over all of them: the removed particles (sorted last) end up in rows
        # n_alive .. n-1, where their books are read.
        vmax = 0.5 * self.skin / self.dt  # more than half the skin per step: contacts could be missed
        if self.cell_sort == "count":  # (see _pick_cell_sort: the same permutation as the radix sort's)
            self._cell_cnt.zero_()
            # (the wrap and the finite check in its first pass: change 93)
            self._launch("cell_keys_count", [rows, self.x, self.x_ref, self.v, self._box, k.scalar(vmax * vmax),
                                             self._rb_bad, self.dead, self._lo, self._inv_cell, self._dims,
                                             self._keys, self._rb_rows, self._n_cells, self._cell_cnt, self._rank],
                         dim=rows)
            if rows > 0:
                self._exclusive_scan(self._cell_cnt, self._cell_off)
            self._launch("cell_scatter", [rows, self._keys, self._n_cells, self._cell_off, self._rank, self._vals,
                                          self._rb_alive], dim=rows)
            if rows > 0:
                self._launch("cell_order", [self._n_cells, self._cell_off, self._vals], dim=self._n_cells)
        else:
            if rows > 0 and any(f.periodic):
                self._launch("wrap_periodic", [rows, self.x, self.x_ref, self._lo, self._box], dim=rows)
            self._launch("first_nonfinite", [rows, self.x, self.v, k.scalar(vmax * vmax), self._rb_bad,
                                             self._rb_rows], dim=rows)
            self._launch("cell_keys", [rows, self.x, self.dead, self._lo, self._inv_cell, self._dims, self._keys,
                                       self._vals, self._rb_rows], dim=rows)
            if rows > 0:
                wp.utils.radix_sort_pairs(self._keys, self._vals, rows, end_bit=self._key_bits)
            self._cell_start.fill_(-1)
            self._launch("cell_bounds", [rows, self._keys, self._n_cells, self._cell_start, self._cell_end,
                                         self._rb_alive], dim=rows)
        # reorder into cell order (the removed last)
        self._launch_split(
            "reorder",
            [
                rows,
                0,
                self._vals,
                self.x,
                self.v,
                self.w,
                self.rad,
                self.inv_m,
                self.inv_i,
                self.pid,
                self.e_damp,
                self.e_fric,
                self.x2,
                self.v2,
                self.w2,
                self.rad2,
                self.inv_m2,
                self.inv_i2,
                self.pid2,
                self.e_damp2,
                self.e_fric2,
                self.x_ref,
                self.dead,
                self.vd,
                self.wd,
                self.vd2,
                self.wd2,
                self.ap,
                self.ap2,
            ],
            rows,
        )
        for a in ("x", "v", "w", "rad", "inv_m", "inv_i", "pid", "e_damp", "e_fric", "vd", "wd", "ap") + tuple(
            sorted({e[2] for e in self._state_spec() if not e[2].endswith("2")})  # (the records: _xs, _vs)
        ):
            cur, alt = getattr(self, a), getattr(self, a + "2")
            setattr(self, a, alt)
            setattr(self, a + "2", cur)
        perm = self._vals
        if rows > 0:
            wp.copy(self._n_dev, self._rb_alive)
        else:
            self._n_dev.fill_(0)
        self._flags.zero_()
        if self.features.disp_bound:  # (x_ref is x now: no row has moved since)
            self._dslots.zero_()
        # pair list and wall-candidate list: count and scan over the old rows (the search skips rows
        # >= the live count on the device), read back, grow, fill (history carried over)
        sargs = [
            rows,
            0,
            self.x,
            self.rad,
            self._lo,
            self._box,
            self._inv_cell,
            self._dims,
            k.scalar(self.skin),
            self._cell_start,
            self._cell_end,
            self._counts,
        ]
        fill_pairs = self._build_list(
            "pair_search", sargs, ("pair_start", "pj", "hist"), perm, rolling="rhist", slot=3, lanes=self.list_lanes
        )
        fill_walls = None
        if f.walls:
            wargs = [
                rows,
                0,
                self.x,
                self.rad,
                k.scalar(self.skin),
                self.w_active,
                len(self.walls),
                self.seg_a,
                self.seg_b,
                self.pl_p,
                self.pl_n,
                self.rc_c,
                self.rc_u,
                self.rc_v,
                self.hp_p,
                self.hp_n,
                self.hp_a,
                self.cy_p,
                self.cy_a,
                self.cy_r,
                self.n_seg,
                self.n_pl,
                self.n_rc,
                self.n_hp,
                self._wcounts,
            ]
            # (the time only where walls move: a constant otherwise, so the pooled launch is reused)
            moving = [self.w_vel, self.w_amp, self.w_om, k.scalar(self.time if f.moving_walls else 0.0)]
            fill_walls = self._build_list(
                "wall_search", wargs, ("wall_start", "cw", "whist"), perm, extra=moving, rolling="wrhist", slot=4
            )
        return fill_pairs, fill_walls

    def _cut_due(self) -> bool:
        """Whether the rebuild launches ``cut_books``: on CUDA always (it reads the removal flag on the device, and
        the launch may be captured); on the CPU only when a particle left the domain at the last step (dead = 1),
        as its ~50 arguments take ~200 us to pack (the seed hopper, session 37), where the check takes ~10 us."""
        if self.device.is_cuda:
            return True
        return bool(self._status_np[2]) and bool((self.dead.numpy()[: self.n] == 1).any())

    #: captured rebuilds kept (two alternate: the rebuild swaps the double buffers; more after a list grew)
    REBUILD_GRAPHS = 4
    #: arrays the captured part of the rebuild does not use, grown at other times (removed rows' books,
    #: diagnostics, host read-back buffers): left out of its graphs' key so that they make no new graph
    _RB_UNKEYED = frozenset({"_removed_rows", "_pdiag", "_pdiag_none", "_diag", "_rb_host", "_status_host",
                             "_ev_host"})

    def _rebuild_captured(self) -> tuple[list[int], tuple]:
        """The rebuild up to its host sync as one captured graph over the capacity, launched by one
        call: the ~20 launches, sorts, scans, fills and copies of :meth:`_rebuild_count` cost the host
        ~1.3 ms per rebuild on the seed hopper when launched one by one (docs/performance.md, change
        33). A graph is kept per identity of every device array the simulation holds (pointer and
        shape): the buffers it swaps alternate between two graphs, and a grown list makes a new one.
        Its launches do not depend on the live count (the kernels read it, and the rows in use,
        ``_rb_rows``, from the device), so a count that changes as a hopper drains needs no new
        graph. The first rebuild runs eagerly over the same rows: it sizes the sort's and the scans'
        scratch, which must not grow inside a capture. Returns the status read back and the fill calls."""
        fills = self._rebuild_launch_count()
        wp.copy(self._rb_host, self._rb_status)
        wp.synchronize_device(self.device)
        return [int(a) for a in self._rb_host.numpy()], fills

    def _rebuild_launch_count(self) -> tuple:
        """Launch the rebuild up to its host sync over the capacity (see :meth:`_rebuild_captured`):
        the captured graph, captured now or (the first time) the launches themselves; returns the
        lists' fill calls."""
        n, cap = self.n, self.x.shape[0]
        self._rb_status.fill_(n)
        key = self._arrays_key()
        entry = self._rb_graphs.get(key)
        if entry is None and not self._rb_seeded:
            fills = self._rebuild_count(cap)
            self._rb_seeded = True
        elif entry is None:
            arrays = {name: a for name, a in vars(self).items() if isinstance(a, wp.array)}
            launched = self.launched.copy()
            self._capturing = True
            try:
                # (every kernel here ran at the seeding rebuild: nothing to load)
                with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                    fills = self._rebuild_count(cap)
            finally:
                self._capturing = False
            after = {name: a for name, a in vars(self).items() if isinstance(a, wp.array)}
            swapped = {name: a for name, a in after.items() if arrays.get(name) is not a}
            # (the arrays key after the swaps: a replay from the same arrays ends with the same ones)
            entry = (capture.graph, swapped, fills, self.launched - launched, self._arrays_key())
            _keep(self._rb_graphs, key, entry, self.REBUILD_GRAPHS)
            self.rebuild_captures += 1
            wp.capture_launch(capture.graph)
        else:
            graph, swapped, fills, counted, key_after = entry
            for name, a in swapped.items():
                setattr(self, name, a)
            d = self.__dict__  # the key after the swaps, known: not made again (~30-60 us; change 36)
            d["_akey"], d["_akey_gen"] = key_after, d["_agen"]
            self.launched.update(counted)
            wp.capture_launch(graph)
        return fills

    def _rebuild_deferred(self) -> None:
        """The neighbour rebuild with no host sync (``defer_rebuild``): launched whole (count, scans,
        ``guard_lists``, fill passes) and followed by the step's force pass, its status copied back
        behind it; the host reads that with the next block's and then finishes the rebuild
        (:meth:`_rebuild_finish`). Where the host must act first (a list outgrew its arrays, a row is
        non-finite or too fast) ``guard_lists`` stops the device: the fill passes write nothing and
        the live count on the device is 0, so every launch up to the host's read does nothing."""
        n = self.n
        self._make_rebuild_table()
        if self.capture_rebuild:
            fill_pairs, fill_walls = self._rebuild_launch_count()
        else:
            self._rb_status.fill_(n)
            fill_pairs, fill_walls = self._rebuild_count(n)
        self._hot.clear()  # arrays were swapped: re-record the per-step launches (the tail's force pass too)
        tail = self.capture_tail and self._tail_seeded
        if tail:  # guard, fills and the step's force pass as one captured graph (see _tail_graph)
            wp.capture_launch(self._tail_graph(fill_pairs, fill_walls))
        else:
            self._rebuild_tail(fill_pairs, fill_walls)
            self._tail_seeded = True
        self._queue_rebuild_status(fill_pairs, fill_walls, n)
        if not tail:
            self._forces(store=False)

    def _make_rebuild_table(self) -> None:
        """``pack_rebuild``'s table (status, guard, removed rows), made at the first deferred rebuild."""
        if self._rb_table is None:
            self._rb_table = wp.zeros((1 + self._removed_dev_rows(), max(8, self._removed_cols())), dtype=wp.float64,
                                      device=self.device)

    def _queue_rebuild_status(self, fill_pairs, fill_walls, n: int, copied: bool = False) -> None:
        """After a deferred rebuild's launches (``n`` rows were in use): queue its table's copy to the host
        with an event behind it (``copied``: queued already, :meth:`_copy_rebuild_table`), and leave the rest
        to :meth:`_rebuild_finish` at the next read."""
        if not copied:
            self._copy_rebuild_table()
        self._rb_pending = (fill_pairs, fill_walls, n, self.step_count)
        self._mark_rebuild()

    def _copy_rebuild_table(self) -> None:
        """Queue the copy of a deferred rebuild's table to the host (status, guard and removed rows: one copy,
        ``pack_rebuild``), with an event behind it."""
        if self._rb_snap is None:
            self._rb_snap = (wp.zeros(self._rb_table.shape, dtype=wp.float64, device="cpu", pinned=self.device.is_cuda),
                             wp.Event(self.device) if self.device.is_cuda else None)
        table_h, event = self._rb_snap
        wp.copy(table_h, self._rb_table)
        if event is not None:
            wp.record_event(event)

    def _rebuild_tail(self, fill_pairs, fill_walls) -> None:
        """A deferred rebuild after its count part: ``guard_lists`` (stops the device where a list
        outgrew its arrays or a row is not finite) and the fill passes."""
        self._guard.zero_()
        wcap = self.cw.shape[0] if fill_walls is not None else 2**31 - 1
        self._launch("guard_lists", [self._rb_status, self.pj.shape[0], wcap, self._n_dev, self._guard], dim=1)
        fill_pairs(None)
        if fill_walls is not None:
            fill_walls(None)
        t = self._rb_table
        self._launch(
            "pack_rebuild",
            [self._rb_status, self._guard, self.pid, self.inv_m, self.v, self.x, self.w, self.inv_i, self.e_damp,
             self.e_fric, t],
            dim=t.shape[0],
        )

    #: captured deferred-rebuild tails kept (two alternate with the buffer sets; more after a list grew)
    TAIL_GRAPHS = 4

    def _tail_graph(self, fill_pairs, fill_walls):
        """:meth:`_rebuild_tail` and the rebuild step's force pass as one captured graph, kept per
        identity of the arrays (after the count part's swaps) like the captured rebuilds: five
        launches and a memset that cost the host ~250 us per rebuild one by one (issue 8, session 14).
        Captured over the capacity, the fill passes look up the old list's rows up to the capacity
        instead of the last live count (the old list was built over the capacity too: its free rows
        are empty, as the rows beyond the live count were), so a count that changes as a hopper
        drains needs no new graph. A sliced list (``list_lanes`` > 1) gives its free rows a count of 0
        when it is filled over the capacity, as a CSR list's free rows have no slots (issue 8, change 73;
        until then its free rows kept the counts of an earlier list and the tail was CSR only). The first
        tail runs eagerly (``_tail_seeded``), so that its kernels are loaded before a capture, as the
        captured rebuilds' first rebuild does."""
        key = ("tail", self._arrays_key())
        entry = self._tail_graphs.get(key)
        if entry is None:
            launched = self.launched.copy()
            self._capturing = True
            try:
                with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                    self._rebuild_tail(fill_pairs, fill_walls)
                    self._forces(store=False)
            finally:
                self._capturing = False
            self.rebuild_captures += 1  # (part of the rebuild: counted with its captured count parts)
            entry = _keep(self._tail_graphs, key, (capture.graph, self.launched - launched), self.TAIL_GRAPHS)
            self.launched = launched
        self.launched.update(entry[1])
        return entry[0]

    def _speculate_rebuild(self, store: bool = False) -> tuple | None:
        """Queue the deferred rebuild (:meth:`_rebuild_deferred`'s count part, tail and force pass) behind
        the block just queued, under the rebuild flag (``capture_if``: it runs only if that block stopped
        for a rebuild; the count part clears the flag). One captured graph per identity of the arrays
        before it, kept like the captured rebuilds. Its capture swaps the double buffers on the host as
        a rebuild does: they are put back, and :meth:`_adopt_rebuild` applies them once the block's
        status says the rebuild ran. Returns the graph's entry, or None where nothing was queued (the
        rebuild's kernels not loaded yet, a rebuild still to finish, the capture refused: then off).
        ``store``: the step's force pass is the storing one (an advance's last step, :meth:`_last_queued`)."""
        if not (self._rb_seeded and self._tail_seeded) or self.n <= 0:
            return None
        if self._rb_pending is not None:  # (its event precedes the block: waiting for it leaves the device busy)
            self._rebuild_finish()
            if self.n <= 0:
                return None
        self._make_rebuild_table()
        if store:  # (allocated outside the capture)
            self._ensure_store()
            self._prepare_output()
        key = (self._arrays_key(), store)
        entry = self._spec_graphs.get(key)
        if entry is None:
            entry = self._capture_speculation(store)
            if entry is None:
                return None
            _keep(self._spec_graphs, key, entry, self.REBUILD_GRAPHS)
        self._rb_status.fill_(self.n)
        wp.capture_launch(entry[0])
        return entry

    def _capture_speculation(self, store: bool = False) -> tuple | None:
        """Capture :meth:`_speculate_rebuild`'s conditional graph (see there); None if refused."""
        cap = self.x.shape[0]
        arrays = {name: a for name, a in vars(self).items() if isinstance(a, wp.array)}
        launched = self.launched.copy()
        out: dict[str, tuple] = {}

        def body():
            fills = self._rebuild_count(cap)
            self._hot.clear()
            self._rebuild_tail(*fills)
            self._forces(store=store)
            if store:  # the output's checks and sums of the rebuilt rows (see _last_queued)
                self._output_kernels(cap)
            out["fills"] = fills

        from warpdem.engine import scan  # (array_scan allocates CUB's storage: refused in a conditional body)

        longest = self._cell_cnt.shape[0] if self.cell_sort == "count" else 0  # (the counting sort's scan)
        self._scan_sums = scan.scratch(max(cap + 1, longest), self._scan_sums, self.device)
        wp.load_module(scan, device=self.device, block_dim=scan.BLOCK)
        self._capturing = self._conditional = True
        failed = None
        try:
            with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                wp.capture_if(self._flags, on_true=body)
        except Exception as e:  # (a driver that refuses a node in a conditional body: run without speculating)
            failed = e
        finally:
            self._capturing = self._conditional = False
        after = {name: a for name, a in vars(self).items() if isinstance(a, wp.array)}
        swapped = {name: a for name, a in after.items() if arrays.get(name) is not a}
        key_after = self._arrays_key()
        for name in swapped:  # (the host's arrays stay those before the rebuild until it is known to have run)
            if name in arrays:
                setattr(self, name, arrays[name])
        counted = self.launched - launched
        self.launched = launched
        self._hot.clear()
        if failed is not None or "fills" not in out or any(name not in arrays for name in swapped):
            self.speculate_rebuild = False
            warnings.warn(f"the speculative rebuild could not be captured ({failed!r}): it is off for this run",
                          RuntimeWarning, stacklevel=3)
            return None
        self.rebuild_captures += 1
        return capture.graph, swapped, out["fills"], counted, key_after

    def _adopt_rebuild(self, entry: tuple, copied: bool = False) -> None:
        """The host's part of a speculative rebuild that ran (:meth:`_speculate_rebuild`): the swapped
        arrays, and then what :meth:`_rebuild_deferred` does after its launches (``copied``: its table's copy
        was queued behind the graph)."""
        _, swapped, (fill_pairs, fill_walls), counted, key_after = entry
        for name, a in swapped.items():
            setattr(self, name, a)
        d = self.__dict__
        d["_akey"], d["_akey_gen"] = key_after, d["_agen"]
        self.launched.update(counted)
        self._hot.clear()
        self.speculated_rebuilds += 1
        self._queue_rebuild_status(fill_pairs, fill_walls, self.n, copied=copied)

    def _rebuild_finish(self, store: bool = False) -> bool:
        """Read a deferred rebuild's status (:meth:`_rebuild_deferred`) and do what the host does after
        a rebuild's sync: raise for a non-finite or too fast row, book the removed rows, take the live
        count and the lists' totals; where a list outgrew its arrays, grow it, fill again, restore the
        live count on the device and run the rebuild step's force pass again (it did nothing; ``store``:
        the storing pass). Returns whether it did."""
        fill_pairs, fill_walls, n, step = self._rb_pending
        self._rb_pending = None
        table_h, event = self._rb_snap
        if event is not None:
            wp.synchronize_event(event)
        table = table_h.numpy()
        st = [int(a) for a in table[0, :7]]
        guard = int(table[0, 7])
        n_alive = self._take_rebuild_status(st, n, step, table[1:])
        if guard:
            self._guard.zero_()
            fill_pairs(st[3])
            if fill_walls is not None:
                fill_walls(st[4])
            wp.copy(self._n_dev, self._rb_alive)
            self.list_regrows += 1
            self._hot.clear()
            self._forces(store=store)
        self.n_pairs = st[5] if self.list_lanes > 1 or self.features.full_list else st[3]
        if fill_walls is not None:
            self.n_wall_contacts = st[4]
        self._n_old = n_alive
        return bool(guard)

    def _rebuild_fill(self, n: int, st, fill_pairs, fill_walls) -> None:
        """The rebuild after its host sync: check, book the removed rows, fill the lists (grown where
        their totals outgrew them)."""
        f = self.features
        n_alive = self._take_rebuild_status(st, n)
        fill_pairs(st[3])  # (sliced ELL: st[3] counts slots, st[5] pairs)
        self.n_pairs = st[5] if self.list_lanes > 1 or f.full_list else st[3]
        if fill_walls is not None:
            self.n_wall_contacts = fill_walls(st[4])
            if f.moving_walls:
                self._wall_u_ref = self._wall_displacements(self.time)
        n = n_alive
        if self.force_pass == "pairs" and self.n_pairs:
            if self.pown.shape[0] < self.pj.shape[0]:
                self.pown = wp.zeros(self.pj.shape[0], dtype=wp.int32, device=self.device)
            self._launch("pair_owner", [n, self.pair_start, self.pown])
        if f.contact_books:  # no records for the new list's pairs yet (zero: nothing to book)
            for name in ("bk_f", "bk_t", "bk_q") if f.friction else ("bk_f",):
                a = getattr(self, name)
                if a.shape[0] < self.pj.shape[0]:
                    setattr(self, name, wp.zeros(self.pj.shape[0], dtype=a.dtype, device=self.device))
                else:
                    a.zero_()
        if self.force_pass in ("gather", "records"):
            self._build_reverse()
        self._n_old = n  # rows of the list just built (history lookups at the next rebuild)
        self._mark_rebuild()
        self._hot.clear()  # arrays were swapped / regrown: re-record the per-step launches
        if self._pool is not None:
            self._chunks = self._plan_chunks()
            self._rows = self._plan_rows()

    def _take_rebuild_status(self, st, n: int, step: int | None = None, packed: np.ndarray | None = None) -> int:
        """The host's part of a rebuild's status ``st`` (read back; ``n`` rows were in use): raise for a
        non-finite or too fast row, book the rows removed at the rebuild of step ``step`` (default:
        the step count; ``packed``: the removed rows the device packed, see _book_removed), take the
        live count; returns it."""
        if st[0] < n or st[1] < n:
            self._finite_error(st[0], st[1], n, "neighbour rebuild", self.pid2, self.v2)
        n_alive = st[2]
        if n_alive < n:
            self._book_removed(n_alive, n, step, packed)
        self.n = n_alive
        return n_alive

    def _mark_rebuild(self) -> None:
        """Count a rebuild and keep its step for the prediction of the next (_block_limit)."""
        self.rebuild_count += 1
        self._rb_marks[:-1] = self._rb_marks[1:]
        self._rb_marks[-1] = self.step_count

    #: a list that outgrows its arrays gets LIST_HEADROOM x its total + LIST_PAD slots
    LIST_HEADROOM = 1.25
    LIST_PAD = 16

    #: partners per row the count pass keeps for the fill pass (pair list; a row with more is searched
    #: again; 0: every row searched twice): 2D half / full list, 3D half / full list. Dense packings have
    #: at most 6 (2D) and 12 (3D) touching neighbours; the skin and the full list's copies add more
    #: (docs/performance.md, change 26)
    MEMO_WIDTH = {(2, False): 8, (2, True): 16, (3, False): 16, (3, True): 24}

    def _search_memo(self, rows: int) -> tuple:
        """The pair search's memo arguments for ``rows`` rows: (array, width, row stride, column stride),
        laid out by column on CUDA (a warp's rows write adjacent words) and by row on the CPU."""
        w = self.MEMO_WIDTH[(self.dim, bool(self.features.full_list))]
        if self._memo.shape[0] < w * rows:
            self._memo = wp.empty(w * rows, dtype=wp.int32, device=self.device)  # (written before it is read)
        if self.device.is_cuda:
            return self._memo, w, 1, rows
        return self._memo, w, w, 1

    def _build_list(
        self,
        kernel: str,
        args: list,
        names: tuple[str, str, str],
        perm: wp.array,
        extra: list | tuple = (),
        rolling: str = "",
        slot: int = 3,
        lanes: int = 1,
    ):
        """Count and scan one CSR list (``names`` = its start, index and history arrays), its
        total copied into ``_rb_status[slot]`` on the device (no host sync); returns
        ``fill(total)``, which grows the index/history arrays when too small and writes the list.
        The previous list becomes ``old_*`` (double buffer) so the fill pass can carry each
        contact's tangential history over. ``extra``: kernel arguments after ``fill``; ``rolling``:
        the list's EPSD rolling-spring array (passed last with its old copy, carried over and
        grown like the history). The search kernels skip rows >= the live count ``_rb_alive``.
        ``lanes`` > 1 (the pair list only): sliced ELL, the slot total (padding included) goes to
        ``_rb_status[slot]`` and the pair count to ``_rb_status[5]``. A full list (force_pass "full")
        counts its owned slots per row into ``pair_ocnt`` and their total into ``_rb_status[5]``."""
        pair_list = kernel == "pair_search"
        full = pair_list and self.features.full_list
        for name in names + ((rolling,) if rolling else ()) + (("pair_cnt", "pair_ocnt") if pair_list else ()):
            cur, old = getattr(self, name), getattr(self, "old_" + name)
            setattr(self, name, old)
            setattr(self, "old_" + name, cur)
        start, idx, hist = names

        blocks = self._search_blocks(kernel)

        def launch(fill: int) -> None:
            # (change 100: a list's count pass its own kernel, where split)
            name = kernel.replace("_search", "_count") if fill == 0 and self.features.split_search else kernel
            bufs = [getattr(self, start), getattr(self, idx), getattr(self, hist), perm]
            olds = [getattr(self, "old_" + start), getattr(self, "old_" + idx), getattr(self, "old_" + hist)]
            roll = [getattr(self, rolling), getattr(self, "old_" + rolling)] if rolling else []
            # (captured, the old list's rows up to the capacity: see _tail_graph)
            n_old = self.x.shape[0] if self._capturing else self._n_old
            inputs = args + bufs + olds + [n_old, fill] + list(extra) + roll + [self._rb_alive]
            if pair_list:
                inputs += [self.pair_cnt, self.old_pair_cnt, self.pair_ocnt, self.old_pair_ocnt, self._rb_pairs,
                           self.k.scalar(self._r_max), *memo]
            inputs.append(self._guard)
            if pair_list:
                # (change 114: the counting sort's cell bounds hold every cell, so runs of cells are ranges of rows)
                inputs += [self.pair_first, self._r_min_dev, self._count_every,
                           int(self.SEARCH_RUNS and self.cell_sort == "count")]
            if blocks is None:
                self._launch(name, inputs, dim=args[0])
                return
            # rows [a, b) per thread: each row writes only its own count and slots; the direct call runs without
            # the GIL (wp.launch holds it)
            self._run_parallel([
                self._search_call(name, f"{kernel}@{fill}.{k}", [b, a] + inputs[2:], b - a)
                for k, (a, b) in enumerate(blocks)
            ])
            self.launched[kernel] += 1

        rows = args[0]
        memo = self._search_memo(rows) if pair_list else ()
        counts = args[-1]  # (the pair and the wall lists count into arrays of their own)
        counts.zero_()
        if full:
            self._rb_pairs.zero_()  # (the count pass adds the owned pairs)
        launch(0)
        if rows > 0 and lanes > 1:  # slices of L rows, each L x its longest row wide
            n_sl = (rows + lanes - 1) // lanes
            total = self._sell_total if full else self._rb_pairs  # (full: the slots, not the pairs)
            total.zero_()
            self._sell_w.zero_()  # (the scan runs over the whole array: the slices from n_sl on count 0)
            if self.list_sort:  # (the rows of each window by count: slices of rows of about one length)
                self._launch("sell_order", [rows, counts, self.pair_rows], dim=-(-rows // self.list_sort))
            self._launch("sell_widths", [rows, lanes, counts, self._sell_w, total, self.pair_rows], dim=n_sl)
            self._exclusive_scan(self._sell_w, self._sell_start)
            self._launch("sell_starts", [rows, lanes, self._sell_start, getattr(self, start), self.pair_rows],
                         dim=rows + 1)
            wp.copy(self._rb_status, getattr(self, start), dest_offset=slot, src_offset=rows, count=1)
        elif rows > 0:
            # the whole arrays when they are as long (the counts from row `rows` on are zero, so
            # start[rows:] holds the total): no views, each ~5 us of host time to make (issue 8)
            starts = getattr(self, start)
            if counts.shape[0] != starts.shape[0]:
                counts, starts = counts[: rows + 1], starts[: rows + 1]
            self._exclusive_scan(counts, starts)
            wp.copy(self._rb_status, getattr(self, start), dest_offset=slot, src_offset=rows, count=1)

        def fill(total: int | None) -> int | None:
            if total is None:  # (a deferred rebuild: no host total; guard_lists stops the fill if it outgrew)
                launch(1)
                return None
            if total == 0:
                return 0
            if getattr(self, idx).shape[0] < total:
                grow = int(total * self.LIST_HEADROOM) + self.LIST_PAD
                setattr(self, idx, wp.zeros(grow, dtype=wp.int32, device=self.device))
                if self.features.friction:
                    setattr(self, hist, wp.zeros(grow, dtype=self.k.vec, device=self.device))
                if rolling and self.features.epsd:
                    setattr(self, rolling, wp.zeros(grow, dtype=self.k.spin_t, device=self.device))
                self._store = None
            launch(1)
            return total

        return fill

    def _exclusive_scan(self, counts: wp.array, starts: wp.array) -> None:
        """``starts`` = the exclusive prefix sum of ``counts`` (int32, the whole array): Warp's CUB scan, or
        in a conditional body, where it may not allocate, :func:`warpdem.engine.scan.exclusive_scan`
        (the same integers)."""
        if self._conditional:
            from warpdem.engine import scan

            scan.exclusive_scan(counts, starts, self._scan_sums, self.device)
        else:
            wp.utils.array_scan(counts, starts, inclusive=False)

    def _build_reverse(self) -> None:
        """The gather pass's reverse CSR of the half list (count - scan - fill - sort per row) and
        history next-buffers as large as the histories."""
        n, dev = self.n, self.device
        self._counts.zero_()
        self._launch("rev_count", [n, self.pair_start, self.pj, self._counts, self.pair_cnt])
        total = self.n_pairs  # every pair has one partner: no read-back of the scan's total
        if n > 0:
            wp.utils.array_scan(self._counts[: n + 1], self.rev_start[: n + 1], inclusive=False)
        if self.rev_c.shape[0] < total:
            grow = int(total * 1.25) + 16
            self.rev_c = wp.zeros(grow, dtype=wp.int32, device=dev)
            self.rev_o = wp.zeros(grow, dtype=wp.int32, device=dev)
        self._rev_cursor.zero_()
        rev = [self.rev_start, self._rev_cursor, self.rev_c, self.rev_o]
        self._launch("rev_fill", [n, self.pair_start, self.pj, *rev, self.pair_cnt])
        self._launch("rev_sort", [n, self.rev_start, self.rev_c, self.rev_o])
        if self.force_pass == "gather":
            self._grow_next()
        else:  # records: one per half-list slot
            for name in ("rec_f", "rec_t", "rec_fd", "rec_fdt"):
                a = getattr(self, name)
                if self._records_used(name) and a.shape[0] < self.pj.shape[0]:
                    setattr(self, name, wp.zeros(self.pj.shape[0], dtype=a.dtype, device=dev))

    def _records_used(self, name: str) -> bool:
        """Whether the records pass writes array ``name`` in this scene (friction: torques; books)."""
        f = self.features
        return {"rec_f": True, "rec_t": f.friction, "rec_fd": f.track_energy,
                "rec_fdt": f.track_energy and f.friction}[name]

    def _grow_next(self) -> None:
        """Next buffers at least as large as the histories (re-recording the gather launches)."""
        grown = False
        if self.features.friction and self.hist_next.shape[0] < self.hist.shape[0]:
            self.hist_next = wp.zeros(self.hist.shape[0], dtype=self.k.vec, device=self.device)
            grown = True
        if self.features.epsd and self.rhist_next.shape[0] < self.rhist.shape[0]:
            self.rhist_next = wp.zeros(self.rhist.shape[0], dtype=self.k.spin_t, device=self.device)
            grown = True
        if grown:
            self._drop_hot("forces")

    def _drop_hot(self, prefix: str) -> None:
        """Forget the recorded launches whose names start with ``prefix`` (their arrays changed)."""
        for key in [key for key in self._hot if key.startswith(prefix)]:
            del self._hot[key]

    #: removed rows a deferred rebuild packs on the device for the host's one read (``pack_rebuild``;
    #: a rebuild that removed more is packed again after the read); 0 where no particle can leave
    REMOVED_ROWS_DEV = 64

    def _removed_dev_rows(self) -> int:
        """Rows of the deferred rebuild's table for removed particles: none when every axis is periodic."""
        return 0 if all(self.features.periodic) else self.REMOVED_ROWS_DEV

    def _removed_cols(self) -> int:
        """Columns of a removed rows' table (``pack_row``): id, 1/m, v, x, then w and 1/I, then the books."""
        d, f = self.dim, self.features
        q = (1 if d == 2 else 3) if f.spin else 0
        return 2 + 2 * d + (q + 1 if f.spin else 0) + (1 + int(f.friction) if f.track_energy else 0)

    def _book_removed(self, a: int, b: int, step: int | None = None, packed: np.ndarray | None = None) -> None:
        """Account for particles removed from the domain: rows a .. b-1 (cell order, after the
        rebuild's reorder put them after the live ones), read in one table (``pack_removed``), at the
        rebuild of step ``step`` (default: the step count). ``packed``: a table the device packed
        before the host's read (``pack_rebuild``), used when it holds all b - a rows."""
        m, d, f = b - a, self.dim, self.features
        q = (1 if d == 2 else 3) if f.spin else 0
        cols = self._removed_cols()
        if packed is not None and m <= packed.shape[0]:
            t = packed[:m, :cols].copy()
        else:
            if self._removed_rows.shape[0] < m or self._removed_rows.shape[1] != cols:
                self._removed_rows = wp.zeros((max(m, 64), cols), dtype=wp.float64, device=self.device)
            self._launch(
                "pack_removed",
                [a, b, self.pid, self.inv_m, self.v, self.x, self.w, self.inv_i, self.e_damp, self.e_fric,
                 self._removed_rows],
                dim=m,
            )
            t = self._removed_rows.numpy()[:m].copy()
        pid = t[:, 0].astype(np.int32)
        m_k = 1.0 / t[:, 1]
        # v holds v_{n+1/2}; the books use synchronised v_{n+1} (a leaving particle is free: gravity only)
        v = t[:, 2 : 2 + d] + 0.5 * self.dt * self.scene.gravity
        x = t[:, 2 + d : 2 + 2 * d]
        self.removed_ids.append(pid)
        self.removed_steps.append(np.full(pid.shape, self.step_count if step is None else step, dtype=np.int64))
        self.removed_count += int(pid.size)
        self.removed_mass += float(m_k.sum())
        self.removed_energy += float((0.5 * m_k * (v * v).sum(1) - m_k * (x @ self.scene.gravity)).sum())
        col = 2 + 2 * d
        if f.spin:  # rotational kinetic energy leaves too
            w = t[:, col : col + q]
            inertia = 1.0 / t[:, col + q]
            self.removed_energy += float((0.5 * inertia * (w * w).sum(1)).sum())
            col += q + 1
        if f.track_energy:
            self._removed_dissipation[0] += float(t[:, col].sum())
            if f.friction:
                self._removed_dissipation[1] += float(t[:, col + 1].sum())

    # ================================================================== forces
    def _ensure_store(self) -> dict[str, wp.array]:
        k = self.k
        # (both buffers of each list: a rebuild swaps them, also inside a captured rebuild, which may not allocate)
        cap_p = max(self.pj.shape[0], self.old_pj.shape[0], 1)
        cap_w = max(self.cw.shape[0], self.old_cw.shape[0], 1)
        s = self._store
        if s is None or s["c_delta"].shape[0] < cap_p or s["cw_delta"].shape[0] < cap_w:
            if self._capturing:
                raise SimulationError("the contact records must be made before a capture (_ensure_store)")
            s = {
                "c_delta": wp.zeros(cap_p, dtype=k.scalar, device=self.device),
                "c_fn": wp.zeros(cap_p, dtype=k.scalar, device=self.device),
                "c_ft": wp.zeros(cap_p, dtype=k.vec, device=self.device),
                "c_nrm": wp.zeros(cap_p, dtype=k.vec, device=self.device),
                "cw_delta": wp.zeros(cap_w, dtype=k.scalar, device=self.device),
                "cw_fn": wp.zeros(cap_w, dtype=k.scalar, device=self.device),
                "cw_ft": wp.zeros(cap_w, dtype=k.vec, device=self.device),
                "cw_nrm": wp.zeros(cap_w, dtype=k.vec, device=self.device),
            }
            self._store = s
            self._drop_hot("forces_store")
        return s

    def _forces(self, store: bool = False, tick: int = 0) -> None:
        """The force pass (``store``: the contact records and diagnostics too); ``tick``: it also does
        ``tick_stop``'s work for a deferred-sync step (``_fuse_tick``, the scatter and full passes; 2: an
        advance's last step, which stops for a particle that left the domain too, :meth:`_last_queued`)."""
        k = self.k
        kn, kt, zn, zt, mu = self._pair_params
        if store:
            s = self._ensure_store()
            pdiag = self._ensure_pdiag()
            if self.walls:
                self.wall_force.zero_()
            name = "forces_store"
        else:
            s = self._no_store
            pdiag = self._pdiag_none
            name = "forces"
        gather = self.force_pass == "gather"
        records = self.force_pass == "records"
        full = self.force_pass == "full"
        if records:
            name += "_records"
        if full:
            name += "_full"
        key = name
        if gather:
            name += "_gather"
            self._grow_next()  # (a restored checkpoint may hold larger histories)
            # one recorded launch per buffer parity (the histories alternate with their next buffers)
            key = name + ("" if self._hist_parity == 0 else "#1")
        pairs = self.force_pass == "pairs" and not store
        if pairs:  # one thread per pair, then the wall contacts and own sums per particle
            if self.pj.shape[0]:  # over the list's capacity (the kernel reads the pair count on the device)
                self._launch_hot("pair_forces", self._pair_inputs, dim=self.pj.shape[0])
            name = "forces_walls"
        wrows = self._no_rows
        fused = False  # (the lane pass's threads run the walls too, change 110)
        if self.force_pass == "lanes" and not store:  # eight rows a thread, then the wall contacts per particle
            name = "forces_walls"
            if self.walls and self.features.wall_rows:  # (change 109: over the rows with wall candidates alone)
                wrows, m = self._wall_rows()
                fused = (m > 0 and self._chunks is not None and not self._capturing and self.FUSED_WALLS
                         and not self.features.moving_walls)  # (a moving wall's time is set every pass)
                if m == 0:
                    self._forces_lanes()
                    return
            if not fused:
                self._forces_lanes()
                if not self.walls:
                    return
        threaded = self._chunks is not None and not store and self.force_pass == "scatter" and not self._capturing
        rows = self._graph_rows()
        if self._capturing:
            key = name + "@cap"
        if tick:
            key += "@tick" if tick == 1 else "@tick2"

        def inputs():
            return [
                rows,
                0,
                self.x,
                self.v,
                self.w,
                self.rad,
                self.inv_m,
                self.f,
                self.tq,
                self._box,
                k.scalar(self.dt),
                k.scalar(kn),
                k.scalar(kt),
                k.scalar(zn),
                k.scalar(zt),
                k.scalar(mu),
                self.pair_start,
                self.pj,
                self.hist,
                self.wall_start,
                self.cw,
                self.whist,
                self.w_active,
                self.w_kn,
                self.w_kt,
                self.w_zn,
                self.w_zt,
                self.w_mu,
                self.seg_a,
                self.seg_b,
                self.pl_p,
                self.pl_n,
                self.rc_c,
                self.rc_u,
                self.rc_v,
                self.hp_p,
                self.hp_n,
                self.hp_a,
                self.cy_p,
                self.cy_a,
                self.cy_r,
                self.n_seg,
                self.n_pl,
                self.n_rc,
                self.n_hp,
                self.e_damp,
                self.e_fric,
                s["c_delta"],
                s["c_fn"],
                s["c_ft"],
                s["c_nrm"],
                s["cw_delta"],
                s["cw_fn"],
                s["cw_ft"],
                s["cw_nrm"],
                self.wall_force,
                pdiag,
                self.fd,
                self.fdt,
                self.tdt,
                self.vd,
                self.wd,
                self.inv_i,
                k.scalar(self.scene.contact.rolling_friction),
                self.w_mur,
                self.w_vel,
                self.w_amp,
                self.w_om,
                k.scalar(self.time if self.features.moving_walls else 0.0),  # (unused without: poolable)
                self.wall_work,
                self.w_rot,
                self.w_rax,
                self.rhist,
                self.wrhist,
                k.scalar(self.scene.rolling_damping_ratio),
                k.scalar(self._overlap_lim),
                self._overlap_row,
                self.rev_start,
                self.rev_c,
                self.rev_o,
                self.hist if full else self.hist_next,  # (full: each row writes its own springs in place)
                self.rhist if full else self.rhist_next,
                self.bk_f,
                self.bk_t,
                self.bk_q,
                self._n_dev,
                self.rec_f,
                self.rec_t,
                self.rec_fd,
                self.rec_fdt,
                self.pair_cnt,
                self.pair_ocnt,
                self._acc,
                self.pair_first,
                self._flags,
                self._step_dev,
                int(tick),
                wrows,
            ]

        if fused:  # (the lane pass's section, each thread's wall rows after its pairs)
            self._forces_lanes(walls=inputs)
            return
        (self._launch_chunked if threaded else self._launch_hot)(
            name,
            inputs,
            key=key if gather or records or self._capturing or tick else None,
            **({"dim": self._wrows_m if wrows is not self._no_rows else rows} if not threaded else {}),
            **({"t_now": k.scalar(self.time)} if self.features.moving_walls else {}),
        )
        if records:  # the partners' terms, summed per particle over its reverse row
            self._launch_hot(
                "gather_records",
                lambda: [rows, self._n_dev, self.rev_start, self.rev_c, self.rec_f, self.rec_t, self.rec_fd,
                         self.rec_fdt, self.f, self.tq, self.fd, self.fdt],
                dim=rows,
                key="gather_records@cap" if self._capturing else None,
            )
        if gather:  # the new histories are the current ones now
            self.hist, self.hist_next = self.hist_next, self.hist
            self.rhist, self.rhist_next = self.rhist_next, self.rhist
            self._hist_parity ^= 1
        if store:
            self._stored_step = self.step_count

    def _wall_rows(self) -> tuple[wp.array, int]:
        """The rows with wall candidates, in row order, and their count (``wall_rows``, change 109): the walls-only
        pass's rows, one a thread. Made from the wall list (the CPU: its numpy view, ~20 us at 12k rows) at the
        first pass after a rebuild, an added particle or a restore; the array grows, never shrinks."""
        if self._wrows_m is None:
            ws = self.wall_start.numpy()[: self.n + 1]
            rows = np.flatnonzero(ws[1:] != ws[:-1]).astype(np.int32)
            m = rows.size
            if self._wrows.shape[0] < m:
                self._wrows = wp.zeros(max(m, 2 * self._wrows.shape[0]), dtype=wp.int32, device=self.device)
            self._wrows.numpy()[:m] = rows
            self._wrows_m = m
            self._hot.pop("forces_lanes@sec", None)  # (its threads' wall rows, change 110)
        return self._wrows, self._wrows_m

    def _lane_records(self) -> tuple:
        """The lane pass's particle records A, B, C (float32 x 8 a row, :mod:`warpdem.engine.lanes`), made or
        grown to the particle capacity here; a new set re-records the launches that take them."""
        cap = self.x.shape[0]
        if getattr(self, "_lrec_a", None) is None or self._lrec_a.shape[0] < cap:
            from warpdem.engine.lanes import lane_t

            f = self.features  # (record B: 2D with damping, 3D with friction or damping; C: 3D's spin estimates)
            need_b = f.damping or (self.dim == 3 and f.friction)
            need_c = self.dim == 3 and f.tangential_damping
            self._lrec_a = wp.zeros(cap, dtype=lane_t, device=self.device)
            self._lrec_b = wp.zeros(cap if need_b else 0, dtype=lane_t, device=self.device)
            self._lrec_c = wp.zeros(cap if need_c else 0, dtype=lane_t, device=self.device)
            self._lanes_fresh = None
            for key in [key for key in self._hot if key.split("@")[0] in ("pack_lanes", "forces_lanes", "integrate")]:
                del self._hot[key]
        return self._lrec_a, self._lrec_b, self._lrec_c

    def _no_records(self) -> tuple:
        """Empty lane-record arrays: integrate's records where it writes none (Features.lane_pack off; made with
        the particles' arrays, so that the arrays' identity key of the captured graphs holds it from the start)."""
        return (self._no_rec,) * 3

    #: the lane pass's wall contacts on its threads, in its section (change 110; ``WARPDEM_FUSED_WALLS=0``: after it,
    #: on this thread)
    FUSED_WALLS = os.environ.get("WARPDEM_FUSED_WALLS", "1") != "0"

    def _walls_tail(self, make_inputs):
        """For the lane pass's section (change 110): the ops thread t runs after its pairs, the walls-only pass over
        the wall rows of its own block [lo_t, hi_t). Thread t's pairs write rows of blocks t - 1 and t + 1 only
        within 2 span of the cuts (:meth:`_plan_chunks`), and before it has waited for thread t + 1's near rows
        and signalled its own; what is left is thread t - 1's zone, which writes the first rows of block t. So
        thread t < T - 1 raises signal T + t once its pairs are done, and thread t > 0 waits for T + t - 1 before
        its walls: each row gets its pairs' terms, then its walls', as on one thread (the same sums to the bit).
        Each thread's rows are in an array of its own (kept across rebuilds, so its recorded launch is pooled)."""
        plans = self._chunks
        n_t = len(plans)
        rows = self._wrows.numpy()[: self._wrows_m]
        bufs = self._wrows_t

        def tail(t: int) -> list:
            spans = [(a, b) for op, *ab in plans[t] if op == "rows" for a, b in [ab]]
            lo, hi = min(a for a, _ in spans), max(b for _, b in spans)
            i, j = (int(c) for c in np.searchsorted(rows, [lo, hi]))
            ops = [("signal", n_t + t)] if t < n_t - 1 else []
            if t > 0:
                ops.append(("wait", n_t + t - 1))
            if j > i:
                while len(bufs) <= t:
                    bufs.append(self._empty(wp.int32))
                if bufs[t].shape[0] < j - i:
                    bufs[t] = wp.zeros(max(j - i, 2 * bufs[t].shape[0]), dtype=wp.int32, device=self.device)
                bufs[t].numpy()[: j - i] = rows[i:j]
                inputs = self._thread_inputs(make_inputs, t)()
                inputs[-1] = bufs[t]
                cmd = self._pooled_launch("forces_walls", f"forces_walls@{t}", inputs, j - i, False)
                ops.append(("call", cmd.call))
            return ops

        return tail

    def _forces_lanes(self, walls=None) -> None:
        """The lane pass's pairs (force_pass "lanes"): the particles' lane records, then the sliced list's
        pairs a slice of eight rows a thread (:mod:`warpdem.engine.lanes`); ``walls``: the walls-only pass's
        inputs, for its rows on the same threads (change 110, :meth:`_walls_tail`)."""
        k = self.k
        kn, kt, zn, zt, mu = self._pair_params
        self._lane_records()
        rows = self._graph_rows()
        if self._lanes_fresh != self.x.ptr:  # (integrate packed them unless a rebuild reordered the rows since)
            self._launch_hot("pack_lanes", lambda: [
                rows, self._n_dev, self.x, self.v, self.w, self.rad, self.inv_m, self.vd, self.wd, self._lrec_a,
                self._lrec_b, self._lrec_c], dim=rows)
        self._lanes_fresh = None
        def inputs():
            return [
                rows, 0, self._n_dev, self.pair_start, self.pair_cnt, self.pair_rows, self.pj, self.hist, self._lrec_a,
                self._lrec_b,
                self._lrec_c, self._box, k.scalar(self.dt), k.scalar(kn), k.scalar(kt), k.scalar(zn), k.scalar(zt),
                k.scalar(mu), k.scalar(self._overlap_lim), self.f, self.tq, self._overlap_row, self.fd, self.fdt,
                self.e_fric]

        if self._chunks is not None and not self._capturing:  # the CPU threads: slice-aligned blocks of rows
            tail = None
            if walls is not None and "forces_lanes@sec" not in self._hot:
                tail = ("forces_walls", self._walls_tail(walls))
            elif walls is not None:
                tail = ("forces_walls", None)  # (the section holds them)
            self._launch_chunked("forces_lanes", inputs, per_thread=8, tail=tail)
        else:
            self._launch_hot("forces_lanes", inputs, dim=(rows + 7) // 8)

    def _pair_inputs(self) -> list:
        """Arguments of ``pair_forces`` (the pair-parallel pass)."""
        k = self.k
        kn, kt, zn, zt, mu = self._pair_params
        return [
            self._n_dev, self.pair_start, self.pown, self.pj, self.x, self.v, self.w, self.rad, self.inv_m, self.inv_i,
            self.vd, self.wd, self._box, k.scalar(self.dt), k.scalar(kn), k.scalar(kt), k.scalar(zn), k.scalar(zt),
            k.scalar(mu), k.scalar(self.scene.contact.rolling_friction), k.scalar(self.scene.rolling_damping_ratio),
            self.hist, self.rhist, self.f, self.tq, self.fd, self.fdt, self.tdt, self.e_damp, self.e_fric,
            k.scalar(self._overlap_lim), self._overlap_row,
        ]

    # ================================================================== stepping
    def advance(self, steps: int = 1, *, store: bool = False) -> None:
        """Advance ``steps`` time steps. With ``store`` the last step keeps per-contact
        forces, wall reactions and the elastic energy for :meth:`frame`/:meth:`diagnostics`.

        With ``graphs`` on (CUDA default) runs of steps between neighbour rebuilds go in
        captured blocks of :attr:`graph_block` steps (see :meth:`_run_block`); the results are
        the same as stepping one by one (the same launches in the same order)."""
        if steps < 0:
            raise ValueError(f"steps must be >= 0, got {steps}")
        self._synced = False
        checked = False  # the last step queued with its checks (see _last_queued)
        with wp.ScopedDevice(self.device):
            s = 0
            while s < steps:
                self._open_due_walls()
                last = s == steps - 1
                if last and self.queue_output and self.n > 0 and not self._walls_off.size:
                    checked = self._last_queued(store)
                    s += 1
                    continue
                # (a step after a wall was switched off one by one: its rebuild books the cut contacts)
                if self.n > 0 and (self.graphs or self.sync_every > 1) and not self._walls_off.size:
                    want = self.graph_block if self.graphs else self._block_limit(self.sync_every)
                    # (the last step one by one: there the particles that left the domain are removed)
                    block = min(want, steps - s - 1, self._steps_to_next_opening())
                    if block >= (want if self.graphs else 2):
                        if self.queue_blocks:
                            s += self._run_queued(steps - s - 1)
                        else:
                            s += self._run_block(block)
                        continue
                self._integrate()
                self.step_count += 1
                self.time = self.step_count * self.dt
                # a particle that left the domain is frozen and out of every contact until the next rebuild
                # (integrate; change 80); the advance's last step rebuilds for it, so that between advances
                # (frames, diagnostics, checkpoints, reinjection) every particle is in the domain
                if self.n > 0 and (self._read_flag(removal=last) != 0 or self._forced_rebuild(self.step_count)):
                    self._drain_events()
                    self._rebuild()
                self._forces(store=store and last)
                s += 1
            if store and steps == 0 and self._stored_step != self.step_count:
                raise SimulationError("store needs at least one step (the forces of a step are stored as computed)")
            if checked:
                return
            self._drain_events()
            if self.n > 0 and int(self._overlap_row.numpy()[0]):
                self._overlap_failure(int(self._overlap_row.numpy()[0]) - 1)
            if store:
                self._check_finite("output step")

    def _last_queued(self, store: bool) -> bool:
        """An advance's last step queued as a deferred block's step is (``queue_output``, change 91): integrate
        and the force pass (the storing one with ``store``) with the fused tick, which stops the step on the
        device when it needs a neighbour rebuild or a particle left the domain (``tick`` = 2: there the
        advance's last step removes it); behind it the rebuild under that flag (:meth:`_speculate_rebuild`, CUDA)
        and, with ``store``, the output's finite check and sums (:meth:`_output_kernels`), then one wait for all
        of it. Run one by one, the step read the device four times (the flag, the overlap guard, the finite
        check, the sums), each after the host's launches that came before: ~580 us of an idle GPU an output
        step at 2D 1e6 on an H100 (docs/performance.md, session 41). The same launches in the same order as
        the step one by one, plus the output's. Returns whether the advance's closing checks are done (not
        where the step stopped for a rebuild the host ran, or a list outgrew its arrays: then the output is
        made again as one by one)."""
        if self._rb_pending is not None:
            self._rebuild_finish()
        if self._step_dev_at != self.step_count:
            self._set_step_dev(self.step_count)
        self._step_dev_at = -1
        self._deferred = True
        try:
            self._integrate(tick=True)
            self._forces(store=store, tick=2)
        finally:
            self._deferred = False
        self._snapshot(0)  # (the step's status, before the rebuild behind it clears its flag)
        queued = store
        if store:  # the output of the step if it did not stop (the live count not 0; before the rebuild restores it)
            if self._capture_output():
                graph = self._output_graph()
                queued = graph is not None
                if queued:
                    wp.capture_launch(graph)
            else:
                self._output_kernels(self.n)
        # if it stopped, the rebuild under the flag, with the output of the rebuilt rows (in its graph: they are in
        # the other buffers, which the host takes when it knows the rebuild ran)
        spec = self._speculate_rebuild(store=store) if self.speculate_rebuild else None
        if spec is not None:  # (its table's copy behind it, read only if it ran: one wait for everything)
            self._copy_rebuild_table()
        if queued:
            self._snapshot_output()
        st, counts = self._take(0)
        self.step_count = int(st[0])
        self.time = self.step_count * self.dt
        self._step_dev_at = self.step_count
        self._drain_events(counts)
        done = True
        if st[1] != 0:
            self.queued_stops += 1
            if spec is not None:
                self._adopt_rebuild(spec, copied=True)
                regrown = self._rebuild_finish(store=store)
                # (without an output nothing read the rebuilt step's overlap guard: the closing checks do)
                done = store and not regrown
            else:
                self._rebuild()
                self._forces(store=store)
                done = False
        if store:
            self._stored_step = self.step_count
            done = done and queued and self._take_output()
        return done

    def _capture_output(self) -> bool:
        """Whether the queued output (:meth:`_last_queued`) runs as a graph under the live count on the device
        (CUDA with the speculative rebuild, whose graph holds the output of a step that stopped)."""
        return self.speculate_rebuild and self.device.is_cuda

    def _output_kernels(self, rows: int) -> None:
        """The output's finite check and sums over ``rows`` rows, of which those from the live count on the
        device on are skipped (the check) and zeroed (the sums: the same sums as over the live rows)."""
        self._bad.fill_(rows)
        vmax = 0.5 * self.skin / self.dt  # more than half the skin per step: contacts could be missed
        self._launch("first_nonfinite", [rows, self.x, self.v, self.k.scalar(vmax * vmax), self._bad[0:2],
                                         self._n_dev], dim=rows)
        self._queue_sums(rows, self._n_dev)
        # the last good state where the checks passed (decided on the device: no copies after the host's read)
        self._launch("keep_good", [rows, self._n_dev, self._bad[0:2], self._overlap_row, self.pid, self.x, self.v,
                                   self.rad, *self._last_good_arrays()], dim=rows)

    def _prepare_output(self) -> None:
        """What a capture of :meth:`_output_kernels` over the capacity needs made before it: the per-particle
        rows, the partial sums' buffers, the kernels' modules loaded (a capture loads none)."""
        self._ensure_pdiag()
        self._reduce_plan(self.x.shape[0])
        self._last_good_arrays()
        for name in ("first_nonfinite", "particle_energy", "reduce_rows", "keep_good"):
            wp.load_module(getattr(self.k, name).module, device=self.device, block_dim=self._bd.get("block_dim"))

    def _output_graph(self):
        """:meth:`_output_kernels` over the capacity as one captured graph under the live count on the device
        (not 0: the step was taken; 0: it stopped for a rebuild, whose speculative graph makes the output).
        Kept per identity of the arrays like the captured rebuilds."""
        cap = self.x.shape[0]
        key = ("output", self._arrays_key())
        entry = self._out_graphs.get(key)
        if entry is None:
            self._prepare_output()
            launched = self.launched.copy()
            self._capturing = True
            failed = None
            try:
                with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                    wp.capture_if(self._n_dev, on_true=lambda: self._output_kernels(cap))
            except Exception as e:  # (a driver that refuses a conditional node: the output read as one by one)
                failed = e
            finally:
                self._capturing = False
            if failed is not None:
                self.launched = launched
                self.queue_output = False
                warnings.warn(f"the queued output could not be captured ({failed!r}): it is off for this run",
                              RuntimeWarning, stacklevel=3)
                return None
            self.output_captures += 1
            entry = _keep(self._out_graphs, key, (capture.graph, self.launched - launched), self.REBUILD_GRAPHS)
            self.launched = launched
        self.launched.update(entry[1])
        return entry[0]

    def _snapshot_output(self) -> None:
        """Queue the copies of the status, the finite check and the sums into pinned host memory (CUDA), and an
        event behind them."""
        if self._out_snap is None:
            pinned = self.device.is_cuda
            self._out_snap = (wp.zeros(self._status_dev.shape[0], dtype=wp.int32, device="cpu", pinned=pinned),
                              wp.zeros(2, dtype=wp.int32, device="cpu", pinned=pinned),
                              wp.zeros(8, dtype=wp.float64, device="cpu", pinned=pinned),
                              wp.Event(self.device) if self.device.is_cuda else None)
        st, bad, diag, event = self._out_snap
        wp.copy(st, self._status_dev)
        wp.copy(bad, self._bad[0:2])
        wp.copy(diag, self._diag)
        if event is not None:
            wp.record_event(event)

    def _take_output(self) -> bool:
        """Wait for the queued output (:meth:`_snapshot_output`) and take it: the overlap guard, the finite
        check (raising as :meth:`_check_finite` does), the last good state, the sums; returns True."""
        st, bad, diag, event = self._out_snap
        if event is not None:
            wp.synchronize_event(event)
        h = st.numpy()
        if h[3]:
            self._overlap_failure(int(h[3]) - 1)
        b = bad.numpy()
        if int(b[0]) < self.n or int(b[1]) < self.n:
            self._finite_error(int(b[0]), int(b[1]), self.n, "output step", self.pid, self.v)
        self._lg_step, self._lg_time, self._lg_n = self.step_count, self.time, self.n  # (copied: keep_good)
        self._diag_np = diag.numpy().copy()
        self._synced = True
        self.queued_outputs += 1
        return True

    def _integrate(self, tick: bool = False) -> None:
        """Integrate the step (``k.integrate``); ``tick``: a deferred-sync step whose force pass counts it
        (``_fuse_tick``): a rebuild forced at this step is flagged here."""
        k = self.k
        g_axis, g_level, g_lo, g_hi, g_c, g_r2 = self._g
        if self.features.gauge and not (self._capturing or self._deferred):
            self._set_step_dev(self.step_count)  # the gauge stamps events with step_dev + 1
            self._step_dev_at = -1
        threaded = self._rows is not None and not self._capturing
        rows = self._graph_rows()
        recs = self._lane_records() if self.features.lane_pack else self._no_records()
        inputs = lambda: [  # noqa: E731  (recorded once per rebuild)
            rows,
            0,
            self.x,
            self.v,
            self.w,
            self.f,
            self.tq,
            self.inv_m,
            self.inv_i,
            self.dead,
            self.rad,
            self.x_ref,
            self.pid,
            self._gravity,
            k.scalar(self.dt),
            self._lo,
            self._hi,
            k.scalar(0.25 * self.skin * self.skin),
            self._flags,
            self._step_dev,
            g_axis,
            g_level,
            g_lo,
            g_hi,
            g_c,
            g_r2,
            self.ev_pid,
            self.ev_step,
            self.ev_count,
            0,
            self._ev_seg,
            self.fd,
            self.fdt,
            self.tdt,
            self.e_damp,
            self.e_fric,
            self.vd,
            self.wd,
            k.scalar(self.scene.local_damping),
            self.ap,
            self._n_dev,
            self._acc,
            self.rebuild_every if tick else 0,
            self._remove_now,
            self._dslots,
            wp.float32(0.5 * self.skin * self._disp_frac),
            *recs,
        ]
        if threaded:
            self._launch_rows("integrate", inputs)
        else:
            key = ("integrate@cap" if self._capturing else "integrate") + ("@tick" if tick else "")
            self._launch_hot("integrate", inputs, dim=rows, key=key)
        if self.features.lane_pack:
            self._lanes_fresh = self.x.ptr  # (the next lane pass reads them unless a rebuild swapped x since)

    def _inverse_masses(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """1/m [1/kg] and 1/I [1/(kg m^2)] of radii ``r`` [m] (float64, shape (n,)) in the run's precision, for
        inv_m and inv_i: 1/m and 1/I of the scene's masses in float64, rounded once."""
        sc = self.scene
        mass = sc.density * np.pi * r**2 * sc.thickness if self.dim == 2 else sc.density * 4.0 / 3.0 * np.pi * r**3
        inertia = (0.5 if self.dim == 2 else 0.4) * mass * r**2
        return (1.0 / mass).astype(self._np), (1.0 / inertia).astype(self._np)

    def _disp_unknown(self) -> None:
        """Set the displacement bound to +inf (change 97): every row tests its displacement against x_ref until the
        next rebuild, as where the bound is not known (a state restored from a checkpoint)."""
        if self.features.disp_bound:
            self._dslots.fill_(0x7F800000)

    def _forced_rebuild(self, step: int) -> bool:
        """The host's copy of the kernels' ``forced_rebuild``: ``step`` is a multiple of ``rebuild_every``."""
        return self.rebuild_every > 0 and step % self.rebuild_every == 0

    def _graph_rows(self) -> int:
        """Rows a launch covers: the live count, or while a block is captured the capacity (the
        kernels read the live count from ``_n_dev``, so the graph stays valid as it changes)."""
        return self.x.shape[0] if self._capturing else self.n

    # ================================================================== captured blocks
    def _steps_to_next_opening(self, now: int | None = None) -> int:
        """Steps that can run from step ``now`` (default: the step count) before a scheduled wall
        opening is due (a large number if none)."""
        out = 1 << 30
        for code, w in enumerate(self.walls):
            if w.open_at is not None and self._wall_active_host[code]:
                s0 = self.step_count if now is None else now  # the first later step s whose start time s dt is due
                s_open = max(s0 + 1, math.ceil(w.open_at / self.dt))
                while s_open - 1 > s0 and (s_open - 1) * self.dt >= w.open_at:
                    s_open -= 1
                while s_open * self.dt < w.open_at:
                    s_open += 1
                out = min(out, s_open - s0)
        return out

    #: rebuild step counts kept to predict the next rebuild (see _block_limit)
    REBUILD_MARKS = 4

    def _predicted_rebuild(self) -> tuple[int, int] | None:
        """(step of the last rebuild, median of the last intervals between rebuilds): the next is
        predicted at their sum; None until :attr:`REBUILD_MARKS` rebuilds are seen."""
        marks = self._rb_marks.tolist()
        if marks[0] < 0:
            return None
        gaps = sorted(b - a for a, b in zip(marks[:-1], marks[1:], strict=True))
        return marks[-1], gaps[len(gaps) // 2]

    def _block_limit(self, want: int, now: int | None = None) -> int:
        """Steps the next deferred-sync block may take (at most ``want``): up to the predicted next
        neighbour rebuild, the last one plus the median of the last intervals between rebuilds;
        past it, blocks of a quarter of that interval (at least 2) until the flag trips. A block's
        steps after the one that trips the flag are launched for nothing (each costs its launches'
        host time: 8 of 16 per rebuild on the seed hopper, ~30 % of a rebuild's cost, issue 8); an
        early block end costs one more flag read. ``want`` until enough rebuilds are seen. ``now``: the
        step the block starts from (default: the step count; a queued block starts where the one before
        it ends). Only the schedule of host reads changes: the steps and their results are the same."""
        pred = self._predicted_rebuild()
        if pred is None:
            return want
        last, gap = pred
        left = last + gap - (self.step_count if now is None else now)
        # (captured blocks: an empty step costs the GPU ~8 us and no host time, a read ~300 us of idle GPU on
        # the seed hopper's H100 (change 34), so the blocks past the prediction are longer)
        return max(2, min(want, left if left >= 2 else gap // (2 if self.capture_blocks else 4)))

    def _graph_step(self) -> None:
        wp.capture_if(self._go, on_true=self._graph_integrate)
        wp.capture_if(self._go, on_true=self._graph_forces)

    def _graph_integrate(self) -> None:
        self._integrate()
        self._launch_hot("tick", lambda: [self._step_dev, self._flags, self._go, self.rebuild_every], dim=1)

    def _graph_forces(self) -> None:
        self._forces(store=False)

    def _run_block(self, block: int) -> int:
        """Run up to ``block`` steps with one host sync at the end; returns the steps taken.

        With ``graphs`` the block is one captured graph: each step is integrate + tick and
        the force pass, each under a device-side condition ``go`` that ``tick`` clears when
        the step needs a neighbour rebuild. Graphs are cached by the identity of every device
        array the simulation holds (the rebuild swaps double buffers, so two graphs alternate).
        Without (``sync_every`` > 1, a deferred-sync block) the steps are launched as one by
        one, but nothing is read back between them: after each step's integrate ``tick_stop``
        counts the step and, when it needs a rebuild, sets the live count on the device to 0,
        so that step's force pass and every later launch of the block do nothing (every
        per-step kernel reads the live count from ``_n_dev``). The host then reads the step
        counter, the flag and the overlap guard back once, rebuilds if needed (which restores
        the live count) and runs that step's force pass: the same launches in the same order
        as one by one, and the host queues the next step while the device runs this one."""
        if self.graphs:
            self._launch_graph(block)
        else:
            self._set_step_dev(self.step_count)
            self._step_dev_at = -1
            self._launch_block(block)
        st = self._read_status(events=True)
        taken = int(st[0]) - self.step_count
        self._settle(st, self._ev_host.numpy() if self.device.is_cuda else None)
        return taken

    def _launch_block(self, block: int) -> None:
        """Queue the launches of a deferred-sync block of ``block`` steps, from the step the device's
        counter holds (no host read): captured graphs of 2^k steps, or the steps one by one."""
        if self.capture_blocks:
            left = block
            while left > 0:  # (as graphs of 2^k steps: a few shapes, kept across rebuilds)
                c = min(1 << (left.bit_length() - 1), self.BLOCK_GRAPH_MAX)
                wp.capture_launch(self._block_graph(c))
                left -= c
        else:
            self._deferred = True
            try:
                for _ in range(block):
                    self._deferred_step()
            finally:
                self._deferred = False

    def _settle(self, st: np.ndarray, counts: np.ndarray | None, spec: tuple | None = None) -> None:
        """Take a deferred block's status ``st`` (read back: step counter, flags, ...): the steps it
        took, the gauge's crossings when due (``counts``: the event counts read with it; None: read
        here) and, when it stopped for one, the neighbour rebuild and that step's force pass."""
        self.step_count = int(st[0])
        self.time = self.step_count * self.dt
        if self._rb_pending is not None:  # (its status came back before this block's)
            self._rebuild_finish()
        if self.gauge is not None:  # (the counts as read with the status: no sync of their own)
            self._drain_events(counts, keep=self._ev_keep)
        if st[1] != 0:
            if spec is not None:  # (queued under the flag behind the block: it ran, see _speculate_rebuild)
                self._adopt_rebuild(spec)
            elif self.defer_rebuild:
                self._rebuild_deferred()
            else:
                self._rebuild()
                self._forces(store=False)

    def _run_queued(self, budget: int) -> int:
        """Run deferred-sync blocks for up to ``budget`` steps with one block queued on the device
        ahead of the host's read (``queue_blocks``); returns the steps taken, with nothing left queued.

        Each block's status (and the gauge's event counts) is copied into one of two host slots
        behind it, with an event: the host queues block k+1, then waits for block k's copy only, so
        the device runs k+1 while the host reads k, drains, plans and launches (issue 8: the seed
        hopper's H100 idled ~300 us at each of ~5 reads per rebuild, change 34). Block k+1 starts
        where block k is planned to end (the device's step counter carries on; block sizes from
        :meth:`_block_limit` at that step). When block k stopped for a neighbour rebuild, block k+1
        does nothing: k set the live count on the device to 0, and ``tick_stop`` counts no step
        then; the rebuild is queued behind it and restores the count. When block k's crossings are
        due to be read, block k+1 is waited for too and taken with it (the drain resets the device's
        counts: no block may be adding to them). The same launches in the same order as
        :meth:`_run_block`, plus those of the blocks that did nothing."""
        start = self.step_count
        end = start + budget
        if self._step_dev_at != self.step_count:
            self._set_step_dev(self.step_count)
        self._step_dev_at = -1  # (counted on by the device from here)
        sched, slot, pending = start, 0, None
        while self.n > 0:
            block = min(self._block_limit(self.sync_every, now=sched), end - sched, self._steps_to_next_opening(sched))
            if block < 2:
                break
            self._launch_block(block)
            self._snapshot(slot)
            sched += block
            self.queued_blocks += pending is not None
            queued, slot = slot, slot ^ 1
            if pending is not None:
                st, counts = self._take(pending)
                if st[1] != 0 or (self.gauge is not None and self._drain_due(counts)):
                    if st[1] == 0:  # crossings to read: the queued block's too (nothing may add to them)
                        st, counts = self._take(queued)
                    queued = None  # (a block queued behind a stop did nothing; its copy lands before the next)
                self._settle(st, counts)
                if queued is None:
                    sched = self.step_count
            pending = queued
            if pending is not None and not self._queue_behind(sched):
                # (it should stop for a rebuild: nothing queued behind it but, speculating, the rebuild itself)
                spec = self._speculate_rebuild() if self.speculate_rebuild else None
                self._settle(*self._take(pending), spec=spec)
                pending = None
                sched = self.step_count
        if pending is not None:
            self._settle(*self._take(pending))
        if self._rb_pending is not None:
            self._rebuild_finish()
        self._step_dev_at = self.step_count
        return self.step_count - start

    def _queue_behind(self, sched: int) -> bool:
        """Whether a block may be queued behind one that ends at step ``sched``: only when that is
        before the predicted neighbour rebuild (:meth:`_block_limit`). A block queued behind one
        that stops for a rebuild does nothing but costs its launches on the device (~8 us a step at
        any N: with a rebuild forced every 20 steps, 1e6 discs, ~5 % of the step), so the blocks
        that end at or past the prediction are read before the next is queued."""
        pred = self._predicted_rebuild()
        return pred is not None and sched < pred[0] + pred[1]

    def _snapshot(self, slot: int) -> None:
        """Queue the copy of the status (and the gauge's event counts) into read-back slot ``slot``
        (pinned host memory on CUDA), and an event behind it."""
        if self._snaps is None:
            pinned, cuda = self.device.is_cuda, self.device.is_cuda
            self._snaps = [
                (wp.zeros(self._status_dev.shape[0], dtype=wp.int32, device="cpu", pinned=pinned),
                 wp.zeros(self._ev_blocks, dtype=wp.int32, device="cpu", pinned=pinned),
                 wp.Event(self.device) if cuda else None)
                for _ in range(2)
            ]
        st, ev, event = self._snaps[slot]
        wp.copy(st, self._status_dev)
        if self.gauge is not None:
            wp.copy(ev, self.ev_count)
        if event is not None:
            wp.record_event(event)

    def _take(self, slot: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Wait for read-back slot ``slot`` and return its status and event counts (copies: the slot
        is written again); stops the run when the overlap guard was set."""
        st, ev, event = self._snaps[slot]
        if event is not None:
            wp.synchronize_event(event)
        h = st.numpy().copy()
        if h[3]:
            self._overlap_failure(int(h[3]) - 1)
        return h, (ev.numpy().copy() if self.gauge is not None else None)

    def _drain_due(self, counts: np.ndarray) -> bool:
        """Whether :meth:`_drain_events` with these counts reads the crossings (a segment has at
        most ``_ev_keep`` free slots), rather than leaving them on the device."""
        keep = self._ev_keep
        return bool(counts.any()) and (not keep or int(counts.max()) >= self._ev_seg - keep)

    def _deferred_step(self) -> None:
        """One step of a deferred-sync block: integrate, ``tick_stop`` (counts the step, stops the block
        on the device when it needs a rebuild), the force pass. With ``_fuse_tick`` (change 74) the force
        pass does tick_stop's work (integrate flags a forced rebuild): two launches a step instead of three."""
        if self._fuse_tick:
            self._integrate(tick=True)
            self._forces(store=False, tick=True)
            self.launched["tick_fused"] += 1
            return
        self._integrate()
        self._launch_hot("tick_stop", lambda: [self._step_dev, self._flags, self._n_dev, self.rebuild_every], dim=1)
        self._forces(store=False)

    #: the most steps in one captured deferred block (longer blocks are launched as several)
    BLOCK_GRAPH_MAX = 32
    #: captured deferred blocks kept (a few lengths x two buffer sets)
    BLOCK_GRAPHS = 12

    def _block_graph(self, steps: int):
        """A deferred-sync block of ``steps`` steps (:meth:`_deferred_step`, over the capacity: the
        kernels read the live count from ``_n_dev``, which ``tick_stop`` sets to 0 to stop the block)
        as a captured graph: the same launches in the same order, one call on the host instead of
        three launches a step (~9 us each on the H100's host, ~40 % of the seed hopper's step;
        docs/performance.md, change 34). Kept per length and identity of every device array, as the
        captured rebuilds are (:attr:`_RB_UNKEYED`)."""
        key = (steps, self._arrays_key())
        entry = self._block_graphs.get(key)
        if entry is None:
            launched = self.launched.copy()
            self._capturing = self._deferred = True
            try:
                with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                    for _ in range(steps):
                        self._deferred_step()
            finally:
                self._capturing = self._deferred = False
            self.graph_captures += 1
            entry = _keep(self._block_graphs, key, (capture.graph, self.launched - launched), self.BLOCK_GRAPHS)
            self.launched = launched  # (counted below, as at every launch of the graph)
        self.launched.update(entry[1])  # the launches the graph makes, as if launched one by one
        return entry[0]

    def _launch_graph(self, block: int) -> None:
        """The captured graph of ``block`` steps (see :meth:`_run_block`), captured on first use."""
        # (not the live count: the captured launches cover the capacity and read it on the device)
        key = (block, tuple(a.ptr for a in vars(self).values() if isinstance(a, wp.array)))
        graph = self._graphs.get(key)
        if graph is None:
            self._capturing = True
            try:
                with wp.ScopedCapture(device=self.device) as cap:
                    for _ in range(block):
                        self._graph_step()
            finally:
                self._capturing = False
            graph = cap.graph
            self.graph_captures += 1
            if len(self._graphs) >= 4:
                self._graphs.pop(next(iter(self._graphs)))
            self._graphs[key] = graph
        self._set_step_dev(self.step_count)
        self._step_dev_at = -1  # (tick counts on the device)
        self._go.fill_(1)
        wp.capture_launch(graph)

    def run_until(self, t_end: float, *, store: bool = False) -> None:
        """Advance to the first step at or after ``t_end`` [s]."""
        steps = max(0, int(math.ceil(t_end / self.dt - 1e-9)) - self.step_count)
        self.advance(steps, store=store)

    def _open_due_walls(self) -> None:
        changed = False
        for code, w in enumerate(self.walls):
            if w.open_at is not None and self._wall_active_host[code] and self.time >= w.open_at:
                if self.features.track_energy:
                    self._walls_off = np.append(self._walls_off, code)
                self._wall_active_host[code] = 0
                changed = True
        if changed:
            self.w_active.assign(self._wall_active_host)
            self._flags.fill_(1)
        if self.features.moving_walls and self.n > 0:
            # a wall that moved more than skin/2 since the last rebuild (by the positions of the next
            # step) could miss contacts: rebuild (the particles' own skin/2 test covers the rest)
            du = self._wall_displacements(self.time + self.dt) - self._wall_u_ref
            if float(np.max(np.sum(du * du, axis=1), initial=0.0)) > 0.25 * self.skin * self.skin:
                self._flags.fill_(1)

    def _wall_displacements(self, t: float) -> np.ndarray:
        """Displacement of every wall at time ``t`` [m], shape (n_walls, dim) (0 for static walls)."""
        out = np.zeros((len(self.walls), self.dim))
        for code, m in enumerate(self._motions):
            if m is not None:
                out[code] = m.displacement(t)
        return out

    def add_particles(
        self,
        positions: np.ndarray,
        radii: np.ndarray,
        ids: np.ndarray,
        velocities: np.ndarray | None = None,
    ) -> None:
        """Insert particles (e.g. reinjection at the top of a hopper) [m, m, -, m/s].

        They take free rows at the end of the arrays (rows of removed particles), at rest
        unless ``velocities`` is given, without spin or contact history, and join the
        neighbour lists at the rebuild of the next step. Their kinetic and gravitational
        energy is booked as ``injected_energy`` so the energy balance still closes. The
        arrays hold at most the initial particle count.
        """
        d, n = self.dim, self.n
        r = np.asarray(radii, dtype=np.float64).reshape(-1)
        m = r.size
        if m == 0:
            return
        x = np.asarray(positions, dtype=np.float64).reshape(m, d)
        v = np.zeros((m, d)) if velocities is None else np.asarray(velocities, dtype=np.float64).reshape(m, d)
        pid = np.asarray(ids, dtype=np.int32).reshape(m)
        if n + m > self.x.shape[0]:
            raise SimulationError(f"cannot add {m} particles: {n} live, capacity {self.x.shape[0]}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(r > 0)):
            raise SimulationError("added particles need finite positions/velocities and positive radii")
        # (the neighbour grid's reach and its periodic-length check are made for r_max; compared in the run's
        # precision, in which the kernels see both: a float32 copy of r_max itself is not larger)
        if self._np(r.max()) > self._np(self._r_max):
            raise SimulationError(
                f"added particles' radii must be at most the scene's largest radius r_max = {self._r_max:.6g} m, "
                f"got {r.max():.6g} m"
            )
        live = self.x.numpy()[:n].astype(self._np)
        _refuse_coincident(
            np.concatenate([live, x.astype(self._np)]),
            np.concatenate([self.pid.numpy()[:n], pid]),
            "added particles",
            SimulationError,
        )
        if r.min() < self._r_min:  # (a smaller grain: its rows, not the others, skip cells in pair_search)
            self._r_min = float(r.min())
            if self._search_skip:
                self._r_min_dev.assign(np.array([self._r_min], dtype=self._np))
        sc = self.scene
        mass = sc.density * np.pi * r**2 * sc.thickness if d == 2 else sc.density * 4.0 / 3.0 * np.pi * r**3
        inv_mass, inv_inertia = self._inverse_masses(r)
        sl = slice(n, n + m)
        self.x[sl].assign(x.astype(self._np))
        self.x_ref[sl].assign(x.astype(self._np))
        self.v[sl].assign(v.astype(self._np))
        self.f[sl].zero_()
        self.rad[sl].assign(r.astype(self._np))
        self.inv_m[sl].assign(inv_mass)
        self.pid[sl].assign(pid)
        self.dead[sl].zero_()
        if self.vd.shape[0]:  # (integrate rewrites them before the next forces)
            self.vd[sl].assign(v.astype(self._np))
        if self.ap.shape[0]:
            self.ap[sl].assign(np.broadcast_to(np.asarray(sc.gravity, dtype=self._np), (m, d)).copy())
        if self.wd.shape[0]:
            self.wd[sl].zero_()
        if self.features.spin:
            self.w[sl].zero_()
            self.tq[sl].zero_()
            self.inv_i[sl].assign(inv_inertia)
        if self.features.track_energy:
            self.e_damp[sl].zero_()
            if self.features.friction:
                self.e_fric[sl].zero_()
            self.fd[sl].zero_()
            if self.fdt.shape[0]:
                self.fdt[sl].zero_()
            if self.tdt.shape[0]:
                self.tdt[sl].zero_()
        self.injected_energy += float((0.5 * mass * (v * v).sum(1) - mass * (x @ sc.gravity)).sum())
        self.injected_count += m
        self._synced = False
        self.n = n + m
        self._n_dev.fill_(self.n)
        self._hot.clear()
        self._lanes_fresh = None  # (the lane records of the new rows: packed before the next lane pass)
        self._wrows_m = None
        self._chunks = self._rows = None  # planned again at the rebuild the flag asks for
        self._flags.fill_(1)

    def set_wall_active(self, name: str, active: bool) -> None:
        """Switch the walls called ``name`` on or off now (a gate opening an orifice)."""
        codes = [c for c, w in enumerate(self.walls) if w.name == name]
        if not codes:
            raise KeyError(f"no wall named {name!r}; walls: {sorted({w.name for w in self.walls})}")
        if not active and self.features.track_energy:
            on = [c for c in codes if self._wall_active_host[c]]
            self._walls_off = np.append(self._walls_off, np.asarray(on, dtype=np.int64))
        for c in codes:
            self._wall_active_host[c] = int(active)
        self.w_active.assign(self._wall_active_host)
        self._flags.fill_(1)

    def _book_walls_off(self) -> None:
        """The energy books, at the rebuild that drops the walls switched off since the last one (``_walls_off``;
        the switch forces it at the next step, taken one by one): the elastic energy of their contacts, cut from
        this step's force pass on, into the particles' damping books (``wall_off_books``). The contacts acted
        until the last force pass, so the cut is the same as a leaving particle's at a rebuild (cut_books)."""
        codes, self._walls_off = self._walls_off, np.zeros(0, dtype=np.int64)
        if self.n <= 0:
            return
        k = self.k
        for code in codes.tolist():
            self._launch(
                "wall_off_books",
                [self.n, code, self.x, self.v, self.rad, k.scalar(self.dt), self.wall_start, self.cw, self.whist,
                 self.wrhist, self.w_kn, self.w_kt, self.w_mur, *self._wall_geometry(),
                 k.scalar(self.time if self.features.moving_walls else 0.0), self.w_vel, self.w_amp, self.w_om,
                 self.e_damp],
            )

    def _wall_geometry(self) -> list:
        """The walls' geometry arguments of the kernels, in their order (segments, planes, rectangles, holed
        planes, cylinders, then the four counts)."""
        return [self.seg_a, self.seg_b, self.pl_p, self.pl_n, self.rc_c, self.rc_u, self.rc_v, self.hp_p, self.hp_n,
                self.hp_a, self.cy_p, self.cy_a, self.cy_r, self.n_seg, self.n_pl, self.n_rc, self.n_hp]

    def _drain_events(self, counts: np.ndarray | None = None, keep: int = 0) -> None:
        """Move the gauge's crossings from the device buffers to the host lists. ``counts``: the
        segments' counts if already read (else read here); ``keep``: leave them on the device while
        every segment has more than ``keep`` free slots."""
        if self.gauge is None:
            return
        if counts is None:
            counts = self.ev_count.numpy()[: self._ev_blocks]
        if not counts.any():
            return
        seg = self._ev_seg
        if keep and counts.max() < seg - keep:
            return
        if counts.max() > seg:
            raise SimulationError(f"gauge event buffer overflow: {int(counts.max())} crossings > capacity {seg}")
        if self._ev_blocks == 1:  # (the used slots only: on CUDA one copy each)
            c = int(counts[0])
            pid, step = self.ev_pid[:c].numpy(), self.ev_step[:c].numpy()
        else:
            pids, steps = self.ev_pid.numpy(), self.ev_step.numpy()
            pid = np.concatenate([pids[b * seg : b * seg + c] for b, c in enumerate(counts)])
            step = np.concatenate([steps[b * seg : b * seg + c] for b, c in enumerate(counts)])
        if self._ev_blocks > 1:  # blocks in row order; by step: the serial order (step, then row)
            order = np.argsort(step, kind="stable")
            pid, step = pid[order], step[order]
        self._events_pid.append(pid.copy())
        self._events_step.append(step.copy())
        self.ev_count.zero_()

    def crossings(self) -> tuple[np.ndarray, np.ndarray]:
        """Gauge crossings so far: (particle ids, times [s]) in the order recorded."""
        self._drain_events()
        if not self._events_pid:
            return np.zeros(0, dtype=np.int32), np.zeros(0)
        pid = np.concatenate(self._events_pid)
        steps = np.concatenate(self._events_step).astype(np.float64)
        return pid, steps * self.dt

    # ================================================================== guards
    def _check_finite(self, where: str) -> None:
        if self.n == 0:
            return
        self._bad.fill_(self.n)
        vmax = 0.5 * self.skin / self.dt  # more than half the skin per step: contacts could be missed
        self._launch("first_nonfinite", [self.n, self.x, self.v, self.k.scalar(vmax * vmax), self._bad[0:2],
                                         self._bad[2:3]])
        bad, fast = (int(b) for b in self._bad.numpy()[:2])
        if bad < self.n or fast < self.n:
            self._finite_error(bad, fast, self.n, where, self.pid, self.v)
        if where in ("output step", "start"):
            self._keep_last_good()

    #: the last good state's device copies: (copy, live array) attribute names
    _LAST_GOOD = (("_lg_pid", "pid"), ("_lg_x", "x"), ("_lg_v", "v"), ("_lg_rad", "rad"))

    def _keep_last_good(self) -> None:
        """Keep the state as the last good one (what :meth:`_write_last_good` writes when a run
        fails): device-to-device copies of the live rows' ids, positions, velocities and radii, read
        back only on failure. (Kept on the host before, the copies took ~3.5 ms per output step at
        1e6 discs on the H100: 8 % of the bench's step at an output every 100 steps; session 14.)"""
        n = self.n
        for (_, live), dst in zip(self._LAST_GOOD, self._last_good_arrays(), strict=True):
            if n > 0:
                wp.copy(dst, getattr(self, live), count=n)
        self._lg_step, self._lg_time, self._lg_n = self.step_count, self.time, n

    def _last_good_arrays(self) -> list[wp.array]:
        """The last good state's device arrays (id, position, velocity, radius), made to the live arrays' shapes."""
        out = []
        for name, live in self._LAST_GOOD:
            src = getattr(self, live)
            dst = getattr(self, name, None)
            if dst is None or dst.shape != src.shape:
                dst = wp.empty(src.shape, dtype=src.dtype, device=self.device)
                setattr(self, name, dst)
            out.append(dst)
        return out

    def _finite_error(self, bad: int, fast: int, n: int, where: str, pid_rows: wp.array, v_rows: wp.array) -> None:
        """Raise for the first non-finite (``bad`` < ``n``) or else too-fast (``fast``) row of the ``n``
        rows of ``pid_rows``/``v_rows`` the check ran on, after writing the last good state."""
        row = bad if bad < n else fast
        pid = int(pid_rows.numpy()[row])
        path = self._write_last_good()
        if row == bad:
            what = f"non-finite position or velocity of particle id {pid}"
        else:
            speed = float(np.linalg.norm(v_rows.numpy()[row]))
            what = (
                f"particle id {pid} moves {speed * self.dt:.3g} m per step ({speed:.4g} m/s), more than half "
                f"the neighbour skin {self.skin:.3g} m: contacts could be missed (unstable run, or dt too "
                "large for this speed; reduce dt or enlarge the skin)"
            )
        raise SimulationError(
            f"{what} at step {self.step_count} (t = {self.time:.6g} s, {where}); last good state "
            + (f"written to {path}" if path else "not available (no output step passed yet)")
        )

    def _write_last_good(self) -> str | None:
        """Write the last good state (:meth:`_keep_last_good`) to ``state_dir``/last_good_state.npz
        (step, time [s], id, position [m], velocity [m/s], radius [m]); None if there is none."""
        n = self._lg_n
        if n < 0:
            return None
        state = {"step": np.array(self._lg_step), "time": np.array(self._lg_time)}
        for key, (name, _) in zip(("id", "position", "velocity", "radius"), self._LAST_GOOD, strict=True):
            state[key] = getattr(self, name).numpy()[:n].copy()
        d = os.fspath(self.state_dir) if self.state_dir is not None else os.getcwd()
        os.makedirs(d, exist_ok=True)
        path = os.path.join(d, "last_good_state.npz")
        np.savez(path, **state)
        return path

    # ================================================================== host views
    def _require_store(self, what: str) -> None:
        if self._stored_step != self.step_count:
            raise SimulationError(f"{what} needs the last step run with store=True (advance(..., store=True))")

    def ids(self) -> np.ndarray:
        """Particle ids, shape (n,) int32, in the current (cell-sorted) order."""
        return self.pid.numpy()[: self.n].copy()

    def positions(self) -> np.ndarray:
        """Positions [m], shape (n, dim), float64 copy."""
        return self.x.numpy()[: self.n].astype(np.float64)

    def radii(self) -> np.ndarray:
        return self.rad.numpy()[: self.n].astype(np.float64)

    def masses(self) -> np.ndarray:
        return 1.0 / self.inv_m.numpy()[: self.n].astype(np.float64)

    def _ensure_pdiag(self) -> wp.array:
        if self._pdiag is None:
            self._pdiag = wp.zeros((8, self.x.shape[0]), dtype=wp.float64, device=self.device)
            self._drop_hot("forces_store")
        return self._pdiag

    def _reduce_diag(self, n: int | None = None) -> None:
        """Sum particles [0, n) (default: the live count) of the per-particle diagnostics (``_pdiag``, a column a
        particle) into ``_diag`` (quantity 1 by max) in passes of 64 (a thread per output chunk and quantity): a
        fixed order, no contended atomics."""
        n, chunk = self.n if n is None else n, 64
        if n == 0:
            self._diag.zero_()
            return
        bufs = self._reduce_plan(n)
        src, m = self._pdiag, n
        for dst in bufs:
            self._launch("reduce_rows", [src, m, chunk, dst], dim=dst.shape[0] * dst.shape[1])
            src, m = dst, dst.shape[1]
        wp.copy(self._diag, src.flatten())

    def _reduce_plan(self, n: int, chunk: int = 64) -> list[wp.array]:
        """The partial sums' buffers of :meth:`_reduce_diag` over ``n`` rows, made at first use; those over
        the capacity are kept beside them (a captured output sums over the capacity: its graph holds them)."""
        bufs = self._reduce_bufs.get(n)
        if bufs is None:
            bufs, m = [], n
            while not bufs or m > 1:  # (at least one pass: the last is the (8, 1) column of the sums)
                m = -(-m // chunk)
                bufs.append(wp.zeros((8, m), dtype=wp.float64, device=self.device))
            cap = self.x.shape[0]
            self._reduce_bufs = {k: b for k, b in self._reduce_bufs.items() if k == cap}
            self._reduce_bufs[n] = bufs
        return bufs

    def _sync(self) -> None:
        """The synchronised velocities v_n, w_n (``v_sync``, ``w_sync``) and the summed diagnostics
        (``_diag``) of the current state: once per state (``_synced``; an advance, added particles or a
        restore makes a new one), as a sample reads the velocities and then the diagnostics."""
        if self._synced:
            return
        self._queue_sums(self.n, self._all_rows)
        self._synced = True

    def _queue_sums(self, n: int, rows: wp.array) -> None:
        """Launch ``particle_energy`` over ``n`` rows (those from ``rows[0]`` on zeroed) and the sums into
        ``_diag``; no read."""
        self._diag_np = None
        self._launch(
            "particle_energy",
            [
                n,
                self.x,
                self.v,
                self.w,
                self.f,
                self.tq,
                self.inv_m,
                self.inv_i,
                self._gravity,
                self.k.scalar(self.dt),
                self.e_damp,
                self.e_fric,
                self.v_sync,
                self.w_sync,
                self._ensure_pdiag(),
                self.fd,
                self.fdt,
                rows,
            ],
            dim=n,
        )
        self._reduce_diag(n)

    def velocities(self) -> np.ndarray:
        """Synchronised velocities v_n [m/s], shape (n, dim)."""
        self._sync()
        return self.v_sync.numpy()[: self.n].astype(np.float64)

    def spins(self) -> np.ndarray:
        """Synchronised angular velocities [rad/s]: (n,) in 2D, (n, 3) in 3D (zeros if frictionless)."""
        if not self.features.spin:
            return np.zeros(self.n) if self.dim == 2 else np.zeros((self.n, 3))
        self._sync()
        return self.w_sync.numpy()[: self.n].astype(np.float64)

    def wall_forces(self) -> np.ndarray:
        """Force exerted by the particles on each wall [N], shape (n_walls, dim), from the
        last stored step; walls in :attr:`walls` order."""
        self._require_store("wall_forces")
        return self.wall_force.numpy().astype(np.float64).reshape(-1, self.dim)

    def diagnostics(self) -> dict[str, float]:
        """Energies [J] and contact statistics at the current (stored) step.

        ``energy_total`` = kinetic + rotational + gravitational + elastic + dissipated
        (damping, friction) + carried out by removed particles; constant up to the
        integrator's error for static walls.
        """
        self._require_store("diagnostics")
        self._sync()
        d = (self._diag_np if self._diag_np is not None else self._diag.numpy()).astype(np.float64)
        e_damp = d[6] + self._removed_dissipation[0]
        e_fric = d[7] + self._removed_dissipation[1]
        out = {
            "time_s": self.time,
            "step": float(self.step_count),
            "particles": float(self.n),
            "removed": float(self.removed_count),
            "contacts": d[2],
            "max_overlap_over_d": d[1],
            "kinetic_energy_J": d[3],
            "rotational_energy_J": d[4],
            "gravity_energy_J": d[5],
            "elastic_energy_J": d[0],
            "damping_dissipated_J": e_damp,
            "friction_dissipated_J": e_fric,
            "removed_energy_J": self.removed_energy,
            "injected_energy_J": self.injected_energy,
        }
        if self.features.wall_work:  # work done by moving and rotating walls on the particles (energy brought in)
            out["wall_work_J"] = float(self.wall_work.numpy()[0])
        out["energy_total_J"] = d[0] + d[3] + d[4] + d[5] + e_damp + e_fric + self.removed_energy - self.injected_energy
        out["energy_total_J"] -= out.get("wall_work_J", 0.0)
        self.max_overlap_seen = max(self.max_overlap_seen, float(d[1]))
        if d[1] > self.max_overlap_warn and not self._overlap_warned:
            self._overlap_warned = True  # once per run; the largest value is in max_overlap_seen
            warnings.warn(
                f"max overlap {d[1]:.3g} d exceeds {self.max_overlap_warn:g} d at t = {self.time:.4g} s: "
                "contacts too soft or dt too large (warned once; see Simulation.max_overlap_seen)",
                RuntimeWarning,
                stacklevel=2,
            )
        return out

    def _pair_slots(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pair of the list as (owner row, slot), rows in order and each row's pairs in order
        (CSR: the slots 0 .. n_pairs-1; sliced ELL: start[i] + L k for k < the row's count; a full
        list: the owned slots, the first ``pair_ocnt[i]`` of each row)."""
        n = self.n
        start = self.pair_start.numpy()[: n + 1].astype(np.int64)
        if self.list_lanes == 1 and not self.features.full_list:
            return np.repeat(np.arange(n), np.diff(start)), np.arange(self.n_pairs)
        cnt = (self.pair_ocnt if self.features.full_list else self.pair_cnt).numpy()[:n].astype(np.int64)
        row = np.repeat(np.arange(n), cnt)
        k = np.arange(row.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        return row, start[row] + self.list_lanes * k

    def contacts(self, fields=None) -> dict[str, np.ndarray]:
        """Active contacts (overlap > 0) of the last stored step, particle-particle and
        particle-wall; see :class:`warpdem.frame.Frame` for the fields (j = -1 - wall code).
        ``fields``: the contact fields wanted (default all of ``i, j, point, normal, fn, ft``); only
        those are read back and returned (a frame that needs no contact points reads no positions)."""
        from warpdem.frame import CONTACT_FIELDS

        self._require_store("contacts")
        want = set(CONTACT_FIELDS) if fields is None else set(fields) & set(CONTACT_FIELDS)
        s = self._store
        n, d = self.n, self.dim
        pid = self.pid.numpy()[:n]
        if "point" in want:
            x = self.x.numpy()[:n].astype(np.float64)
            r = self.rad.numpy()[:n].astype(np.float64)
        parts = []

        def part(row, j, delta, nrm, fn, ft):  # the wanted fields of one kind of contact (readers: lazy)
            out = {}
            if "i" in want:
                out["i"] = pid[row]
            if "j" in want:
                out["j"] = j()
            if "point" in want or "normal" in want:
                nv = nrm()
                if "normal" in want:
                    out["normal"] = nv
                if "point" in want:
                    out["point"] = x[row] - (r[row] - 0.5 * delta)[:, None] * nv
            if "fn" in want:
                out["fn"] = fn()
            if "ft" in want:
                out["ft"] = ft()
            return out

        if self.n_pairs:
            if self.list_lanes == 1 and not self.features.full_list:  # CSR: the slots 0 .. n_pairs - 1
                delta = s["c_delta"].numpy()[: self.n_pairs]
                m = delta > 0
                slots = np.flatnonzero(m)
                start = self.pair_start.numpy()[: n + 1]
                row = np.searchsorted(start, slots, side="right") - 1
                delta = delta.astype(np.float64)
            else:
                row, slots = self._pair_slots()
                delta = s["c_delta"].numpy()[slots].astype(np.float64)
                m = delta > 0
                row, slots = row[m], slots[m]
            parts.append(part(
                row,
                lambda: pid[self.pj.numpy()[slots]],
                delta[m],
                lambda: s["c_nrm"].numpy()[slots].astype(np.float64).reshape(-1, d),
                lambda: s["c_fn"].numpy()[slots],
                lambda: s["c_ft"].numpy()[slots].reshape(-1, d),
            ))
        if self.n_wall_contacts:
            start = self.wall_start.numpy()[: n + 1]
            row = np.repeat(np.arange(n), np.diff(start))
            nc = self.n_wall_contacts
            delta = s["cw_delta"].numpy()[:nc].astype(np.float64)
            m = delta > 0
            parts.append(part(
                row[m],
                lambda: -1 - self.cw.numpy()[:nc][m],
                delta[m],
                lambda: s["cw_nrm"].numpy()[:nc][m].astype(np.float64).reshape(-1, d),
                lambda: s["cw_fn"].numpy()[:nc][m],
                lambda: s["cw_ft"].numpy()[:nc][m].reshape(-1, d),
            ))
        empty = {"i": np.zeros(0, np.int32), "j": np.zeros(0, np.int32), "point": np.zeros((0, d)),
                 "normal": np.zeros((0, d)), "fn": np.zeros(0), "ft": np.zeros((0, d))}
        dtypes = {"i": np.int32, "j": np.int32, "fn": np.float64, "ft": np.float64}
        out = {}
        for key in CONTACT_FIELDS:
            if key in want:
                out[key] = (np.concatenate([p[key] for p in parts]) if parts else empty[key])
                if key in dtypes:
                    out[key] = out[key].astype(dtypes[key])
        return out

    def frame(self, fields: frozenset[str] | set[str] | None = None) -> Frame:
        """A host snapshot with the requested fields (default: all). Float arrays are in the
        run's precision (float32 or float64), exactly what a recorder stores, so a quantity
        measured live on a frame equals the same measurement on its replay."""
        from warpdem.frame import ALL_FIELDS, CONTACT_FIELDS

        fields = ALL_FIELDS if fields is None else frozenset(fields)
        fr = Frame(step=self.step_count, time=self.time, dim=self.dim)
        n = self.n
        # (the arrays in the run's precision as they are: copies, no float64 round trip)
        if "id" in fields:
            fr.id = self.pid.numpy()[:n].astype(np.int64)
        if "position" in fields:
            fr.position = self.x.numpy()[:n].astype(self._np)
        if "velocity" in fields:
            self._sync()
            fr.velocity = self.v_sync.numpy()[:n].astype(self._np)
        if "radius" in fields:
            fr.radius = self.rad.numpy()[:n].astype(self._np)
        if "spin" in fields:
            fr.spin = self.spins()
        if fields & set(CONTACT_FIELDS):
            c = self.contacts(fields)
            for key in CONTACT_FIELDS:
                if key in fields:
                    setattr(fr, key, c[key])
        if "scalars" in fields:
            fr.scalars = {k: float(v) for k, v in self.diagnostics().items()}
        for key in ("position", "velocity", "radius", "spin", "point", "normal", "fn", "ft"):
            a = getattr(fr, key)
            if a is not None:
                setattr(fr, key, a.astype(self._np, copy=False))
        return fr

    # ================================================================== checkpoints, determinism
    def _select_kernels(self, deterministic: Any) -> tuple[Any, Any]:
        """(mode, kernels): the default kernels, or with a ``deterministic`` option the variant built
        in Warp's deterministic mode (:func:`warpdem.engine.checkpoint.deterministic_kernels`)."""
        from warpdem.engine import checkpoint

        mode = checkpoint.deterministic_mode(deterministic)
        if mode is None:
            return None, build_kernels(self.features)
        records = checkpoint.deterministic_max_records(self.dim)
        return mode, checkpoint.deterministic_kernels(self.features, mode, records)

    def checkpoint(self, path: str | os.PathLike, *, extra: dict[str, Any] | None = None) -> str:
        """Write the whole state to ``path`` (one .npz, atomic rename; ``extra``: JSON the caller
        wants back); see :func:`warpdem.engine.checkpoint.save`. Returns the path."""
        from warpdem.engine import checkpoint

        return checkpoint.save(self, path, extra=extra)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, *, device: str = "cpu", **options: Any) -> Simulation:
        """A Simulation in the state saved by :meth:`checkpoint` (``options``: scene, graphs,
        graph_block, deterministic, state_dir, max_overlap_warn, force_pass, cpu_threads); see
        :func:`warpdem.engine.checkpoint.load`. On CPU its steps are bit-identical to the run's."""
        from warpdem.engine import checkpoint

        return checkpoint.load(path, device=device, **options)

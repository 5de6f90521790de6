"""Checkpoint and restart of a :class:`~warpdem.engine.simulation.Simulation`, and Warp's
deterministic mode for CUDA runs.

A checkpoint is one ``.npz`` file (a zip of numpy arrays, written to a temporary file in the
same folder and renamed, so a process that dies mid-write leaves the previous file intact)
holding the whole evolving state:

- ``dev/<name>``: every Warp array the Simulation holds, as its raw bytes: positions,
  velocities (v_{n-1/2}), spins, radii, masses, ids, the forces and torques of the last step,
  the dissipative forces booked at the next ``integrate`` (fd, fdt; tdt with contact books), the dashpot
  estimates (vd, wd), x_ref, dead flags, the energy books, the CSR pair and wall lists with
  their tangential (and rolling) histories *and* their ``old_*`` double buffers, the wall
  switches, the wall-work book, gauge buffers, the device step counter and rebuild flag;
- ``store/<name>``: the per-contact arrays of the last stored step (``contacts()``);
- ``host/<name>``: the host books: step count, time, rebuild count, live count n, list sizes,
  removed / injected books, gauge crossings, max overlap seen, the last good state, ...;
- ``scene.pickle``: the Scene and Gauge (so :func:`load` needs only the file; a pickle, so
  load checkpoints you trust only);
- ``meta.json``: format name, schema version, the fingerprint of scene + features + run
  parameters (dt, skin, precision, gauge, energy books), the constructor options, the list
  of host entries, and the caller's ``extra`` JSON (a run loop's own state, e.g. the
  reinjection RNG's ``bit_generator.state``).

Restoring puts every array back as it was (the contact lists are *not* rebuilt: a rebuild
reorders particles and restarts the history lookup, so the next steps would differ) and
clears the recorded per-step launches and captured graphs (they point at the old arrays).
On CPU, ``advance(k)`` after a restore is then bit-identical to an uninterrupted run
(tests/verification/test_restart.py). Both directions are generic: a Warp array added to
the Simulation later is saved without a change here; a host attribute of a type this module
does not know is refused at save time (``CheckpointError`` naming it) rather than dropped.

Deterministic mode (:func:`deterministic_kernels`): ``Simulation(deterministic=True)``
builds the kernels as separate Warp modules with the ``deterministic`` module option
(``wp.DeterministicMode.RUN_TO_RUN``): float atomics (force, torque and book scatters) are
recorded, sorted by (destination, thread) and reduced in that order, so two CUDA runs agree
bit for bit. It changes nothing on CPU (serial, already deterministic). See docs/restart.md.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import os
import pickle
import tempfile
import time
import zipfile
from collections import Counter
from typing import Any

import numpy as np
import warp as wp

from warpdem.engine.kernels import build_kernels
from warpdem.engine.scene import Features, Scene

FORMAT = "warpdem-checkpoint"
SCHEMA_VERSION = 1

# Configuration fixed by the scene and the constructor (checked through the fingerprint, not restored).
_STATIC = frozenset(
    {
        "scene", "dim", "features", "k", "device", "precision", "_np", "state_dir", "graphs", "graph_block",
        "sync_every", "rebuild_every",
        "dt_critical", "dt_damped_limit", "dt", "skin", "_dims", "_n_cells", "_inv_cell", "_lo", "_hi", "_box",
        "_gravity", "walls", "n_seg", "n_pl", "n_rc", "n_hp", "_pair_params", "_motions", "gauge", "_g",
        "max_overlap_warn", "deterministic", "force_pass", "books", "list_lanes", "list_sort", "capture_rebuild",
        "capture_blocks", "queue_blocks", "defer_rebuild", "capture_tail", "speculate_rebuild", "packed_acc",
        "_count_every", "_remove_now", "cell_sort", "queue_output",
    }
)
# Scratch and per-process objects: rebuilt or cleared on restore, never saved.
_SCRATCH = frozenset(
    {
        "_status_dev", "_status_np", "_status_host", "_status_host_np", "_graphs", "_capturing", "graph_captures",
        "_hot", "_reduce_bufs",
        # the threads' wall-work slots (zero between steps: folded into wall_work after each force pass) and views
        "_ww_slots", "_ww_np", "_wwt", "_span",
        "_no_store", "_launch_pool", "_pool_specs", "_pool_scalars", "_deferred",
        # the rebuild's read-back buffer and its views (written and read within one rebuild)
        "_rb_status", "_rb_bad", "_rb_alive", "_rb_pairs", "_rb_host", "_removed_rows", "_sell_w", "_sell_start",
        "_memo", "_rb_rows", "_bad", "_rb_graphs", "_rb_seeded", "rebuild_captures", "_block_graphs",
        # the displacement bound's slots (change 97): not saved; a restored state tests every row until its rebuild
        "_dslots",
        # the cell sort's keys, permutation, counts and cell bounds (written and read within one rebuild; their
        # shapes depend on Simulation.cell_sort, so a checkpoint restores across it)
        "_keys", "_vals", "_rank", "_cell_cnt", "_cell_off", "_cell_start", "_cell_end",
        # this process's CPU threads (a restart may use another count; the chunks are planned again)
        "cpu_threads", "_pool", "_chunks", "_rows", "_ev_blocks", "_ev_seg", "_ev_keep",
        "_ev_host",
        # the arrays' identity key of the captured graphs and its generation (Simulation._arrays_key); the
        # queued blocks' read-back slots and what the host knows of the device's step counter
        "_agen", "_akey", "_akey_gen", "_snaps", "_step_dev_at", "queued_blocks",
        # the last good state (device copies; a restored state is kept as the last good one)
        "_lg_pid", "_lg_x", "_lg_v", "_lg_rad", "_lg_step", "_lg_time", "_lg_n",
        # a deferred rebuild's stop, read-back and pending finish (none between advances)
        "_guard", "_rb_snap", "_rb_pending", "list_regrows", "_tail_graphs", "_tail_seeded", "_rb_table",
        # the speculative rebuilds' graphs and their count (Simulation._speculate_rebuild)
        "_spec_graphs", "speculated_rebuilds", "_conditional", "_scan_sums",
        # the queued output's graphs, read-back and count, and the sums as read back (Simulation._last_queued)
        "_out_graphs", "_out_snap", "queued_outputs", "queued_stops", "output_captures", "_diag_np", "_all_rows",
        # threads per block of the CUDA launches (from the device and the capacity)
        "block_dim", "_bd", "_bd_forces",
        # the synchronised velocities and diagnostics are of the current state (Simulation._sync)
        "_synced",
        # the lane pass's particle records (change 102: made from the state before each of its force passes; change
        # 108: by integrate, and then by the packing pass after a rebuild or a restore), and integrate's empty ones
        "_lrec_a", "_lrec_b", "_lrec_c", "_no_rec", "_lanes_fresh",
        # the walls-only pass's rows (change 109: made from the wall list at its first pass after a rebuild or a
        # restore)
        "_wrows", "_wrows_m", "_no_rows", "_wrows_t",
    }
)


class CheckpointError(ValueError):
    """A checkpoint that cannot be written or restored (the message names the file and why)."""


# ====================================================================== deterministic mode
_MODES = {
    "run_to_run": wp.DeterministicMode.RUN_TO_RUN,
    "gpu_to_gpu": wp.DeterministicMode.GPU_TO_GPU,
}


def deterministic_mode(value: Any) -> wp.DeterministicMode | None:
    """The Warp mode for a ``Simulation(deterministic=...)`` value: False/None -> None (off),
    True or ``"run_to_run"`` -> RUN_TO_RUN (bit-exact reruns on one GPU model), ``"gpu_to_gpu"``
    -> GPU_TO_GPU (Warp's stronger cross-GPU path), or a ``wp.DeterministicMode``."""
    if value is None or value is False:
        return None
    if value is True:
        return wp.DeterministicMode.RUN_TO_RUN
    if isinstance(value, wp.DeterministicMode):
        return None if value == wp.DeterministicMode.NOT_GUARANTEED else value
    if isinstance(value, str) and value.lower() in _MODES:
        return _MODES[value.lower()]
    raise ValueError(f"deterministic must be False, True, 'run_to_run' or 'gpu_to_gpu', got {value!r}")


def deterministic_max_records(dim: int) -> int:
    """Warp's per-thread record budget for the deterministic scatters of the force kernel.

    Warp sizes each scatter target's record pool as launch size x this number; the force
    kernel of particle i writes one record per owned contact to f, fd, fdt (two to tq with
    rolling resistance) plus one for its own row. The half list owns on average at most
    z/2 contacts per particle (z < 6 for discs: the contact graph is planar; about 12 for dense
    sphere packings), so 2 (z/2) + 1 is 7 in 2D and 13 in 3D; the budget is about twice that.
    A launch that needs more raises ``warp.WarpDeterminismError`` (eager launches) naming
    ``deterministic_max_records``."""
    return 16 if dim == 2 else 32


@functools.cache
def deterministic_kernels(feat: Features, mode: wp.DeterministicMode, max_records: int) -> Any:
    """The kernels of ``feat`` (as :func:`warpdem.engine.kernels.build_kernels`) built as their own
    Warp modules with the ``deterministic`` and ``deterministic_max_records`` module options.

    Warp copies ``wp.config.deterministic`` into a module's options when the module is created,
    and the options are part of the module hash, so building under a temporarily set config
    gives modules distinct from (and cached beside) the default ones."""
    old = (wp.config.deterministic, wp.config.deterministic_max_records)
    wp.config.deterministic, wp.config.deterministic_max_records = mode, int(max_records)
    try:
        return build_kernels.__wrapped__(feat)
    finally:
        wp.config.deterministic, wp.config.deterministic_max_records = old


# ====================================================================== fingerprint
def _canon(value: Any) -> Any:
    """A JSON-able canonical form (floats by repr, arrays by dtype, shape and SHA-256)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [type(value).__name__, {f.name: _canon(getattr(value, f.name)) for f in dataclasses.fields(value)}]
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        return ["ndarray", str(a.dtype), list(a.shape), hashlib.sha256(a.tobytes()).hexdigest()]
    if isinstance(value, dict):
        return {str(k): _canon(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, list | tuple):
        return [_canon(v) for v in value]
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, bool | int | str | type(None) | np.integer | np.bool_):
        return value.item() if isinstance(value, np.generic) else value
    return repr(value)


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(_canon(value), sort_keys=True).encode()).hexdigest()[:16]


#: features that change how the kernels move the state, not what it means (changes 88-89; 97, the displacement
#: bound, which decides the same rebuilds; 99, the fill pass's lookup that stops at the match, the same springs;
#: 100, the count pass its own kernel; 101, the force pass's register cap; 108, the lane records written by
#: integrate, the same records; 109, the walls-only pass over a row list, the same sums): left out of the
#: fingerprint, so a checkpoint restores across them (a CUDA run's on the CPU) and those written before them keep
#: their fingerprint
_LAYOUT_FEATURES = frozenset({"warp_merge", "packed_state", "disp_bound", "remap_break", "split_search",
                              "forces_cap", "lane_pack", "wall_rows"})


#: compiled features added after checkpoints of this schema were first written, with the value those checkpoints
#: had: a feature at that value is left out of the fingerprint, so they still load (list_sort: change 103)
_LATER_FEATURES = {"list_sort": 0}


#: the accumulators' layout (``Features.packed``: the packed record ``_acc``, or f, fd, fdt and tq as arrays of their
#: own; on CUDA packed by default for the scatter pass, not for the others nor in the deterministic mode): hashed
#: into the fingerprint as the checkpoint has it, since a restore converts between the layouts (_restore_acc)
_ACC_FEATURE = "packed"


def _acc_arrays(sim) -> frozenset[str]:
    """The arrays of the accumulators that one layout packs and the other keeps apart: ``_acc`` and the fields of
    :func:`warpdem.engine.scene.acc_layout` for ``sim``'s features (with the contact books fd and fdt stay apart)."""
    return frozenset({"_acc", *_acc_lay(sim)})


def _acc_lay(sim) -> dict[str, tuple[int, int]]:
    from warpdem.engine.scene import acc_layout

    feat = sim.features
    return acc_layout(sim.dim, feat.track_energy and not feat.contact_books, feat.friction)[0]


def _feature_values(sim, packed: Any = None) -> dict[str, Any]:
    """The compiled feature set that the fingerprint's "features" hashes, field by field (canonical, JSON-able):
    kept in the metadata so that a refusal can name the fields that differ. ``packed``: the value taken for the
    accumulators' layout (a checkpoint's, to compare the rest with it; default: the Simulation's own)."""
    feat = sim.features
    out = {f.name: _canon(getattr(feat, f.name)) for f in dataclasses.fields(feat) if f.name not in _LAYOUT_FEATURES
           and not (f.name in _LATER_FEATURES and getattr(feat, f.name) == _LATER_FEATURES[f.name])}
    if packed is not None and _ACC_FEATURE in out:
        out[_ACC_FEATURE] = packed
    return out


def fingerprint(sim, packed: Any = None) -> dict[str, str]:
    """Hashes of everything a checkpoint's state is only valid for: each Scene field, the
    compiled feature set (but :data:`_LAYOUT_FEATURES`), and the run parameters (dt, skin, precision, gauge,
    energy books). ``packed``: see :func:`_feature_values`."""
    out = {f"scene.{f.name}": _digest(getattr(sim.scene, f.name)) for f in dataclasses.fields(Scene)}
    out["features"] = _digest(["Features", _feature_values(sim, packed)])
    out["run"] = _digest([sim.dt, sim.skin, sim.precision, sim.gauge, sim.features.track_energy])
    return out


def _run_params(sim) -> dict[str, Any]:
    return {
        "dt_s": sim.dt,
        "skin_m": sim.skin,
        "precision": sim.precision,
        "track_energy": bool(sim.features.track_energy),
        "graph_block": sim.graph_block,
        "sync_every": sim.sync_every,
        "rebuild_every": sim.rebuild_every,
        "max_overlap_warn": sim.max_overlap_warn,
        "particles_capacity": int(sim.scene.count),
        "force_pass": sim.force_pass,
        "packed_acc": sim.packed_acc,  # (the arrays saved: the packed record or the separate ones)
        "books": sim.books,
        "cpu_threads": sim.cpu_threads,  # not state: a restart may use another count (rounding-level change)
    }


# ====================================================================== save
def _host_entries(sim) -> tuple[dict[str, np.ndarray], dict[str, str], dict[str, Any]]:
    """Host state -> (npz arrays, {name: kind}, JSON-able values)."""
    arrays: dict[str, np.ndarray] = {}
    kinds: dict[str, str] = {}
    values: dict[str, Any] = {}
    for name, v in vars(sim).items():
        if name in _STATIC or name in _SCRATCH or isinstance(v, wp.array) or name == "_store":
            continue
        if v is None:
            kinds[name] = "none"
        elif isinstance(v, bool | np.bool_):
            kinds[name], values[name] = "bool", bool(v)
        elif isinstance(v, int | np.integer):
            kinds[name], values[name] = "int", int(v)
        elif isinstance(v, float | np.floating):
            kinds[name] = "float"
            arrays[f"host/{name}"] = np.array(float(v), dtype=np.float64)  # exact, also inf/nan
        elif isinstance(v, np.ndarray):
            kinds[name], arrays[f"host/{name}"] = "ndarray", v
        elif isinstance(v, Counter):
            kinds[name], values[name] = "counter", {str(k): int(c) for k, c in v.items()}
        elif isinstance(v, list) and all(isinstance(e, np.ndarray) for e in v):
            kinds[name] = "list"
            arrays[f"host/{name}.lengths"] = np.array([e.shape[0] for e in v], dtype=np.int64)
            if v:
                arrays[f"host/{name}"] = np.concatenate(v)
        elif isinstance(v, dict) and all(isinstance(e, np.ndarray) for e in v.values()):
            kinds[name] = "dict"
            values[name] = list(v)
            for key, e in v.items():
                arrays[f"host/{name}/{key}"] = e
        else:
            raise CheckpointError(
                f"Simulation attribute {name!r} ({type(v).__name__}) is not handled by warpdem.engine.checkpoint: "
                "add it to _STATIC (configuration), _SCRATCH (rebuilt on restore) or teach _host_entries its type"
            )
    return arrays, kinds, values


def _device_arrays(sim) -> dict[str, wp.array]:
    views = {name for name, _, _ in sim._acc_fields()}  # (views of the packed _acc: saved as it)
    # (the packed state, change 89: x, rad, inv_m, v, vd and their rebuild buffers are saved and restored as
    # the arrays they are views of, not the records _xs, _vs, so a checkpoint does not depend on the layout)
    views |= {"_xs", "_xs2", "_vs", "_vs2"}
    return {name: a for name, a in vars(sim).items() if isinstance(a, wp.array) and name not in _SCRATCH | views}


def save(sim, path: str | os.PathLike, *, extra: dict[str, Any] | None = None) -> str:
    """Write the whole state of ``sim`` to ``path`` (one ``.npz`` file; the name is used as
    given) through a temporary file in the same folder and an atomic rename. ``extra``: a
    JSON-serialisable dict stored beside (see :func:`read_meta`). Returns the path."""
    path = os.fspath(path)
    try:
        extra_json = json.loads(json.dumps(extra if extra is not None else {}))
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint extra must be JSON-serialisable: {e}") from e
    arrays: dict[str, np.ndarray] = {}
    for name, a in _device_arrays(sim).items():
        arrays[f"dev/{name}"] = a.numpy()
    store = sim._store
    if store is not None:
        for key, a in store.items():
            arrays[f"store/{key}"] = a.numpy()
    host_arrays, kinds, values = _host_entries(sim)
    arrays.update(host_arrays)
    meta = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "warp_version": wp.__version__,
        "written_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "written_on": str(sim.device),
        "step": int(sim.step_count),
        "time_s": float(sim.time),
        "fingerprint": fingerprint(sim),
        "features": _feature_values(sim),
        "run": _run_params(sim),
        "deterministic": str(getattr(sim, "deterministic", None)),
        "host_kinds": kinds,
        "host_values": values,
        "has_store": store is not None,
        "extra": extra_json,
    }
    arrays["meta.json"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    arrays["scene.pickle"] = np.frombuffer(pickle.dumps({"scene": sim.scene, "gauge": sim.gauge}), dtype=np.uint8)

    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


# ====================================================================== read
class _Checkpoint:
    """A checkpoint read fully into memory (every entry's zip CRC checked)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        try:
            with open(self.path, "rb") as fh:
                raw = fh.read()
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                self.arrays = {key: z[key] for key in z.files}
        except FileNotFoundError:
            raise CheckpointError(f"checkpoint {self.path} does not exist") from None
        except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as e:
            raise CheckpointError(
                f"checkpoint {self.path} is truncated or corrupt ({type(e).__name__}: {e}); "
                "it was not written completely, or is not a warpdem checkpoint"
            ) from e
        if "meta.json" not in self.arrays:
            raise CheckpointError(f"{self.path} is not a warpdem checkpoint (no meta.json entry)")
        self.meta = json.loads(self.arrays.pop("meta.json").tobytes().decode())
        if self.meta.get("format") != FORMAT:
            raise CheckpointError(f"{self.path} is not a warpdem checkpoint (format {self.meta.get('format')!r})")
        if self.meta.get("schema_version") != SCHEMA_VERSION:
            raise CheckpointError(
                f"checkpoint {self.path} has schema version {self.meta.get('schema_version')!r}; "
                f"this warpdem reads version {SCHEMA_VERSION}"
            )

    def scene_and_gauge(self):
        blob = self.arrays.get("scene.pickle")
        if blob is None:
            raise CheckpointError(f"checkpoint {self.path} has no scene.pickle entry")
        d = pickle.loads(blob.tobytes())  # noqa: S301  (a checkpoint is trusted input, see the module doc)
        return d["scene"], d["gauge"]


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The checkpoint's metadata: step, time_s, fingerprint, run parameters, ``extra``, ..."""
    return _Checkpoint(path).meta


# ====================================================================== restore
def _saved_packed(ck: _Checkpoint) -> Any:
    """The accumulators' layout the checkpoint was written with (``Features.packed``; None if it does not say)."""
    saved = ck.meta.get("features")
    return saved.get(_ACC_FEATURE) if isinstance(saved, dict) else None


def _check_compatible(sim, ck: _Checkpoint) -> None:
    packed = _saved_packed(ck)  # (a restore converts the accumulators' layout: _restore_acc)
    mine, theirs = fingerprint(sim, packed), ck.meta["fingerprint"]
    differ = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
    if differ:
        run = ck.meta.get("run", {})
        saved = ck.meta.get("features")
        if "features" in differ and isinstance(saved, dict):  # (name the compiled features that differ)
            now = _feature_values(sim, packed)
            fields = [f"{k}: {saved.get(k)!r} in the checkpoint, {now.get(k)!r} here"
                      for k in sorted(set(now) | set(saved)) if now.get(k) != saved.get(k)]
            differ[differ.index("features")] = "features (" + "; ".join(fields) + ")"
        raise CheckpointError(
            f"checkpoint {ck.path} was written for a different scene or run: {', '.join(differ)} differ "
            f"(checkpoint: dt = {run.get('dt_s')!r} s, skin = {run.get('skin_m')!r} m, precision "
            f"{run.get('precision')!r}, {run.get('particles_capacity')} particles; this Simulation: dt = {sim.dt!r} s, "
            f"skin = {sim.skin!r} m, precision {sim.precision!r}, {sim.scene.count} particles)"
        )
    saved = {k[4:] for k in ck.arrays if k.startswith("dev/")}
    arrays = _device_arrays(sim)
    # (an empty array holds no state: one a later version added, absent from an older checkpoint, is left as it is)
    have = {name for name, a in arrays.items() if name in saved or a.size > 0}
    if packed is not None and packed != sim.features.packed:  # (the accumulators: converted, _restore_acc)
        saved, have = saved - _acc_arrays(sim), have - _acc_arrays(sim)
    if saved != have:
        raise CheckpointError(
            f"checkpoint {ck.path} holds a different set of engine arrays (written by another warpdem version?): "
            f"only in the checkpoint {sorted(saved - have)}, only in this Simulation {sorted(have - saved)}"
        )


def _to_warp(data: np.ndarray, like: wp.array, device) -> wp.array:
    if data.size == 0:
        shape = data.shape[: like.ndim] if like.ndim > 1 else (0,)
        return wp.empty(shape, dtype=like.dtype, device=device)
    return wp.array(np.ascontiguousarray(data), dtype=like.dtype, device=device)


def _restore_acc(sim, ck: _Checkpoint) -> None:
    """Put the checkpoint's accumulators (the last force pass's f, fd, fdt, tq: integrate's next input) into
    ``sim``'s layout where the two differ: the packed record ``_acc`` (``Features.packed`` floats a row, each field
    at its offset, :func:`warpdem.engine.scene.acc_layout`) or an array a field. Packing is float32 only, so the
    values move unchanged. The fields are those of the Simulation's features, which the fingerprint has shown to be
    the checkpoint's (energy books, contact books, friction)."""
    feat, cap, lay = sim.features, sim.x.shape[0], _acc_lay(sim)
    saved = int(_saved_packed(ck))
    if saved:
        rec = ck.arrays["dev/_acc"].reshape(cap, saved)
        vals = {name: rec[:, off:off + w] for name, (off, w) in lay.items()}
    else:
        vals = {name: ck.arrays[f"dev/{name}"].reshape(cap, -1) for name in lay}
    if feat.packed:
        rec = np.zeros((cap, feat.packed), dtype=np.float32)
        for name, (off, w) in lay.items():
            rec[:, off:off + w] = vals[name]
        sim._acc.assign(rec.reshape(-1, 4))
    else:
        for name in lay:
            arr = getattr(sim, name)
            arr.assign(np.ascontiguousarray(vals[name].reshape(arr.numpy().shape)).astype(sim._np))


def restore(sim, path: str | os.PathLike | _Checkpoint) -> None:
    """Put the state saved in ``path`` into ``sim``, a Simulation of the same scene and run
    parameters (refused otherwise, naming what differs): every array as saved (contact lists
    included, not rebuilt), the host books, and no recorded launches or captured graphs."""
    ck = path if isinstance(path, _Checkpoint) else _Checkpoint(path)
    _check_compatible(sim, ck)
    dev = sim.device
    current = _device_arrays(sim)
    packed = set(sim._state_fields())  # (views of the packed state: their records keep their place)
    acc_other = _saved_packed(ck) not in (None, sim.features.packed)  # (another accumulator layout: _restore_acc)
    acc_arrays = _acc_arrays(sim)
    for name, like in current.items():
        if f"dev/{name}" not in ck.arrays:  # (empty here and absent there: _check_compatible)
            continue
        if acc_other and name in acc_arrays:
            continue
        if name in packed:
            like.assign(ck.arrays[f"dev/{name}"].astype(np.float32))
        else:
            setattr(sim, name, _to_warp(ck.arrays[f"dev/{name}"], like, dev))
    # the per-step status: saved as its views, restored into the one buffer the host reads back
    status = np.concatenate([ck.arrays[f"dev/{name}"] for name in ("_step_dev", "_flags", "_overlap_row")])
    sim._status_dev.assign(status.astype(np.int32))
    sim._status_views()
    if acc_other:
        _restore_acc(sim, ck)
    sim._acc_views()
    sim._disp_unknown()  # (x_ref as saved, the displacement bound not: every row tested until the next rebuild)
    sim._lanes_fresh = None  # (the lane records: packed from the restored state by the next lane pass, change 108)
    sim._wrows_m = None  # (the walls-only pass's rows: from the restored wall list, change 109)
    if ck.meta["has_store"]:
        k, old = sim.k, sim._store or {}
        sim._store = {}
        for key in [e[6:] for e in ck.arrays if e.startswith("store/")]:
            dtype = old[key].dtype if key in old else (k.vec if key.endswith(("_ft", "_nrm")) else k.scalar)
            data = ck.arrays[f"store/{key}"]
            sim._store[key] = wp.array(data, dtype=dtype, device=dev) if data.size else wp.empty(0, dtype, device=dev)
    else:
        sim._store = None
    values = ck.meta["host_values"]
    for name, kind in ck.meta["host_kinds"].items():
        a = ck.arrays
        if kind == "none":
            v = None
        elif kind in ("bool", "int"):
            v = values[name]
        elif kind == "float":
            v = float(a[f"host/{name}"])
        elif kind == "ndarray":
            v = a[f"host/{name}"].copy()
        elif kind == "counter":
            v = Counter(values[name])
        elif kind == "list":
            lengths = a[f"host/{name}.lengths"]
            flat = a.get(f"host/{name}")
            cuts = np.cumsum(lengths)[:-1]
            v = [e.copy() for e in np.split(flat, cuts)] if lengths.size else []
        elif kind == "dict":
            v = {key: a[f"host/{name}/{key}"].copy() for key in values[name]}
        else:
            raise CheckpointError(f"checkpoint {ck.path}: unknown host entry kind {kind!r} for {name!r}")
        setattr(sim, name, v)
    # recorded launches and captured graphs hold the old arrays' pointers
    sim._hot.clear()
    sim._launch_pool.clear()
    sim._graphs.clear()
    sim._step_dev_at = -1  # (the device's step counter was put back with the status)
    sim._keep_last_good()  # (the restored state is a good one: written where the run fails before an output step)
    sim._rb_graphs.clear()
    sim._block_graphs.clear()
    sim._tail_graphs.clear()
    sim._spec_graphs.clear()
    sim._out_graphs.clear()
    sim._diag_np = None
    sim._synced = False
    sim._reduce_bufs = {}
    sim._chunks = sim._plan_chunks() if sim._pool is not None else None
    sim._rows = sim._plan_rows() if sim._pool is not None else None
    if sim.gauge is not None:  # drained at the end of every advance: empty; laid out for this run's threads
        if np.any(ck.arrays["dev/ev_count"]):
            raise CheckpointError(f"checkpoint {ck.path} holds undrained gauge events (written mid-step?)")
        blocks = sim.cpu_threads if sim._pool is not None else 1
        if sim.ev_count.shape[0] != blocks or sim.ev_pid.shape[0] != blocks * sim._ev_seg:
            sim._alloc_events()  # saved with another thread count: this run's segments


def _placeholder_positions(scene: Scene) -> np.ndarray:
    """Distinct points on a regular lattice filling the domain box (no coincident centres, a
    bounded number of neighbours): the constructor needs a valid initial state, which the
    restore then overwrites."""
    n, d = scene.count, scene.dim
    lo, hi = np.asarray(scene.domain.lo, dtype=np.float64), np.asarray(scene.domain.hi, dtype=np.float64)
    box = hi - lo
    h = (float(np.prod(box)) / max(n, 1)) ** (1.0 / d)
    m = np.maximum(1, np.floor(box / h)).astype(int)
    while int(np.prod(m)) < n:
        m[int(np.argmax(box / m))] += 1
    axes = [lo[a] + (np.arange(m[a]) + 0.5) * box[a] / m[a] for a in range(d)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    return grid[:n]


def load(
    path: str | os.PathLike,
    *,
    device: str = "cpu",
    scene: Scene | None = None,
    graphs: bool | None = None,
    graph_block: int | None = None,
    sync_every: int | None = None,
    deterministic: Any = False,
    state_dir: str | os.PathLike | None = None,
    max_overlap_warn: float | None = None,
    force_pass: str | None = None,
    cpu_threads: int | None = None,
):
    """A new Simulation on ``device`` in the state saved in ``path``.

    ``scene``: default the one stored in the checkpoint; a scene given here must match it
    (fingerprint). ``graphs``, ``graph_block``, ``sync_every``, ``deterministic``, ``state_dir``,
    ``max_overlap_warn``: the Simulation options (not part of the state; default: the device's
    default, the saved block sizes and overlap warning level, off, the working folder).
    ``force_pass``: default the saved run's (its arrays are in the checkpoint). ``cpu_threads``:
    default the saved run's, so a CPU restart continues bit for bit (another count changes
    the order of some force sums: the same physics, rounding-level differences)."""
    from warpdem.engine.simulation import Simulation

    ck = _Checkpoint(path)
    saved_scene, gauge = ck.scene_and_gauge()
    scene = saved_scene if scene is None else scene
    run = ck.meta["run"]
    if scene.count != run["particles_capacity"]:
        raise CheckpointError(
            f"checkpoint {ck.path} holds {run['particles_capacity']} particle rows, the scene given has {scene.count}"
        )
    kwargs: dict[str, Any] = {}
    if deterministic_mode(deterministic) is not None:
        kwargs["deterministic"] = deterministic
    sim = Simulation(
        scene,
        _placeholder_positions(scene),
        device=device,
        precision=run["precision"],
        dt=run["dt_s"],
        skin=run["skin_m"],
        gauge=gauge,
        track_energy=run["track_energy"],
        max_overlap_warn=run["max_overlap_warn"] if max_overlap_warn is None else max_overlap_warn,
        state_dir=state_dir,
        allow_unstable_dt=True,  # dt is the saved run's (checked then); the fingerprint pins it
        graphs=graphs,
        graph_block=run["graph_block"] if graph_block is None else graph_block,
        sync_every=run.get("sync_every", 1) if sync_every is None else sync_every,
        rebuild_every=run.get("rebuild_every", 0),  # (it sets where the rebuilds fall: part of the run)
        force_pass=run.get("force_pass", "scatter") if force_pass is None else force_pass,
        cpu_threads=run.get("cpu_threads", 1) if cpu_threads is None else cpu_threads,
        books=run.get("books", "atomic"),  # (checkpoints before the contact books used the atomic ones)
        packed_acc=run.get("packed_acc", False),  # (the saved arrays' layout; it changes no result)
        **kwargs,
    )
    restore(sim, ck)
    return sim


__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "CheckpointError",
    "deterministic_kernels",
    "deterministic_max_records",
    "deterministic_mode",
    "fingerprint",
    "load",
    "read_meta",
    "restore",
    "save",
]


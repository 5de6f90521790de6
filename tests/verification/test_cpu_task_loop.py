"""Issue 8, change 76: warpdem's CPU modules run Warp's task loop over a copy of the launch's arguments made once a
launch (``warpdem.engine.kernels.TASK_LOOP_LOCAL``). It changes where the compiler loads the arguments from, not what
a kernel computes, so what must hold is:
- the generated CPU source of an engine kernel has the local copy, and a module without warpdem's marker (any other
  Warp code in the process) keeps Warp's own loop: the change is scoped to warpdem's modules;
- a run with the local-argument kernels is bit-identical to the same run with Warp's loop (a silo with walls, a
  gate that opens, friction, damping, the energy books, a gauge, rebuilds and removals, one and two threads): the
  same arithmetic in the same order, so no tolerance.
The speed is measured by ``tools/compare_lammps.py`` and the A/B with ``WARPDEM_CPU_LOCAL_ARGS=0``
(docs/performance.md), not here. This is CPU code generation, so the tests run on the CPU whatever devices are present.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

import warpdem.engine.kernels as kernels
from tests.verification.helpers import Simulation, silo_2d
from warpdem.engine import LinearContact

pytestmark = pytest.mark.skipif(
    not kernels.TASK_LOOP_LOCAL, reason="Warp's CPU task loop template is not the one change 76 was written against"
)


def _warp_loop_options() -> dict:
    """The engine's module options without the marker: Warp's own task loop."""
    opts = dict(kernels._OPTS)
    bo = opts["extra_build_options"]
    opts["extra_build_options"] = wp.ModuleBuildOptions(
        extra_cpu_preamble=bo.extra_cpu_preamble.replace(kernels.TASK_LOOP_MARKER, ""),
        extra_cuda_preamble=bo.extra_cuda_preamble,
    )
    return opts


def _silo_run(threads: int) -> Simulation:
    law = LinearContact(kn=1e5, kt=1e5, damping_ratio=0.2, friction=0.4)
    sc, x, v, gauge = silo_2d(law)
    sim = Simulation(sc, x, v, device="cpu", dt_fraction=0.2, gauge=gauge, cpu_threads=threads, track_energy=True)
    sim.advance(1499)
    sim.advance(1, store=True)  # (the diagnostics' output step: the store pass, walls' reactions)
    return sim


def _cpu_source(kern) -> str:
    """The CPU source Warp built (or found cached) for ``kern``'s module as a CPU launch loads it (block_dim 1):
    the kernel cache's ``<id>/<id>.cpp`` of exactly that build. (Reading whichever of the block_dim 1 and default
    builds was present made the result depend on what earlier runs had left in the cache: it failed on a clean
    clone's CI in session 33. CPU launches use block_dim 1.)"""
    import os

    kern.module.load(wp.get_device("cpu"), block_dim=1)
    ident = kern.module.get_module_identifier(1)
    path = os.path.join(wp.config.kernel_cache_dir, ident, ident + ".cpp")
    if os.path.exists(path):
        with open(path) as fh:
            return fh.read()
    raise AssertionError(f"no cached CPU source for {kern.key} at {path}")


def test_engine_kernels_get_the_local_copy_and_other_modules_keep_warps_loop():
    kern = _silo_run(1).k.integrate
    ours = _cpu_source(kern)
    assert kernels.TASK_LOOP_MARKER.strip() in ours and "(wp_local_dim, task_index, &wp_local_args)" in ours
    plain = wp.kernel(kern.func, module="unique", module_options=_warp_loop_options())
    theirs = _cpu_source(plain)
    assert "wp_local_args" not in theirs and "(*dim, task_index, _wp_args)" in theirs


@pytest.mark.parametrize("threads", [1, 2])
def test_a_run_is_bit_identical_with_warps_task_loop(threads, monkeypatch):
    ours = _silo_run(threads)
    monkeypatch.setattr(kernels, "_OPTS", _warp_loop_options())
    kernels.build_kernels.cache_clear()  # (a fresh feature set's kernels, made under Warp's loop)
    try:
        theirs = _silo_run(threads)
        assert theirs.k is not ours.k
        assert "wp_local_args" not in _cpu_source(theirs.k.integrate)
        assert "wp_local_args" in _cpu_source(ours.k.integrate)
    finally:
        monkeypatch.undo()
        kernels.build_kernels.cache_clear()
    assert ours.removed_count == theirs.removed_count and ours.removed_count >= 5  # (grains did leave)
    assert ours.rebuild_count == theirs.rebuild_count
    for a, b in ((ours.positions(), theirs.positions()), (ours.velocities(), theirs.velocities())):
        np.testing.assert_array_equal(a, b)
    pa, ta = ours.crossings()
    pb, tb = theirs.crossings()
    assert np.array_equal(pa, pb) and np.array_equal(ta, tb)
    da, db = ours.diagnostics(), theirs.diagnostics()
    assert da.keys() == db.keys() and all(da[key] == db[key] for key in da)

#!/usr/bin/env bash
# Session 22 GPU round (after the warp install of ../shared/gpu/README.md): the friction-10 packing's wall-force
# residual on CUDA (tests/stability/test_stability_friction.py), with and without WARPDEM_CUDA_NOWRAP, R runs each
# (CUDA float atomics: each run sums in its own order, so each settles along its own path)              (~2 min)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
for r in $(seq ${R:-2}); do for nw in 0 1; do
  WARPDEM_CUDA_NOWRAP=$nw timeout 100 python3 -c "
from tests.stability.test_stability_friction import _settled
for mu in (0.0, 10.0):
    sim, w, d = _settled('cuda:0', mu)
    f = sim.wall_forces()
    print('nowrap=$nw run=$r mu', mu, 'steps', sim.step_count, 'KE/(W D)', d['kinetic_energy_J'] / (w * 2e-3),
          'residual', abs(f[:, 1].sum() / -w - 1.0))
" 2>&1 | grep "^nowrap" | tee -a "$OUT/friction_cuda.txt"
done; done

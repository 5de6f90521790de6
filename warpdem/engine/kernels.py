"""Warp kernels of the DEM step, built per feature set.

:func:`build_kernels` is a factory keyed by :class:`~warpdem.engine.scene.Features`: every
discrete switch (dimension, precision, friction, walls present, periodic axes, ...) is
resolved at codegen with ``wp.static`` and each variant gets its own module
(``module="unique"``), so a scene compiles only the terms it uses. Continuous numbers
(stiffness, dt, ...) are kernel arguments, never captured constants.

Kernels only gather inputs, call the laws of :mod:`warpdem.engine.laws` and scatter.
The force kernel calls one whole-contact law function (``response``, today
``laws.linear_response``) for particle-particle and particle-wall contacts alike: it
returns the normal and tangential force, the new tangential history, the dissipative
part and the books' terms; the kernel only does the geometry (normal, overlap, branch
vectors, m_eff) before it and the scatter (forces, torques, books, stores) after it.
With damping (``Features.damping``, else compiled out) ``integrate`` also writes the
dashpots' velocity estimate (vd, wd), and the force kernel gives contacts within
|vn| dt/2 of touching their share of the dashpot (``laws.linear_window``); the scheme
and its order are in :mod:`warpdem.engine.laws`.
Arrays a variant does not use are passed as empty arrays and never touched.

Layout (structure of arrays, particles sorted by cell at every neighbour rebuild):
particle arrays have length >= n; the pair list is a half list in CSR form: row i
(``pair_start[i]:pair_start[i+1]``) holds the partners j that particle i *owns*
(r_j < r_i, or r_j == r_i and j > i), so each pair is stored and computed once, and the
owner is the larger particle (this keeps the cell search cheap for a 1:10 size ratio:
a particle searches only the range 2 r_i + skin). Wall candidates have their own CSR.

Two force passes (``Simulation(force_pass=...)``): ``forces`` ("scatter") computes each pair
once in its owner's thread and adds the partner's share with float atomics; ``forces_gather``
has every thread sum all the pairs its particle takes part in: its own row, then its row of
the reverse list (``rev_count``/``rev_fill``/``rev_sort``: per particle the half-list slots
whose partner it is, sorted by slot), each pair through one call of ``pair_eval`` from the
owner's side, so the two particles get exact negatives and no float atomics are needed; the
owner writes the new history into a second buffer (the partner reads the current one).
"""

import functools
import hashlib
import math
import os
import threading
from collections.abc import Callable
from typing import Any

import warp as wp

from warpdem.engine.laws import make_laws
from warpdem.engine.scene import Features, acc_layout

#: Every engine module's CPU build gets :data:`CPU_PREAMBLE` (Warp's ``extra_cpu_preamble``; CUDA builds are unchanged).
CPU_PREAMBLE = r"""
namespace wp {
// warpdem (warpdem/engine/kernels.py, CPU_PREAMBLE): 1D array element access without the negative-index wrap
// of Warp's index() ("if (i < 0) i += shape[0]"). No warpdem kernel indexes from the end of an array, and the
// wrap sits on every load's address chain: a sign shift, a mask and an add before the stride's multiply.
// Removing it makes the 2D 12k scatter force pass 1.21x faster on one core (docs/performance.md, change 58).
// These overloads are more specialised than array.h's (A<T> over any array kind), so they win for array_t.
template <typename T> CUDA_CALLABLE inline T& warpdem_at(const array_t<T>& a, int i)
{
    return *data_at_byte_offset(a, size_t(i) * size_t(a.strides[0]));
}
template <typename T> inline CUDA_CALLABLE T* address(const array_t<T>& buf, int i) { return &warpdem_at(buf, i); }
template <typename T> inline CUDA_CALLABLE void array_store(const array_t<T>& buf, int i, T value)
{
    warpdem_at(buf, i) = value;
}
template <typename T> inline CUDA_CALLABLE T atomic_add(const array_t<T>& buf, int i, T value)
{
    return atomic_add(&warpdem_at(buf, i), value);
}
template <typename T> inline CUDA_CALLABLE T atomic_sub(const array_t<T>& buf, int i, T value)
{
    return atomic_add(&warpdem_at(buf, i), -value);
}
}  // namespace wp
"""

#: the radius a particle gets when it leaves the domain [m] (with the energy books one force pass later: until then
#: its radius is negated, cut_pair): every contact test (r_i + r_j - dist, r_i - dist for a wall) comes out negative,
#: so until the next rebuild removes it the particle takes part in no contact (no extra read per pair: the force pass
#: reads the radii anyway; issue 8, change 80)
GONE_RADIUS = -1.0e30

#: eight float32: a lane record of the CPU's lane pass (warpdem.engine.lanes.lane_t; integrate writes them with
#: Features.lane_pack)
vec8f = wp.types.vector(length=8, dtype=wp.float32)

#: Warp's CPU task loop (``warp._src.codegen.cpu_module_template_forward``, Warp 1.19) calls the kernel once a row with
#: the launch's argument struct by pointer. The row's stores through the arrays' pointers may alias that struct as far
#: as the compiler can tell, so it loads every argument again at every row: ~45 loads a row in ``integrate``, ~90 in
#: the force pass (objdump of the cached objects, session 32). :data:`TASK_LOOP_LOCAL` runs the loop over a copy of
#: the struct made once a launch, whose address never escapes: the compiler keeps the arguments in registers or
#: spill slots and reloads only those a row uses. The same arithmetic in the same order (bit-identical results), for
#: warpdem's modules only (those whose CPU preamble carries :data:`TASK_LOOP_MARKER`). Measured on the 2-core VM,
#: the seed hopper's discharge: ``integrate`` 1.3-1.4x, the force pass 1.05-1.1x, a step 1.02-1.2x
#: (docs/performance.md, change 76). ``WARPDEM_CPU_LOCAL_ARGS=0`` (read once at import) leaves Warp's loop as it is.
_TASK_LOOP_WARP = """    for (size_t task_index = 0; task_index < dim->size; ++task_index)
    {{
        {name}_cpu_kernel_forward<wp_linear_contiguous>(*dim, task_index, _wp_args);
    }}"""
_TASK_LOOP_LOCAL = """    wp_args_{name} wp_local_args = *_wp_args;  // warpdem: one copy a launch
    const wp::launch_bounds_t<{launch_ndim}> wp_local_dim = *dim;
    for (size_t task_index = 0; task_index < wp_local_dim.size; ++task_index)
    {{
        {name}_cpu_kernel_forward<wp_linear_contiguous>(wp_local_dim, task_index, &wp_local_args);
    }}"""
#: the CPU preamble line that selects the local-argument task loop for a module. It also keys the kernel cache: Warp
#: hashes a module's build options, the preamble included, and the line carries a digest of the loop's text, so
#: neither Warp's loop nor an older version of this one is ever taken from the cache for it
TASK_LOOP_MARKER = (
    "// warpdem: CPU task loop over a local copy of the launch's arguments (kernels.TASK_LOOP_LOCAL) "
    + hashlib.sha256(_TASK_LOOP_LOCAL.encode()).hexdigest()[:12]
    + "\n"
)


def _install_task_loop_local() -> bool:
    """Wrap Warp's ``codegen_module`` so that modules whose CPU preamble holds :data:`TASK_LOOP_MARKER` get the
    task loop over a local copy of the arguments; False (nothing changed) where Warp's template is not the one
    this was written against."""
    try:
        import warp._src.codegen as cg
    except ImportError:
        return False
    template = getattr(cg, "cpu_module_template_forward", None)
    original = getattr(cg, "codegen_module", None)
    if getattr(original, "warpdem_task_loop", False):
        return True
    if not isinstance(template, str) or original is None or template.count(_TASK_LOOP_WARP) != 1:
        return False
    local = template.replace(_TASK_LOOP_WARP, _TASK_LOOP_LOCAL)

    def codegen_module(kernel, device, options):
        if device == "cpu" and TASK_LOOP_MARKER in ((options or {}) | kernel.options).get("extra_cpu_preamble", ""):
            saved = cg.cpu_module_template_forward
            cg.cpu_module_template_forward = local
            try:
                return original(kernel, device, options)
            finally:
                cg.cpu_module_template_forward = saved
        return original(kernel, device, options)

    codegen_module.warpdem_task_loop = True
    cg.codegen_module = codegen_module
    return True


#: whether warpdem's CPU modules run the local-argument task loop (see :data:`_TASK_LOOP_LOCAL`)
TASK_LOOP_LOCAL = os.environ.get("WARPDEM_CPU_LOCAL_ARGS", "1") != "0" and _install_task_loop_local()

#: CUDA builds get the same preamble unless ``WARPDEM_CUDA_NOWRAP=0`` (read once at import). On an H100 (session 22,
#: two interleaved rounds, as a knob) it gave 3D 1.03x (1e6: 1.622e9 -> 1.671e9; 4e6: 1.758e9 -> 1.812e9
#: sphere-steps/s) and 2D nothing (3.82e9 both); on by default since session 23 (docs/performance.md, change 62)
_CUDA_PREAMBLE = "" if os.environ.get("WARPDEM_CUDA_NOWRAP", "1") == "0" else CPU_PREAMBLE

#: CUDA only: array elements of 2 or 4 float32 (vec2f, vec4f) and of 2 float64 (vec2d) loaded and stored whole, by one
#: 64- or 128-bit access. Warp's vec_t is an array of its scalars, aligned as one scalar, so ``x[i]`` of a vec2f
#: compiled to two 32-bit loads and a packed record's vec4f (rec_read, rec_zero) to four: each such access a warp
#: makes is split into 2-4 instructions over the same sectors (Nsight Compute on the 2D bench at 1e6, session 38:
#: 63 % of the force pass's sectors and 78 % of integrate's were "excessive"). These overloads of Warp's ``load`` and
#: ``array_store`` (non-templates, so they win over Warp's) reinterpret the element as float2 / float4 / double2.
#: They need the element aligned to its size: every such array is a CUDA allocation (256-byte aligned) or a view of
#: one at a multiple of the element size (the packed records' views: offsets 0, 8, 16 B of a 32-byte record), whose
#: elements are then aligned too. The same values are loaded and stored: results are unchanged to the bit.
#: ``WARPDEM_VEC_LDST=0`` (read once at import) leaves Warp's accesses as they are (a measurement knob)
VEC_LDST = os.environ.get("WARPDEM_VEC_LDST", "1") != "0"
_VEC_LDST = r"""
#if defined(__CUDA_ARCH__)
namespace wp {
// warpdem (warpdem/engine/kernels.py, VEC_LDST): whole-element loads and stores of vec2f, vec4f and vec2d
inline __device__ vec_t<2, float> load(vec_t<2, float>* a)
{
    const float2 t = *reinterpret_cast<const float2*>(a);
    return vec_t<2, float>(t.x, t.y);
}
inline __device__ vec_t<4, float> load(vec_t<4, float>* a)
{
    const float4 t = *reinterpret_cast<const float4*>(a);
    return vec_t<4, float>(t.x, t.y, t.z, t.w);
}
inline __device__ vec_t<2, double> load(vec_t<2, double>* a)
{
    const double2 t = *reinterpret_cast<const double2*>(a);
    return vec_t<2, double>(t.x, t.y);
}
inline __device__ void array_store(const array_t<vec_t<2, float>>& buf, int i, vec_t<2, float> value)
{
    *reinterpret_cast<float2*>(address(buf, i)) = make_float2(value.c[0], value.c[1]);
}
inline __device__ void array_store(const array_t<vec_t<4, float>>& buf, int i, vec_t<4, float> value)
{
    *reinterpret_cast<float4*>(address(buf, i)) = make_float4(value.c[0], value.c[1], value.c[2], value.c[3]);
}
inline __device__ void array_store(const array_t<vec_t<2, double>>& buf, int i, vec_t<2, double> value)
{
    *reinterpret_cast<double2*>(address(buf, i)) = make_double2(value.c[0], value.c[1]);
}
}  // namespace wp
#endif
"""
if VEC_LDST:
    _CUDA_PREAMBLE += _VEC_LDST
_OPTS = {
    "enable_backward": False,
    "extra_build_options": wp.ModuleBuildOptions(
        extra_cpu_preamble=CPU_PREAMBLE + (TASK_LOOP_MARKER if TASK_LOOP_LOCAL else ""),
        extra_cuda_preamble=_CUDA_PREAMBLE,
    ),
}


#: CUDA register cap of the per-particle force kernels (``__maxnreg__``; 0: the compiler's choice),
#: a measurement knob read once at import: ``WARPDEM_FORCES_MAXREG=64`` (docs/performance.md, change 10);
#: when set it replaces every per-kernel default below
FORCES_MAXREG = int(os.environ.get("WARPDEM_FORCES_MAXREG", "0") or 0)

#: the 3D full pass's register cap: with energy books it takes 141 registers (ptxas 12.9, sm_90:
#: 12.5 % occupancy); capped at 128 it spills 20 B and runs at 25 % (H200, 1e6 spheres: bench
#: 7.96e8 -> 1.07e9 sphere-steps/s; docs/performance.md, change 20). A cap changes no arithmetic.
#: With changes 52-53 (session 19: the partner's state at once, the next index one pair ahead) it spills 48 B
#: and runs 1.17x faster (H100, 1e6 spheres: 1.38e9 -> 1.62e9 over two A/B calls).
FULL_MAXREG_3D = 128

#: the 2D scatter pass's register cap with the packed state and the energy books (change 89): its two record
#: loads take it from 128 to 130 registers (ptxas 13.5, sm_90, the bench's features), which at blocks of 128
#: threads fits 12 warps an SM instead of 16; capped at 128 it spills nothing. (Without the books it takes 88,
#: and the cap would let it take 100: none there)
PACKED_STATE_MAXREG = 128


#: change 101 (issue 8; ``WARPDEM_WAVE_FIT=1``, opt-in until measured on a GPU): the 2D scatter pass with the
#: energy books takes 123 registers (ptxas 13.4, sm_90), so an SM holds 16 warps, 4 blocks of 128; capped at
#: 80 (176 B of spill stores) it holds 24, 6 blocks. At 1e5 rows on 132 SMs that is 1.48 waves against 0.99:
#: the second wave's ~2 blocks an SM are too few to hide the loads' latency and take about as long as the first
#: (docs/performance.md, "Session 46"). ``WAVE_FIT_SPILL`` is the capped pass's cost per row relative to the
#: default where the waves are full (session 38: 0.945x at 1e6 with a cap of 80, so 1.06). The registers are a
#: count, not a law: recount them (``tools/kernel_resources.py --dim 2``) when the pass changes.
WAVE_FIT_REGS = 123
WAVE_FIT_CAP = 80
WAVE_FIT_SPILL = 1.06
#: rows a block of the force passes (the launch's block_dim on CUDA)
FORCES_BLOCK = 128


def blocks_per_sm(regs: int, block: int = FORCES_BLOCK, regs_per_sm: int = 65536, max_warps: int = 64) -> int:
    """Blocks of ``block`` threads an SM holds at ``regs`` registers a thread (sm_90: registers allocated in
    units of 256 a warp, 64 K registers and 64 warps an SM), by the register file alone."""
    per_warp = -(-regs * 32 // 256) * 256
    warps = min(regs_per_sm // per_warp, max_warps)
    return warps // (block // 32)


def wave_fit_cap(rows: int, sms: int, regs: int = WAVE_FIT_REGS, cap: int = WAVE_FIT_CAP,
                 spill: float = WAVE_FIT_SPILL, block: int = FORCES_BLOCK) -> int:
    """The register cap for a force pass over ``rows`` rows on ``sms`` SMs: ``cap`` where its waves cost less,
    else 0 (the compiler's choice). A pass of w waves costs ceil(w) times a full wave's time (the last wave runs
    about as long as a full one), and a full wave's time is its rows (bandwidth-bound) times ``spill`` for the
    capped pass: so the cost per row is ceil(w) / w, times ``spill`` capped. 132 SMs: 1e5 rows 80 (1.48 waves ->
    0.99), 2e5 and 1e6 rows 0, and where both are one wave (fewer than ~67,000 rows) 0."""
    if rows <= 0 or sms <= 0:
        return 0
    blocks = -(-rows // block)

    def cost(r: int, factor: float) -> float:
        w = blocks / (blocks_per_sm(r, block) * sms)
        return math.ceil(w) / w * factor

    return cap if cost(cap, spill) < cost(regs, 1.0) else 0


def _kernel(fn, name: str, maxreg: int = 0):
    cap = (FORCES_MAXREG if name.startswith("forces") else 0) if FORCES_MAXREG > 0 else maxreg
    if cap > 0:
        return wp.kernel(fn, module="unique", module_options=_OPTS, cuda_max_registers=cap)
    return wp.kernel(fn, module="unique", module_options=_OPTS)


class Kernels:
    """The kernels of one feature set (:func:`build_kernels`), each made on first use: ``wp.kernel``
    parses, resolves and hashes its function (~10 ms each, ~0.4 s for all 32 on this CPU), and a
    scene launches only some of them (one force pass of five, no gather rows without the gather
    pass...), so a scene builds only what it runs (issue 8: warm start). ``scalar``, ``vec``,
    ``spin_t``, ``vec3``: the feature set's types. A kernel is made under the Warp config the
    set was built under (the deterministic mode is copied into a module when it is created)."""

    def __init__(self, types: dict[str, Any], factories: dict[str, Callable[[], Any]]) -> None:
        self.__dict__.update(types)
        self._factories = factories
        self._config = (wp.config.deterministic, wp.config.deterministic_max_records)
        self._lock = threading.Lock()

    def __getattr__(self, name: str) -> Any:  # (only for attributes not made yet)
        factories = self.__dict__.get("_factories")
        if factories is None or name not in factories:
            raise AttributeError(f"no kernel {name!r}")
        with self._lock:
            if name not in self.__dict__:
                old = (wp.config.deterministic, wp.config.deterministic_max_records)
                wp.config.deterministic, wp.config.deterministic_max_records = self._config
                try:
                    self.__dict__[name] = factories[name]()
                finally:
                    wp.config.deterministic, wp.config.deterministic_max_records = old
        return self.__dict__[name]


#: a 128-bit vector reduction ``a[i] += v`` of four float32 (``red.global.add.v4.f32``, sm_90: one memory
#: transaction where four scalar float atomics make four; issue 8, ``tools/red_probe.py``); element-wise
#: atomics on older GPUs, a plain add on the CPU (whose kernels run serially: the same sums in the same order)
_RED_ADD4 = """
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
    float* p = (float*)wp::address(a, i);
    asm volatile("red.global.add.v4.f32 [%0], {%1, %2, %3, %4};" :: "l"(p), "f"(v[0]), "f"(v[1]), "f"(v[2]),
                 "f"(v[3]) : "memory");
#elif defined(__CUDA_ARCH__)
    float* p = (float*)wp::address(a, i);
    atomicAdd(p, v[0]); atomicAdd(p + 1, v[1]); atomicAdd(p + 2, v[2]); atomicAdd(p + 3, v[3]);
#else
    wp::vec4f* p = wp::address(a, i);
    *p = *p + v;
#endif
"""


@wp.func_native(_RED_ADD4)
def red_add4(a: wp.array(dtype=wp.vec4f), i: int, v: wp.vec4f): ...


#: the packed particle state (issue 8, change 89; ``Features.packed_state``, 2D float32): x, rad and inv_m are
#: strided views of one 16-byte record a particle, [x.x, x.y, r, 1/m], and with damping v, vd of another,
#: [v.x, v.y, v~.x, v~.y] (Simulation._state_views). ``load_xr`` reads the whole record at x[j]'s (or v[j]'s)
#: address, one 128-bit load on CUDA where the separate arrays took three loads (two) and, for a partner off the
#: warp's run of rows, as many sectors; the CPU reads the same bytes
_LOAD_XR = """
#if defined(__CUDA_ARCH__)
    const float4 q = *(const float4*)wp::address(x, j);
    return wp::vec4f(q.x, q.y, q.z, q.w);
#else
    const float* q = (const float*)wp::address(x, j);
    return wp::vec4f(q[0], q[1], q[2], q[3]);
#endif
"""


@wp.func_native(_LOAD_XR)
def load_xr(x: wp.array(dtype=wp.vec2f), j: int) -> wp.vec4f: ...


#: the warp hand-over of the packed scatter pass (issue 8, change 88; ``Features.warp_merge``, CUDA). In the
#: cell-sorted order a pair's partner j is often a row of the same warp a few rows on: in the 2D bench packing
#: 56 % of the touching pairs have j - i in 1 .. 3 within one warp, and none a larger gap there (3D: 39 %).
#: Such a partner's terms are not added to its record by vector reductions (two a pair in 2D with the books):
#: the owner stores them in shared memory, in its own slot for that gap, and j's thread adds them to its own sums
#: before it adds those to its record, with the vector reductions it makes anyway. Mode 1 (in the pair loop):
#: i's terms r for partner j; where j is not such a row, the vector reductions of :func:`red_add4`; returns the
#: slot's bit (1 << (j - i - 1)) or 0. Mode 2 (once a row, after the pair loop, where every thread of a row below
#: ``limit`` arrives, as :func:`warp_book`'s callers do): row i's own sums r plus what rows i-1 .. i-3 left for it
#: (``bits``: the slots this row filled), added to its record; returns 0. The adds are in a fixed order (own sums,
#: then gaps 1, 2, 3), so the hand-over adds no run-to-run variation. Slots for blocks of up to WM_BLOCK threads
#: (the force pass's 128); a larger block makes no hand-over. On the CPU (serial rows) mode 1 is the plain add of
#: red_add4 and mode 2 the plain add of the own sums: bit for bit the packed pass without it
WM_GAPS = 3
WM_BLOCK = 128


def _wm_snippet(groups: int) -> str:
    """The body of ``warp_merge<groups>`` (records of 4 ``groups`` floats), see above."""
    g = range(groups)
    qr = [(q, f"r{q}") for q in g]
    red = "".join(
        f'        asm volatile("red.global.add.v4.f32 [%0], {{%1, %2, %3, %4}};" :: "l"(p + {4 * q}), "f"({r}[0]), '
        f'"f"({r}[1]), "f"({r}[2]), "f"({r}[3]) : "memory");\n' for q, r in qr)
    red_old = "".join(
        f"        for (int e = 0; e < 4; ++e) atomicAdd(p + {4 * q} + e, {r}[e]);\n" for q, r in qr)
    cpu = "".join(f"    {{ wp::vec4f* c = wp::address(a, {groups} * row + {q}); *c = *c + {r}; }}\n"
                  for q, r in qr)
    store = "".join(f"            s[{q}] = make_float4({r}[0], {r}[1], {r}[2], {r}[3]);\n"
                    for q, r in qr)
    own = "".join(f"    float4 t{q} = make_float4({r}[0], {r}[1], {r}[2], {r}[3]);\n" for q, r in qr)
    take = "".join(f"                    t{q}.x += s[{q}].x; t{q}.y += s[{q}].y; t{q}.z += s[{q}].z; "
                   f"t{q}.w += s[{q}].w;\n" for q in g)
    red_own = "".join(
        f'        asm volatile("red.global.add.v4.f32 [%0], {{%1, %2, %3, %4}};" :: "l"(p + {4 * q}), "f"(t{q}.x), '
        f'"f"(t{q}.y), "f"(t{q}.z), "f"(t{q}.w) : "memory");\n' for q in g)
    red_own_old = "".join(
        f"        atomicAdd(p + {4 * q}, t{q}.x); atomicAdd(p + {4 * q} + 1, t{q}.y); atomicAdd(p + {4 * q} + 2, "
        f"t{q}.z); atomicAdd(p + {4 * q} + 3, t{q}.w);\n" for q in g)
    return f"""
#if defined(__CUDA_ARCH__)
    __shared__ float4 wm_s[{WM_BLOCK} * {WM_GAPS} * {groups}];
    __shared__ int wm_b[{WM_BLOCK}];
    const int lane = threadIdx.x & 31;
    const bool slots = blockDim.x <= {WM_BLOCK};
    if (mode == 1) {{
        const int k = j - i;
        if (slots && k >= 1 && k <= {WM_GAPS} && lane + k < 32 && threadIdx.x + k < blockDim.x && j < limit) {{
            float4* s = wm_s + (threadIdx.x * {WM_GAPS} + (k - 1)) * {groups};
{store}            return 1 << (k - 1);
        }}
        float* p = (float*)wp::address(a, {groups} * j);
#if __CUDA_ARCH__ >= 900
{red}#else
{red_old}#endif
        return 0;
    }}
{own}    if (slots) {{
        int cnt = min(32, (int)blockDim.x - (int)(threadIdx.x - lane));
        cnt = min(cnt, limit - (i - lane));
        const unsigned mask = cnt >= 32 ? 0xffffffffu : ((1u << cnt) - 1u);
        wm_b[threadIdx.x] = bits;
        __syncwarp(mask);
        for (int k = 1; k <= {WM_GAPS}; ++k) {{
            if (lane >= k) {{
                if ((wm_b[threadIdx.x - k] >> (k - 1)) & 1) {{
                    const float4* s = wm_s + ((threadIdx.x - k) * {WM_GAPS} + (k - 1)) * {groups};
{take}                }}
            }}
        }}
        __syncwarp(mask);
    }}
    {{
        float* p = (float*)wp::address(a, {groups} * i);
#if __CUDA_ARCH__ >= 900
{red_own}#else
{red_own_old}#endif
    }}
    return 0;
#else
    const int row = mode == 1 ? j : i;
{cpu}    return 0;
#endif
"""


@wp.func_native(_wm_snippet(1))
def warp_merge1(a: wp.array(dtype=wp.vec4f), mode: int, i: int, j: int, limit: int, bits: int,
                r0: wp.vec4f) -> int: ...


@wp.func_native(_wm_snippet(2))
def warp_merge2(a: wp.array(dtype=wp.vec4f), mode: int, i: int, j: int, limit: int, bits: int,
                r0: wp.vec4f, r1: wp.vec4f) -> int: ...


@wp.func_native(_wm_snippet(3))
def warp_merge3(a: wp.array(dtype=wp.vec4f), mode: int, i: int, j: int, limit: int, bits: int,
                r0: wp.vec4f, r1: wp.vec4f, r2: wp.vec4f) -> int: ...


#: add v to a[i] (float64) by a reduction, which returns nothing, so no thread waits on it (``red.global.add.f64``);
#: a plain add on the CPU. Warp's atomic_add compiles to a generic-address ``atom`` that returns the old value
_RED_ADD_F64 = """
#if defined(__CUDA_ARCH__)
    double* p = wp::address(a, i);
    asm volatile("red.global.add.f64 [%0], %1;" :: "l"(p), "d"(v) : "memory");
#else
    double* p = wp::address(a, i);
    *p = *p + v;
#endif
"""


@wp.func_native(_RED_ADD_F64)
def red_add_f64(a: wp.array(dtype=wp.float64), i: int, v: wp.float64): ...


#: a per-row energy-book term v added to the book a [J] (float64): on CUDA summed over the rows of a warp (a shuffle
#: tree, in a fixed order) and added by the warp's first lane to its own row's entry, one reduction a warp instead of
#: one a row (issue 8, change 61). Only the books' total is a physical quantity: it is their sum over the rows and
#: the removed particles (Simulation.diagnostics), which a reorder or a removal keeps. Every thread of a row
#: i < ``limit`` must reach the call (no return before it); rows >= limit must have returned, and threads of a warp
#: are consecutive rows (i0 = 0 on CUDA). Each entry has one writer a launch, so the sums are the same from run to
#: run. On the CPU a plain add to row i (its kernels run rows serially; the threads own whole rows): bit-identical
#: to a per-row book. ``WARPDEM_WARP_BOOKS=0`` (read once at import): each CUDA row adds its own term, by a
#: reduction, as before change 61
WARP_BOOKS = os.environ.get("WARPDEM_WARP_BOOKS", "1") != "0"
_WARP_BOOK_CUDA = r"""
    const int lane = threadIdx.x & 31;
    int cnt = min(32, (int)blockDim.x - (int)(threadIdx.x - lane));  // threads of this warp
    cnt = min(cnt, limit - (i - lane));                            // ... whose rows are below the limit
    const unsigned mask = cnt >= 32 ? 0xffffffffu : ((1u << cnt) - 1u);
    double s = v;
    for (int off = 16; off > 0; off >>= 1) {
        const double o = __shfl_down_sync(mask, s, off);
        if (lane + off < cnt) s += o;
    }
    if (lane == 0) {
        double* p = wp::address(a, i);
        asm volatile("red.global.add.f64 [%0], %1;" :: "l"(p), "d"(s) : "memory");
    }
""" if WARP_BOOKS else r"""
    double* p = wp::address(a, i);
    asm volatile("red.global.add.f64 [%0], %1;" :: "l"(p), "d"(v) : "memory");
"""
_WARP_BOOK = "\n#if defined(__CUDA_ARCH__)" + _WARP_BOOK_CUDA + r"""#else
    double* p = wp::address(a, i);
    *p = *p + v;
#endif
"""


@wp.func_native(_WARP_BOOK)
def warp_book(a: wp.array(dtype=wp.float64), i: int, limit: int, v: wp.float64): ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
    return 0;
#else
    return 1;
#endif
""")
def on_cpu() -> int:
    """1 in a CPU kernel, 0 in a CUDA one (a branch the compiler folds)."""
    ...


#: the displacement bound (``Features.disp_bound``, change 97), layout 4 (session 44): one slot of float32 bits
#: (uint32; non-negative floats order as their bits) per warp of rows on CUDA (slot i >> 5: warp w's rows are rows
#: 32w .. 32w+31 at every step between two rebuilds) and per row on the CPU (slot i), each a bound on its rows'
#: displacements since the last rebuild, which zeroes the slots. No global reduction and no two warps on one slot
#: (layouts 1-3 reduced every warp's bound into 16 or 128 shared slots: 0.75x to 0.90x at 2D 1e6 on an H200)
_DISP_LOAD = """
#if defined(__CUDA_ARCH__)
    return __uint_as_float(*wp::address(slots, i >> 5));
#else
    const unsigned b = *wp::address(slots, i);
    float f;
    memcpy(&f, &b, sizeof(f));
    return f;
#endif
"""


@wp.func_native(_DISP_LOAD)
def disp_load(slots: wp.array(dtype=wp.uint32), i: int) -> wp.float32: ...


#: note row i's bound ``ub`` >= 0 in its slot, as a maximum: on CUDA the warp's largest (``__reduce_max_sync`` over
#: the lanes here) by a reduction of its first lane (``red.global.max``: lanes that reach this apart, diverged, each
#: raise it, never lower it); on the CPU the row's own slot. A bound that is not finite notes +inf. Not in Warp's
#: deterministic mode, whose counting phase would land it too (build_kernels' two_phase: there wp.atomic_max)
_DISP_NOTE = """
#if defined(__CUDA_ARCH__)
    unsigned bits = ub <= 3.4028234e38f ? __float_as_uint(ub) : 0x7f800000u;
    const unsigned m = __activemask();
#if __CUDA_ARCH__ >= 800
    bits = __reduce_max_sync(m, bits);
    if ((threadIdx.x & 31) == (unsigned)(__ffs(m) - 1)) {
#else
    {
#endif
        unsigned* p = wp::address(slots, i >> 5);
        asm volatile("red.global.max.u32 [%0], %1;" :: "l"(p), "r"(bits));
    }
#else
    float u = ub;
    unsigned bits;
    memcpy(&bits, &u, sizeof(bits));
    if (!(u <= 3.4028234e38f)) bits = 0x7f800000u;
    unsigned* p = wp::address(slots, i);
    if (bits > *p) *p = bits;
#endif
"""


@wp.func_native(_DISP_NOTE)
def disp_note(slots: wp.array(dtype=wp.uint32), i: int, ub: wp.float32): ...


#: the bits of a bound ``ub`` >= 0 as an unsigned integer (+inf's where it is not finite): for non-negative floats the
#: order of the bits is the order of the values, so an integer maximum is the floats' maximum
_FLOAT_BITS = """
    float u = ub;
    unsigned bits;
    memcpy(&bits, &u, sizeof(bits));
    return (u <= 3.4028234e38f) ? bits : 0x7f800000u;
"""


@wp.func_native(_FLOAT_BITS)
def bound_bits(ub: wp.float32) -> wp.uint32: ...


#: row i's slot of the displacement bound: its warp's on CUDA, its own on the CPU (as disp_load and disp_note)
_DISP_SLOT = """
#if defined(__CUDA_ARCH__)
    return i >> 5;
#else
    return i;
#endif
"""


@wp.func_native(_DISP_SLOT)
def disp_slot(i: int) -> int: ...


@functools.cache
def build_kernels(feat: Features) -> Kernels:  # noqa: C901  (one factory, read top to bottom)
    dim = feat.dim
    scalar = wp.float64 if feat.precision == "float64" else wp.float32
    damped = feat.damping
    hertz = feat.hertz
    local = feat.local_damping
    dashpot3 = feat.dashpot3
    rolling = feat.rolling
    moving = feat.moving_walls
    epsd = feat.epsd
    # the dissipative forces' whole work booked in integrate (change 64; Features.books_in_integrate: the scatter
    # and lane passes, no rolling resistance, no contact books; a moving wall's contacts: change 104, below). The
    # pair sum of F_d . (v_i - v_j) dt/2 is the particle sum of F_d,i . v_i dt/2, so integrate takes both halves of
    # the step's work from the summed fd, fdt, tq and v_{n-1/2}, v_{n+1/2}; the force pass books only the springs'
    # energy changes, and it keeps no per-thread damping book (2D packed scatter pass, sm_90: 112 -> 96 registers)
    ib = feat.books_in_integrate
    # a moving or rotating wall's contact: integrate books the share wshare of the dissipative forces' work F_d . v
    # dt with the particle's absolute velocity (all of it under ib, else the second half), so the force pass gives
    # the damping and friction books wshare F_d . v_wall dt back (their work is F_d . (v - v_wall) dt) and books
    # the wall's whole work F . v_wall dt (change 104)
    wshare = 1.0 if ib else 0.5
    ibw = ib and feat.wall_work
    laws = make_laws(
        dim, scalar, feat.clip_normal, feat.friction, feat.tangential_damping, damped, hertz, local, rolling, epsd,
        work_books=not ib,
    )
    # the contact law of every pair and wall contact
    response = laws.hertz_response if hertz else laws.linear_response
    vec = laws.vec
    spin_t = scalar if dim == 2 else vec
    per = tuple(feat.periodic) + (False,) * (3 - dim)
    friction = feat.friction
    tdamp = feat.tangential_damping
    energy = feat.track_energy
    has_seg, has_pl, has_rc, has_hp = feat.segments, feat.planes, feat.rects, feat.holed
    has_cy = feat.cylinders
    has_walls = feat.walls
    wall_rows = feat.wall_rows and has_walls  # (the CPU's walls-only pass over a list of rows, change 109)
    rotating = feat.rotating_walls
    wwork = feat.wall_work  # the wall-work book (moving or rotating walls)
    gauge = feat.gauge
    cbooks = feat.contact_books  # the partner's half of the books from per-contact records (no book atomics)
    lanes = feat.list_lanes  # pair list: 1 = CSR; L > 1 = sliced ELL (slot k of row i at start[i] + L k)
    full = feat.full_list  # full pair list: each pair in both rows (owner's slots first, ocnt[i] of them)
    packed = feat.packed  # floats per packed accumulator record (0: separate f, fd, fdt, tq; see Features)
    first = feat.first_partner  # per row the first slot's partner beside the list (pfirst; put_pair)
    pstate = feat.packed_state  # x, rad, inv_m: views of one record [x, r, 1/m] a particle (load_xr; change 89)
    disp_bound = feat.disp_bound  # integrate reads x_ref only where the displacement bound says (change 97)
    # built in Warp's deterministic mode (checkpoint.deterministic_kernels sets the config around this factory and
    # each kernel's making): on CUDA a kernel that uses an atomic's return (integrate's gauge events) runs twice, a
    # counting phase whose array stores and integer atomics Warp holds back, then the real one; a native reduction
    # (warp_book's and disp_note's red.global) would land in both, so there integrate books and notes by Warp's own
    # stores and atomics (session 55: the displacement bound 2.000x its path on an H200 in this mode)
    two_phase = wp.config.deterministic != wp.DeterministicMode.NOT_GUARANTEED
    zero_sep = packed == 0 and not full  # integrate zeroes the separate accumulators f, tq, fd, fdt one by one
    rbreak = feat.remap_break  # the fill pass's history lookup stops at the match (change 99)
    split = feat.split_search  # the pair search's count pass its own kernel (pair_count; change 100)
    vec3 = wp.types.vector(3, scalar)

    # ------------------------------------------------------------------ geometry funcs
    if dim == 2:

        @wp.func
        def zero_spin():
            return scalar(0.0)

    else:

        @wp.func
        def zero_spin():
            return vec()

    if dim == 2:

        @wp.func
        def spin_dot(a: scalar, b: scalar):
            return a * b

    else:

        @wp.func
        def spin_dot(a: vec, b: vec):
            return wp.dot(a, b)

    @wp.func
    def nearest_image(d: scalar, box: scalar):
        """d shifted by a whole box length into [-box/2, box/2] (valid for |d| < 3 box / 2)."""
        out = d
        if d > scalar(0.5) * box:
            out = d - box
        elif d < scalar(-0.5) * box:
            out = d + box
        return out

    @wp.func
    def nonzero(h: vec):
        """Whether any component of h is not zero (a spring that holds something; -0.0 counts as zero)."""
        out = False
        for q in range(wp.static(dim)):
            if h[q] != scalar(0.0):
                out = True
        return out

    @wp.func
    def spring_release(h0: vec, kt: scalar, dist2: scalar, rsum: scalar, vrel: vec, d: vec, r_eff: scalar, dt: scalar):
        """The friction book's term [J, float64] of a tangential spring h0 released as its contact ends: k_t |xi|^2 / 2
        (Hertz: k_t at the last step's overlap, ``laws.hertz_release_energy``; nothing for coincident centres).
        d: the centres' separation, dist2 = |d|^2, vrel = v_i - v_j."""
        e = wp.float64(0.0)
        if wp.static(hertz):
            if dist2 > scalar(0.0):
                dh = wp.sqrt(dist2)
                e = wp.float64(laws.hertz_release_energy(h0, kt, rsum - dh, wp.dot(vrel, d / dh), r_eff, dt))
        else:
            e = wp.float64(scalar(0.5) * kt * wp.dot(h0, h0))
        return e

    @wp.func
    def min_image(d: vec, box: vec):
        """Minimum-image displacement along the periodic axes (box: domain lengths [m]).

        Positions are wrapped into the domain at every neighbour rebuild and move less than a
        skin before the next, so |d| < box + skin < 3 box / 2 and one compare-and-shift per axis
        gives d - box round(d / box) (a division and a rounding per axis: 20 % of the CPU force
        pass, issue 8); only exact ties |d| = box / 2 may pick the other, equally near, image."""
        out = d
        if wp.static(per[0]):
            out[0] = nearest_image(d[0], box[0])
        if wp.static(per[1]):
            out[1] = nearest_image(d[1], box[1])
        if wp.static(dim == 3 and per[2]):
            out[2] = nearest_image(d[2], box[2])
        return out

    @wp.func
    def row_len(start: wp.array(dtype=wp.int32), cnt: wp.array(dtype=wp.int32), i: int):
        """Pairs in row i of the pair list: start[i+1] - start[i] (CSR) or cnt[i] (sliced ELL)."""
        if wp.static(lanes == 1):
            return start[i + 1] - start[i]
        else:
            return cnt[i]

    @wp.func
    def cell_coord(x: scalar, lo: scalar, inv_cell: scalar, n: int):
        c = int(wp.floor((x - lo) * inv_cell))
        return wp.clamp(c, 0, n - 1)

    @wp.func
    def cell_of(x: vec, lo: vec, inv_cell: vec, dims: wp.vec3i):
        cx = cell_coord(x[0], lo[0], inv_cell[0], dims[0])
        cy = cell_coord(x[1], lo[1], inv_cell[1], dims[1])
        cz = int(0)
        if wp.static(dim == 3):
            cz = cell_coord(x[2], lo[2], inv_cell[2], dims[2])
        return wp.vec3i(cx, cy, cz)

    @wp.func
    def wrap_cell(c: int, n: int, periodic: int):
        """Neighbour cell index along one axis; -1 when outside a non-periodic grid.

        The search asks only for c = c0 + d with c0 in [0, n) and |d| <= k, the cells per reach, and a
        periodic axis holds n >= 2k - 1 >= k cells (its length exceeds twice the reach, checked when the
        grid is made), so c lies in [-n, 2n) and one compare-and-shift wraps it: the same index as
        ((c % n) + n) % n, without its two integer divisions per cell visited (~25 cycles each on x86;
        they were most of the CPU pair search's time, docs/performance.md, change 69)."""
        out = c
        if periodic != 0:
            if out < 0:
                out = out + n
            elif out >= n:
                out = out - n
        elif c < 0 or c >= n:
            out = -1
        return out

    @wp.func
    def span(k: int, n: int, periodic: int):
        """Number of neighbour cells visited along an axis: 2k + 1, at most n if periodic."""
        out = 2 * k + 1
        if periodic != 0:
            out = wp.min(out, n)
        return out

    @wp.func
    def segment_closest(a: vec, b: vec, x: vec):
        """Closest point to x on the segment [a, b] (its end points included: rounded ends)."""
        ab = b - a
        t = wp.dot(x - a, ab) / wp.max(wp.dot(ab, ab), scalar(1e-30))
        t = wp.clamp(t, scalar(0.0), scalar(1.0))
        return a + t * ab

    @wp.func
    def rect_closest(c: vec, u: vec, v: vec, x: vec):
        """Closest point to x on the rectangle c + s u + t v, |s|, |t| <= 1."""
        d = x - c
        s = wp.clamp(wp.dot(d, u) / wp.dot(u, u), scalar(-1.0), scalar(1.0))
        t = wp.clamp(wp.dot(d, v) / wp.dot(v, v), scalar(-1.0), scalar(1.0))
        return c + s * u + t * v

    @wp.func
    def wall_gap(
        code: int,
        x: vec,
        r: scalar,
        seg_a: wp.array(dtype=vec),
        seg_b: wp.array(dtype=vec),
        pl_p: wp.array(dtype=vec),
        pl_n: wp.array(dtype=vec),
        rc_c: wp.array(dtype=vec),
        rc_u: wp.array(dtype=vec),
        rc_v: wp.array(dtype=vec),
        hp_p: wp.array(dtype=vec),
        hp_n: wp.array(dtype=vec),
        hp_a: wp.array(dtype=scalar),
        cy_p: wp.array(dtype=vec),
        cy_a: wp.array(dtype=vec),
        cy_r: wp.array(dtype=scalar),
        n_seg: int,
        n_pl: int,
        n_rc: int,
        n_hp: int,
    ):
        """Unit normal (wall -> particle) and overlap delta [m] of particle (x, r) with wall
        ``code`` (segments first, then planes, then rectangles, then holed planes, then cylinders).
        Cylinder (inside of a drum: axis through p along unit a (3D), radius R; 2D: a circle about p):
        with q the distance of x from the axis and e_q the unit vector from the axis to x, normal
        -e_q, delta = r - (R - q) (no contact for a centre on the axis).
        delta <= 0: no contact. Holed plane (point p, normal n, hole radius a): with
        s = (x - p).n and q the in-plane distance from the hole axis, q >= a touches the face
        (normal n, delta = r - s, one-sided); q < a touches the nearest rim point
        c = p + a e_q (normal (x - c)/|x - c|, delta = r - |x - c|), so a centre inside the
        hole cylinder is never pushed back up by the face; a centre below the plane outside the
        cylinder touches the underside (normal -n, delta = r + s: continuous with the rim)."""
        nrm = vec()
        delta = scalar(-1.0)
        if wp.static(has_seg):
            if code < n_seg:
                p = segment_closest(seg_a[code], seg_b[code], x)
                d = x - p
                dist = wp.length(d)
                if dist > scalar(0.0):
                    nrm = d * (scalar(1.0) / dist)
                    delta = r - dist
        if wp.static(has_pl):
            k = code - n_seg
            if k >= 0 and k < n_pl:
                nrm = pl_n[k]
                delta = r - wp.dot(x - pl_p[k], nrm)
        if wp.static(has_rc):
            k = code - n_seg - n_pl
            if k >= 0 and k < n_rc:
                p = rect_closest(rc_c[k], rc_u[k], rc_v[k], x)
                d = x - p
                dist = wp.length(d)
                if dist > scalar(0.0):
                    nrm = d * (scalar(1.0) / dist)
                    delta = r - dist
        if wp.static(has_hp):
            k = code - n_seg - n_pl - n_rc
            if k >= 0 and k < n_hp:
                pn = hp_n[k]
                a = hp_a[k]
                d = x - hp_p[k]
                s = wp.dot(d, pn)
                dq = d - s * pn
                q = wp.length(dq)
                if q >= a:
                    if s >= scalar(0.0):
                        nrm = pn
                        delta = r - s
                    else:
                        # under the floor (came through the hole): the sheet's underside
                        nrm = -pn
                        delta = r + s
                else:
                    eq = vec()
                    if q > scalar(0.0):
                        eq = dq / q
                    else:
                        # any in-plane direction: n x (the axis least aligned with n)
                        t = vec(scalar(1.0), scalar(0.0), scalar(0.0))
                        if wp.abs(pn[0]) > scalar(0.9):
                            t = vec(scalar(0.0), scalar(1.0), scalar(0.0))
                        eq = wp.normalize(wp.cross(pn, t))
                    dr = d - a * eq
                    dist = wp.length(dr)
                    if dist > scalar(0.0):
                        nrm = dr * (scalar(1.0) / dist)
                        delta = r - dist
        if wp.static(has_cy):
            k = code - n_seg - n_pl - n_rc - n_hp
            if k >= 0:
                dq = x - cy_p[k]
                if wp.static(dim == 3):
                    ax = cy_a[k]
                    dq = dq - wp.dot(dq, ax) * ax
                q = wp.length(dq)
                if q > scalar(0.0):
                    nrm = -dq / q
                    delta = r - (cy_r[k] - q)
        return nrm, delta

    if moving:

        @wp.func
        def wall_disp(
            code: int, t: scalar, w_vel: wp.array(dtype=vec), w_amp: wp.array(dtype=vec), w_om: wp.array(dtype=scalar)
        ):
            """Displacement u(t) = v0 t + A sin(w t) [m] of wall ``code`` (walls.Motion; 0 if static)."""
            return w_vel[code] * t + w_amp[code] * wp.sin(w_om[code] * t)

        @wp.func
        def wall_vel(
            code: int, t: scalar, w_vel: wp.array(dtype=vec), w_amp: wp.array(dtype=vec), w_om: wp.array(dtype=scalar)
        ):
            """Velocity u'(t) = v0 + A w cos(w t) [m/s] of wall ``code``."""
            om = w_om[code]
            return w_vel[code] + w_amp[code] * (om * wp.cos(om * t))

    if epsd:

        @wp.func
        def rolling_stiffness(kn: scalar, delta: scalar, r_eff: scalar, mur: scalar):
            """EPSD rolling stiffness k_r = 2.25 k_n mu_r^2 R*^2 [N m/rad] (Ai et al. 2011); k_n = kn
            (linear) or the Hertz tangent stiffness 2 E* sqrt(R* delta) (the kn slot holds E*)."""
            k = kn
            if wp.static(hertz):
                k = scalar(2.0) * kn * wp.sqrt(r_eff * wp.max(delta, scalar(0.0)))
            return scalar(2.25) * k * mur * mur * r_eff * r_eff

    # ------------------------------------------------------------------ contacts cut by a particle that leaves
    # A particle that leaves the domain has its radius negated for one force pass (integrate), which takes it out of
    # every contact and books the contacts' elastic energy once, at the leave step's positions; then it gets
    # GONE_RADIUS until a rebuild removes it (a rebuild before that force pass books the same energy: cut_books)
    normal_energy = laws.hertz_normal_energy if hertz else laws.linear_normal_energy

    @wp.func
    def left_now(r: scalar):
        """Whether radius ``r`` marks a particle that left the domain at the last step (its radius negated)."""
        return r < scalar(0.0) and r > scalar(0.5 * GONE_RADIUS)

    @wp.func
    def cut_pair(ri: scalar, rj: scalar):
        """Whether the pair of radii ri, rj is a contact cut at this step: one of them left at the last step and
        neither earlier (GONE_RADIUS: its contacts were cut then)."""
        return (left_now(ri) or left_now(rj)) and wp.min(ri, rj) > scalar(0.5 * GONE_RADIUS)

    @wp.func
    def pair_cut_energy(
        h0: vec, th0: spin_t, kn: scalar, kt: scalar, mur: scalar, ri: scalar, rj: scalar, d: vec, vrel: vec,
        dt: scalar,
    ):
        """Elastic energy [J, float64] of the pair contact between radii |ri|, |rj| (one negated: cut_pair) at
        centre separation d, relative velocity vrel = v_i - v_j: the normal spring's where the two still overlap
        (laws' linear_normal_energy / hertz_normal_energy) and the tangential spring h0 and the EPSD rolling spring
        th0 as their release books them when a contact ends (spring_release; k_r at the last step's overlap)."""
        ra = wp.abs(ri)
        rb = wp.abs(rj)
        rs = ra + rb
        re = ra * rb / rs
        dist2 = wp.dot(d, d)
        e = wp.float64(0.0)
        # the normal spring's: the mean of its energies at this step's separation d and the last step's, d - dt vrel
        # (the leapfrog's positions x_{n+1}, x_n): the trapezoid of the books' work (the energy at x_{n+1} alone
        # leaves one step's change of it unbooked, ~1e-5 of it in docs/cpu_s36/cut_two_bodies.py)
        dn = d - dt * vrel
        dn2 = wp.dot(dn, dn)
        if dn2 < rs * rs:
            e += wp.float64(scalar(0.5) * normal_energy(rs - wp.sqrt(dn2), kn, re))
        if dist2 < rs * rs:
            e += wp.float64(scalar(0.5) * normal_energy(rs - wp.sqrt(dist2), kn, re))
        if wp.static(friction):
            e += spring_release(h0, kt, dist2, rs, vrel, d, re, dt)
        if wp.static(epsd):
            if dist2 > scalar(0.0):
                dr = wp.sqrt(dist2)
                kr0 = rolling_stiffness(kn, rs - dr + wp.dot(vrel, d / dr) * dt, re, mur)
                e += wp.float64(scalar(0.5) * kr0 * spin_dot(th0, th0))
        return e

    @wp.func
    def wall_contact_energy(
        c: int,
        code: int,
        ri: scalar,
        xi: vec,
        vi: vec,
        dt: scalar,
        normal: bool,
        whist: wp.array(dtype=vec),
        wrhist: wp.array(dtype=spin_t),
        w_kn: wp.array(dtype=scalar),
        w_kt: wp.array(dtype=scalar),
        w_mur: wp.array(dtype=scalar),
        seg_a: wp.array(dtype=vec),
        seg_b: wp.array(dtype=vec),
        pl_p: wp.array(dtype=vec),
        pl_n: wp.array(dtype=vec),
        rc_c: wp.array(dtype=vec),
        rc_u: wp.array(dtype=vec),
        rc_v: wp.array(dtype=vec),
        hp_p: wp.array(dtype=vec),
        hp_n: wp.array(dtype=vec),
        hp_a: wp.array(dtype=scalar),
        cy_p: wp.array(dtype=vec),
        cy_a: wp.array(dtype=vec),
        cy_r: wp.array(dtype=scalar),
        n_seg: int,
        n_pl: int,
        n_rc: int,
        n_hp: int,
        t_now: scalar,
        w_vel: wp.array(dtype=vec),
        w_amp: wp.array(dtype=vec),
        w_om: wp.array(dtype=scalar),
    ):
        """Elastic energy [J, float64] of wall candidate slot c (wall ``code``) of a particle of radius ri > 0 at
        xi moving at vi = v_{n+1/2}, as the contact is cut before the next force pass: with ``normal`` the normal
        spring's where it overlaps, the mean of its energies at x_{n+1} and x_n = x_{n+1} - dt v_{n+1/2} (as
        pair_cut_energy's); the tangential and EPSD rolling springs as the force pass releases them (k_t, k_r at
        the last step's overlap)."""
        xq = xi
        vq = vi
        if wp.static(moving):
            xq = xi - wall_disp(code, t_now, w_vel, w_amp, w_om)
            vq = vi - wall_vel(code, t_now - scalar(0.5) * dt, w_vel, w_amp, w_om)
        nrm, delta = wall_gap(
            code, xq, ri, seg_a, seg_b, pl_p, pl_n, rc_c, rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a, cy_r,
            n_seg, n_pl, n_rc, n_hp,
        )
        e = wp.float64(0.0)
        if normal:
            nrm_o, delta_o = wall_gap(
                code, xq - dt * vq, ri, seg_a, seg_b, pl_p, pl_n, rc_c, rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a,
                cy_r, n_seg, n_pl, n_rc, n_hp,
            )
            if delta_o > scalar(0.0):
                e += wp.float64(scalar(0.5) * normal_energy(delta_o, w_kn[code], ri))
            if delta > scalar(0.0):
                e += wp.float64(scalar(0.5) * normal_energy(delta, w_kn[code], ri))
        if wp.static(friction):
            h0 = whist[c]
            if wp.static(hertz):
                e += wp.float64(laws.hertz_release_energy(h0, w_kt[code], delta, wp.dot(vq, nrm), ri, dt))
            else:
                e += wp.float64(scalar(0.5) * w_kt[code] * wp.dot(h0, h0))
        if wp.static(epsd):
            th0 = wrhist[c]
            kr0 = rolling_stiffness(w_kn[code], delta + wp.dot(vq, nrm) * dt, ri, w_mur[code])
            e += wp.float64(scalar(0.5) * kr0 * spin_dot(th0, th0))
        return e

    @wp.func
    def wall_cut_energy(
        i: int,
        ri: scalar,
        xi: vec,
        vi: vec,
        dt: scalar,
        wstart: wp.array(dtype=wp.int32),
        cw: wp.array(dtype=wp.int32),
        whist: wp.array(dtype=vec),
        wrhist: wp.array(dtype=spin_t),
        active: wp.array(dtype=wp.int32),
        w_kn: wp.array(dtype=scalar),
        w_kt: wp.array(dtype=scalar),
        w_mur: wp.array(dtype=scalar),
        seg_a: wp.array(dtype=vec),
        seg_b: wp.array(dtype=vec),
        pl_p: wp.array(dtype=vec),
        pl_n: wp.array(dtype=vec),
        rc_c: wp.array(dtype=vec),
        rc_u: wp.array(dtype=vec),
        rc_v: wp.array(dtype=vec),
        hp_p: wp.array(dtype=vec),
        hp_n: wp.array(dtype=vec),
        hp_a: wp.array(dtype=scalar),
        cy_p: wp.array(dtype=vec),
        cy_a: wp.array(dtype=vec),
        cy_r: wp.array(dtype=scalar),
        n_seg: int,
        n_pl: int,
        n_rc: int,
        n_hp: int,
        t_now: scalar,
        w_vel: wp.array(dtype=vec),
        w_amp: wp.array(dtype=vec),
        w_om: wp.array(dtype=scalar),
    ):
        """Elastic energy [J, float64] of particle i's wall contacts (radius ri > 0, the true one), cut as it left
        the domain: wall_contact_energy of each candidate, the normal spring's on active walls only."""
        e = wp.float64(0.0)
        for c in range(wstart[i], wstart[i + 1]):
            code = cw[c]
            e += wall_contact_energy(
                c, code, ri, xi, vi, dt, active[code] != 0, whist, wrhist, w_kn, w_kt, w_mur, seg_a, seg_b, pl_p,
                pl_n, rc_c, rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a, cy_r, n_seg, n_pl, n_rc, n_hp, t_now, w_vel,
                w_amp, w_om,
            )
        return e

    # ------------------------------------------------------------------ packed accumulator records
    # (with the contact books the record holds f and tq alone: i's side of fd, fdt is stored by its own thread)
    lay, _ = acc_layout(dim, energy and not cbooks, friction)
    o_f, o_fd, o_fdt, o_tq = (lay[name][0] if name in lay else -1 for name in ("f", "fd", "fdt", "tq"))
    groups = packed // 4
    rec_t = wp.types.vector(max(packed, 4), wp.float32)

    @wp.func
    def rec_read(acc: wp.array(dtype=wp.vec4f), i: int):
        """Particle i's packed record (``packed`` floats, :func:`acc_layout`) by 128-bit loads on CUDA, one per 4
        floats (:data:`VEC_LDST`; Warp's own vec4f access makes four 32-bit ones): force, dissipative normal and
        tangential forces, torque (zero where the layout has no field)."""
        rec = rec_t()
        for g in range(wp.static(groups)):
            a4 = acc[wp.static(groups) * i + g]
            for q in range(4):
                rec[4 * g + q] = a4[q]
        f = vec()
        fd = vec()
        fdt = vec()
        t = zero_spin()
        for q in range(wp.static(dim)):
            f[q] = rec[wp.static(o_f) + q]
        if wp.static(o_fd >= 0):
            for q in range(wp.static(dim)):
                fd[q] = rec[wp.static(o_fd) + q]
        if wp.static(o_fdt >= 0):
            for q in range(wp.static(dim)):
                fdt[q] = rec[wp.static(o_fdt) + q]
        if wp.static(o_tq >= 0):
            if wp.static(dim == 2):
                t = rec[wp.static(o_tq)]
            else:
                for q in range(3):
                    t[q] = rec[wp.static(o_tq) + q]
        return f, fd, fdt, t

    @wp.func
    def rec_zero(acc: wp.array(dtype=wp.vec4f), i: int):
        """Zero particle i's packed record by 128-bit stores on CUDA (:data:`VEC_LDST`)."""
        for g in range(wp.static(groups)):
            acc[wp.static(groups) * i + g] = wp.vec4f()

    lane_fns: dict = {}

    def lane_funcs() -> dict:
        """The lane pass's kernels and funcs (force_pass "lanes", :mod:`warpdem.engine.lanes`: float32), made on
        first use."""
        if not lane_fns:
            from warpdem.engine import lanes as lane_mod

            if feat.precision != "float32":
                raise ValueError("the lane pass is float32")
            if energy and not ib:
                raise ValueError("the lane pass's energy books are those booked in integrate (change 64)")
            lane_fns.update(lane_mod.make_lane_kernels(
                friction, damped, tdamp, feat.clip_normal, per[:dim], energy=energy, cut_energy=pair_cut_energy,
                min_image=min_image, gone_radius=GONE_RADIUS, dim=dim, sorted_rows=feat.list_sort > 0))
        return lane_fns

    # the lane records written by integrate (change 108), the lane pass's own packing of a row
    lane_pack = feat.lane_pack
    lane_pack_row = lane_funcs()["pack_row"] if lane_pack else None

    # ------------------------------------------------------------------ integration
    @wp.func
    def book_add(book: wp.array(dtype=wp.float64), i: int, e: wp.float64):
        """Add e [J] to particle i's energy book: a fire-and-forget reduction (RED on CUDA, a plain add on the
        CPU). Every caller is its launch's only writer of book[i], so the sum is deterministic, as the
        load-add-store's was; but no load waits at the end of the thread (docs/performance.md, change 51:
        that load was one more memory round trip of every thread of the latency-bound passes)."""
        red_add_f64(book, i, e)

    def integrate(
        n: int,
        i0: int,
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=spin_t),
        inv_m: wp.array(dtype=scalar),
        inv_i: wp.array(dtype=scalar),
        dead: wp.array(dtype=wp.int32),
        rad: wp.array(dtype=scalar),
        x_ref: wp.array(dtype=vec),
        pid: wp.array(dtype=wp.int32),
        gravity: vec,
        dt: scalar,
        lo: vec,
        hi: vec,
        half_skin_sq: scalar,
        flags: wp.array(dtype=wp.int32),
        step_dev: wp.array(dtype=wp.int32),
        g_axis: int,
        g_level: scalar,
        g_lo: vec,
        g_hi: vec,
        g_c: vec,
        g_r2: scalar,
        ev_pid: wp.array(dtype=wp.int32),
        ev_step: wp.array(dtype=wp.int32),
        ev_count: wp.array(dtype=wp.int32),
        ev_blk: int,
        ev_seg: int,
        fd: wp.array(dtype=vec),
        fdt: wp.array(dtype=vec),
        tdt: wp.array(dtype=spin_t),
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=spin_t),
        alpha: scalar,
        ap: wp.array(dtype=vec),
        n_dev: wp.array(dtype=wp.int32),
        # the packed accumulator records (``packed``: f, fd, fdt, tq are views of them, read and zeroed here whole)
        acc: wp.array(dtype=wp.vec4f),
        # a deferred-sync step whose force pass counts it (the fused tick, see make_forces): a rebuild forced every
        # ``every`` steps (forced_rebuild) is flagged here, by row 0; 0 elsewhere (tick / tick_stop flag it)
        every: int,
        # nonzero: a particle that leaves the domain also flags a rebuild, which removes it at the next step (the
        # behaviour before change 80; a measurement knob, Simulation's WARPDEM_REMOVE_AT_ONCE)
        remove_now: int,
        # the displacement bound (``disp_bound``, change 97): its slots (a warp's rows' bound on CUDA, a row's on the
        # CPU: disp_load) and the bound above which a row tests its displacement: (1 - 1e-5) skin/2 [m]
        dslots: wp.array(dtype=wp.uint32),
        disp_thr: wp.float32,
        # the lane pass's records of the rows (``lane_pack``, change 108: written last, from the state the step
        # leaves, as its packing pass would; empty otherwise)
        rec_a: wp.array(dtype=vec8f),
        rec_b: wp.array(dtype=vec8f),
        rec_c: wp.array(dtype=vec8f),
    ):
        """Leapfrog (velocity Verlet with fused kicks): v_{n+1/2} = v_{n-1/2} + dt a_n,
        x_{n+1} = x_n + dt v_{n+1/2}; second order in dt. With damping it also writes the
        dashpots' velocity estimate vd = v~_{n+1} (and wd for the spin when the tangential
        dashpot is on; error O(dt^2), see laws). Zeroes f (and torque) for the next
        force pass, flags a rebuild when a particle moved more than skin/2 since the last
        one (with the full pair list nothing is zeroed: the full pass stores each row's sums).
        A particle that leaves the domain along a non-periodic axis is marked for removal (dead,
        flags[1]) and taken out of every contact: it stays, frozen, until the next rebuild removes it
        and forces no rebuild of its own (:meth:`Simulation.advance` removes it at the latest at the
        advance's last step; issue 8, change 80). With the energy books its radius is negated for one
        force pass, which books the contacts it cut (dead = 1, cut_pair; their energy comes back here
        in f[0] and goes into the damping book), and then set to :data:`GONE_RADIUS` (dead = 2);
        without them it gets GONE_RADIUS at once.
        Energy books: the leapfrog's kinetic energy changes by F_n . (v_{n-1/2} + v_{n+1/2}) dt/2,
        so the force pass books the dissipative forces' work with v_{n-1/2} dt/2 and this
        kernel adds the other half with v_{n+1/2} (fd, fdt: the dissipative normal and tangential
        forces on the particle, accumulated by the force pass; their torque is the contact torque
        tq itself, as every torque a contact exerts is dissipative; tdt holds it only with the
        contact books, i's own side).
        With ``local_damping`` Cundall's local damping (coefficient ``alpha``, laws) adds
        -alpha |F| sign(v_{n-1/2}) per component to the unbalanced force F = f + m g (and the
        same for the moment), its work over the step booked whole here into the damping book:
        -F_d . (v_{n-1/2} + v_{n+1/2}) dt/2 (the synchronised velocities of the diagnostics do
        not carry its half kick either, so the balance closes at every step)."""
        i = wp.tid() + i0  # rows i0 .. n-1 (a block of the CPU threads; i0 = 0 otherwise)
        # n_dev[0]: the live count on the device (a captured block launches over the capacity). A removed particle's
        # thread does not return: the books' warp sums (warp_book) take every row below the live count
        if i >= n or i >= n_dev[0]:
            return
        if every > 0:
            if i == 0:
                if forced_rebuild(step_dev[0] + 1, every):  # (the step being taken: the force pass counts it)
                    flags[0] = 1
        b_damp = wp.float64(0.0)  # this step's damping and friction book terms of particle i [J]
        b_fric = wp.float64(0.0)
        if dead[i] == 0:
            # the accumulators (packed: the whole record here, in 128-bit loads, rec_read; change 55. Separate
            # arrays: each where it is used, as before change 55)
            tq_i = zero_spin()
            fd_i = vec()
            fdt_i = vec()
            if wp.static(packed > 0):
                f_i, fd_i, fdt_i, tq_i = rec_read(acc, i)
            else:
                f_i = f[i]
            v_o = v[i]  # v_{n-1/2}
            im = inv_m[i]  # 1/m [1/kg]
            vi = v_o + dt * (f_i * im + gravity)
            de = wp.float64(0.0)  # this step's damping book terms of particle i [J] (energy), added once, at the end
            if wp.static(local):
                fl = laws.local_damping_force(f_i + gravity / im, v_o, alpha)
                vi = vi + dt * im * fl
                if wp.static(energy):
                    de = de - wp.float64(scalar(0.5) * dt * wp.dot(fl, v_o + vi))
            x_old = x[i]
            xi = x_old + dt * vi
            if wp.static(damped):
                if wp.static(local):
                    a_n = (f_i + fl) * im + gravity
                else:
                    a_n = f_i * im + gravity
                if wp.static(dashpot3):  # v~_{n+1} = v_{n+1/2} + dt/2 a_n + 3/8 dt (a_n - a_{n-1}) (laws)
                    vd[i] = vi + scalar(0.5) * dt * a_n + scalar(0.375) * dt * (a_n - ap[i])
                    ap[i] = a_n
                else:
                    vd[i] = vi + scalar(0.5) * dt * a_n  # v~_{n+1} = v_{n+1/2} + dt/2 a_n
            v[i] = vi
            x[i] = xi
            # the next scatter pass adds to f, fd, fdt and tq: zeroed here, late, after the loads (the compiler
            # may not move a load above a store to an array it cannot tell apart: with the zeroing stores moved
            # ahead of the loads, session 17, the bench's 2D step at 1e6 ran 30 % slower on an H100). The full
            # pass stores every row's sums, so with the full list nothing is zeroed. Packed: the whole record
            # by 128-bit stores (the strided views' 8- and 4-byte stores wrote each sector in parts)
            if wp.static(packed > 0):
                rec_zero(acc, i)
            elif wp.static(zero_sep):
                f[i] = vec()
            if wp.static(friction):
                if wp.static(packed == 0):
                    tq_i = tq[i]
                w_o = w[i]
                ii = inv_i[i]  # 1/I [1/(kg m^2)]
                wi = w_o + dt * ii * tq_i
                if wp.static(local):
                    tl = laws.local_damping_torque(tq_i, w_o, alpha)
                    wi = wi + dt * ii * tl
                    if wp.static(energy):
                        de = de - wp.float64(scalar(0.5) * dt * spin_dot(tl, w_o + wi))
                if wp.static(tdamp):
                    if wp.static(local):
                        wd[i] = wi + scalar(0.5) * dt * ii * (tq_i + tl)
                    else:
                        wd[i] = wi + scalar(0.5) * dt * ii * tq_i
                w[i] = wi
                if wp.static(zero_sep):
                    tq[i] = zero_spin()
                if wp.static(energy):
                    # every torque a contact exerts is dissipative (the tangential force's moment, rolling
                    # resistance), so the books' torque is the contact torque tq itself; only the contact
                    # books keep i's own side apart (the partner's comes from the per-contact records)
                    tb = tq_i
                    if wp.static(cbooks):
                        tb = tdt[i]
                        tdt[i] = zero_spin()
                    if wp.static(packed == 0 or cbooks):  # (the contact books: i's side, an array of its own)
                        fdt_i = fdt[i]
                    if wp.static(ib):  # both halves: v_{n-1/2} + v_{n+1/2}
                        b_fric = -wp.float64(scalar(0.5) * dt * (wp.dot(fdt_i, v_o + vi) + spin_dot(tb, w_o + wi)))
                    else:
                        b_fric = -wp.float64(scalar(0.5) * dt * (wp.dot(fdt_i, vi) + spin_dot(tb, wi)))
                    if wp.static(zero_sep):
                        fdt[i] = vec()
            if wp.static(energy):
                if wp.static(packed == 0 or cbooks):
                    fd_i = fd[i]
                if wp.static(ib):
                    b_damp = de - wp.float64(scalar(0.5) * dt * wp.dot(fd_i, v_o + vi))
                else:
                    b_damp = de - wp.float64(scalar(0.5) * dt * wp.dot(fd_i, vi))
                if wp.static(zero_sep):
                    fd[i] = vec()
            out = int(0)
            if wp.static(not per[0]):
                if xi[0] < lo[0] or xi[0] > hi[0]:
                    out = int(1)
            if wp.static(not per[1]):
                if xi[1] < lo[1] or xi[1] > hi[1]:
                    out = int(1)
            if wp.static(dim == 3 and not per[2]):
                if xi[2] < lo[2] or xi[2] > hi[2]:
                    out = int(1)
            if out != 0:  # removed at the next rebuild; until then frozen and out of every contact
                dead[i] = 1
                if wp.static(energy):
                    rad[i] = -rad[i]  # (for the next force pass, which books the cut contacts' energy: cut_pair)
                else:
                    rad[i] = scalar(GONE_RADIUS)
                flags[1] = 1
                if remove_now != 0:
                    flags[0] = 1
            if wp.static(disp_bound):
                # (change 97) |x_{n+1} - x_ref| <= B + |x_{n+1} - x_n|, B the slot's bound on its rows' displacements
                # since the last rebuild up to x_n (a warp's rows on CUDA: one 4-byte load a warp; the row's own on
                # the CPU). A lane that reads the slot after another lane's note this step gets a larger B, still a
                # bound. The sum is inflated by 1e-6 so that float rounding cannot make it smaller than the true one.
                # Only a row whose bound passes (1 - 1e-5) skin/2 reads x_ref for the test, the same test as without
                # the bound: the same rebuild steps, to the bit, and no 8-byte load a row a step otherwise (the load
                # alone: 1.8 % of the 2D 1e6 step on an H100, session 43)
                dx = xi - x_old
                ub = (disp_load(dslots, i) + wp.float32(wp.sqrt(wp.dot(dx, dx)))) * wp.float32(1.000001)
                if ub > disp_thr:
                    d = xi - x_ref[i]
                    if wp.dot(d, d) > half_skin_sq:
                        flags[0] = 1
                if wp.static(two_phase):  # (held back in the counting phase: see two_phase)
                    wp.atomic_max(dslots, disp_slot(i), bound_bits(ub))
                else:
                    disp_note(dslots, i, ub)
            else:
                d = xi - x_ref[i]
                if wp.dot(d, d) > half_skin_sq:
                    flags[0] = 1
            if wp.static(gauge):
                if x_old[g_axis] >= g_level and xi[g_axis] < g_level:
                    inside = int(1)
                    q2 = scalar(0.0)
                    for a in range(wp.static(dim)):
                        if a != g_axis:
                            if xi[a] < g_lo[a] or xi[a] > g_hi[a]:
                                inside = int(0)
                            q2 += (xi[a] - g_c[a]) * (xi[a] - g_c[a])
                    if g_r2 >= scalar(0.0) and q2 > g_r2:
                        inside = int(0)
                    if inside != 0:  # block ev_blk's segment of ev_seg slots (one block unless threaded)
                        slot = wp.atomic_add(ev_count, ev_blk, 1)
                        if slot < ev_seg:
                            ev_pid[ev_blk * ev_seg + slot] = pid[i]
                            # the step being taken (tick counts it next)
                            ev_step[ev_blk * ev_seg + slot] = step_dev[0] + 1
        elif dead[i] == 1:
            # left at the last step: the force pass since has put its cut contacts' elastic energy into the
            # particle's force accumulator, f[0] (pair_cut_energy, wall_cut_energy), booked here into the damping
            # book; from now on the particle is out of every contact (GONE_RADIUS) until a rebuild removes it
            if wp.static(energy):
                if wp.static(packed > 0):
                    f_c, fd_c, fdt_c, tq_c = rec_read(acc, i)
                    b_damp = wp.float64(f_c[0])
                else:
                    b_damp = wp.float64(f[i][0])
                if wp.static(packed > 0):
                    rec_zero(acc, i)
                elif wp.static(zero_sep):
                    f[i] = vec()
            dead[i] = 2
            rad[i] = scalar(GONE_RADIUS)
        if wp.static(energy):  # (after the body: every row below the live count reaches these, see warp_book)
            if wp.static(two_phase):  # (each row its own entry, by a store Warp holds back in the counting phase)
                e_damp[i] = e_damp[i] + b_damp
                if wp.static(friction):
                    e_fric[i] = e_fric[i] + b_fric
            else:
                warp_book(e_damp, i, wp.min(n, n_dev[0]), b_damp)
                if wp.static(friction):
                    warp_book(e_fric, i, wp.min(n, n_dev[0]), b_fric)
        if wp.static(lane_pack):  # (every row below the live count, its radius as left above: the packing pass's)
            lane_pack_row(i, x, v, w, rad, inv_m, vd, wd, rec_a, rec_b, rec_c)

    @wp.func
    def forced_rebuild(step: int, every: int) -> bool:
        """A rebuild forced at a fixed interval: the step just taken (the step count after it:
        1, 2, ...) is a multiple of ``every`` (0: never). On top of the displacement test, as LAMMPS's
        ``neigh_modify every K check no``; the bench uses it to stand for a flowing hopper's rebuilds."""
        if every > 0:
            return step % every == 0
        return False

    def tick(
        step_dev: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32), go: wp.array(dtype=wp.int32),
        every: int,
    ):
        """After ``integrate``: count the step on the device and, when the step needs a
        neighbour rebuild (the displacement test, or ``every`` > 0 and the step a multiple of
        it: :func:`forced_rebuild`), clear ``go`` so a captured block of steps skips the rest
        (the host rebuilds and runs that step's force pass)."""
        step_dev[0] = step_dev[0] + 1
        if forced_rebuild(step_dev[0], every):
            flags[0] = 1
        if flags[0] != 0:
            go[0] = 0

    def tick_stop(
        step_dev: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32), n_dev: wp.array(dtype=wp.int32),
        every: int,
    ):
        """After ``integrate`` in a deferred-sync block: count the step on the device and, when it
        needs a neighbour rebuild (as in ``tick``), set the live count to 0 so that the step's
        force pass and the rest of the block do nothing (the host rebuilds, restoring the count,
        and runs that step's force pass)."""
        if n_dev[0] == 0:
            return  # stopped earlier in this block: the step is not taken
        step_dev[0] = step_dev[0] + 1
        if forced_rebuild(step_dev[0], every):
            flags[0] = 1
        if flags[0] != 0:
            n_dev[0] = 0

    def kick(
        n: int,
        v: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=spin_t),
        inv_m: wp.array(dtype=scalar),
        inv_i: wp.array(dtype=scalar),
        gravity: vec,
        h: scalar,
    ):
        """v += h a (used once with h = -dt/2 to turn v_0 into the leapfrog's v_{-1/2})."""
        i = wp.tid()
        if i >= n:
            return
        v[i] = v[i] + h * (f[i] * inv_m[i] + gravity)
        if wp.static(friction):
            w[i] = w[i] + h * inv_i[i] * tq[i]

    def wrap_periodic(n: int, x: wp.array(dtype=vec), x_ref: wp.array(dtype=vec), lo: vec, box: vec):
        """Wrap positions into [lo, lo + box) along periodic axes (and shift x_ref along)."""
        i = wp.tid()
        if i >= n:
            return
        wrap_row(i, x, x_ref, lo, box)

    # ------------------------------------------------------------------ neighbour grid
    @wp.func
    def sort_key(x: wp.array(dtype=vec), dead: wp.array(dtype=wp.int32), i: int, live: int, lo: vec, inv_cell: vec,
                 dims: wp.vec3i) -> int:
        """Row i's cell sort key: its linear cell index, or n_cells (sorted last, in row order) for a removed row
        or a free one (i >= ``live``: a captured rebuild launches over the capacity)."""
        if dead[i] == 0 and i < live:
            c = cell_of(x[i], lo, inv_cell, dims)
            return c[0] + dims[0] * (c[1] + dims[1] * c[2])
        return dims[0] * dims[1] * dims[2]

    def cell_keys(
        n: int,
        x: wp.array(dtype=vec),
        dead: wp.array(dtype=wp.int32),
        lo: vec,
        inv_cell: vec,
        dims: wp.vec3i,
        keys: wp.array(dtype=wp.int32),
        vals: wp.array(dtype=wp.int32),
        rows: wp.array(dtype=wp.int32),
    ):
        """Sort key = linear cell index; removed particles and the rows from ``rows[0]`` on (free
        rows: a captured rebuild launches over the capacity) get n_cells, sorted last in row order."""
        i = wp.tid()
        if i >= n:
            return
        keys[i] = sort_key(x, dead, i, rows[0], lo, inv_cell, dims)
        vals[i] = i

    @wp.func
    def row_check(i: int, xi: vec, vi: vec, vmax2: scalar, out: wp.array(dtype=wp.int32)):
        """``first_nonfinite``'s test of row i: out[0] = min(out[0], i) for a NaN or infinite position or
        velocity, else out[1] = min(out[1], i) for a speed over sqrt(vmax2)."""
        # 0 x a is 0 for every finite a and NaN for an infinite or NaN one, so the sum of the zeroed components is 0
        # exactly when all are finite (no overflow, unlike the components' own sum); four isfinite calls a row were
        # 11 ns of this kernel's 13 ns a row on one CPU core (session 32)
        z = scalar(0.0)
        for a in range(wp.static(dim)):
            z += scalar(0.0) * xi[a] + scalar(0.0) * vi[a]
        if not (z == scalar(0.0)):
            wp.atomic_min(out, 0, i)
        elif wp.dot(vi, vi) > vmax2:
            wp.atomic_min(out, 1, i)

    @wp.func
    def wrap_row(i: int, x: wp.array(dtype=vec), x_ref: wp.array(dtype=vec), lo: vec, box: vec) -> vec:
        """Row i's position wrapped into [lo, lo + box) along the periodic axes (x_ref shifted along), stored and
        returned."""
        xi = x[i]
        s = vec()
        if wp.static(per[0]):
            s[0] = -box[0] * wp.floor((xi[0] - lo[0]) / box[0])
        if wp.static(per[1]):
            s[1] = -box[1] * wp.floor((xi[1] - lo[1]) / box[1])
        if wp.static(dim == 3 and per[2]):
            s[2] = -box[2] * wp.floor((xi[2] - lo[2]) / box[2])
        xi = xi + s
        x[i] = xi
        x_ref[i] = x_ref[i] + s
        return xi

    def cell_keys_count(
        n: int,
        x: wp.array(dtype=vec),
        x_ref: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        box: vec,
        vmax2: scalar,
        bad: wp.array(dtype=wp.int32),
        dead: wp.array(dtype=wp.int32),
        lo: vec,
        inv_cell: vec,
        dims: wp.vec3i,
        keys: wp.array(dtype=wp.int32),
        rows: wp.array(dtype=wp.int32),
        n_cells: int,
        cnt: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
    ):
        """The counting sort's first pass (``Simulation.cell_sort == "count"``), with the two row passes
        before it (change 93: one read of x instead of three): row i wrapped along the periodic axes
        (``wrap_periodic``), checked (``first_nonfinite`` into ``bad``, rows below ``rows[0]``), then its key as
        ``cell_keys`` gives it, and either its place among its cell's rows (``rank``, from an integer
        atomic on the cell's count ``cnt[key]``: in no fixed order until ``cell_order``) or, for a
        removed or free row (key n_cells), the flag ``cnt[n_cells + i] = 1``. ``cnt`` (n_cells + rows
        + 1, zeroed) is then scanned: the live cells' offsets, then each removed row's place after the
        live rows, in row order (as the stable radix sort leaves them)."""
        i = wp.tid()
        if i >= n:
            return
        if wp.static(per[0] or per[1] or (dim == 3 and per[2])):
            wrap_row(i, x, x_ref, lo, box)
        if i < rows[0]:
            row_check(i, x[i], v[i], vmax2, bad)
        key = sort_key(x, dead, i, rows[0], lo, inv_cell, dims)
        keys[i] = key
        if key < n_cells:
            rank[i] = wp.atomic_add(cnt, key, 1)
        else:
            cnt[n_cells + i] = 1

    def cell_scatter(
        n: int,
        keys: wp.array(dtype=wp.int32),
        n_cells: int,
        off: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
        perm: wp.array(dtype=wp.int32),
        alive: wp.array(dtype=wp.int32),
    ):
        """The counting sort's scatter: row i goes to ``perm[off[key] + rank[i]]`` (a live row) or
        ``perm[off[n_cells + i]]`` (removed or free); ``off`` is the exclusive scan of
        ``cell_keys_count``'s counts. alive[0] = the live count (off[n_cells])."""
        i = wp.tid()
        if i >= n:
            return
        key = keys[i]
        if key < n_cells:
            perm[off[key] + rank[i]] = i
        else:
            perm[off[n_cells + i]] = i
        if i == 0:
            alive[0] = off[n_cells]

    def cell_order(n_cells: int, off: wp.array(dtype=wp.int32), perm: wp.array(dtype=wp.int32)):
        """The counting sort's last pass: cell c's rows perm[off[c] .. off[c + 1] - 1] put in ascending
        old row order (an insertion sort: a cell holds a few rows), so that the order does not depend on
        the atomics' and is the stable radix sort's, row for row."""
        c = wp.tid()
        if c >= n_cells:
            return
        s = off[c]
        e = off[c + 1]
        for a in range(s + 1, e):
            v = perm[a]
            b = a - 1
            while b >= s and perm[b] > v:
                perm[b + 1] = perm[b]
                b -= 1
            perm[b + 1] = v

    def cell_bounds(
        n: int,
        keys: wp.array(dtype=wp.int32),
        n_cells: int,
        cell_start: wp.array(dtype=wp.int32),
        cell_end: wp.array(dtype=wp.int32),
        alive: wp.array(dtype=wp.int32),
    ):
        """First/one-past-last sorted index of each occupied cell; alive[0] = live count."""
        k = wp.tid()
        if k >= n:
            return
        key = keys[k]
        if key >= n_cells:
            if k == 0 or keys[k - 1] < n_cells:
                alive[0] = k
            return
        if k == 0 or keys[k - 1] != key:
            cell_start[key] = k
        if k == n - 1 or keys[k + 1] != key:
            cell_end[key] = k + 1
            if k == n - 1:
                alive[0] = n

    srt = feat.list_sort  # (sliced ELL: rows per window ordered by count, 0 none; change 103)

    sort_bins = 32  # (sell_order's counts: 0 .. 30 apart, 31 and more together)
    bins_t = wp.types.vector(length=sort_bins, dtype=wp.int32)

    def sell_order(n: int, counts: wp.array(dtype=wp.int32), rows_of: wp.array(dtype=wp.int32)):
        """Sliced ELL with ``list_sort`` = S: the rows of window w (rows w S .. w S + S - 1 below n) in the order
        of their counts, largest first (counts of 31 and more as one), rows of one count in index order (a stable
        counting sort: a histogram, its prefix sums, the rows placed): rows_of[w S + q] = the q-th. A row past
        the live count has count 0 and a higher index than every live row, so the live rows of a window stay its
        first positions."""
        w = wp.tid()
        a = w * wp.static(max(srt, 1))
        b = wp.min(a + wp.static(max(srt, 1)), n)
        top = wp.static(sort_bins - 1)
        h = bins_t()
        for i in range(a, b):
            k = top - wp.min(counts[i], top)
            h[k] = h[k] + 1
        pos = bins_t()
        q = a
        for k in range(wp.static(sort_bins)):
            pos[k] = q
            q += h[k]
        for i in range(a, b):
            k = top - wp.min(counts[i], top)
            rows_of[pos[k]] = i
            pos[k] = pos[k] + 1

    def sell_widths(n: int, lanes_n: int, counts: wp.array(dtype=wp.int32), widths: wp.array(dtype=wp.int32),
                    pairs: wp.array(dtype=wp.int32), rows_of: wp.array(dtype=wp.int32)):
        """Sliced ELL: slice b (rows b L .. b L + L - 1; with ``list_sort`` the rows rows_of[b L + l]) gets
        L x its longest row's count slots; the pair total is summed into pairs[0] (integer atomics: exact)."""
        b = wp.tid()
        w = int(0)
        tot = int(0)
        for r in range(lanes_n):
            i = b * lanes_n + r
            if i < n:
                if wp.static(srt > 0):
                    i = rows_of[i]
                w = wp.max(w, counts[i])
                tot += counts[i]
        widths[b] = lanes_n * w
        wp.atomic_add(pairs, 0, tot)

    def sell_starts(n: int, lanes_n: int, slice_start: wp.array(dtype=wp.int32), start: wp.array(dtype=wp.int32),
                    rows_of: wp.array(dtype=wp.int32)):
        """Sliced ELL: start[i] = the first slot of row i (its slice's start + its lane; with ``list_sort`` row
        rows_of[q] takes position q's); start[n] = the slot total."""
        q = wp.tid()
        if q < n:
            i = q
            if wp.static(srt > 0):
                i = rows_of[q]
            start[i] = slice_start[q / lanes_n] + q % lanes_n
        if q == n:
            start[n] = slice_start[(n + lanes_n - 1) / lanes_n]

    def reorder(
        n: int,
        i0: int,
        perm: wp.array(dtype=wp.int32),
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        rad: wp.array(dtype=scalar),
        inv_m: wp.array(dtype=scalar),
        inv_i: wp.array(dtype=scalar),
        pid: wp.array(dtype=wp.int32),
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        x2: wp.array(dtype=vec),
        v2: wp.array(dtype=vec),
        w2: wp.array(dtype=spin_t),
        rad2: wp.array(dtype=scalar),
        inv_m2: wp.array(dtype=scalar),
        inv_i2: wp.array(dtype=scalar),
        pid2: wp.array(dtype=wp.int32),
        e_damp2: wp.array(dtype=wp.float64),
        e_fric2: wp.array(dtype=wp.float64),
        x_ref: wp.array(dtype=vec),
        dead: wp.array(dtype=wp.int32),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=spin_t),
        vd2: wp.array(dtype=vec),
        wd2: wp.array(dtype=spin_t),
        ap: wp.array(dtype=vec),
        ap2: wp.array(dtype=vec),
    ):
        """Gather every per-particle array into cell order (new k <- old perm[k]), rows i0 .. n-1 (a block of the
        CPU threads, each row written by its own thread only; i0 = 0 otherwise)."""
        k = wp.tid() + i0
        if k >= n:
            return
        o = perm[k]
        x2[k] = x[o]
        x_ref[k] = x[o]
        v2[k] = v[o]
        rad2[k] = rad[o]
        inv_m2[k] = inv_m[o]
        pid2[k] = pid[o]
        dead[k] = 0
        if wp.static(friction):
            w2[k] = w[o]
            inv_i2[k] = inv_i[o]
        if wp.static(energy):
            e_damp2[k] = e_damp[o]
            if wp.static(friction):
                e_fric2[k] = e_fric[o]
        if wp.static(damped):
            vd2[k] = vd[o]
            if wp.static(tdamp):
                wd2[k] = wd[o]
            if wp.static(dashpot3):
                ap2[k] = ap[o]

    @wp.func
    def put_pair(
        i: int,
        j: int,
        owned: bool,
        cnt: int,
        n_own: int,
        n_oth: int,
        o_end: int,
        base: int,
        oi: int,
        pj: wp.array(dtype=wp.int32),
        hist: wp.array(dtype=vec),
        perm: wp.array(dtype=wp.int32),
        old_start: wp.array(dtype=wp.int32),
        old_j: wp.array(dtype=wp.int32),
        old_hist: wp.array(dtype=vec),
        n_old: int,
        rhist: wp.array(dtype=spin_t),
        old_rhist: wp.array(dtype=spin_t),
        old_pcnt: wp.array(dtype=wp.int32),
        old_ocnt: wp.array(dtype=wp.int32),
        pfirst: wp.array(dtype=wp.int32),
    ):
        """Write pair (i, j), the cnt-th of row i (n_own owned and n_oth other ones before it), into
        its slot of the new list (fill mode of :func:`pair_search`), its springs carried over from
        the old list; the row's first slot's partner also into pfirst[i] (where the force passes read
        it: no wait on start[i] before the first partner's index, docs/performance.md, change 54)."""
        kslot = cnt
        if wp.static(full):
            if owned:
                kslot = n_own
            else:
                kslot = o_end + n_oth
        slot = base + wp.static(lanes) * kslot
        if slot < pj.shape[0]:
            pj[slot] = j
            if wp.static(first):
                if kslot == 0:
                    pfirst[i] = j
            if wp.static(friction):
                h = vec()
                if wp.static(epsd):
                    rh = zero_spin()
                oj = perm[j]
                # old rows exist only for particles of the old list
                # (added particles have indices >= n_old and no history)
                if oi < n_old and oj < n_old:
                    found = int(0)
                    for kq in range(row_len(old_start, old_pcnt, oi)):
                        q = old_start[oi] + wp.static(lanes) * kq
                        if old_j[q] == oj:
                            # half list: i owned it; full list: i's copy, in the
                            # orientation of the old owner (negated if that changed)
                            sgn = scalar(1.0)
                            if wp.static(full):
                                if (kq < old_ocnt[oi]) != owned:
                                    sgn = scalar(-1.0)
                            h = sgn * old_hist[q]
                            if wp.static(epsd):
                                rh = sgn * old_rhist[q]
                            found = int(1)
                            if wp.static(rbreak):  # (a pair is at most once in a row)
                                break
                    if wp.static(not full):  # (a full list has the pair in both rows)
                        if found == 0:
                            for kq in range(row_len(old_start, old_pcnt, oj)):
                                q = old_start[oj] + wp.static(lanes) * kq
                                if old_j[q] == oi:
                                    h = -old_hist[q]
                                    if wp.static(epsd):
                                        rh = -old_rhist[q]
                                    if wp.static(rbreak):
                                        break
                hist[slot] = h
                if wp.static(epsd):
                    rhist[slot] = rh

    def make_pair_search(mode: int):
        """The pair search kernel: ``mode`` -1 both passes (the ``fill`` argument picks), 0 the count pass alone,
        1 the fill pass alone (change 100: the count pass without the fill's history lookup and writes, in fewer
        registers; the launch passes ``fill`` either way)."""

        def pair_search(
            n: int,
            i0: int,
            x: wp.array(dtype=vec),
            rad: wp.array(dtype=scalar),
            lo: vec,
            box: vec,
            inv_cell: vec,
            dims: wp.vec3i,
            skin: scalar,
            cell_start: wp.array(dtype=wp.int32),
            cell_end: wp.array(dtype=wp.int32),
            counts: wp.array(dtype=wp.int32),
            # fill mode only:
            start: wp.array(dtype=wp.int32),
            pj: wp.array(dtype=wp.int32),
            hist: wp.array(dtype=vec),
            perm: wp.array(dtype=wp.int32),
            old_start: wp.array(dtype=wp.int32),
            old_j: wp.array(dtype=wp.int32),
            old_hist: wp.array(dtype=vec),
            n_old: int,
            fill: int,
            # EPSD rolling springs (epsd): carried over like the tangential history
            rhist: wp.array(dtype=spin_t),
            old_rhist: wp.array(dtype=spin_t),
            # the live count on the device (rows beyond it hold particles removed at this rebuild)
            n_live: wp.array(dtype=wp.int32),
            # sliced ELL (lanes > 1): the row counts of the new list (written in fill mode) and of the old one
            pcnt: wp.array(dtype=wp.int32),
            old_pcnt: wp.array(dtype=wp.int32),
            # full list (``full``): the owned slots per row of the new list (written in count mode) and of the
            # old one, and the owned-pair total (added in count mode)
            ocnt: wp.array(dtype=wp.int32),
            old_ocnt: wp.array(dtype=wp.int32),
            own_total: wp.array(dtype=wp.int32),
            r_max: scalar,  # the largest radius [m] (a full list's row reaches its largest partners)
            # the count pass's partners per row (the first memo_w of each, at i memo_rs + k memo_cs): the
            # fill pass of a row that has no more reads them instead of searching the cells again
            memo: wp.array(dtype=wp.int32),
            memo_w: int,
            memo_rs: int,
            memo_cs: int,
            # set (nonzero) by ``guard_lists`` when a list outgrew its arrays: the fill pass writes nothing
            guard: wp.array(dtype=wp.int32),
            # (fill mode; every force pass but the gather one) per row the first slot's partner (put_pair)
            pfirst: wp.array(dtype=wp.int32),
            # the smallest radius of the scene [m] (a device value: reinjection may lower it without a new capture)
            r_min: wp.array(dtype=scalar),
            # nonzero (the CPU): the count pass of a half list writes the memo slot for every candidate and raises the
            # count by the distance test, so no branch depends on the test (change 79); 0 (CUDA): only the partners
            # are written, which keeps a warp's memo stores to the rows that have a partner
            count_every: int,
            # nonzero: cell c's rows are cell_start[c] .. cell_end[c] - 1 for every cell, empty ones included (the
            # counting sort's offsets), so a run of cells along x is one range of rows, and a row of the smallest
            # radius starts its ranges past itself (change 114); 0: cell by cell, every row of each cell read
            runs: int,
        ):
            """Count (fill == 0) or write (fill == 1) the pairs particle i owns within
            r_i + r_j + skin. The rows are in cell order, so every row of a cell before i's own (by
            linear cell index) is below i; the half list gives such a row j to i only if r_j < r_i. A
            row of the smallest radius (every row of a monodisperse scene) skips those cells: the same
            pairs in the same order, 4 of 9 cells (2D) or 13 of 27 (3D) not read (change 75).
            In fill mode the tangential history of a pair that existed before the rebuild is looked up
            in the old list (either owner) and carried over.
            Rows i0 .. n-1 (a block of the CPU threads; i0 = 0 otherwise) below n_live[0]: each row
            writes only its own count and slots.
            Full list (``full``): every partner within reach, the ones i owns in slots 0 .. ocnt[i]-1
            of its row and the others after them; each slot carries its own copy of the pair's springs
            in the owner's orientation, looked up in i's old row (negated when the ownership of the
            pair changed: equal radii reordered)."""
            # the pass: 0 count, 1 fill (``mode`` 0 or 1: compiled in, and the other pass's code left out, change 100)
            fl = fill
            if wp.static(mode == 0):
                fl = 0
            if wp.static(mode == 1):
                fl = 1
            i = wp.tid() + i0
            if i >= n:
                return
            if fl != 0 and guard[0] != 0:
                return
            if i >= n_live[0]:
                if wp.static(lanes > 1):
                    if fl != 0:  # a free row of a list built over the capacity is empty: the next rebuild's
                        pcnt[i] = 0  # fill, captured, looks rows up to the capacity in it (Simulation._tail_graph)
                return
            xi = x[i]
            ri = rad[i]
            c = cell_of(xi, lo, inv_cell, dims)
            below = int(-1)  # cells with a lower linear index hold no partner of i (the docstring); -1: none skipped
            if wp.static(not full):
                if ri <= r_min[0]:
                    below = c[0] + dims[0] * (c[1] + dims[1] * c[2])
            reach = scalar(2.0) * ri + skin  # (the half list: i owns only partners no larger than itself)
            if wp.static(full):
                reach = ri + r_max + skin
            kx = int(wp.ceil(reach * inv_cell[0]))
            ky = int(wp.ceil(reach * inv_cell[1]))
            kz = int(0)
            if wp.static(dim == 3):
                kz = int(wp.ceil(reach * inv_cell[2]))
            # along a periodic axis visit each cell once even when the grid is short
            nx = span(kx, dims[0], int(wp.static(per[0])))
            ny = span(ky, dims[1], int(wp.static(per[1])))
            nz = span(kz, dims[2], int(wp.static(per[2])))
            cnt = int(0)
            base = int(0)
            if fl != 0:
                base = start[i]
            n_own = int(0)  # full list: owned pairs seen so far; the partners' copies start at ocnt[i]
            n_oth = int(0)
            o_end = int(0)
            if wp.static(full):
                if fl != 0:
                    o_end = ocnt[i]
            oi = int(0)
            if wp.static(friction):
                if fl != 0:
                    oi = perm[i]
            if fl != 0:
                m = counts[i]
                if m <= memo_w:  # every partner of the row is in the memo, in the search's order: no search
                    nz = int(0)
                    for k in range(m):
                        j = memo[i * memo_rs + k * memo_cs]
                        rj = rad[j]
                        owned = not (rj > ri or (rj == ri and j < i))
                        put_pair(i, j, owned, cnt, n_own, n_oth, o_end, base, oi, pj, hist, perm, old_start, old_j,
                                 old_hist, n_old, rhist, old_rhist, old_pcnt, old_ocnt, pfirst)
                        cnt += 1
                        if wp.static(full):
                            if owned:
                                n_own += 1
                            else:
                                n_oth += 1
            # (change 114) along a non-periodic x the cells c0 - kx .. c0 + kx of a row of cells are consecutive, and
            # with ``runs`` so are their rows: one range a row of cells, the same candidates in the same order as
            # cell by cell (3 ranges a row in 2D instead of 9 cells, 9 in 3D instead of 27)
            one_run = int(0)
            if wp.static(not per[0]):
                if runs != 0:
                    one_run = int(1)
            n_runs = nx
            if one_run != 0:
                n_runs = int(1)
            for dz in range(-kz, -kz + nz):
                cz = wrap_cell(c[2] + dz, dims[2], int(wp.static(per[2])))
                if cz < 0:
                    continue
                for dy in range(-ky, -ky + ny):
                    cy = wrap_cell(c[1] + dy, dims[1], int(wp.static(per[1])))
                    if cy < 0:
                        continue
                    row0 = dims[0] * (cy + dims[1] * cz)  # the linear index of cell (0, cy, cz)
                    for q in range(n_runs):
                        s = int(0)
                        e = int(0)
                        if one_run != 0:
                            xa = wp.max(wp.max(c[0] - kx, 0), below - row0)  # (cells below i's own skipped)
                            xb = wp.min(c[0] + kx, dims[0] - 1)
                            if xa > xb:
                                continue
                            s = cell_start[row0 + xa]
                            e = cell_end[row0 + xb]
                        else:
                            cx = wrap_cell(c[0] - kx + q, dims[0], int(wp.static(per[0])))
                            if cx < 0:
                                continue
                            cell = cx + row0
                            if cell < below:
                                continue
                            s = cell_start[cell]
                            if s < 0:
                                continue
                            e = cell_end[cell]
                        if runs != 0 and below >= 0:  # (a row of the smallest radius owns no row below its own:
                            s = wp.max(s, i + 1)  # none read; with the runs, change 114)
                        for j in range(s, e):
                            if j == i:
                                continue
                            rj = rad[j]
                            owned = not (rj > ri or (rj == ri and j < i))
                            if wp.static(not full):
                                if not owned:
                                    continue
                            d = min_image(xi - x[j], box)
                            cut = ri + rj + skin
                            inside = wp.dot(d, d) < cut * cut
                            if wp.static(not full):
                                if fl == 0 and count_every != 0:  # (the slot past the row's last partner is never read)
                                    if cnt < memo_w:
                                        memo[i * memo_rs + cnt * memo_cs] = j
                                    cnt += wp.where(inside, 1, 0)
                                    continue
                            if inside:
                                if fl != 0:
                                    put_pair(i, j, owned, cnt, n_own, n_oth, o_end, base, oi, pj, hist, perm, old_start,
                                             old_j, old_hist, n_old, rhist, old_rhist, old_pcnt, old_ocnt, pfirst)
                                elif cnt < memo_w:
                                    memo[i * memo_rs + cnt * memo_cs] = j
                                cnt += 1
                                if wp.static(full):
                                    if owned:
                                        n_own += 1
                                    else:
                                        n_oth += 1
            if fl == 0:
                counts[i] = cnt
                if wp.static(full):
                    ocnt[i] = n_own
                    wp.atomic_add(own_total, 0, n_own)
            elif wp.static(lanes > 1):
                pcnt[i] = cnt

        return pair_search

    def make_wall_search(mode: int):
        """The wall search kernel: ``mode`` -1 both passes (the ``fill`` argument picks), 0 the count pass alone
        (``wall_count``), 1 the fill pass alone (change 100, as :func:`make_pair_search`)."""

        def wall_search(
            n: int,
            i0: int,
            x: wp.array(dtype=vec),
            rad: wp.array(dtype=scalar),
            skin: scalar,
            active: wp.array(dtype=wp.int32),
            n_walls: int,
            seg_a: wp.array(dtype=vec),
            seg_b: wp.array(dtype=vec),
            pl_p: wp.array(dtype=vec),
            pl_n: wp.array(dtype=vec),
            rc_c: wp.array(dtype=vec),
            rc_u: wp.array(dtype=vec),
            rc_v: wp.array(dtype=vec),
            hp_p: wp.array(dtype=vec),
            hp_n: wp.array(dtype=vec),
            hp_a: wp.array(dtype=scalar),
            cy_p: wp.array(dtype=vec),
            cy_a: wp.array(dtype=vec),
            cy_r: wp.array(dtype=scalar),
            n_seg: int,
            n_pl: int,
            n_rc: int,
            n_hp: int,
            counts: wp.array(dtype=wp.int32),
            start: wp.array(dtype=wp.int32),
            cw: wp.array(dtype=wp.int32),
            hist: wp.array(dtype=vec),
            perm: wp.array(dtype=wp.int32),
            old_start: wp.array(dtype=wp.int32),
            old_w: wp.array(dtype=wp.int32),
            old_hist: wp.array(dtype=vec),
            n_old: int,
            fill: int,
            # moving walls: motion per wall and the time of the positions [s]
            w_vel: wp.array(dtype=vec),
            w_amp: wp.array(dtype=vec),
            w_om: wp.array(dtype=scalar),
            t_now: scalar,
            # EPSD rolling springs (epsd)
            rhist: wp.array(dtype=spin_t),
            old_rhist: wp.array(dtype=spin_t),
            n_live: wp.array(dtype=wp.int32),
            guard: wp.array(dtype=wp.int32),  # (as in pair_search)
        ):
            """Count or write the active walls within skin of particle i (history carried over).
            A moving wall is tested in its own frame: the particle at x - u(t_now). Rows i0 .. n-1
            below the live count n_live[0]."""
            fl = fill  # the pass: 0 count, 1 fill (``mode`` 0 or 1: compiled in, as in make_pair_search)
            if wp.static(mode == 0):
                fl = 0
            if wp.static(mode == 1):
                fl = 1
            i = wp.tid() + i0
            if i >= n or i >= n_live[0]:
                return
            if fl != 0 and guard[0] != 0:
                return
            xi = x[i]
            ri = rad[i]
            cnt = int(0)
            base = int(0)
            if fl != 0:
                base = start[i]
                if start[i + 1] == base:  # no wall in reach (the count pass's finding, most rows): no search again
                    return
            for code in range(n_walls):
                if active[code] == 0:
                    continue
                xq = xi
                if wp.static(moving):
                    xq = xi - wall_disp(code, t_now, w_vel, w_amp, w_om)
                nrm, delta = wall_gap(
                    code, xq, ri, seg_a, seg_b, pl_p, pl_n, rc_c, rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a, cy_r,
                    n_seg, n_pl, n_rc, n_hp,
                )
                if delta > -skin:
                    if fl != 0:
                        slot = base + cnt
                        if slot < cw.shape[0]:
                            cw[slot] = code
                            if wp.static(friction):
                                h = vec()
                                if wp.static(epsd):
                                    rh = zero_spin()
                                oi = perm[i]
                                if oi < n_old:
                                    for q in range(old_start[oi], old_start[oi + 1]):
                                        if old_w[q] == code:
                                            h = old_hist[q]
                                            if wp.static(epsd):
                                                rh = old_rhist[q]
                                            if wp.static(rbreak):  # (a wall is at most once in a row; change 99)
                                                break
                                hist[slot] = h
                                if wp.static(epsd):
                                    rhist[slot] = rh
                    cnt += 1
            if fl == 0:
                counts[i] = cnt

        return wall_search

    # ------------------------------------------------------------------ reverse list (gather pass)
    def rev_count(
        n: int, start: wp.array(dtype=wp.int32), pj: wp.array(dtype=wp.int32), counts: wp.array(dtype=wp.int32),
        pcnt: wp.array(dtype=wp.int32),
    ):
        """counts[j] += the number of half-list pairs whose partner is j (integer atomics: exact)."""
        i = wp.tid()
        if i >= n:
            return
        for k in range(row_len(start, pcnt, i)):
            wp.atomic_add(counts, pj[start[i] + wp.static(lanes) * k], 1)

    def rev_fill(
        n: int,
        start: wp.array(dtype=wp.int32),
        pj: wp.array(dtype=wp.int32),
        rev_start: wp.array(dtype=wp.int32),
        cursor: wp.array(dtype=wp.int32),
        rev_c: wp.array(dtype=wp.int32),
        rev_o: wp.array(dtype=wp.int32),
        pcnt: wp.array(dtype=wp.int32),
    ):
        """Reverse CSR of the half list: row j holds the slots c (and their owners) whose partner
        is j, in whatever order the slot counter gives (``rev_sort`` fixes it)."""
        i = wp.tid()
        if i >= n:
            return
        for k in range(row_len(start, pcnt, i)):
            c = start[i] + wp.static(lanes) * k
            j = pj[c]
            q = rev_start[j] + wp.atomic_add(cursor, j, 1)
            rev_c[q] = c
            rev_o[q] = i

    def rev_sort(
        n: int, rev_start: wp.array(dtype=wp.int32), rev_c: wp.array(dtype=wp.int32), rev_o: wp.array(dtype=wp.int32)
    ):
        """Sort each reverse row by slot (insertion sort; rows are short): the same order, hence
        the same force sums, on every device and every run."""
        j = wp.tid()
        if j >= n:
            return
        a = rev_start[j]
        b = rev_start[j + 1]
        for q in range(a + 1, b):
            key = rev_c[q]
            own = rev_o[q]
            s = q - 1
            while s >= a:
                if rev_c[s] <= key:
                    break
                rev_c[s + 1] = rev_c[s]
                rev_o[s + 1] = rev_o[s]
                s -= 1
            rev_c[s + 1] = key
            rev_o[s + 1] = own

    @wp.func
    def pack_row(
        r: int,
        i: int,
        pid: wp.array(dtype=wp.int32),
        inv_m: wp.array(dtype=scalar),
        v: wp.array(dtype=vec),
        x: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        inv_i: wp.array(dtype=scalar),
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        out: wp.array2d(dtype=wp.float64),
    ):
        """Row i of the particle arrays into row r of a removed rows' float64 table: columns id, 1/m,
        v (dim), x (dim), then (spin) w (1 or 3) and 1/I, then (books) the damping and friction books.
        Exact conversions: the host books from it as from the arrays."""
        out[r, 0] = wp.float64(pid[i])
        out[r, 1] = wp.float64(inv_m[i])
        for q in range(wp.static(dim)):
            out[r, 2 + q] = wp.float64(v[i][q])
            out[r, 2 + dim + q] = wp.float64(x[i][q])
        col = 2 + 2 * dim
        if wp.static(friction):
            if wp.static(dim == 2):
                out[r, col] = wp.float64(w[i])
                col += 1
            else:
                for q in range(3):
                    out[r, col + q] = wp.float64(w[i][q])
                col += 3
            out[r, col] = wp.float64(inv_i[i])
            col += 1
        if wp.static(energy):
            out[r, col] = e_damp[i]
            if wp.static(friction):
                out[r, col + 1] = e_fric[i]
        return 0

    def pack_removed(
        a: int,
        b: int,
        pid: wp.array(dtype=wp.int32),
        inv_m: wp.array(dtype=scalar),
        v: wp.array(dtype=vec),
        x: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        inv_i: wp.array(dtype=scalar),
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        out: wp.array2d(dtype=wp.float64),
    ):
        """Rows a .. b-1 (the particles a rebuild removed) into one float64 table for one host
        read (:func:`pack_row`)."""
        r = wp.tid()
        i = a + r
        if i >= b:
            return
        pack_row(r, i, pid, inv_m, v, x, w, inv_i, e_damp, e_fric, out)

    def pack_rebuild(
        status: wp.array(dtype=wp.int32),
        guard: wp.array(dtype=wp.int32),
        pid: wp.array(dtype=wp.int32),
        inv_m: wp.array(dtype=scalar),
        v: wp.array(dtype=vec),
        x: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        inv_i: wp.array(dtype=scalar),
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        out: wp.array2d(dtype=wp.float64),
    ):
        """A deferred rebuild's read-back as one float64 table, packed on the device before the host
        knows what it holds (exact for int32): row 0 the rebuild's status (``guard_lists``: 7 values)
        and the guard, rows 1 .. the removed rows status[2] (the live count) .. status[6] - 1 (the rows
        in use) by :func:`pack_row`, the first ``out.shape[0] - 1`` of them (the host packs the rest
        itself when more were removed). Launched over ``out.shape[0]`` threads."""
        r = wp.tid()
        if r == 0:
            for k in range(7):
                out[0, k] = wp.float64(status[k])
            out[0, 7] = wp.float64(guard[0])
            return
        i = status[2] + r - 1
        if i >= status[6]:
            return
        pack_row(r, i, pid, inv_m, v, x, w, inv_i, e_damp, e_fric, out)

    def gather_records(
        n: int,
        n_dev: wp.array(dtype=wp.int32),
        rev_start: wp.array(dtype=wp.int32),
        rev_c: wp.array(dtype=wp.int32),
        rec_f: wp.array(dtype=vec),
        rec_t: wp.array(dtype=spin_t),
        rec_fd: wp.array(dtype=vec),
        rec_fdt: wp.array(dtype=vec),
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=spin_t),
        fd: wp.array(dtype=vec),
        fdt: wp.array(dtype=vec),
    ):
        """Records pass, second half: particle i adds what its partners' threads recorded for it
        (its reverse row: the half-list slots whose partner it is, in slot order, so the sum has
        a fixed order on every device) to the force, torque and (books) dissipative forces the
        owner pass stored. No float atomics; deterministic on CUDA."""
        i = wp.tid()
        if i >= n or i >= n_dev[0]:
            return
        sf = vec()
        st = zero_spin()
        sd = vec()
        sdt = vec()
        for k in range(rev_start[i], rev_start[i + 1]):
            c = rev_c[k]
            sf += rec_f[c]
            if wp.static(friction):
                st += rec_t[c]
            if wp.static(energy):
                sd += rec_fd[c]
                if wp.static(friction):
                    sdt += rec_fdt[c]
        f[i] = f[i] + sf
        if wp.static(friction):
            tq[i] = tq[i] + st
        if wp.static(energy):
            fd[i] = fd[i] + sd
            if wp.static(friction):
                fdt[i] = fdt[i] + sdt

    # ------------------------------------------------------------------ one pair (gather pass)
    @wp.func
    def packed_kin(j: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec)):
        """Position, radius, v_{n-1/2}, 1/m and (damping) the dashpot estimate v~ of particle j from the packed
        state's records [x, r, 1/m] and [v, v~] (change 89: x and v are views of them; kernels.load_xr)."""
        q = load_xr(x, j)
        if wp.static(damped):
            p = load_xr(v, j)
            return vec(q[0], q[1]), q[2], vec(p[0], p[1]), q[3], vec(p[2], p[3])
        return vec(q[0], q[1]), q[2], v[j], q[3], vec()

    @wp.func
    def partner_state(
        j: int,
        c: int,
        x: wp.array(dtype=vec),
        rad: wp.array(dtype=scalar),
        v: wp.array(dtype=vec),
        inv_m: wp.array(dtype=scalar),
        w: wp.array(dtype=spin_t),
        hist: wp.array(dtype=vec),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=spin_t),
    ):
        """What the scatter pass reads of partner j and of slot c: position, radius, v_{n-1/2}, 1/m, spin,
        the tangential spring (friction) and the dashpot estimates (damping; wd with the tangential dashpot);
        zeros for what the scene has not."""
        wj = zero_spin()
        hj = vec()
        if wp.static(friction):
            wj = w[j]
            hj = hist[c]
        vdj = vec()
        wdj = zero_spin()
        if wp.static(damped):
            if wp.static(not pstate):
                vdj = vd[j]
            if wp.static(tdamp):
                wdj = wd[j]
        if wp.static(pstate):  # position, radius and 1/m in one record; with damping v, v~ in another (change 89)
            xj, rj, vj, mj, vdj = packed_kin(j, x, v)
            return xj, rj, vj, mj, wj, hj, vdj, wdj
        return x[j], rad[j], v[j], inv_m[j], wj, hj, vdj, wdj

    @wp.func
    def pair_eval(
        o: int,
        p: int,
        c: int,
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        rad: wp.array(dtype=scalar),
        inv_m: wp.array(dtype=scalar),
        inv_i: wp.array(dtype=scalar),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=spin_t),
        box: vec,
        dt: scalar,
        kn: scalar,
        kt: scalar,
        zn: scalar,
        zt: scalar,
        mu: scalar,
        mur: scalar,
        eta_r: scalar,
        hist: wp.array(dtype=vec),
        rhist: wp.array(dtype=spin_t),
    ):
        """Pair (o, p) of half-list slot c from its owner o's point of view (the same geometry and
        law calls as the scatter pass; the gather pass calls this from both particles' threads, so
        the two sides are exact negatives). Returns: touching (1/0), the force on o, the torques
        on o and on p (also the books' torques), the dissipative normal force and the tangential
        force on o (books), the pair's damping and friction book terms [J], its elastic
        energy [J], overlap delta [m], F_n [N], normal n (p -> o), the new tangential history
        and the new EPSD rolling spring (written by the owner only); and for a contact cut because o or p left
        the domain at the last step (cut_pair) which of them takes its elastic energy into its force accumulator
        (1: o, 2: p; 0: not cut) and that energy [J] (pair_cut_energy)."""
        xi = x[o]
        vi = v[o]
        ri = rad[o]
        mi_inv = inv_m[o]
        wi = zero_spin()
        if wp.static(friction):
            wi = w[o]
        vdi = vec()
        wdi = zero_spin()
        if wp.static(damped):
            vdi = vd[o]
            if wp.static(tdamp):
                wdi = wd[o]
        j = p
        # all of p's state (and the spring) loaded here, at once: one memory round trip, not two (position and
        # radius, then the rest after the contact test; docs/performance.md, change 52)
        xj, rj, vj, mj_inv, wj, h_old, vdj, wdj = partner_state(j, c, x, rad, v, inv_m, w, hist, vd, wd)
        touch = int(0)
        force = vec()
        t_o = zero_spin()
        t_p = zero_spin()
        fdn = vec()
        ft = vec()
        ed = wp.float64(0.0)
        ef = wp.float64(0.0)
        e_el = scalar(0.0)
        delta = scalar(0.0)
        fn = scalar(0.0)
        nrm = vec()
        h = vec()
        rh = zero_spin()
        d = min_image(xi - xj, box)
        rsum = ri + rj
        dist2 = wp.dot(d, d)
        e_cut = scalar(0.0)
        cut = int(0)
        # (the radii: negative for a particle that left the domain, negated at the last step or GONE_RADIUS)
        if wp.min(ri, rj) < scalar(0.0) or dist2 >= rsum * rsum or dist2 == scalar(0.0):
            if wp.static(energy):
                if cut_pair(ri, rj):  # its elastic energy, for the accumulator of the one that left (o where both did)
                    cut = int(2)
                    if ri < scalar(0.0):
                        cut = int(1)
                    th_c = zero_spin()
                    if wp.static(epsd):
                        th_c = rhist[c]
                    e_cut = scalar(pair_cut_energy(h_old, th_c, kn, kt, mur, ri, rj, d, vi - vj, dt))
            if wp.static(friction and energy):
                if cut == 0:
                    ef += spring_release(h_old, kt, dist2, rsum, vi - vj, d, ri * rj / rsum, dt)
            if wp.static(epsd and energy):
                th0 = rhist[c]
                if dist2 > scalar(0.0) and cut == 0:
                    dr = wp.sqrt(dist2)
                    d_old = rsum - dr + wp.dot(vi - vj, d / dr) * dt  # the last step's overlap
                    kr0 = rolling_stiffness(kn, d_old, ri * rj / rsum, mur)
                    ef += wp.float64(scalar(0.5) * kr0 * spin_dot(th0, th0))
            if wp.static(damped):
                if cut == 0 and dist2 > scalar(0.0) and laws.window_possible(wp.sqrt(dist2), rsum, vdi - vdj, dt):
                    # overlap forming or just ended within the kick window: its dashpot share
                    dist = wp.sqrt(dist2)
                    nrm_w = d * (scalar(1.0) / dist)
                    m_eff = scalar(1.0) / (mi_inv + mj_inv)
                    if wp.static(hertz):
                        fw, ed_c = laws.hertz_window(
                            rsum - dist, wp.dot(vi - vj, nrm_w), wp.dot(vdi - vdj, nrm_w), kn, zn, m_eff,
                            ri * rj / rsum, dt,
                        )
                    else:
                        fw, ed_c = laws.linear_window(
                            rsum - dist, wp.dot(vi - vj, nrm_w), wp.dot(vdi - vdj, nrm_w), kn, zn, m_eff, dt
                        )
                    if fw != scalar(0.0):
                        force = fw * nrm_w
                        if wp.static(energy):
                            ed += ed_c
                            fdn = force
        else:
            touch = int(1)
            dist = wp.sqrt(dist2)
            nrm = d * (scalar(1.0) / dist)
            delta = rsum - dist
            m_eff = scalar(1.0) / (mi_inv + mj_inv)
            vrel = vi - vj
            ci = -(ri - scalar(0.5) * delta) * nrm
            cj = (rj - scalar(0.5) * delta) * nrm
            if wp.static(friction):
                vrel = vrel + laws.spin_velocity(wi, ci) - laws.spin_velocity(wj, cj)
            vrel_d = vrel
            if wp.static(damped):
                vrel_d = vdi - vdj
                if wp.static(tdamp):
                    vrel_d = vrel_d + laws.spin_velocity(wdi, ci) - laws.spin_velocity(wdj, cj)
            fn, ft_c, h_new, fnd, ed_c, ef_c, e_c = response(
                delta, nrm, vrel, vrel_d, h_old, kn, kt, zn, zt, mu, m_eff, ri * rj / rsum, dt
            )
            e_el = e_c
            force = fn * nrm
            if wp.static(energy):
                ed += ed_c
                fdn = fnd * nrm
            if wp.static(friction):
                h = h_new
                ft = ft_c
                mo = laws.moment(ci, ft_c)
                mp = laws.moment(cj, -ft_c)
                if wp.static(energy):
                    ef += ef_c
                force = force + ft_c
                t_o = mo
                t_p = mp
            if wp.static(rolling):
                # rolling resistance: torque on o, the opposite on p; work in the friction book
                w_rel = wi - wj
                mr = zero_spin()
                if wp.static(epsd):
                    r_eff = ri * rj / rsum
                    kr = rolling_stiffness(kn, delta, r_eff, mur)
                    # inertia of each body about the contact point, in series
                    i_c = scalar(1.0) / (scalar(1.0) / (scalar(1.0) / inv_i[o] + ri * ri / mi_inv)
                                         + scalar(1.0) / (scalar(1.0) / inv_i[j] + rj * rj / mj_inv))
                    th0 = rhist[c]
                    th = th0
                    if mur > scalar(0.0):
                        mr, th = laws.epsd_torque(
                            th0, w_rel, nrm, fn, mur, r_eff, kr, eta_r * scalar(2.0) * wp.sqrt(i_c * kr), dt
                        )
                    rh = th
                    e_el += scalar(0.5) * kr * spin_dot(th, th)
                    if wp.static(energy):
                        kr0 = rolling_stiffness(kn, delta + wp.dot(vrel, nrm) * dt, r_eff, mur)
                        ef += wp.float64(
                            -spin_dot(mr, w_rel) * scalar(0.5) * dt
                            - scalar(0.5) * (kr * spin_dot(th, th) - kr0 * spin_dot(th0, th0))
                        )
                else:
                    i_r = scalar(1.0) / (inv_i[o] + inv_i[j])
                    mr = laws.rolling_torque(w_rel, nrm, fn, mur, ri * rj / rsum, i_r, dt)
                    if wp.static(energy):
                        ef += wp.float64(-spin_dot(mr, w_rel) * scalar(0.5) * dt)
                t_o = t_o + mr
                t_p = t_p - mr
        return touch, force, t_o, t_p, fdn, ft, ed, ef, e_el, delta, fn, nrm, h, rh, cut, e_cut

    # ------------------------------------------------------------------ pair-parallel pass ("pairs")
    def pair_owner(n: int, start: wp.array(dtype=wp.int32), owner: wp.array(dtype=wp.int32)):
        """owner[c] = i for every slot c of row i of the half list (built at each rebuild)."""
        i = wp.tid()
        if i >= n:
            return
        for c in range(start[i], start[i + 1]):
            owner[c] = i

    def pair_forces(
        n_dev: wp.array(dtype=wp.int32),
        start: wp.array(dtype=wp.int32),
        owner: wp.array(dtype=wp.int32),
        pj: wp.array(dtype=wp.int32),
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        rad: wp.array(dtype=scalar),
        inv_m: wp.array(dtype=scalar),
        inv_i: wp.array(dtype=scalar),
        vd: wp.array(dtype=vec),
        wd: wp.array(dtype=spin_t),
        box: vec,
        dt: scalar,
        kn: scalar,
        kt: scalar,
        zn: scalar,
        zt: scalar,
        mu: scalar,
        mur: scalar,
        eta_r: scalar,
        hist: wp.array(dtype=vec),
        rhist: wp.array(dtype=spin_t),
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=spin_t),
        fd: wp.array(dtype=vec),
        fdt: wp.array(dtype=vec),
        tdt: wp.array(dtype=spin_t),
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        overlap_lim: scalar,
        overlap_row: wp.array(dtype=wp.int32),
    ):
        """One thread per half-list pair (slot c, owner o, partner p): the pair through
        :func:`pair_eval` (the scatter pass's law calls), its history written in place (only this
        thread touches slot c), forces, torques and the books' terms added to both particles with
        float atomics (the books' pair terms [J] to the owner's). Wall contacts and the output-step
        stores are the per-particle kernels' (``forces_walls``, ``forces_store``). More threads
        than the per-particle pass, each with one contact's independent loads, for the GPU.
        Launched over the list's capacity; the pair count start[n_dev[0]] is read on the device,
        so a captured graph stays valid when a rebuild changes it."""
        c = wp.tid()
        if c >= start[n_dev[0]]:
            return
        o = owner[c]
        p = pj[c]
        touch, force, t_o, t_p, fdn, ft, ed_c, ef_c, e_el, delta, fn, nrm, h, rh, cut, e_cut = pair_eval(
            o, p, c, x, v, w, rad, inv_m, inv_i, vd, wd, box, dt, kn, kt, zn, zt, mu, mur, eta_r, hist, rhist
        )
        if wp.static(energy):
            if cut != 0:  # a contact cut as o or p left: its energy into the accumulator of the one that did
                jc = vec()
                jc[0] = e_cut
                if cut == 1:
                    wp.atomic_add(f, o, jc)
                else:
                    wp.atomic_add(f, p, jc)
        if wp.static(friction):
            hist[c] = h
        if wp.static(epsd):
            rhist[c] = rh
        if touch != 0:
            if delta > overlap_lim * scalar(2.0) * wp.min(rad[o], rad[p]):
                overlap_row[0] = o + 1
        if touch != 0 or wp.dot(force, force) > scalar(0.0):
            wp.atomic_add(f, o, force)
            wp.atomic_sub(f, p, force)
            if wp.static(friction):
                wp.atomic_add(tq, o, t_o)
                wp.atomic_add(tq, p, t_p)
            if wp.static(energy):
                wp.atomic_add(fd, o, fdn)
                wp.atomic_sub(fd, p, fdn)
                if wp.static(friction):
                    wp.atomic_add(fdt, o, ft)
                    wp.atomic_sub(fdt, p, ft)
        if wp.static(energy):
            if ed_c != wp.float64(0.0):
                wp.atomic_add(e_damp, o, ed_c)
            if wp.static(friction):
                if ef_c != wp.float64(0.0):
                    wp.atomic_add(e_fric, o, ef_c)

    # ------------------------------------------------------------------ forces

    @wp.func
    def rec_of(f: vec, fd: vec, fdt: vec, t: spin_t):
        """Force f, dissipative forces fd, fdt and torque t as a packed record (the fields of :func:`acc_layout`)."""
        rec = rec_t()
        for q in range(wp.static(dim)):
            rec[wp.static(o_f) + q] = f[q]
        if wp.static(o_fd >= 0):
            for q in range(wp.static(dim)):
                rec[wp.static(o_fd) + q] = fd[q]
        if wp.static(o_fdt >= 0):
            for q in range(wp.static(dim)):
                rec[wp.static(o_fdt) + q] = fdt[q]
        if wp.static(o_tq >= 0):
            if wp.static(dim == 2):
                rec[wp.static(o_tq)] = t
            else:
                for q in range(3):
                    rec[wp.static(o_tq) + q] = t[q]
        return rec

    @wp.func
    def red_rec(acc: wp.array(dtype=wp.vec4f), i: int, f: vec, fd: vec, fdt: vec, t: spin_t):
        """Add force f, dissipative forces fd, fdt and torque t to particle i's packed accumulator record
        (``packed`` floats, the fields of :func:`acc_layout`) by 128-bit vector reductions, one per 4 floats."""
        rec = rec_of(f, fd, fdt, t)
        for g in range(wp.static(groups)):
            q = 4 * g
            red_add4(acc, wp.static(groups) * i + g, wp.vec4f(rec[q], rec[q + 1], rec[q + 2], rec[q + 3]))

    @wp.func
    def merge_rec(acc: wp.array(dtype=wp.vec4f), mode: int, i: int, j: int, limit: int, bits: int, rec: rec_t):
        """The warp hand-over of the packed scatter pass (``warp_merge``, change 88): mode 1 gives row i's pair
        terms ``rec`` to partner j, mode 2 adds row i's own sums ``rec`` and what it was handed (``bits``: the
        slots i filled in mode 1) to its record; see :func:`warp_merge2`. Returns the slot's bit (mode 1) or 0."""
        out = int(0)
        if wp.static(groups == 1):
            out = warp_merge1(acc, mode, i, j, limit, bits, wp.vec4f(rec[0], rec[1], rec[2], rec[3]))
        elif wp.static(groups == 2):
            out = warp_merge2(acc, mode, i, j, limit, bits, wp.vec4f(rec[0], rec[1], rec[2], rec[3]),
                              wp.vec4f(rec[4], rec[5], rec[6], rec[7]))
        else:
            out = warp_merge3(acc, mode, i, j, limit, bits, wp.vec4f(rec[0], rec[1], rec[2], rec[3]),
                              wp.vec4f(rec[4], rec[5], rec[6], rec[7]), wp.vec4f(rec[8], rec[9], rec[10], rec[11]))
        return out

    def make_forces(store: bool, gather: bool = False, walls_only: bool = False, records: bool = False,
                    full: bool = False):
        # the scatter pass on packed accumulators: a pair's partner terms and the owner's sums by vector reductions
        red4 = packed > 0 and not (gather or walls_only or records or full)
        wmerge = red4 and feat.warp_merge  # the partner terms of rows a few on in the warp handed over (change 88)
        # (Simulation launches only the scatter pass with them, and the walls-only pass after the lane pass's pairs:
        # its wall terms under ib are the scatter pass's)
        if ib and (gather or records or full or cbooks):
            raise ValueError("the books in integrate (change 64) need the scatter or the lane pass")
        def forces(
            n: int,
            i0: int,
            x: wp.array(dtype=vec),
            v: wp.array(dtype=vec),
            w: wp.array(dtype=spin_t),
            rad: wp.array(dtype=scalar),
            inv_m: wp.array(dtype=scalar),
            f: wp.array(dtype=vec),
            tq: wp.array(dtype=spin_t),
            box: vec,
            dt: scalar,
            kn: scalar,
            kt: scalar,
            zn: scalar,
            zt: scalar,
            mu: scalar,
            start: wp.array(dtype=wp.int32),
            pj: wp.array(dtype=wp.int32),
            hist: wp.array(dtype=vec),
            # walls
            wstart: wp.array(dtype=wp.int32),
            cw: wp.array(dtype=wp.int32),
            whist: wp.array(dtype=vec),
            active: wp.array(dtype=wp.int32),
            w_kn: wp.array(dtype=scalar),
            w_kt: wp.array(dtype=scalar),
            w_zn: wp.array(dtype=scalar),
            w_zt: wp.array(dtype=scalar),
            w_mu: wp.array(dtype=scalar),
            seg_a: wp.array(dtype=vec),
            seg_b: wp.array(dtype=vec),
            pl_p: wp.array(dtype=vec),
            pl_n: wp.array(dtype=vec),
            rc_c: wp.array(dtype=vec),
            rc_u: wp.array(dtype=vec),
            rc_v: wp.array(dtype=vec),
            hp_p: wp.array(dtype=vec),
            hp_n: wp.array(dtype=vec),
            hp_a: wp.array(dtype=scalar),
            cy_p: wp.array(dtype=vec),
            cy_a: wp.array(dtype=vec),
            cy_r: wp.array(dtype=scalar),
            n_seg: int,
            n_pl: int,
            n_rc: int,
            n_hp: int,
            # energy books (track_energy)
            e_damp: wp.array(dtype=wp.float64),
            e_fric: wp.array(dtype=wp.float64),
            # output-step stores (store variant)
            c_delta: wp.array(dtype=scalar),
            c_fn: wp.array(dtype=scalar),
            c_ft: wp.array(dtype=vec),
            c_nrm: wp.array(dtype=vec),
            cw_delta: wp.array(dtype=scalar),
            cw_fn: wp.array(dtype=scalar),
            cw_ft: wp.array(dtype=vec),
            cw_nrm: wp.array(dtype=vec),
            wall_force: wp.array(dtype=vec),
            pdiag: wp.array2d(dtype=wp.float64),
            # dissipative forces for the second half of the books (track_energy, see integrate)
            fd: wp.array(dtype=vec),
            fdt: wp.array(dtype=vec),
            tdt: wp.array(dtype=spin_t),
            # dashpot velocity estimates v~_{n+1} (damping; see laws)
            vd: wp.array(dtype=vec),
            wd: wp.array(dtype=spin_t),
            # rolling resistance (rolling): inverse inertia [1/(kg m^2)], pair and per-wall mu_r
            inv_i: wp.array(dtype=scalar),
            mur: scalar,
            w_mur: wp.array(dtype=scalar),
            # moving walls: motion per wall, the time of the positions [s], the wall-work book [J]
            w_vel: wp.array(dtype=vec),
            w_amp: wp.array(dtype=vec),
            w_om: wp.array(dtype=scalar),
            t_now: scalar,
            wall_work: wp.array(dtype=wp.float64),
            # rotating walls: angular velocity omega per wall [rad/s] (3D: a vector) and a point of its axis [m]
            w_rot: wp.array(dtype=spin_t),
            w_rax: wp.array(dtype=vec),
            # EPSD rolling springs per pair / wall contact [rad] and the rolling damping ratio
            rhist: wp.array(dtype=spin_t),
            wrhist: wp.array(dtype=spin_t),
            eta_r: scalar,
            # overlap guard: row + 1 of a particle whose overlap exceeds overlap_lim x the smaller
            # diameter (a plain write: rare, any such row will do)
            overlap_lim: scalar,
            overlap_row: wp.array(dtype=wp.int32),
            # gather pass (``gather``): the reverse CSR of the half list (per particle the slots c
            # whose partner it is, and their owners) and the histories' next buffers (the owner
            # writes there while the partner reads the current ones in the same launch)
            rev_start: wp.array(dtype=wp.int32),
            rev_c: wp.array(dtype=wp.int32),
            rev_o: wp.array(dtype=wp.int32),
            hist_out: wp.array(dtype=vec),
            rhist_out: wp.array(dtype=spin_t),
            # contact books (``contact_books``, scatter pass): per half-list slot the partner's share of the
            # dissipative normal force, the tangential force and the partner's dissipative torque (see book_flush)
            bk_f: wp.array(dtype=vec),
            bk_t: wp.array(dtype=vec),
            bk_q: wp.array(dtype=spin_t),
            # the live count on the device (a captured block launches over the capacity)
            n_dev: wp.array(dtype=wp.int32),
            # records pass (``records``): per half-list slot the partner's force, torque and (books) dissipative
            # forces, written once instead of added with float atomics; gather_records sums them per particle
            rec_f: wp.array(dtype=vec),
            rec_t: wp.array(dtype=spin_t),
            rec_fd: wp.array(dtype=vec),
            rec_fdt: wp.array(dtype=vec),
            # sliced ELL pair list (lanes > 1): the row counts
            pcnt: wp.array(dtype=wp.int32),
            # full pair list (``full``): the owned slots per row (the first ones)
            ocnt: wp.array(dtype=wp.int32),
            # the packed accumulator records (``packed``): f, fd, fdt and tq are strided views of them
            acc: wp.array(dtype=wp.vec4f),
            # per row the first slot's partner, pj[start[i]] (every pass but the gather one; written by put_pair)
            pfirst: wp.array(dtype=wp.int32),
            # the fused tick (``tick`` != 0: a deferred-sync step, integrate just ran): the rebuild flag and the
            # device's step counter, as tick_stop takes them; ``tick`` = 2: an advance's last step, queued
            # (Simulation._last_queued), which also stops when a particle left the domain (flags[1])
            flags: wp.array(dtype=wp.int32),
            step_dev: wp.array(dtype=wp.int32),
            tick: int,
            # (``wall_rows``, the walls-only pass: the rows that have wall candidates, one a thread; change 109;
            # empty otherwise)
            wrows: wp.array(dtype=wp.int32),
        ):
            """Contact forces of the pairs particle i owns and of its wall contacts.

            Pair (i, j): n from j to i, delta = r_i + r_j - |d|, branch vectors
            c_i = -(r_i - delta/2) n, c_j = (r_j - delta/2) n, m_eff = m_i m_j/(m_i + m_j).
            Wall: the wall is a rigid body of zero radius (m_eff = m_i).
            Dissipation books: normal -(F_n - kn delta) vn dt (dashpot work, and the
            spring energy lost when the force is clipped), tangential
            -F_t . v_t dt - d(kt |xi|^2 / 2) (sliding and tangential dashpot), with the work
            terms taken at the step-centred velocity: half here with v_{n-1/2}, half in the
            next ``integrate`` with v_{n+1/2} (fd, fdt carry the forces there, tq the torque: every
            torque a contact exerts is the moment of its tangential force or rolling resistance).
            With damping the dashpots see v~_{n+1} (vd, wd), and a contact whose overlap
            forms or ends within the kick window (|delta| < |vn| dt/2) gets the window's
            share of the dashpot, also on the non-overlapping side (``laws.linear_window``).
            Contact books (``contact_books``): the partner j's second half is not scattered to
            fd_j, fdt_j (4 float atomics per pair in 2D, 6 in 3D) but kept in the pair's slot
            (bk_f, bk_t, bk_q) and booked by the owner in the next pass, where v_j, w_j are the
            v_{n+1/2}, w_{n+1/2} integrate would have used (:func:`book_flush` at a rebuild):
            the same sum, in another order; fd, fdt, tdt then hold i's own side only (plain stores).
            """
            i = wp.tid() + i0  # rows i0 .. n-1 (a chunk of the CPU threads; i0 = 0 otherwise)
            if wp.static(walls_only and wall_rows):  # (launched over the rows with wall candidates alone, no tick)
                i = wrows[wp.tid()]
            if tick != 0:
                # tick_stop's work, here instead of a launch of its own (change 74): a step that integrate took
                # (the live count not 0) is counted, and when it flagged a rebuild the live count goes to 0 (the
                # host rebuilds and runs this pass). Every thread decides from the flag, which no thread changes
                # here; row 0 writes the counter, which no other thread reads, and the live count only where
                # every thread returns (one that reads the 0 returns too)
                # With ``tick`` = 2 a particle that left the domain stops the step too, and row 0 raises the rebuild
                # flag for it (the rebuild queued behind the step runs under that flag): no thread's decision changes,
                # as each takes flags[1] too
                if n_dev[0] == 0:
                    return
                stop = flags[0] != 0 or (tick == 2 and flags[1] != 0)
                if i == 0:
                    step_dev[0] = step_dev[0] + 1
                    if stop:
                        n_dev[0] = 0
                        if tick == 2:
                            flags[0] = 1
                if stop:
                    return
            lim = wp.min(n, n_dev[0])  # (rows below it reach the books' warp_book at the end: no return before)
            if i >= lim:
                return
            if wp.static(walls_only and has_walls):
                # (the walls-only pass after the pairs, on the CPU: a row without wall candidates adds nothing, and
                # warp_book is a plain add there; on CUDA every thread of a warp must reach it)
                if on_cpu() != 0 and wstart[i] == wstart[i + 1]:
                    return
            wmb = int(0)  # (wmerge: the hand-over slots this row filled, merge_rec)
            vdi = vec()  # (the dashpot estimate v~_{n+1}: damping)
            if wp.static(pstate):  # (change 89: one record; with damping v, v~ in another)
                xi, ri, vi, mi_inv, vdi = packed_kin(i, x, v)
            else:
                xi = x[i]
                ri = rad[i]
                mi_inv = inv_m[i]
                vi = v[i]
            wi = zero_spin()
            if wp.static(friction):
                wi = w[i]
            wdi = zero_spin()
            if wp.static(damped):
                if wp.static(not pstate):
                    vdi = vd[i]
                if wp.static(tdamp):
                    wdi = wd[i]
            fi = vec()
            ti = zero_spin()
            ed = wp.float64(0.0)
            ef = wp.float64(0.0)
            fdi = vec()
            fdti = vec()
            tdti = zero_spin()
            if wp.static(wwork):
                ww = wp.float64(0.0)  # wall work on this particle this step [J]
            el_i = wp.float64(0.0)  # store: this particle's share of the elastic energy, overlap, contacts
            ov_i = wp.float64(0.0)
            nc_i = wp.float64(0.0)
            if wp.static(gather or full):
                # every pair of i, owned (its half row) or not (gather: its reverse row; full: the
                # copies after its owned slots), through one call of pair_eval from the owner's
                # side: the two sides are exact negatives. The full list's copies of a pair's springs
                # see the same operands in both rows, so they stay equal; each row writes its own.
                n_own = int(0)
                r0 = int(0)
                n_all = int(0)
                if wp.static(full):
                    n_own = ocnt[i]
                    n_all = row_len(start, pcnt, i)
                else:
                    n_own = start[i + 1] - start[i]
                    r0 = rev_start[i]
                    n_all = n_own + rev_start[i + 1] - r0
                q_next = int(0)  # (full) the next slot's particle, loaded one pair ahead (change 53)
                if wp.static(full):
                    if n_all > 0:
                        q_next = pfirst[i]  # (= pj[start[i]], without the wait on start[i]: change 54)
                for k in range(n_all):
                    c = int(0)
                    o = i
                    p = i
                    if wp.static(full):
                        c = start[i] + wp.static(lanes) * k
                        q = q_next
                        if k + 1 < n_all:
                            q_next = pj[c + wp.static(lanes)]
                        if k < n_own:
                            p = q
                        else:
                            o = q
                    elif k < n_own:
                        c = start[i] + k
                        p = pj[c]
                    else:
                        c = rev_c[r0 + k - n_own]
                        o = rev_o[r0 + k - n_own]
                    touch, force, t_o, t_p, fdn, ft, ed_c, ef_c, e_el, delta, fn, nrm, h, rh, cut, e_cut = (
                        pair_eval(
                            o, p, c, x, v, w, rad, inv_m, inv_i, vd, wd, box, dt, kn, kt, zn, zt, mu, mur, eta_r,
                            hist, rhist,
                        )
                    )
                    if wp.static(energy):
                        if (cut == 1 and o == i) or (cut == 2 and p == i):  # (i left: pair_eval)
                            fi[0] = fi[0] + e_cut
                    if o == i:
                        fi += force
                        if wp.static(friction):
                            ti += t_o
                            hist_out[c] = h
                        if wp.static(epsd):
                            rhist_out[c] = rh
                        if wp.static(energy):
                            ed += ed_c
                            ef += ef_c
                            fdi += fdn
                            if wp.static(friction):
                                fdti += ft
                        if touch != 0:
                            if delta > overlap_lim * scalar(2.0) * wp.min(ri, rad[p]):
                                overlap_row[0] = i + 1
                        if wp.static(store):
                            if touch != 0:
                                c_delta[c] = delta
                                c_fn[c] = fn
                                c_ft[c] = ft
                                c_nrm[c] = nrm
                                el_i += wp.float64(e_el)
                                ov_i = wp.max(ov_i, wp.float64(delta / (scalar(2.0) * wp.min(ri, rad[p]))))
                                nc_i += wp.float64(1.0)
                            else:
                                c_delta[c] = scalar(0.0)
                                c_fn[c] = scalar(0.0)
                    else:
                        fi -= force
                        if wp.static(friction):
                            ti += t_p
                            if wp.static(full):
                                hist_out[c] = h
                        if wp.static(full and epsd):
                            rhist_out[c] = rh
                        if wp.static(energy):
                            fdi -= fdn
                            if wp.static(friction):
                                fdti -= ft
            elif wp.static(not walls_only):  # (walls_only: the pairs are pair_forces', launched before)
                # the partner's state is loaded at the top of each pair, all at once, and the next pair's
                # partner index one pair ahead: the loads of a pair wait on one memory round trip, not on
                # three (index, then position and radius, then the rest after the contact test and the
                # overlap guard's store, which no later load may pass). The pass is latency-bound on CUDA
                # (docs/performance.md, change 49; loading the next pair's whole state ahead, change 50,
                # gained nothing and took 127 registers instead of 108)
                n_row = row_len(start, pcnt, i)
                c_row = start[i]
                j_next = int(0)
                if n_row > 0:
                    j_next = pfirst[i]  # (= pj[c_row], without the wait on start[i]: change 54)
                for kk in range(n_row):
                    c = c_row + wp.static(lanes) * kk
                    j = j_next
                    if kk + 1 < n_row:
                        j_next = pj[c + wp.static(lanes)]
                    xj, rj, vj, mj_inv, wj, h_old, vdj, wdj = partner_state(j, c, x, rad, v, inv_m, w, hist, vd, wd)
                    if wp.static(records or red4):  # what this pair gives the partner j (force, torque, books' forces)
                        jf = vec()
                        jt = zero_spin()
                        jfd = vec()
                        jfdt = vec()
                        jhit = int(0)  # (red4: the pair gives j something)
                    if wp.static(cbooks):  # the partner's half of the last step's books (v_j = v_{n+1/2})
                        pf = vec()  # and this pair's records of it for the next pass
                        pt = vec()
                        pq = zero_spin()
                        ed += wp.float64(scalar(0.5) * dt * wp.dot(bk_f[c], vj))
                        if wp.static(friction):
                            ef += wp.float64(scalar(0.5) * dt * (wp.dot(bk_t[c], vj) - spin_dot(bk_q[c], wj)))
                    d = min_image(xi - xj, box)
                    rsum = ri + rj
                    dist2 = wp.dot(d, d)
                    # (the radii: negative for a particle that left the domain, negated at the last step or GONE_RADIUS)
                    if wp.min(ri, rj) < scalar(0.0) or dist2 >= rsum * rsum or dist2 == scalar(0.0):
                        cut = int(0)
                        if wp.static(energy):
                            if cut_pair(ri, rj):  # its elastic energy, into the accumulator of the one that left
                                cut = int(1)  # (the owner where both did; integrate books it)
                                th_c = zero_spin()
                                if wp.static(epsd):
                                    th_c = rhist[c]
                                e_cut = scalar(pair_cut_energy(h_old, th_c, kn, kt, mur, ri, rj, d, vi - vj, dt))
                                if ri < scalar(0.0):
                                    fi[0] = fi[0] + e_cut
                                else:
                                    jc = vec()
                                    jc[0] = e_cut
                                    if wp.static(records or red4):
                                        jf = jc
                                        jhit = 1
                                    else:
                                        wp.atomic_add(f, j, jc)
                                if wp.static(friction):
                                    hist[c] = vec()
                                if wp.static(epsd):
                                    rhist[c] = zero_spin()
                        if cut == 0:
                            if wp.static(friction):
                                # a separated pair's spring is released once: most separated pairs of the list hold
                                # none, and for them the release books nothing and the store writes what is there
                                # (change 63: the results are unchanged to the bit)
                                if nonzero(h_old):
                                    if wp.static(energy):
                                        ef += spring_release(h_old, kt, dist2, rsum, vi - vj, d, ri * rj / rsum, dt)
                                    hist[c] = vec()
                            if wp.static(epsd):
                                th0 = rhist[c]
                                if wp.static(energy):
                                    if dist2 > scalar(0.0):
                                        dr = wp.sqrt(dist2)
                                        d_old = rsum - dr + wp.dot(vi - vj, d / dr) * dt  # the last step's overlap
                                        kr0 = rolling_stiffness(kn, d_old, ri * rj / rsum, mur)
                                        ef += wp.float64(scalar(0.5) * kr0 * spin_dot(th0, th0))
                                rhist[c] = zero_spin()
                        if wp.static(store):
                            c_delta[c] = scalar(0.0)
                            c_fn[c] = scalar(0.0)
                        if cut == 0:
                            if wp.static(damped):
                                if dist2 > scalar(0.0) and laws.window_possible(wp.sqrt(dist2), rsum, vdi - vdj, dt):
                                    # overlap forming or just ended within the kick window: its dashpot share
                                    dist = wp.sqrt(dist2)
                                    nrm = d * (scalar(1.0) / dist)
                                    m_eff = scalar(1.0) / (mi_inv + mj_inv)
                                    if wp.static(hertz):
                                        fn, ed_c = laws.hertz_window(
                                            rsum - dist, wp.dot(vi - vj, nrm), wp.dot(vdi - vdj, nrm), kn, zn, m_eff,
                                            ri * rj / rsum, dt,
                                        )
                                    else:
                                        fn, ed_c = laws.linear_window(
                                            rsum - dist, wp.dot(vi - vj, nrm), wp.dot(vdi - vdj, nrm), kn, zn, m_eff, dt
                                        )
                                    if fn != scalar(0.0):
                                        force = fn * nrm
                                        fi += force
                                        if wp.static(records or red4):
                                            jf = -force
                                            jhit = 1
                                        else:
                                            wp.atomic_sub(f, j, force)
                                        if wp.static(energy):
                                            if wp.static(not ib):
                                                ed += ed_c
                                            fdi += force
                                            if wp.static(cbooks):
                                                pf = force
                                            elif wp.static(records or red4):
                                                jfd = -force
                                            else:
                                                wp.atomic_sub(fd, j, force)
                        if wp.static(cbooks):
                            bk_f[c] = pf
                            if wp.static(friction):
                                bk_t[c] = vec()
                                bk_q[c] = zero_spin()
                        if wp.static(records):
                            rec_f[c] = jf
                            if wp.static(friction):
                                rec_t[c] = jt
                            if wp.static(energy):
                                rec_fd[c] = jfd
                                if wp.static(friction):
                                    rec_fdt[c] = jfdt
                        if wp.static(red4):
                            if jhit != 0:
                                if wp.static(wmerge):
                                    wmb = wmb | merge_rec(acc, 1, i, j, lim, 0, rec_of(jf, jfd, jfdt, jt))
                                else:
                                    red_rec(acc, j, jf, jfd, jfdt, jt)
                        continue
                    dist = wp.sqrt(dist2)
                    nrm = d * (scalar(1.0) / dist)
                    delta = rsum - dist
                    if delta > overlap_lim * scalar(2.0) * wp.min(ri, rj):
                        overlap_row[0] = i + 1
                    m_eff = scalar(1.0) / (mi_inv + mj_inv)
                    vrel = vi - vj
                    ci = -(ri - scalar(0.5) * delta) * nrm
                    cj = (rj - scalar(0.5) * delta) * nrm
                    if wp.static(friction):
                        vrel = vrel + laws.spin_velocity(wi, ci) - laws.spin_velocity(wj, cj)
                    vrel_d = vrel
                    if wp.static(damped):
                        vrel_d = vdi - vdj
                        if wp.static(tdamp):
                            vrel_d = vrel_d + laws.spin_velocity(wdi, ci) - laws.spin_velocity(wdj, cj)
                    fn, ft, h, fnd, ed_c, ef_c, e_el = response(
                        delta, nrm, vrel, vrel_d, h_old, kn, kt, zn, zt, mu, m_eff, ri * rj / rsum, dt
                    )
                    force = fn * nrm
                    if wp.static(energy):
                        if wp.static(not ib):
                            ed += ed_c
                        fdn = fnd * nrm
                        fdi += fdn
                        if wp.static(cbooks):
                            pf = fdn
                        elif wp.static(records or red4):
                            jfd = -fdn
                        else:
                            wp.atomic_sub(fd, j, fdn)
                    if wp.static(friction):
                        hist[c] = h
                        if wp.static(energy):
                            ef += ef_c
                            fdti += ft
                            if wp.static(cbooks):
                                tdti += laws.moment(ci, ft)
                                pt = ft
                                pq = laws.moment(cj, -ft)
                            elif wp.static(records or red4):
                                jfdt = -ft
                            else:
                                wp.atomic_sub(fdt, j, ft)
                        force = force + ft
                        ti += laws.moment(ci, ft)
                        if wp.static(records or red4):
                            jt = laws.moment(cj, -ft)
                        else:
                            wp.atomic_add(tq, j, laws.moment(cj, -ft))
                    if wp.static(rolling):
                        # rolling resistance: torque on i, the opposite on j; work in the friction book
                        w_rel = wi - wj
                        if wp.static(epsd):
                            r_eff = ri * rj / rsum
                            kr = rolling_stiffness(kn, delta, r_eff, mur)
                            # inertia of each body about the contact point, in series
                            i_c = scalar(1.0) / (scalar(1.0) / (scalar(1.0) / inv_i[i] + ri * ri / mi_inv)
                                                 + scalar(1.0) / (scalar(1.0) / inv_i[j] + rj * rj / mj_inv))
                            th0 = rhist[c]
                            mr = zero_spin()
                            th = th0
                            if mur > scalar(0.0):
                                mr, th = laws.epsd_torque(
                                    th0, w_rel, nrm, fn, mur, r_eff, kr, eta_r * scalar(2.0) * wp.sqrt(i_c * kr), dt
                                )
                            rhist[c] = th
                            e_el += scalar(0.5) * kr * spin_dot(th, th)
                            if wp.static(energy):
                                kr0 = rolling_stiffness(kn, delta + wp.dot(vrel, nrm) * dt, r_eff, mur)
                                ef += wp.float64(
                                    -spin_dot(mr, w_rel) * scalar(0.5) * dt
                                    - scalar(0.5) * (kr * spin_dot(th, th) - kr0 * spin_dot(th0, th0))
                                )
                        else:
                            i_r = scalar(1.0) / (inv_i[i] + inv_i[j])
                            mr = laws.rolling_torque(w_rel, nrm, fn, mur, ri * rj / rsum, i_r, dt)
                            if wp.static(energy):
                                ef += wp.float64(-spin_dot(mr, w_rel) * scalar(0.5) * dt)
                        ti += mr
                        if wp.static(records or red4):
                            jt = jt - mr
                        else:
                            wp.atomic_sub(tq, j, mr)
                        if wp.static(energy and cbooks):
                            tdti += mr
                            pq = pq - mr
                    fi += force
                    if wp.static(records):
                        rec_f[c] = -force
                        if wp.static(friction):
                            rec_t[c] = jt
                        if wp.static(energy):
                            rec_fd[c] = jfd
                            if wp.static(friction):
                                rec_fdt[c] = jfdt
                    elif wp.static(red4):  # the partner's terms in vector reductions (two in 2D, three in 3D)
                        if wp.static(wmerge):  # (or, for a row of this warp a few on, handed over: change 88)
                            wmb = wmb | merge_rec(acc, 1, i, j, lim, 0, rec_of(-force, jfd, jfdt, jt))
                        else:
                            red_rec(acc, j, -force, jfd, jfdt, jt)
                    else:
                        wp.atomic_sub(f, j, force)
                    if wp.static(cbooks):
                        bk_f[c] = pf
                        if wp.static(friction):
                            bk_t[c] = pt
                            bk_q[c] = pq
                    if wp.static(store):
                        c_delta[c] = delta
                        c_fn[c] = fn
                        c_ft[c] = ft
                        c_nrm[c] = nrm
                        el_i += wp.float64(e_el)
                        ov_i = wp.max(ov_i, wp.float64(delta / (scalar(2.0) * wp.min(ri, rj))))
                        nc_i += wp.float64(1.0)
            if wp.static(has_walls):
                # (a particle that left the domain, its radius negative, touches no wall: its candidates are
                # skipped, as the laws at a radius of -1e30 would not be finite; at the step after it left, their
                # elastic energy goes into its force accumulator, as its pairs' does)
                wall_end = wstart[i + 1]
                if ri < scalar(0.0):
                    wall_end = wstart[i]
                    if wp.static(energy):
                        if left_now(ri):
                            fi[0] = fi[0] + scalar(wall_cut_energy(
                                i, -ri, xi, vi, dt, wstart, cw, whist, wrhist, active, w_kn, w_kt, w_mur, seg_a, seg_b,
                                pl_p, pl_n, rc_c, rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a, cy_r, n_seg, n_pl, n_rc,
                                n_hp, t_now, w_vel, w_amp, w_om,
                            ))
                for c in range(wstart[i], wall_end):
                    code = cw[c]
                    # a moving wall: geometry in its frame, velocities relative to it (v_{n+1/2} against the
                    # wall at t - dt/2, the dashpot estimate v~_{n+1} against the wall at t)
                    xq = xi
                    vi_w = vi
                    vdi_w = vdi
                    if wp.static(moving):
                        xq = xi - wall_disp(code, t_now, w_vel, w_amp, w_om)
                        vw_t = wall_vel(code, t_now, w_vel, w_amp, w_om)
                        vi_w = vi - wall_vel(code, t_now - scalar(0.5) * dt, w_vel, w_amp, w_om)
                        vdi_w = vdi - vw_t
                    nrm, delta = wall_gap(
                        code, xq, ri, seg_a, seg_b, pl_p, pl_n, rc_c, rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a, cy_r,
                        n_seg, n_pl, n_rc, n_hp,
                    )
                    if wp.static(rotating):
                        # a rotating wall (geometry unchanged): its surface velocity at the contact point
                        # p = x - (r - delta/2) n, v_s = omega x (p - axis point), enters every relative velocity
                        w_wall = w_rot[code]
                        v_s = laws.spin_velocity(w_wall, xq - (ri - scalar(0.5) * delta) * nrm - w_rax[code])
                        vi_w = vi_w - v_s
                        vdi_w = vdi_w - v_s
                    if active[code] == 0 or delta <= scalar(0.0):
                        if wp.static(friction):
                            h0 = whist[c]
                            if wp.static(energy):
                                if wp.static(hertz):
                                    ef += wp.float64(
                                        laws.hertz_release_energy(h0, w_kt[code], delta, wp.dot(vi_w, nrm), ri, dt)
                                    )
                                else:
                                    ef += wp.float64(scalar(0.5) * w_kt[code] * wp.dot(h0, h0))
                            whist[c] = vec()
                        if wp.static(epsd):
                            th0 = wrhist[c]
                            if wp.static(energy):
                                kr0 = rolling_stiffness(w_kn[code], delta + wp.dot(vi_w, nrm) * dt, ri, w_mur[code])
                                ef += wp.float64(scalar(0.5) * kr0 * spin_dot(th0, th0))
                            wrhist[c] = zero_spin()
                        if wp.static(store):
                            cw_delta[c] = scalar(0.0)
                            cw_fn[c] = scalar(0.0)
                        if wp.static(damped):
                            if active[code] != 0:
                                if wp.static(hertz):
                                    fn, ed_c = laws.hertz_window(
                                        delta, wp.dot(vi_w, nrm), wp.dot(vdi_w, nrm), w_kn[code], w_zn[code],
                                        scalar(1.0) / mi_inv, ri, dt,
                                    )
                                else:
                                    fn, ed_c = laws.linear_window(
                                        delta, wp.dot(vi_w, nrm), wp.dot(vdi_w, nrm), w_kn[code], w_zn[code],
                                        scalar(1.0) / mi_inv, dt,
                                    )
                                if fn != scalar(0.0):
                                    force = fn * nrm
                                    fi += force
                                    if wp.static(energy):
                                        if wp.static(not ib):
                                            ed += ed_c
                                        fdi += force
                                        # (the window's force is all dissipative: the wall's whole work, and
                                        # the damping book's share of it back, see wshare)
                                        if wp.static(moving):
                                            ww += wp.float64(dt * wp.dot(vw_t, force))
                                            ed += wp.float64(scalar(wshare) * dt * wp.dot(vw_t, force))
                                        if wp.static(rotating):
                                            ww += wp.float64(dt * wp.dot(v_s, force))
                                            ed += wp.float64(scalar(wshare) * dt * wp.dot(v_s, force))
                                    if wp.static(store):
                                        wp.atomic_sub(wall_force, code, force)
                        continue
                    if delta > overlap_lim * scalar(2.0) * ri:
                        overlap_row[0] = i + 1
                    # the wall: a rigid body of zero radius and infinite mass
                    m_eff = scalar(1.0) / mi_inv
                    ci = -(ri - scalar(0.5) * delta) * nrm
                    vrel = vi_w
                    vrel_d = vi_w
                    if wp.static(damped):
                        vrel_d = vdi_w
                        if wp.static(tdamp):
                            vrel_d = vrel_d + laws.spin_velocity(wdi, ci)
                    h_old = vec()
                    ktw = scalar(0.0)
                    ztw = scalar(0.0)
                    muw = scalar(0.0)
                    if wp.static(friction):
                        vrel = vrel + laws.spin_velocity(wi, ci)
                        h_old = whist[c]
                        ktw = w_kt[code]
                        muw = w_mu[code]
                        if wp.static(tdamp):
                            ztw = w_zt[code]
                    fn, ft, h, fnd, ed_c, ef_c, e_el = response(
                        delta, nrm, vrel, vrel_d, h_old, w_kn[code], ktw, w_zn[code], ztw, muw, m_eff, ri, dt
                    )
                    force = fn * nrm
                    if wp.static(energy):
                        if wp.static(not ib):
                            ed += ed_c
                        fdi += fnd * nrm
                    if wp.static(friction):
                        whist[c] = h
                        if wp.static(energy):
                            ef += ef_c
                            fdti += ft
                            if wp.static(cbooks):
                                tdti += laws.moment(ci, ft)
                        force = force + ft
                        ti += laws.moment(ci, ft)
                    if wp.static(rolling):
                        murw = w_mur[code]
                        w_rw = wi  # the spin relative to the wall (which turns at omega when rotating)
                        if wp.static(rotating):
                            w_rw = wi - w_wall
                        if wp.static(epsd):
                            kr = rolling_stiffness(w_kn[code], delta, ri, murw)
                            i_c = scalar(1.0) / inv_i[i] + ri * ri / mi_inv  # about the contact point
                            th0 = wrhist[c]
                            mr = zero_spin()
                            th = th0
                            if murw > scalar(0.0):
                                mr, th = laws.epsd_torque(
                                    th0, w_rw, nrm, fn, murw, ri, kr, eta_r * scalar(2.0) * wp.sqrt(i_c * kr), dt
                                )
                            wrhist[c] = th
                            e_el += scalar(0.5) * kr * spin_dot(th, th)
                            if wp.static(energy):
                                kr0 = rolling_stiffness(w_kn[code], delta + wp.dot(vrel, nrm) * dt, ri, murw)
                                ef += wp.float64(
                                    -spin_dot(mr, w_rw) * scalar(0.5) * dt
                                    - scalar(0.5) * (kr * spin_dot(th, th) - kr0 * spin_dot(th0, th0))
                                )
                        else:
                            mr = laws.rolling_torque(w_rw, nrm, fn, murw, ri, scalar(1.0) / inv_i[i], dt)
                            if wp.static(energy):
                                ef += wp.float64(-spin_dot(mr, w_rw) * scalar(0.5) * dt)
                        ti += mr
                        if wp.static(energy):
                            if wp.static(cbooks):
                                tdti += mr
                            if wp.static(rotating):
                                # the wall's work through the rolling torque, mr . omega dt, and the friction
                                # book's share back (integrate books its half with the absolute spin)
                                ww += wp.float64(dt * spin_dot(mr, w_wall))
                                ef += wp.float64(scalar(wshare) * dt * spin_dot(mr, w_wall))
                    fi += force
                    if wp.static(moving and energy):
                        # the wall's work on the particle, and the books' share of it back (see wshare)
                        ww += wp.float64(dt * wp.dot(vw_t, force))
                        ed += wp.float64(scalar(wshare) * dt * fnd * wp.dot(vw_t, nrm))
                        if wp.static(friction):
                            ef += wp.float64(scalar(wshare) * dt * wp.dot(vw_t, ft))
                    if wp.static(rotating and energy):
                        # the same for a rotating wall, at its surface velocity v_s at the contact point
                        ww += wp.float64(dt * wp.dot(v_s, force))
                        ed += wp.float64(scalar(wshare) * dt * fnd * wp.dot(v_s, nrm))
                        if wp.static(friction):
                            ef += wp.float64(scalar(wshare) * dt * wp.dot(v_s, ft))
                    if wp.static(store):
                        cw_delta[c] = delta
                        cw_fn[c] = fn
                        cw_ft[c] = ft
                        cw_nrm[c] = nrm
                        wp.atomic_sub(wall_force, code, force)
                        el_i += wp.float64(e_el)
                        ov_i = wp.max(ov_i, wp.float64(delta / (scalar(2.0) * ri)))
                        nc_i += wp.float64(1.0)
            if wp.static(wwork and energy):
                if ww != wp.float64(0.0):
                    wp.atomic_add(wall_work, 0, ww)
            if wp.static(store):  # per-particle columns, summed by reduce_rows (no contended atomics)
                pdiag[0, i] = el_i
                pdiag[1, i] = ov_i
                pdiag[2, i] = nc_i
            if wp.static(walls_only):  # after pair_forces: no other thread of this launch writes row i
                f[i] = f[i] + fi
                if wp.static(friction):
                    tq[i] = tq[i] + ti
                if wp.static(energy):
                    warp_book(e_damp, i, lim, ed)
                    fd[i] = fd[i] + fdi
                    if wp.static(friction):
                        warp_book(e_fric, i, lim, ef)
                        fdt[i] = fdt[i] + fdti
            elif wp.static(gather or records or full):  # only this thread writes row i (records: gather_records adds
                # the partners' terms after this launch): plain stores
                f[i] = fi
                if wp.static(friction):
                    tq[i] = ti
                if wp.static(energy):
                    warp_book(e_damp, i, lim, ed)
                    fd[i] = fdi
                    if wp.static(friction):
                        warp_book(e_fric, i, lim, ef)
                        fdt[i] = fdti
            elif wp.static(red4):  # i's own sums: vector reductions (partners' threads add to the same records)
                if wp.static(wmerge):  # with what rows i-3 .. i-1 of this warp handed over (change 88)
                    merge_rec(acc, 2, i, 0, lim, wmb, rec_of(fi, fdi, fdti, ti))
                else:
                    red_rec(acc, i, fi, fdi, fdti, ti)
                if wp.static(energy):
                    if wp.static(not ib or ibw):  # (ib: integrate books the damping work whole but a wall's share)
                        warp_book(e_damp, i, lim, ed)
                    if wp.static(friction):
                        warp_book(e_fric, i, lim, ef)
                    if wp.static(cbooks):  # i's side of the books' second half, out of the record (change 87): no
                        fd[i] = fdi  # other thread writes these rows, and every live row's thread stores them
                        if wp.static(friction):
                            fdt[i] = fdti
                            tdt[i] = tdti
            else:
                wp.atomic_add(f, i, fi)
                if wp.static(friction):
                    wp.atomic_add(tq, i, ti)
                if wp.static(energy):
                    if wp.static(not ib or ibw):  # (ib: integrate books the damping work whole but a wall's share)
                        warp_book(e_damp, i, lim, ed)
                    if wp.static(cbooks):  # no other thread adds to i's books: plain stores
                        fd[i] = fdi
                    else:
                        wp.atomic_add(fd, i, fdi)
                    if wp.static(friction):
                        warp_book(e_fric, i, lim, ef)
                        if wp.static(cbooks):
                            fdt[i] = fdti
                            tdt[i] = tdti
                        else:
                            wp.atomic_add(fdt, i, fdti)

        return forces

    def book_flush(
        n: int,
        start: wp.array(dtype=wp.int32),
        pj: wp.array(dtype=wp.int32),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        dt: scalar,
        bk_f: wp.array(dtype=vec),
        bk_t: wp.array(dtype=vec),
        bk_q: wp.array(dtype=spin_t),
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        pcnt: wp.array(dtype=wp.int32),
    ):
        """Contact books (``contact_books``), at a neighbour rebuild before the list is replaced:
        the partner's half of the last step's dissipation books for every pair of the list, as the
        next force pass would have booked it: for pair slot c of owner i with partner j,
        e_damp_i += dt/2 bk_f . v_j and e_fric_i += dt/2 (bk_t . v_j - bk_q . w_j) [J], with
        bk_f, bk_t the dissipative normal and the tangential force on i and bk_q the dissipative
        torque on j (v_j, w_j = v_{n+1/2}, w_{n+1/2}: integrate has run)."""
        i = wp.tid()
        if i >= n:
            return
        ed = wp.float64(0.0)
        ef = wp.float64(0.0)
        for k in range(row_len(start, pcnt, i)):
            c = start[i] + wp.static(lanes) * k
            j = pj[c]
            ed += wp.float64(scalar(0.5) * dt * wp.dot(bk_f[c], v[j]))
            if wp.static(friction):
                ef += wp.float64(scalar(0.5) * dt * (wp.dot(bk_t[c], v[j]) - spin_dot(bk_q[c], w[j])))
        book_add(e_damp, i, ed)
        if wp.static(friction):
            book_add(e_fric, i, ef)

    def cut_books(
        n: int,
        rows: wp.array(dtype=wp.int32),
        flags: wp.array(dtype=wp.int32),
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        rad: wp.array(dtype=scalar),
        box: vec,
        dt: scalar,
        kn: scalar,
        kt: scalar,
        mur: scalar,
        start: wp.array(dtype=wp.int32),
        pj: wp.array(dtype=wp.int32),
        pcnt: wp.array(dtype=wp.int32),
        ocnt: wp.array(dtype=wp.int32),
        hist: wp.array(dtype=vec),
        rhist: wp.array(dtype=spin_t),
        wstart: wp.array(dtype=wp.int32),
        cw: wp.array(dtype=wp.int32),
        whist: wp.array(dtype=vec),
        wrhist: wp.array(dtype=spin_t),
        active: wp.array(dtype=wp.int32),
        w_kn: wp.array(dtype=scalar),
        w_kt: wp.array(dtype=scalar),
        w_mur: wp.array(dtype=scalar),
        seg_a: wp.array(dtype=vec),
        seg_b: wp.array(dtype=vec),
        pl_p: wp.array(dtype=vec),
        pl_n: wp.array(dtype=vec),
        rc_c: wp.array(dtype=vec),
        rc_u: wp.array(dtype=vec),
        rc_v: wp.array(dtype=vec),
        hp_p: wp.array(dtype=vec),
        hp_n: wp.array(dtype=vec),
        hp_a: wp.array(dtype=scalar),
        cy_p: wp.array(dtype=vec),
        cy_a: wp.array(dtype=vec),
        cy_r: wp.array(dtype=scalar),
        n_seg: int,
        n_pl: int,
        n_rc: int,
        n_hp: int,
        t_now: scalar,
        w_vel: wp.array(dtype=vec),
        w_amp: wp.array(dtype=vec),
        w_om: wp.array(dtype=scalar),
        e_damp: wp.array(dtype=wp.float64),
    ):
        """Energy books (track_energy), at a neighbour rebuild before the list is replaced, when a particle left
        the domain since the last one (flags[1]): the contacts a particle cut by leaving at the last step (its
        radius still negated: no force pass has seen it since) get their elastic energy booked, as the next force
        pass would have (pair_cut_energy, wall_cut_energy), into the damping book of the particle that left (the
        owner's where both did). Float atomics: a partner's row is another thread's (a plain launch on the CPU).
        Rows below ``rows[0]`` (the rows in use: a captured rebuild launches over the capacity)."""
        i = wp.tid()
        if i >= n or i >= rows[0]:
            return
        if flags[1] == 0:
            return
        ri = rad[i]
        if ri <= scalar(0.5 * GONE_RADIUS):  # (left earlier: its contacts were cut and booked then)
            return
        xi = x[i]
        vi = v[i]
        n_own = row_len(start, pcnt, i)
        if wp.static(full):
            n_own = ocnt[i]
        for k in range(n_own):
            c = start[i] + wp.static(lanes) * k
            j = pj[c]
            rj = rad[j]
            if cut_pair(ri, rj):
                h0 = vec()
                if wp.static(friction):
                    h0 = hist[c]
                th0 = zero_spin()
                if wp.static(epsd):
                    th0 = rhist[c]
                e = pair_cut_energy(h0, th0, kn, kt, mur, ri, rj, min_image(xi - x[j], box), vi - v[j], dt)
                if ri < scalar(0.0):
                    wp.atomic_add(e_damp, i, e)
                else:
                    wp.atomic_add(e_damp, j, e)
        if wp.static(has_walls):
            if left_now(ri):
                wp.atomic_add(e_damp, i, wall_cut_energy(
                    i, -ri, xi, vi, dt, wstart, cw, whist, wrhist, active, w_kn, w_kt, w_mur, seg_a, seg_b, pl_p, pl_n,
                    rc_c, rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a, cy_r, n_seg, n_pl, n_rc, n_hp, t_now, w_vel, w_amp,
                    w_om,
                ))

    def wall_off_books(
        n: int,
        code: int,
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        rad: wp.array(dtype=scalar),
        dt: scalar,
        wstart: wp.array(dtype=wp.int32),
        cw: wp.array(dtype=wp.int32),
        whist: wp.array(dtype=vec),
        wrhist: wp.array(dtype=spin_t),
        w_kn: wp.array(dtype=scalar),
        w_kt: wp.array(dtype=scalar),
        w_mur: wp.array(dtype=scalar),
        seg_a: wp.array(dtype=vec),
        seg_b: wp.array(dtype=vec),
        pl_p: wp.array(dtype=vec),
        pl_n: wp.array(dtype=vec),
        rc_c: wp.array(dtype=vec),
        rc_u: wp.array(dtype=vec),
        rc_v: wp.array(dtype=vec),
        hp_p: wp.array(dtype=vec),
        hp_n: wp.array(dtype=vec),
        hp_a: wp.array(dtype=scalar),
        cy_p: wp.array(dtype=vec),
        cy_a: wp.array(dtype=vec),
        cy_r: wp.array(dtype=scalar),
        n_seg: int,
        n_pl: int,
        n_rc: int,
        n_hp: int,
        t_now: scalar,
        w_vel: wp.array(dtype=vec),
        w_amp: wp.array(dtype=vec),
        w_om: wp.array(dtype=scalar),
        e_damp: wp.array(dtype=wp.float64),
    ):
        """Energy books (track_energy), as wall ``code`` is switched off (a gate opening, between steps: after
        integrate, before the next force pass): its contacts are cut, and their elastic energy
        (wall_contact_energy) is booked into each particle's damping book; their springs are zeroed, so that
        nothing is booked twice. A particle that left the domain (radius negative) is skipped: its contacts are
        booked as it leaves."""
        i = wp.tid()
        if i >= n:
            return
        ri = rad[i]
        if ri <= scalar(0.0):
            return
        xi = x[i]
        vi = v[i]
        e = wp.float64(0.0)
        for c in range(wstart[i], wstart[i + 1]):
            if cw[c] == code:
                e += wall_contact_energy(
                    c, code, ri, xi, vi, dt, True, whist, wrhist, w_kn, w_kt, w_mur, seg_a, seg_b, pl_p, pl_n, rc_c,
                    rc_u, rc_v, hp_p, hp_n, hp_a, cy_p, cy_a, cy_r, n_seg, n_pl, n_rc, n_hp, t_now, w_vel, w_amp,
                    w_om,
                )
                if wp.static(friction):
                    whist[c] = vec()
                if wp.static(epsd):
                    wrhist[c] = zero_spin()
        if e != wp.float64(0.0):
            e_damp[i] = e_damp[i] + e

    # ------------------------------------------------------------------ diagnostics
    def particle_energy(
        n: int,
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        w: wp.array(dtype=spin_t),
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=spin_t),
        inv_m: wp.array(dtype=scalar),
        inv_i: wp.array(dtype=scalar),
        gravity: vec,
        dt: scalar,
        e_damp: wp.array(dtype=wp.float64),
        e_fric: wp.array(dtype=wp.float64),
        v_sync: wp.array(dtype=vec),
        w_sync: wp.array(dtype=spin_t),
        pdiag: wp.array2d(dtype=wp.float64),
        fd: wp.array(dtype=vec),
        fdt: wp.array(dtype=vec),
        rows: wp.array(dtype=wp.int32),
    ):
        """Synchronised velocities v_n = v_{n-1/2} + dt/2 a_n and particle i's energies in
        column i of pdiag (shape (8, capacity): a warp's rows store adjacent words): [3] kinetic (translation),
        [4] kinetic (rotation), [5] gravity potential -m g.x, [6] damping dissipated, [7] friction dissipated
        [J] (0-2 are the force pass's; ``reduce_rows`` sums over the particles). With the books in integrate
        (change 64) the books up to t_n also take the first half of the coming step's work, -F_d . v_{n-1/2} dt/2
        from the summed fd, fdt and tq, which the force pass booked per contact before that change: the half kick
        of v_n holds it, and the balance closes at every sample as before. Rows from ``rows[0]`` on (the live
        count on the device, where the output is queued before the host knows it: a rebuild may have removed
        rows) are zeroed whole, so that the sums over ``n`` rows are those over the live rows."""
        i = wp.tid()
        if i >= n:
            return
        if i >= rows[0]:
            for c in range(8):
                pdiag[c, i] = wp.float64(0.0)
            return
        m = scalar(1.0) / inv_m[i]
        vs = v[i] + scalar(0.5) * dt * (f[i] * inv_m[i] + gravity)
        v_sync[i] = vs
        rot = wp.float64(0.0)
        ed = wp.float64(0.0)
        ef = wp.float64(0.0)
        if wp.static(friction):
            ws = w[i] + scalar(0.5) * dt * inv_i[i] * tq[i]
            w_sync[i] = ws
            if wp.static(dim == 2):
                rot = wp.float64(scalar(0.5) / inv_i[i] * ws * ws)
            else:
                rot = wp.float64(scalar(0.5) / inv_i[i] * wp.dot(ws, ws))
        if wp.static(energy):
            ed = e_damp[i]
            if wp.static(ib):
                ed = e_damp[i] - wp.float64(scalar(0.5) * dt * wp.dot(fd[i], v[i]))
            if wp.static(friction):
                ef = e_fric[i]
                if wp.static(ib):
                    ef = e_fric[i] - wp.float64(scalar(0.5) * dt * (wp.dot(fdt[i], v[i]) + spin_dot(tq[i], w[i])))
        # (each written once: a quantity's column of a warp's rows is one 256-byte store)
        pdiag[3, i] = wp.float64(scalar(0.5) * m * wp.dot(vs, vs))
        pdiag[4, i] = rot
        pdiag[5, i] = wp.float64(-m * wp.dot(gravity, x[i]))
        pdiag[6, i] = ed
        pdiag[7, i] = ef

    def reduce_rows(src: wp.array2d(dtype=wp.float64), n: int, chunk: int, dst: wp.array2d(dtype=wp.float64)):
        """dst[col, t] = the reduction of row col of src over columns [t*chunk, (t+1)*chunk) ∩ [0, n) (one
        column a particle: the quantities are rows, change 92): row 1 (the largest overlap) by max, the others
        by sum, in column order. Repeated until one column is left: a fixed summation order (the same result
        every run on every device, unlike float atomics). One thread per output column and quantity (launched
        over dst's columns times src's rows; adjacent threads take adjacent chunks of one quantity): a thread's
        loads wait on each other through its sum, so a thread per chunk and all quantities was a chain of
        chunk x 8 loads (56-68 us a pass on an H100 at 12k-1e5 discs, session 25's profile; issue 8, change 81);
        the sums are the same to the bit."""
        tid = wp.tid()
        nt = dst.shape[1]
        col = tid // nt
        t = tid - col * nt
        r0 = t * chunk
        r1 = wp.min(r0 + chunk, n)
        acc = wp.float64(0.0)
        if col == 1:
            for r in range(r0, r1):
                acc = wp.max(acc, src[col, r])
        else:
            for r in range(r0, r1):
                acc += src[col, r]
        dst[col, t] = acc

    def first_nonfinite(
        n: int, x: wp.array(dtype=vec), v: wp.array(dtype=vec), vmax2: scalar, out: wp.array(dtype=wp.int32),
        rows: wp.array(dtype=wp.int32),
    ):
        """out[0] = smallest index whose position or velocity is NaN/inf; out[1] = smallest index
        moving faster than sqrt(vmax2) (more than half the skin per step: the Verlet list could
        miss a contact); left as set where none. Rows below ``rows[0]`` (the rows in use: a captured
        rebuild launches over the capacity)."""
        i = wp.tid()
        if i >= n or i >= rows[0]:
            return
        row_check(i, x[i], v[i], vmax2, out)

    def list_span(
        n: int,
        i0: int,
        start: wp.array(dtype=wp.int32),
        cnt: wp.array(dtype=wp.int32),
        pj: wp.array(dtype=wp.int32),
        lanes_l: int,
        out: wp.array(dtype=wp.int32),
        slot: int,
    ):
        """out[slot] = max(out[slot], |j - i|) over the partners j of rows i0 <= i < n: the reach of the scatter
        pass's writes that the CPU threads' plan keeps apart (``Simulation._plan_chunks``). Row i's slot k is at
        start[i] + lanes_l k, k < cnt[i] (a sliced list, ``lanes_l`` > 1) or start[i] + k, k < start[i + 1] -
        start[i] (``lanes_l`` = 1, CSR; ``cnt`` is not read). A block of the CPU threads has a ``slot`` of its own
        (an atomic is a plain load and store on the CPU; change 111)."""
        i = wp.tid() + i0
        if i >= n:
            return
        s = start[i]
        m = int(0)
        if lanes_l > 1:
            m = cnt[i]
        else:
            m = start[i + 1] - s
        span = int(0)
        for k in range(m):
            span = wp.max(span, wp.abs(pj[s + lanes_l * k] - i))
        if span > 0:
            wp.atomic_max(out, slot, span)

    def keep_good(
        n: int,
        rows: wp.array(dtype=wp.int32),
        bad: wp.array(dtype=wp.int32),
        overlap_row: wp.array(dtype=wp.int32),
        pid: wp.array(dtype=wp.int32),
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        rad: wp.array(dtype=scalar),
        lg_pid: wp.array(dtype=wp.int32),
        lg_x: wp.array(dtype=vec),
        lg_v: wp.array(dtype=vec),
        lg_rad: wp.array(dtype=scalar),
    ):
        """The last good state's copy of row i (id, position, velocity, radius) where the output step passed its
        checks on the device: no row below ``rows[0]`` (the live count) non-finite or too fast (``bad``, as
        ``first_nonfinite`` left it) and the overlap guard not set. Queued behind the output's check, before the
        host reads it (Simulation._output_kernels): where a check failed nothing is copied, and the copy holds
        the state of the last output that passed."""
        i = wp.tid()
        live = rows[0]
        if i >= n or i >= live:
            return
        if bad[0] < live or bad[1] < live or overlap_row[0] != 0:
            return
        lg_pid[i] = pid[i]
        lg_x[i] = x[i]
        lg_v[i] = v[i]
        lg_rad[i] = rad[i]

    def guard_lists(
        status: wp.array(dtype=wp.int32), pair_cap: int, wall_cap: int, n_dev: wp.array(dtype=wp.int32),
        guard: wp.array(dtype=wp.int32),
    ):
        """A rebuild whose status the host reads later (``defer_rebuild``): between the lists' count
        and fill passes, stop the run on the device where the host must act first. ``status`` is the
        rebuild's read-back (_rb_status: [first non-finite row, first too-fast row, live count, pair
        slots, wall contacts, pairs, rows in use]): guard[0] = 1 when a list's total outgrew its
        arrays (``pair_cap`` / ``wall_cap`` slots; the fill passes then write nothing), 2 when a row
        is non-finite or too fast; either sets the live count n_dev[0] to 0, so that every later
        launch does nothing until the host has read the status (grown and filled, or raised)."""
        if status[3] > pair_cap or status[4] > wall_cap:
            guard[0] = 1
            n_dev[0] = 0
        elif status[0] < status[6] or status[1] < status[6]:
            guard[0] = 2
            n_dev[0] = 0

    def lane_kernel(name: str):
        """A kernel of the lane pass (:func:`lane_funcs`)."""
        return _kernel(lane_funcs()[name], name)

    full_cap = FULL_MAXREG_3D if dim == 3 else 0
    return Kernels(
        dict(
            scalar=scalar,
            vec=vec,
            spin_t=spin_t,
            vec3=vec3,
            books_in_integrate=ib,  # (change 64: integrate books the dissipative forces' whole work)
        ),
        dict(
            integrate=lambda: _kernel(integrate, "integrate"),
            tick=lambda: _kernel(tick, "tick"),
            tick_stop=lambda: _kernel(tick_stop, "tick_stop"),
            wrap_periodic=lambda: _kernel(wrap_periodic, "wrap_periodic"),
            kick=lambda: _kernel(kick, "kick"),
            cell_keys=lambda: _kernel(cell_keys, "cell_keys"),
            cell_bounds=lambda: _kernel(cell_bounds, "cell_bounds"),
            cell_keys_count=lambda: _kernel(cell_keys_count, "cell_keys_count"),
            cell_scatter=lambda: _kernel(cell_scatter, "cell_scatter"),
            cell_order=lambda: _kernel(cell_order, "cell_order"),
            reorder=lambda: _kernel(reorder, "reorder"),
            sell_order=lambda: _kernel(sell_order, "sell_order"),
            sell_widths=lambda: _kernel(sell_widths, "sell_widths"),
            sell_starts=lambda: _kernel(sell_starts, "sell_starts"),
            pair_search=lambda: _kernel(make_pair_search(1 if split else -1), "pair_search"),
            pair_count=lambda: _kernel(make_pair_search(0), "pair_search"),
            wall_search=lambda: _kernel(make_wall_search(1 if split else -1), "wall_search"),
            wall_count=lambda: _kernel(make_wall_search(0), "wall_search"),
            forces=lambda: _kernel(make_forces(False), "forces",
                                   feat.forces_cap or (PACKED_STATE_MAXREG if pstate and energy else 0)),
            forces_store=lambda: _kernel(make_forces(True), "forces_store"),
            forces_gather=lambda: _kernel(make_forces(False, True), "forces_gather"),
            forces_store_gather=lambda: _kernel(make_forces(True, True), "forces_store_gather"),
            forces_full=lambda: _kernel(make_forces(False, full=True), "forces_full", full_cap),
            forces_store_full=lambda: _kernel(make_forces(True, full=True), "forces_store_full", full_cap),
            forces_records=lambda: _kernel(make_forces(False, records=True), "forces_records"),
            forces_store_records=lambda: _kernel(make_forces(True, records=True), "forces_store_records"),
            gather_records=lambda: _kernel(gather_records, "gather_records"),
            pack_removed=lambda: _kernel(pack_removed, "pack_removed"),
            pack_rebuild=lambda: _kernel(pack_rebuild, "pack_rebuild"),
            rev_count=lambda: _kernel(rev_count, "rev_count"),
            rev_fill=lambda: _kernel(rev_fill, "rev_fill"),
            rev_sort=lambda: _kernel(rev_sort, "rev_sort"),
            book_flush=lambda: _kernel(book_flush, "book_flush"),
            cut_books=lambda: _kernel(cut_books, "cut_books"),
            wall_off_books=lambda: _kernel(wall_off_books, "wall_off_books"),
            pair_owner=lambda: _kernel(pair_owner, "pair_owner"),
            pair_forces=lambda: _kernel(pair_forces, "pair_forces"),
            forces_walls=lambda: _kernel(make_forces(False, False, True), "forces_walls"),
            pack_lanes=lambda: lane_kernel("pack_lanes"),
            forces_lanes=lambda: lane_kernel("forces_lanes"),
            particle_energy=lambda: _kernel(particle_energy, "particle_energy"),
            reduce_rows=lambda: _kernel(reduce_rows, "reduce_rows"),
            first_nonfinite=lambda: _kernel(first_nonfinite, "first_nonfinite"),
            keep_good=lambda: _kernel(keep_good, "keep_good"),
            list_span=lambda: _kernel(list_span, "list_span"),
            guard_lists=lambda: _kernel(guard_lists, "guard_lists"),
        ),
    )

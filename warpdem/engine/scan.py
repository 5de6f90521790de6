"""An exclusive prefix sum of int32 counts that allocates nothing while it runs (issue 8, change 71).

``wp.utils.array_scan`` takes CUB's temporary storage from the allocator at every call: in a CUDA
graph that is a memory-allocation node, and a conditional node's body may not hold one (the driver
refuses it: "Conditional body graph contains an unsupported operation (memory allocation)"). The
speculative rebuild (``Simulation._speculate_rebuild``) is such a body, so its list scans run here:

- ``scan_tiles``: tile b of :data:`TILE` counts scanned in one block (``tile_scan_exclusive``), its
  total stored into ``sums[b]`` (the counts past the array's end read as zero);
- the tile totals scanned the same way, in place, one level up (recursively: three levels hold
  ``TILE**3`` ~ 1.1e9 counts);
- ``add_tile_offsets``: each tile's scanned total added to its entries.

The scratch (one array per level) is :func:`scratch`'s, made by the host before any capture. Integer
sums: the result is the same as ``array_scan``'s, bit for bit, in any order of the blocks.
"""

from __future__ import annotations

import warp as wp

#: counts scanned per block (four a thread at :data:`BLOCK` threads)
TILE = 1024
#: threads per block on CUDA (the CPU runs a block on one thread)
BLOCK = 256


@wp.kernel
def scan_tiles(a: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.int32)):
    """out[bT : (b+1)T] = the exclusive scan of a[bT : (b+1)T]; sums[b] = their total (T = TILE)."""
    b = wp.tid()
    t = wp.tile_load(a, shape=TILE, offset=b * TILE)
    wp.tile_store(out, wp.tile_scan_exclusive(t), offset=b * TILE)
    wp.tile_store(sums, wp.tile_sum(t), offset=b)


@wp.kernel
def add_tile_offsets(sums: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.int32)):
    """out[i] += sums[i // TILE]: the scanned totals of the tiles before i's."""
    i = wp.tid()
    out[i] = out[i] + sums[i // TILE]


def levels(m: int) -> list[int]:
    """The tile totals' lengths per level for ``m`` counts, the last always 1 (one tile's total)."""
    out = []
    while m > TILE:
        m = (m + TILE - 1) // TILE
        out.append(m)
    return out + [1]


def enough(m: int, have: list[wp.array]) -> bool:
    """Whether the scratch ``have`` holds scans of ``m`` counts."""
    want = levels(m)
    return len(have) >= len(want) and all(h.shape[0] >= w for h, w in zip(have, want, strict=False))


def scratch(m: int, have: list[wp.array], device) -> list[wp.array]:
    """Scratch for scans of up to ``m`` counts: ``have`` where long enough, else new arrays (host only,
    never while a graph is captured)."""
    if enough(m, have):
        return have
    return [wp.zeros(w, dtype=wp.int32, device=device) for w in levels(m)]


def exclusive_scan(a: wp.array, out: wp.array, sums: list[wp.array], device) -> None:
    """``out[i] = a[0] + ... + a[i-1]`` over the whole of ``a`` (``out`` at least as long), with the
    scratch ``sums`` from :func:`scratch` (``a`` and ``out`` may be the same array)."""
    m = a.shape[0]
    nb = (m + TILE - 1) // TILE
    if nb == 0:
        return
    top = sums[0]
    wp.launch_tiled(scan_tiles, dim=[nb], inputs=[a, out, top], block_dim=BLOCK, device=device)
    if nb > 1:
        view = top if top.shape[0] == nb else top[:nb]
        exclusive_scan(view, view, sums[1:], device)
        wp.launch(add_tile_offsets, dim=m, inputs=[view, out], device=device)

"""Synthetic frames for the recording tests (no simulator needed).

``packing_frame``: discs on a jittered triangular lattice (2D) or spheres on a jittered cubic lattice
(3D) with contacts between a random subset of lattice neighbours, plus wall contacts for the bottom
row: realistic shapes, sizes and dtypes, fast to build even at 12,000 particles.

``arch_frame``: a hand-built semicircular arch of discs over a slot (see test_arch.py).
"""

from __future__ import annotations

import numpy as np

from warpdem.frame import Frame


def packing_frame(
    n: int = 300,
    *,
    dim: int = 2,
    dtype: type = np.float64,
    seed: int = 0,
    step: int = 0,
    time: float = 0.0,
    keep: float = 0.7,
    radius: float = 1.0e-3,
) -> Frame:
    rng = np.random.default_rng(seed)
    d = 2 * radius
    if dim == 2:
        cols = int(np.ceil(np.sqrt(n)))
        k = np.arange(n)
        row, col = k // cols, k % cols
        pos = np.stack([(col + 0.5 * (row % 2)) * d, row * d * np.sqrt(3) / 2], axis=1)
        # neighbours in the lattice: right, and the two above (offset depends on row parity)
        pairs = []
        right = (col + 1 < cols) & (k + 1 < n)
        pairs.append(np.stack([k[right], k[right] + 1], 1))
        for dc in (0, 1):
            cc = col + dc - (1 - row % 2)
            up = (cc >= 0) & (cc < cols) & ((row + 1) * cols + cc < n)
            pairs.append(np.stack([k[up], ((row + 1) * cols + cc)[up]], 1))
    else:
        side = int(np.ceil(n ** (1 / 3)))
        k = np.arange(n)
        ix, iy, iz = k % side, (k // side) % side, k // (side * side)
        pos = np.stack([ix, iz, iy], axis=1) * d  # y up
        pairs = []
        for step_k, ok in ((1, ix + 1 < side), (side, iy + 1 < side), (side * side, np.ones(n, bool))):
            ok = ok & (k + step_k < n)
            pairs.append(np.stack([k[ok], k[ok] + step_k], 1))
    pos = pos + rng.normal(0, 0.02 * radius, pos.shape)
    pairs = np.concatenate(pairs)
    pairs = pairs[rng.random(pairs.shape[0]) < keep]
    ids = rng.permutation(n).astype(np.int64) + 1000  # ids are not row numbers
    a, b = pairs[:, 0], pairs[:, 1]
    bottom = np.flatnonzero(pos[:, 1] < 0.5 * d)
    m_pp = a.size
    m = m_pp + bottom.size
    normal = np.empty((m, dim))
    diff = pos[a] - pos[b]
    normal[:m_pp] = diff / np.linalg.norm(diff, axis=1, keepdims=True)
    normal[m_pp:] = 0.0
    normal[m_pp:, 1] = 1.0
    point = np.empty((m, dim))
    point[:m_pp] = 0.5 * (pos[a] + pos[b])
    point[m_pp:] = pos[bottom]
    point[m_pp:, 1] -= radius
    i = np.concatenate([ids[a], ids[bottom]]).astype(np.int32)
    j = np.concatenate([ids[b], np.full(bottom.size, -1)]).astype(np.int32)
    fn = rng.exponential(0.05, m)
    ft = rng.normal(0, 0.01, (m, dim))
    spin = rng.normal(0, 5, n if dim == 2 else (n, 3))
    return Frame(
        step=step,
        time=time,
        dim=dim,
        id=ids,
        position=pos.astype(dtype),
        velocity=rng.normal(0, 0.05, (n, dim)).astype(dtype),
        radius=np.full(n, radius, dtype=dtype) * (1 + 0.05 * rng.random(n)).astype(dtype),
        spin=spin.astype(dtype),
        i=i,
        j=j,
        point=point.astype(dtype),
        normal=normal.astype(dtype),
        fn=fn.astype(dtype),
        ft=ft.astype(dtype),
        scalars={"kinetic_energy_J": float(rng.random()), "contact_count": float(m), "flow_rate_per_s": 12.5},
    )


def frames_equal(a: Frame, b: Frame, fields: tuple[str, ...]) -> bool:
    """Bit-exact equality (same dtype, shape and bytes) of the given fields."""
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            if x is not y:
                return False
            continue
        if name == "scalars":
            if x != y:
                return False
            continue
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            return False
    return True


def hopper_frame(
    *,
    width: float = 0.06,
    height: float = 0.05,
    radius: float = 1.0e-3,
    D: float = 0.012,
    dome: float = 0.008,
    seed: int = 0,
    step: int = 0,
    time: float = 0.0,
    dtype: type = np.float64,
) -> tuple[Frame, dict]:
    """A picture of a 2D flat-bottomed silo discharging: discs on a triangular lattice resting on
    the floor y = 0, a slot of width D centred at x = width/2, and the region under an elliptic
    dome of height ``dome`` above the slot emptied except for a few falling discs (no contacts).
    Contact forces grow with depth, times a random factor. Returns the frame and the orifice dict."""
    rng = np.random.default_rng(seed)
    d = 2 * radius
    x0 = width / 2
    rows = int(height / (d * np.sqrt(3) / 2))
    cols = int(width / d)
    pos, grid = [], {}
    for r in range(rows):
        for c in range(cols):
            x = radius + c * d + (radius if r % 2 else 0.0)
            y = radius + r * d * np.sqrt(3) / 2
            if x > width - radius:
                continue
            inside = ((x - x0) / (D / 2 + radius)) ** 2 + (y / dome) ** 2 < 1.0
            if inside:
                continue
            grid[(r, c)] = len(pos)
            pos.append((x, y))
    n_lat = len(pos)
    pairs = []
    for (r, c), k in grid.items():
        for rr_, cc in ((r, c + 1), (r + 1, c - 1 + r % 2), (r + 1, c + r % 2)):
            if (rr_, cc) in grid:
                pairs.append((k, grid[(rr_, cc)]))
    # a few falling discs under the dome (no contacts)
    for _ in range(6):
        pos.append((x0 + rng.uniform(-D / 3, D / 3), rng.uniform(-2 * d, dome - 2 * d)))
    pos = np.asarray(pos) + rng.normal(0, 0.01 * radius, (len(pos), 2))
    n = pos.shape[0]
    ids = np.arange(n, dtype=np.int64) * 3 + 7
    a, b = np.asarray(pairs).T
    depth = height - 0.5 * (pos[a, 1] + pos[b, 1])
    fn = 0.02 * (0.2 + depth / height) * rng.lognormal(0, 0.6, a.size)
    floor = np.flatnonzero(pos[:n_lat, 1] < 1.5 * radius)
    diff = pos[a] - pos[b]
    m = a.size + floor.size
    normal = np.zeros((m, 2))
    normal[: a.size] = diff / np.linalg.norm(diff, axis=1, keepdims=True)
    normal[a.size :, 1] = 1.0
    point = np.concatenate([0.5 * (pos[a] + pos[b]), pos[floor] - [0.0, radius]])
    fr = Frame(
        step=step,
        time=time,
        dim=2,
        id=ids,
        position=pos.astype(dtype),
        velocity=np.concatenate(
            [rng.normal(0, 0.01, (n_lat, 2)), rng.normal([0, -0.5], 0.05, (n - n_lat, 2))]
        ).astype(dtype),
        radius=np.full(n, radius, dtype=dtype),
        spin=rng.normal(0, 1, n).astype(dtype),
        i=np.concatenate([ids[a], ids[floor]]).astype(np.int32),
        j=np.concatenate([ids[b], np.full(floor.size, -1)]).astype(np.int32),
        point=point.astype(dtype),
        normal=normal.astype(dtype),
        fn=np.concatenate([fn, 0.03 * rng.lognormal(0, 0.3, floor.size)]).astype(dtype),
        ft=rng.normal(0, 0.002, (m, 2)).astype(dtype),
        scalars={"kinetic_energy_J": 1e-6 * (1 + seed), "contact_count": float(m)},
    )
    return fr, {"x0": x0, "y0": 0.0, "width": D}


def semicircle(
    n: int, radius: float, *, cx: float = 0.0, base: float | None = None
) -> tuple[np.ndarray, float]:
    """Centres of ``n`` touching discs of radius ``radius`` on a semicircle whose ends rest on the
    floor y = 0 (centres at height ``radius``), centred at ``cx``. Returns (centres, arch radius R):
    neighbours are 2 r apart, so R = r / sin(pi / (2 (n - 1))) and the apex centre is at r + R."""
    R = radius / np.sin(np.pi / (2 * (n - 1)))
    th = np.linspace(np.pi, 0.0, n)
    y0 = radius if base is None else base
    return np.stack([cx + R * np.cos(th), y0 + R * np.sin(th)], axis=1), R


def arch_frame(
    n: int = 9,
    radius: float = 1.0e-3,
    *,
    fn: float = 1.0,
    higher: float | None = None,
    floor_rows: int = 3,
    dtype: type = np.float64,
) -> tuple[Frame, dict, dict]:
    """A hand-built arch: ``n`` discs on a semicircle over a slot of width D = 2 (R - r) centred
    at x = 0 (the end discs sit on the floor at the slot edges), neighbours in contact with normal
    force ``fn``; ``floor_rows`` discs on the floor beyond each end (contacts fn). With ``higher``
    set, a second concentric semicircle of radius R + 2r whose contacts carry ``higher`` N lies on
    the first (contacts between the two layers carry ``higher`` too). Returns the frame, the
    orifice dict and facts: ``{"S": apex centre height (r + R for odd n), "ids": arch ids left to
    right, "D": width}``."""
    c, R = semicircle(n, radius)
    D = 2 * (R - radius)
    pos = [c]
    ids = [np.arange(n) + 100]
    pairs = [(ids[0][k], ids[0][k + 1], fn) for k in range(n - 1)]
    floor = []
    for side in (-1, 1):
        for k in range(1, floor_rows + 1):
            floor.append((side * (R + 2 * radius * k), radius))
    fid = np.arange(len(floor)) + 500
    pos.append(np.asarray(floor))
    ids.append(fid)
    for s, start in ((-1, 0), (1, floor_rows)):
        end = ids[0][0] if s < 0 else ids[0][-1]
        chain = [end] + [fid[start + k] for k in range(floor_rows)]
        pairs += [(chain[k], chain[k + 1], fn) for k in range(floor_rows)]
    if higher is not None:
        m = n + 2
        c2, R2 = semicircle(m, radius)
        scale = (R + 2 * radius) / R2
        c2 = np.stack([c2[:, 0] * scale, radius + (c2[:, 1] - radius) * scale], axis=1)
        hid = np.arange(m) + 300
        pos.append(c2)
        ids.append(hid)
        pairs += [(hid[k], hid[k + 1], higher) for k in range(m - 1)]
        for k in range(n):  # each lower disc touches the nearest upper one
            q = int(np.argmin(np.linalg.norm(c2 - c[k], axis=1)))
            pairs.append((ids[0][k], hid[q], higher))
    pos = np.concatenate(pos)
    ids = np.concatenate(ids).astype(np.int64)
    i, j, f = (np.asarray(v) for v in zip(*pairs, strict=True))
    row = {int(v): k for k, v in enumerate(ids)}
    pi, pj = pos[[row[int(v)] for v in i]], pos[[row[int(v)] for v in j]]
    nrm = (pi - pj) / np.linalg.norm(pi - pj, axis=1, keepdims=True)
    fr = Frame(
        step=0,
        time=0.0,
        dim=2,
        id=ids,
        position=pos.astype(dtype),
        velocity=np.zeros_like(pos, dtype=dtype),
        radius=np.full(ids.size, radius, dtype=dtype),
        spin=np.zeros(ids.size, dtype=dtype),
        i=i.astype(np.int32),
        j=j.astype(np.int32),
        point=(0.5 * (pi + pj)).astype(dtype),
        normal=nrm.astype(dtype),
        fn=f.astype(dtype),
        ft=np.zeros_like(pi, dtype=dtype),
    )
    facts = {"S": float(c[:, 1].max()), "ids": tuple(int(v) for v in ids[:n]), "D": D}
    return fr, {"x0": 0.0, "y0": 0.0, "width": D}, facts

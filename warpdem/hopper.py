"""Static description of a hopper scene: domain, walls, gate, orifice and fill region.

Frame: the orifice plane is at height 0 of the vertical axis (``y`` in 2D, ``z`` in 3D), gravity
points down it, the container spans ``x`` in [-width/2, width/2] (3D: depth ``y`` in
[-depth/2, depth/2]); the orifice is centred at ``x = orifice_offset_m``. Below the floor is a drop
zone of ``drop_height_m``: a particle whose centre leaves the domain (below ``domain.lo``) is
removed by the engine and counted. Grains are counted as discharged when their centre crosses
the orifice plane downwards inside the opening (:meth:`HopperGeometry.crossed_orifice`).

Walls (2D): one closed polyline of :class:`~warpdem.walls.Segment` from the top of the left wall
down, along the floor (or the wedge), across the slot and up the right wall::

    side_left, floor_left | wedge_left, gate, floor_right | wedge_right, side_right

The floor segments end exactly at the slot edges ``x = xc -+ D/2`` (sharp corners: the engine's
segment end-point contact). The gate spans the slot and is the wall named ``"gate"``; it is
built with ``open_at = None`` and the run loop switches it off after settling
(:meth:`HopperGeometry.with_gate_open_at` returns the geometry with the gate's ``open_at`` set).

Walls (3D): side planes at ``x = -+width/2`` (and at ``y = -+depth/2`` when the depth is walled),
the floor and the gate. A slot floor is two :class:`~warpdem.walls.Rect` strips spanning the
depth with edges at ``x = xc -+ D/2``, the gate a Rect across the slot. On a periodic depth the
floor and gate Rects reach ``d_max`` beyond the period on each side (``y`` in
``[-depth/2 - d_max, depth/2 + d_max]``): positions are wrapped only at neighbour-list rebuilds,
so a particle may sit slightly past the box edge between rebuilds and would otherwise meet the
Rect's edge (a spurious rounded-edge contact, or a fall through). Walls are not imaged
periodically, so the overhang adds no contacts. A circular orifice is a floor with a circular
hole, a :class:`~warpdem.walls.HoledPlane` (re-exported here); its gate is a square Rect under the hole,
``gap`` below the floor plane so that a particle resting on the floor never touches both.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from warpdem.config import Config
from warpdem.fill import FillRegion, layout, make_rng, sample_radii
from warpdem.walls import Domain, HoledPlane, Motion, Plane, Rect, Segment, Wall

__all__ = ["GATE_NAME", "HoledPlane", "Orifice", "HopperGeometry", "build_hopper"]

GATE_NAME = "gate"
#: clearance kept between initial particles, as a fraction of the mean diameter
GAP_FRACTION = 0.05


@dataclass(frozen=True, eq=False)
class Orifice:
    """The opening in the floor.

    ``kind``: "slot" (2D slot; 3D slot along the depth y) or "circle". ``axis``: the vertical
    axis index; ``height_m``: the plane's height (y0 in 2D, z0 in 3D) [m]; ``center``: (dim,) [m]
    centre of the opening on the plane; ``width_m``: slot width D or circle diameter [m];
    ``length_m``: the length rates are given per (2D: disc thickness; 3D slot: depth; circle:
    None); ``periods``: (dim,) period [m] of each periodic axis, 0 elsewhere."""

    kind: str
    dim: int
    axis: int
    height_m: float
    center: np.ndarray
    width_m: float
    length_m: float | None
    periods: np.ndarray

    @property
    def radius_m(self) -> float:
        return 0.5 * self.width_m

    @property
    def area(self) -> float:
        """Opening size: D [m] in 2D (per unit thickness), D*depth or pi R^2 [m^2] in 3D."""
        if self.kind == "circle":
            return math.pi * self.radius_m**2
        return self.width_m * (1.0 if self.dim == 2 or self.length_m is None else self.length_m)

    def in_opening(self, pos: np.ndarray) -> np.ndarray:
        """(n,) bool: the horizontal position of ``pos`` (n, dim) lies inside the opening."""
        pos = np.asarray(pos, dtype=np.float64).reshape(-1, self.dim)
        dx = pos[:, 0] - self.center[0]
        if self.kind == "slot":
            return np.abs(dx) <= 0.5 * self.width_m
        dy = pos[:, 1] - self.center[1]
        if self.periods[1] > 0:
            dy = dy - self.periods[1] * np.round(dy / self.periods[1])
        return dx * dx + dy * dy <= self.radius_m**2

    def crossing(self, prev_pos: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mask, frac)``: which particles' centres went from at/above the plane to below it
        inside the opening between ``prev_pos`` and ``pos`` (both (n, dim) [m], the same particles
        in the same order), and the fraction of the step at which they crossed (NaN if not)."""
        a = np.asarray(prev_pos, dtype=np.float64).reshape(-1, self.dim)
        b = np.asarray(pos, dtype=np.float64).reshape(-1, self.dim)
        if a.shape != b.shape:
            raise ValueError(f"prev_pos {a.shape} and pos {b.shape} differ")
        h = self.height_m
        down = (a[:, self.axis] >= h) & (b[:, self.axis] < h)
        frac = np.full(a.shape[0], np.nan)
        if not down.any():
            return down, frac
        d = b[down] - a[down]
        per = self.periods
        d = np.where(per > 0, d - per * np.round(d / np.where(per > 0, per, 1.0)), d)  # minimum image
        f = (a[down, self.axis] - h) / (a[down, self.axis] - b[down, self.axis])
        at = a[down] + f[:, None] * d
        inside = self.in_opening(at)
        mask = np.zeros_like(down)
        idx = np.flatnonzero(down)[inside]
        mask[idx] = True
        frac[idx] = f[inside]
        return mask, frac

    def crossed(self, prev_pos: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(n,) bool mask of discharge events in this step (see :meth:`crossing`)."""
        return self.crossing(prev_pos, pos)[0]


@dataclass(frozen=True, eq=False)
class HopperGeometry:
    """Everything static about a hopper scene (see the module doc for the frame and walls).

    ``domain``: the simulation box; ``walls``: side walls, floor parts / wedge walls and the gate;
    ``orifice``: the opening; ``fill``: where initial particles go (``fill.target_height_m`` is
    the expected settled bed height); ``gravity``: (dim,) [m/s^2]; ``kind``: the geometry kind;
    ``initial_top_m``: the top of the initial loose packing [m]."""

    dim: int
    kind: str
    domain: Domain
    walls: list[Wall | HoledPlane]
    orifice: Orifice
    fill: FillRegion
    gravity: np.ndarray
    initial_top_m: float

    @property
    def vertical_axis(self) -> int:
        return self.dim - 1

    def gate_indices(self) -> list[int]:
        """Indices into ``walls`` of the gate wall(s) (name ``"gate"``)."""
        return [i for i, w in enumerate(self.walls) if w.name == GATE_NAME]

    def with_gate_open_at(self, t_s: float | None) -> HopperGeometry:
        """The same geometry with the gate's ``open_at`` set to ``t_s`` [s] (None: closed)."""
        walls = [dataclasses.replace(w, open_at=t_s) if w.name == GATE_NAME else w for w in self.walls]
        return dataclasses.replace(self, walls=walls)

    def crossed_orifice(self, prev_pos: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(n,) bool: centres that crossed the orifice plane downwards inside the opening."""
        return self.orifice.crossed(prev_pos, pos)

    def in_silo(self, pos: np.ndarray) -> np.ndarray:
        """(n,) bool: centres at or above the orifice plane (still in the container)."""
        pos = np.asarray(pos, dtype=np.float64).reshape(-1, self.dim)
        return pos[:, self.vertical_axis] >= self.orifice.height_m

    def above_orifice(self, pos: np.ndarray) -> np.ndarray:
        """(n,) bool: centres in the container directly above the opening. A run whose flow has
        stopped with such particles is clogged; with none, it is drained."""
        return self.in_silo(pos) & self.orifice.in_opening(pos)


def _fill_region(cfg: Config, top_m: float, gap: float) -> FillRegion:
    g = cfg.geometry
    d_max = cfg.particles.size.d_max_m
    half_w = 0.5 * g.width_m
    common = dict(
        dim=cfg.dim,
        x_lo_m=-half_w,
        x_hi_m=half_w,
        floor_m=0.0,
        top_m=top_m,
        gap_m=gap,
        d_max_m=d_max,
        target_height_m=cfg.fill_height_m,
        center_x_m=g.orifice_offset_m,
        aperture_m=g.aperture_m,
    )
    if g.kind == "wedge2d":
        assert g.half_angle_deg is not None
        return FillRegion(**common, wedge_half_angle_rad=math.radians(g.half_angle_deg))
    if cfg.dim == 3:
        assert g.depth_m is not None
        return FillRegion(
            **common, y_lo_m=-0.5 * g.depth_m, y_hi_m=0.5 * g.depth_m, depth_periodic=bool(g.depth_periodic)
        )
    return FillRegion(**common)


def _walls_2d(cfg: Config, top: float) -> list[Wall | HoledPlane]:
    g = cfg.geometry
    hw, xc, a = 0.5 * g.width_m, g.orifice_offset_m, 0.5 * g.aperture_m
    wm, gm = g.wall_material, g.gate_material
    gate = Segment((xc - a, 0.0), (xc + a, 0.0), material=gm, name=GATE_NAME)
    if g.kind == "silo2d":
        return [
            Segment((-hw, top), (-hw, 0.0), material=wm, name="side_left"),
            Segment((-hw, 0.0), (xc - a, 0.0), material=wm, name="floor_left"),
            gate,
            Segment((xc + a, 0.0), (hw, 0.0), material=wm, name="floor_right"),
            Segment((hw, 0.0), (hw, top), material=wm, name="side_right"),
        ]
    assert g.half_angle_deg is not None
    yw = (hw - a) / math.tan(math.radians(g.half_angle_deg))  # where the wedge meets the walls
    return [
        Segment((-hw, top), (-hw, yw), material=wm, name="side_left"),
        Segment((-hw, yw), (xc - a, 0.0), material=wm, name="wedge_left"),
        gate,
        Segment((xc + a, 0.0), (hw, yw), material=wm, name="wedge_right"),
        Segment((hw, yw), (hw, top), material=wm, name="side_right"),
    ]


def _walls_3d(cfg: Config, gap: float) -> list[Wall | HoledPlane]:
    g = cfg.geometry
    assert g.depth_m is not None
    hw, hd, xc, a = 0.5 * g.width_m, 0.5 * g.depth_m, g.orifice_offset_m, 0.5 * g.aperture_m
    wm, gm = g.wall_material, g.gate_material
    # floor/gate half-extent along the depth: a d_max overhang on a periodic depth (module doc)
    hdf = hd + cfg.particles.size.d_max_m if g.depth_periodic else hd
    walls: list[Wall | HoledPlane] = [
        Plane((-hw, 0.0, 0.0), (1.0, 0.0, 0.0), material=wm, name="side_left"),
        Plane((hw, 0.0, 0.0), (-1.0, 0.0, 0.0), material=wm, name="side_right"),
    ]
    if not g.depth_periodic:
        walls += [
            Plane((0.0, -hd, 0.0), (0.0, 1.0, 0.0), material=wm, name="side_front"),
            Plane((0.0, hd, 0.0), (0.0, -1.0, 0.0), material=wm, name="side_back"),
        ]
    if g.orifice == "slot":
        left, right = xc - a, xc + a
        walls += [
            Rect(
                (0.5 * (-hw + left), 0.0, 0.0),
                (0.5 * (left + hw), 0.0, 0.0),
                (0.0, hdf, 0.0),
                material=wm,
                name="floor_left",
            ),
            Rect((xc, 0.0, 0.0), (a, 0.0, 0.0), (0.0, hdf, 0.0), material=gm, name=GATE_NAME),
            Rect(
                (0.5 * (right + hw), 0.0, 0.0),
                (0.5 * (hw - right), 0.0, 0.0),
                (0.0, hdf, 0.0),
                material=wm,
                name="floor_right",
            ),
        ]
    else:
        walls += [
            HoledPlane((xc, 0.0, 0.0), (0.0, 0.0, 1.0), a, material=wm, name="floor"),
            Rect((xc, 0.0, -0.5 * gap), (a, 0.0, 0.0), (0.0, a, 0.0), material=gm, name=GATE_NAME),
        ]
    return walls


def build_hopper(cfg: Config) -> HopperGeometry:
    """The static hopper description of a validated scene (deterministic by the scene seed).

    The domain is sized from the actual initial packing (the same one :func:`warpdem.fill.
    initial_particles` returns): its top is the packing's top (or the wedge top, or the expected
    bed height, whichever is highest) plus ``geometry.headroom_m``."""
    g = cfg.geometry
    dim = cfg.dim
    size = cfg.particles.size
    d_max = size.d_max_m
    gap = GAP_FRACTION * size.mean_m(dim)
    radii = sample_radii(cfg)
    probe = layout(_fill_region(cfg, math.inf, gap), radii, make_rng(cfg.scene.seed, "fill"))
    initial_top = float(np.max(probe[:, dim - 1] + radii)) + gap
    top = max(initial_top, cfg.fill_height_m)
    if g.kind == "wedge2d":
        assert g.half_angle_deg is not None
        top = max(top, 0.5 * (g.width_m - g.aperture_m) / math.tan(math.radians(g.half_angle_deg)))
    top += g.headroom_m
    hw = 0.5 * g.width_m
    if dim == 2:
        domain = Domain((-hw - d_max, -g.drop_height_m), (hw + d_max, top))
        walls = _walls_2d(cfg, top)
        length = cfg.particles.thickness_m
        periods = np.zeros(2)
        center = np.array([g.orifice_offset_m, 0.0])
        kind = "slot"
    else:
        assert g.depth_m is not None and g.orifice is not None
        hd = 0.5 * g.depth_m
        if g.depth_periodic:
            domain = Domain((-hw - d_max, -hd, -g.drop_height_m), (hw + d_max, hd, top), periodic=(False, True, False))
        else:
            domain = Domain((-hw - d_max, -hd - d_max, -g.drop_height_m), (hw + d_max, hd + d_max, top))
        walls = _walls_3d(cfg, gap)
        length = g.depth_m if g.orifice == "slot" else None
        periods = np.array([0.0, g.depth_m if g.depth_periodic else 0.0, 0.0])
        center = np.array([g.orifice_offset_m, 0.0, 0.0])
        kind = g.orifice
    orifice = Orifice(
        kind=kind,
        dim=dim,
        axis=dim - 1,
        height_m=0.0,
        center=center,
        width_m=g.aperture_m,
        length_m=length,
        periods=periods,
    )
    if g.vibration_amplitude_m > 0.0:  # the whole container vibrates vertically
        amp = np.zeros(dim)
        amp[dim - 1] = g.vibration_amplitude_m
        shake = Motion(tuple(np.zeros(dim)), tuple(amp), g.vibration_frequency_Hz)
        walls = [dataclasses.replace(w, motion=shake) for w in walls]
    gravity = np.zeros(dim)
    gravity[dim - 1] = -cfg.scene.gravity_m_s2
    return HopperGeometry(
        dim=dim,
        kind=g.kind,
        domain=domain,
        walls=walls,
        orifice=orifice,
        fill=_fill_region(cfg, top, gap),
        gravity=gravity,
        initial_top_m=initial_top,
    )

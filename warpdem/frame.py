"""A snapshot of the simulation on the host, as the run loop hands it to writers.

All arrays are numpy, SI units. ``dim`` is 2 or 3. Fields a writer did not ask for may be
``None`` (the loop copies off the device only the union of fields the writers due asked for).

Particle fields (n = live particles):
    id        (n,) int64      stable particle id (survives reordering and removal)
    position  (n, dim) float  centre position [m]
    velocity  (n, dim) float  [m/s]
    radius    (n,) float      [m]
    spin      (n,) float in 2D (angular velocity about z [rad/s]); (n, 3) in 3D

Contact fields (m = contacts with overlap > 0; wall contacts have ``j = -1 - wall_index``):
    i, j      (m,) int32      particle ids (``id`` values, not array rows), or a wall code for j
    point     (m, dim) float  contact point [m]
    normal    (m, dim) float  unit normal, from j towards i
    fn        (m,) float      normal force magnitude on i [N] (>= 0 when clipped)
    ft        (m, dim) float  tangential force on i [N]

Scalars: ``scalars`` maps names (with units, e.g. ``"kinetic_energy_J"``) to floats.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PARTICLE_FIELDS = ("id", "position", "velocity", "radius", "spin")
CONTACT_FIELDS = ("i", "j", "point", "normal", "fn", "ft")
ALL_FIELDS = frozenset(PARTICLE_FIELDS + CONTACT_FIELDS + ("scalars",))


@dataclass
class Frame:
    step: int
    time: float
    dim: int
    id: np.ndarray | None = None
    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    radius: np.ndarray | None = None
    spin: np.ndarray | None = None
    i: np.ndarray | None = None
    j: np.ndarray | None = None
    point: np.ndarray | None = None
    normal: np.ndarray | None = None
    fn: np.ndarray | None = None
    ft: np.ndarray | None = None
    scalars: dict[str, float] = field(default_factory=dict)

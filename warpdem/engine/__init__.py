"""The DEM engine: static scene, kernels built per feature set, and the Simulation.

Importing this package imports Warp.
"""

from warpdem.engine.scene import Features, LinearContact, Scene, SceneError
from warpdem.engine.simulation import Gauge, Simulation, SimulationError

__all__ = ["Features", "Gauge", "LinearContact", "Scene", "SceneError", "Simulation", "SimulationError"]

"""warpdem: discrete element method for granular flow through an aperture, in NVIDIA Warp.

Kernels run on ``cpu`` and ``cuda:0`` from the same source. Importing :mod:`warpdem`
does not import Warp; the engine is in :mod:`warpdem.engine`.
"""

__version__ = "0.1.0"

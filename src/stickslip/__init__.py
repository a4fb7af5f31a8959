"""stickslip: the stochastic stick-slip model of sheared granular matter (Baldassarri et al.,
PRL 96, 118002, 2006) and its domain-wall (ABBM) limit.

Monte Carlo: :func:`simulate` (numba kernels built from the scene's effects).
Scenes: :func:`load_scene`, :func:`preset_names`.
"""

from .errors import ResolutionError, SceneError
from .results import DriveResult, SimulationResult, force_spectrum
from .scene import Scene, load_scene, preset_names
from .simulate import Problem, simulate, simulate_drive

__version__ = "0.1.0"

__all__ = [
    "DriveResult", "Problem", "ResolutionError", "Scene", "SceneError", "SimulationResult",
    "force_spectrum", "load_scene", "preset_names", "simulate", "simulate_drive",
]

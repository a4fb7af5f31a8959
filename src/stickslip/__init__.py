"""stickslip: the stochastic stick-slip model of sheared granular matter (Baldassarri et al.,
PRL 96, 118002, 2006) and its domain-wall (ABBM) limit.

Monte Carlo: :func:`simulate` (numba kernels built from the scene's effects).
Fokker-Planck: :func:`solve_stationary`, :func:`evolve` (py-pde), :func:`fp_summary`.
Scenes: :func:`load_scene`, :func:`preset_names`.
"""

from .errors import ResolutionError, SceneError
from .fokker_planck import EvolutionResult, FokkerPlanckSolution, evolve, fp_summary, solve_stationary
from .results import DriveResult, SimulationResult, force_spectrum
from .scene import Scene, load_scene, preset_names
from .simulate import Problem, simulate, simulate_drive

__version__ = "0.1.0"

__all__ = [
    "DriveResult", "EvolutionResult", "FokkerPlanckSolution", "Problem", "ResolutionError", "Scene", "SceneError", "SimulationResult",
    "evolve", "force_spectrum", "fp_summary", "load_scene", "preset_names", "simulate", "simulate_drive",
    "solve_stationary",
]

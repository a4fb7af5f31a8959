"""stickslip: the stochastic stick-slip model of sheared granular matter (Baldassarri et al.,
PRL 96, 118002, 2006) and its domain-wall (ABBM) limit.

Monte Carlo: :func:`simulate` (numba kernels built from the scene's effects).
Fokker-Planck: :func:`solve_stationary`, :func:`evolve` (py-pde), :func:`fp_summary`.
Scenes: :func:`load_scene`, :func:`preset_names`.
"""

from .errors import ResolutionError, ResolutionWarning, SceneError
from .results import DriveResult, SimulationResult, force_spectrum
from .scene import Scene, load_scene, preset_names
from .simulate import Problem, simulate, simulate_drive

__version__ = "0.1.0"

# The Fokker-Planck names load on first use: py-pde and its numba set-up cost ~1 s at import,
# which the Monte Carlo and the command line's other commands do not need.
_FOKKER_PLANCK = ("EvolutionResult", "FokkerPlanckSolution", "MonteCarloReference", "evolve",
                  "fp_summary", "monte_carlo_reference", "solve_stationary")


def __getattr__(name):
    if name in _FOKKER_PLANCK:
        from . import fokker_planck

        return getattr(fokker_planck, name)
    raise AttributeError(f"module 'stickslip' has no attribute {name!r}")

__all__ = [
    "DriveResult", "EvolutionResult", "FokkerPlanckSolution", "MonteCarloReference", "Problem", "ResolutionError", "ResolutionWarning", "Scene", "SceneError", "SimulationResult",
    "evolve", "force_spectrum", "fp_summary", "load_scene", "monte_carlo_reference", "preset_names", "simulate", "simulate_drive",
    "solve_stationary",
]

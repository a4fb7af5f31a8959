"""stickslip: the stochastic stick-slip model of sheared granular matter (Baldassarri et al.,
PRL 96, 118002, 2006) and its domain-wall (ABBM) limit.

Monte Carlo: :func:`simulate` (numba kernels built from the scene's effects), in
:mod:`stickslip.monte_carlo`.
Fokker-Planck: :func:`solve_stationary`, :func:`evolve` (py-pde), :func:`fp_summary`.
Scenes: :func:`load_scene`, :func:`preset_names`.
"""

from .errors import ResolutionError, ResolutionWarning, SceneError
from .lazy import lazy_attributes
from .scene import Scene, load_scene, preset_names

__version__ = "0.1.0"

# Names that load on first use, with the module that holds them: the Monte Carlo's import
# brings numba (~0.3 s CPU), the Fokker-Planck's py-pde (~1 s), which `stickslip show`,
# `--help` and the scene functions do not need.
_LAZY = {
    **dict.fromkeys(("DriveResult", "SimulationResult", "force_spectrum"), "results"),
    **dict.fromkeys(("Problem", "simulate", "simulate_drive"), "monte_carlo.simulation"),
    **dict.fromkeys(
        (
            "EvolutionResult",
            "FokkerPlanckSolution",
            "MonteCarloReference",
            "evolve",
            "fp_summary",
            "monte_carlo_reference",
            "solve_stationary",
        ),
        "fokker_planck",
    ),
}


__getattr__ = lazy_attributes(__name__, _LAZY)


__all__ = [
    "DriveResult",
    "EvolutionResult",
    "FokkerPlanckSolution",
    "MonteCarloReference",
    "Problem",
    "ResolutionError",
    "ResolutionWarning",
    "Scene",
    "SceneError",
    "SimulationResult",
    "evolve",
    "force_spectrum",
    "fp_summary",
    "load_scene",
    "monte_carlo_reference",
    "preset_names",
    "simulate",
    "simulate_drive",
    "solve_stationary",
]

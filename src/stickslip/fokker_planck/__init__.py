"""Fokker-Planck solver of the stick-slip model: stationary density and time evolution.

The form follows the scene (recorded as ``stats["dimension"]``):

* 1-D CIR in v for overdamped scenes (no inertia; linear friction; a = 0).  Overdamped scenes
  with a > 0 are refused with :class:`~stickslip.errors.ResolutionError` (their state is
  (v, f); not implemented).
* 2-D (v, u = k x - f) for inertial scenes with a = 0, including the deterministic scene
  (D = 0): then the u fluxes are pure upwind and the stationary density is the limit cycle
  smeared by the scheme's numerical diffusion (first order).
* the full model (a > 0): by default the 3-D (v, x, u = k x - f) finite volumes, u graded at
  the release line (``fp.form = "xu"``); with ``fp.form = "hermite"`` Hermite modes in f,
  each a 2-D (v, u) block of the a = 0 form, coupled through the confinement
  (:mod:`.forms.hermite`, modes ``fp.modes``): the accurate form at the paper's parameters, not
  positive by construction elsewhere (``stats["negative_mass"]``).  Both stationary and in
  time (:func:`evolve`).

See :mod:`.discretisation` for the scheme (the forms in :mod:`.forms`, one module each, over
:mod:`.grids`, :mod:`.fluxes` and :mod:`.bounds`) and :mod:`.evolution` for the py-pde
evolution (the equation in :mod:`.equation`, the implicit-Euler steppers in :mod:`.steppers`,
their linear solves in :mod:`.shifted` over the pinned system of :mod:`.linear`).

Public API: :func:`solve_stationary`, :class:`FokkerPlanckSolution`, :func:`evolve`,
:class:`EvolutionResult`, :class:`FokkerPlanckPDE`, :func:`fp_summary`, :func:`plot_fp`,
:func:`log_edges`, :func:`discretise`, :func:`choose_dimension`; the Monte-Carlo reference
the solutions are checked against, :func:`monte_carlo_reference` (a
:class:`MonteCarloReference`).
"""

from .compare import MonteCarloReference, monte_carlo_reference
from .discretisation import Discretisation, choose_dimension, discretise
from .equation import FokkerPlanckPDE
from .evolution import EvolutionResult, evolve
from .solution import FokkerPlanckSolution, log_edges
from .stationary import solve_stationary
from .summary import fp_summary, plot_fp

__all__ = [
    "Discretisation",
    "EvolutionResult",
    "FokkerPlanckPDE",
    "FokkerPlanckSolution",
    "MonteCarloReference",
    "choose_dimension",
    "discretise",
    "evolve",
    "fp_summary",
    "log_edges",
    "monte_carlo_reference",
    "plot_fp",
    "solve_stationary",
]

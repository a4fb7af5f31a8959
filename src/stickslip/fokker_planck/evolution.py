"""Time evolution of the Fokker-Planck density with py-pde: :func:`evolve` and its result.

The equation is :class:`~.equation.FokkerPlanckPDE` (the generator on a py-pde field in
cell-index coordinates), the default steppers :class:`~.steppers.AdaptiveEulerSolver` and
:class:`~.steppers.GeneratorEulerSolver` (implicit Euler: the problem is stiff, cells of 1e-8
rad/s near v = 0 and rates up to ~1e11 /s); py-pde's ``scipy`` solver (BDF, Radau) with the
sparse Jacobian works too but refactorises at every step change.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..blas import single_blas_thread
from ..errors import SceneError
from ..inputs import check_positive, evolve_arguments
from .discretisation import Discretisation, discretise
from .equation import FokkerPlanckPDE, field_layout
from .forms.hermite import HermiteDiscretisation, HermiteSolution
from .solution import FokkerPlanckSolution
from .steppers import (
    DT_GROWTH_STATIONARY,
    EULER_TOL,
    STATIONARY_TOL,
    AdaptiveEulerSolver,
    GeneratorEulerSolver,
    first_step,
)

__all__ = [
    "FokkerPlanckPDE",
    "EvolutionResult",
    "GeneratorEulerSolver",
    "AdaptiveEulerSolver",
    "evolve",
    "field_layout",
]

#: The solver named in ``final.stats["solver"]`` for each method (the others: py-pde scipy).
SOLVER_NAMES = {
    "auto": "py-pde AdaptiveEulerSolver",
    "explicit": "py-pde explicit",
    "implicit-euler": "py-pde GeneratorEulerSolver",
}


@dataclass
class EvolutionResult:
    """Result of :func:`evolve`.

    Attributes
    ----------
    final : FokkerPlanckSolution
        The density at the end (``stats`` has ``t_end``, ``wall_time``, py-pde ``info``).
    storage : pde.MemoryStorage or None
        Stored fields (masses in the field layout) at the tracker times.
    times : ndarray
        Stored times, s.
    stuck_fraction, mean_velocity : ndarray
        Time series at the stored times (fraction; rad/s).
    info : dict
        py-pde solver diagnostics.
    """

    final: FokkerPlanckSolution
    storage: Any
    times: np.ndarray
    stuck_fraction: np.ndarray
    mean_velocity: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


def _start(disc, initial) -> np.ndarray:
    """The unknowns of the start ``initial`` (see :func:`evolve`), mass one."""
    n = disc.n_unknowns
    hermite = isinstance(disc, HermiteDiscretisation)
    if isinstance(initial, HermiteSolution) and hermite:
        m0 = np.asarray(initial.modes, float).T.ravel().copy()
    elif isinstance(initial, FokkerPlanckSolution):
        m0 = np.asarray(initial.masses, float).copy()
        if hermite and m0.size == disc.n_block:  # the (v, u) marginal: f at its stationary law
            full = np.zeros(n)
            full[0 :: disc.modes + 1] = m0
            m0 = full
    elif isinstance(initial, str):
        m0 = np.zeros(n)
        if initial == "stuck":
            m0[disc.pin] = 1.0
        else:  # "uniform" (checked by evolve_arguments): equal mass in every cell, f's law
            step = disc.modes + 1 if hermite else 1
            m0[0::step] = 1.0
    else:
        m0 = np.asarray(initial, float).copy()
    if m0.shape != (n,):
        raise ValueError(f"initial has shape {m0.shape}, expected ({n},)")
    return m0 / _mass(disc, m0)


def _mass(disc, m: np.ndarray) -> float:
    """Total mass of the unknowns ``m`` (the Hermite form's: mode 0's)."""
    if isinstance(disc, HermiteDiscretisation):
        return float(m[0 :: disc.modes + 1].sum())
    return float(m.sum())


def _solution(disc, m: np.ndarray) -> FokkerPlanckSolution:
    """The density of the unknowns ``m`` as a solution (the Hermite form's: with its modes)."""
    if isinstance(disc, HermiteDiscretisation):
        modes = disc.mode_masses(m).copy()
        return HermiteSolution(disc, modes[0].copy(), modes=modes)
    return FokkerPlanckSolution(disc, m)


@single_blas_thread
def evolve(
    scene,
    t_range: float | tuple[float, float] | None = None,
    V: float | None = None,
    *,
    initial: str | np.ndarray | FokkerPlanckSolution = "stuck",
    grid: dict[str, Any] | None = None,
    interval: float | None = None,
    tracker: Any = None,
    steady_tol: float | None = None,
    method: str = "auto",
    rtol: float | None = None,
    atol: float = 1e-10,
    dt: float | None = None,
    stationary_tol: float | None = STATIONARY_TOL,
    dt_max: float | None = None,
    disc: Discretisation | None = None,
) -> EvolutionResult:
    """Evolve the Fokker-Planck density from a start with py-pde.

    Parameters
    ----------
    scene : stickslip.scene.Scene, str or Path
        The scene, or a preset name / TOML path (form and grid as in :func:`solve_stationary`,
        the Hermite form of the full model included: its modes evolve together).
    t_range : float, (float, float) or None
        End time, or (start, end), in s.  With ``method = "auto"`` the run stops earlier
        once the density is stationary (``stationary_tol``).  None (the default): *until
        stationary*, from t = 0 with no end time and, unless ``rtol`` is given, no step error
        control: implicit Euler steps growing :data:`DT_GROWTH_STATIONARY`-fold a step (the
        transient is not resolved; the stored states are the steps', at geometric times).
    V : float, optional
        Drive (rad/s), default the scene's first.
    initial : {"stuck", "uniform"}, ndarray or FokkerPlanckSolution
        ``"stuck"``: all mass stuck just before the release line (1-D: at the cell nearest V;
        the Hermite form: with f at its stationary law); ``"uniform"``: equal mass in every
        cell; an array of unknown masses; or a solution on the same grid.
    grid : dict, optional
        Grid overrides (ignored when ``disc`` is given).
    interval : float, optional
        Storage/tracker interval, s (default: 1/50 of the time span; until stationary: the
        times ``dt 16^k``, ``dt`` the first step).
    tracker : py-pde tracker or list, optional
        Extra trackers (e.g. ``"progress"``).
    steady_tol : float, optional
        If given, a ``pde.SteadyStateTracker`` checked every ``interval`` stops the run once
        ``max |G m| <= steady_tol`` (mass per second, using the exact rate of the generator).
    method : {"auto", "implicit-euler", "BDF", "Radau", "LSODA", "explicit"}
        ``"auto"`` (default): :class:`AdaptiveEulerSolver` (linearly implicit Euler, steps
        grown on a ladder of powers of two with one factorisation per step size, the
        stationarity stop ``stationary_tol``).  ``"implicit-euler"``:
        :class:`GeneratorEulerSolver` (fixed ``dt``, one factorisation, exact mass; first
        order).  ``"BDF"``, ``"Radau"``, ``"LSODA"``: ``solve_ivp`` through py-pde's ``scipy``
        solver with the sparse generator as the Jacobian (refactorised as the step changes:
        slow beyond small grids).  ``"explicit"``: py-pde's adaptive explicit solver (only for
        tiny, non-stiff grids).
    rtol : float, optional
        ``"auto"``: the local error allowed per step (L1 change of the masses, default
        :data:`EULER_TOL`; until stationary, default none); the ODE solvers: their relative
        tolerance (default 1e-6).  For a transient to plot, 1e-3.
    atol : float
        Absolute tolerance of the ODE solvers (mass units).
    dt : float, optional
        Step of ``"implicit-euler"`` (s; required there); first step of ``"auto"``
        (default :data:`DT_FIRST`).
    stationary_tol : float or None
        ``"auto"`` only: stop once the estimated L1 distance of the masses from the
        stationary ones is below this (default :data:`STATIONARY_TOL`); None runs to the end.
    dt_max : float, optional
        ``"auto"`` only: the largest step, s (default unbounded).
    disc : Discretisation, optional
        Reuse a discretisation (e.g. the one of a stationary solution).

    Returns
    -------
    EvolutionResult
        ``final.stats`` holds ``steps`` (the solver's step count), ``t_reached`` (s),
        ``stationary`` (whether the stationarity stop ended the run) and ``cpu_time`` (s);
        ``info["solver"]`` the solver's counters.

    Raises
    ------
    SceneError
        A bad argument (:class:`~stickslip.errors.InputTypeError` for one of the wrong kind),
        see :mod:`stickslip.inputs`; ``method`` must be one of
        :data:`stickslip.inputs.EVOLVE_METHODS`.
    """
    scene, t_range, V, grid = evolve_arguments(
        scene, t_range, V, initial, grid, interval, steady_tol, method, rtol, atol, dt, disc
    )
    check_positive("stationary_tol", stationary_tol, "mass", optional=True)
    check_positive("dt_max", dt_max, "s", optional=True)
    until_stationary = not math.isfinite(t_range[1])
    if until_stationary and stationary_tol is None:
        raise SceneError(
            "stationary_tol = None: a run without an end time (t_range = None) "
            "stops on stationarity; give stationary_tol, a finite float > 0 "
            "(mass), or an end time",
            "stationary_tol",
        )
    import pde

    if disc is None:
        disc = discretise(scene, V, grid)
    eq = FokkerPlanckPDE(disc)
    state = eq.to_field(_start(disc, initial))
    t0, t1 = t_range
    if interval is not None:
        interval = float(interval)
    elif until_stationary:  # the start, then times growing as the steps do (to ~1e290 s)
        first = first_step(dt, rtol is not None)
        interval = [t0, *(first * float(DT_GROWTH_STATIONARY) ** np.arange(240.0))]
    else:
        interval = (t1 - t0) / 50.0
    storage = pde.MemoryStorage()
    trackers = _trackers(eq, storage, interval, tracker, steady_tol)
    if method == "auto":
        options = dict(
            solver=AdaptiveEulerSolver,
            dt=dt,
            stationary_tol=stationary_tol,
            tolerance=(None if until_stationary else EULER_TOL) if rtol is None else rtol,
            dt_max=math.inf if dt_max is None else dt_max,
            t_final=t1,
        )
    elif method == "implicit-euler":
        options = dict(solver=GeneratorEulerSolver, dt=dt)
    elif method == "explicit":
        options = dict(
            backend="numba",
            solver="explicit",
            adaptive=True,
            tolerance=1e-6 if rtol is None else rtol,
        )
    else:
        options = dict(
            backend="numba",
            solver="scipy",
            method=method,
            jac=eq.jacobian,
            rtol=1e-6 if rtol is None else rtol,
            atol=atol,
        )
    wall, cpu = time.perf_counter(), time.process_time()
    final, info = eq.solve(state, t_range=(t0, t1), tracker=trackers, ret_info=True, **options)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return _result(eq, final, storage, info, method, t1, wall, cpu)


def _trackers(eq: FokkerPlanckPDE, storage, interval, tracker, steady_tol) -> list:
    """The storage's tracker, the user's ``tracker`` and, with ``steady_tol``, a
    ``pde.SteadyStateTracker`` on the exact rate of the generator (see :func:`evolve`)."""
    import pde

    trackers = [storage.tracker(interval)]
    if tracker is not None:
        trackers += list(tracker) if isinstance(tracker, (list, tuple)) else [tracker]
    if steady_tol is not None:

        def exact_rate(data, t):
            return eq.rate_data(data)

        trackers.append(
            pde.SteadyStateTracker(
                interval, atol=float(steady_tol), rtol=0.0, evolution_rate=exact_rate
            )
        )
    return trackers


def _result(
    eq: FokkerPlanckPDE, final, storage, info: dict, method: str, t1: float, wall: float, cpu: float
) -> EvolutionResult:
    """The :class:`EvolutionResult` of a py-pde run (``wall``, ``cpu``: its times, s)."""
    disc = eq.disc
    solver_info = info.get("solver", {})
    m = eq.from_field(final)
    t_reached = float(solver_info.get("t_reached", info.get("controller", {}).get("t_final", t1)))
    times = np.asarray(storage.times, float)
    sf, mv = [], []
    for fld in storage:
        s = _solution(disc, eq.from_field(fld))
        sf.append(s.stuck_fraction)
        mv.append(s.mean_velocity)
    out = _solution(disc, m)
    out.stats = {
        "dimension": disc.dimension,
        "unknowns": disc.n_unknowns,
        "t_end": float(t1),
        "wall_time": wall,
        "cpu_time": cpu,
        "mass_error": float(abs(_mass(disc, m) - 1.0)),
        "min_density": float(out.masses.min()),
        "t_reached": t_reached,
        "stationary": bool(solver_info.get("stationary", False)),
        "t_stationary": solver_info.get("t_stationary"),
        "steps": int(solver_info.get("steps", 0) or solver_info.get("steps_total", 0) or 0),
        "solver": SOLVER_NAMES.get(method, "py-pde scipy/" + method),
    }
    if isinstance(disc, HermiteDiscretisation):
        out.stats["form"] = disc.info["form"]
    return EvolutionResult(
        final=out,
        storage=storage,
        times=times,
        stuck_fraction=np.asarray(sf),
        mean_velocity=np.asarray(mv),
        info=info,
    )

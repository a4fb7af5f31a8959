"""Time evolution of the Fokker-Planck density with py-pde.

The state is one :class:`pde.ScalarField` on a :class:`pde.CartesianGrid` in *cell-index*
coordinates (py-pde grids are uniform; the physical v grid is graded, so the grid carries the
layout and the physics lives in the generator).  Its data are cell masses with the layout

* 1-D: ``(nv,)`` — the moving cells;
* 2-D: ``(nv + 1, nu)`` — plane 0 is the stuck density q(u) (zero where u >= F0), planes
  1..nv the moving cells;
* 3-D: ``(nv + 1, nf, nx)`` — plane 0 is q(f, x), planes 1..nv the moving cells; in the
  (v, x, u) form ``(nv + n_q, nx, nu)``, the stuck unknowns of its (f, u) grid packed flat
  into the first ``n_q`` planes.

The evolution rate is the same sparse generator as the stationary solve, applied by a numba
CSR mat-vec in :meth:`FokkerPlanckPDE.make_evolution_rate` (the py-pde 0.59 hook; the older
``_make_pde_rhs_numba`` is only a deprecated alias there).  The problem is stiff (cells of 1e-8
rad/s near v = 0), so the default solver is py-pde's ``scipy`` solver with an implicit method
(BDF) and the sparse generator passed as its Jacobian; py-pde's own implicit and
Crank-Nicolson solvers are fixed-point iterations and do not cope with this stiffness.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import scipy.sparse as sp

from ..blas import single_blas_thread
from ..inputs import evolve_arguments
from .discretisation import Discretisation, choose_dimension, discretise, full_model_form
from .stationary import FokkerPlanckSolution

__all__ = ["FokkerPlanckPDE", "EvolutionResult", "GeneratorEulerSolver", "evolve",
           "field_layout"]


def field_layout(disc: Discretisation) -> tuple[tuple[int, ...], np.ndarray]:
    """Field shape and, for each unknown, its flat index in the field data."""
    if disc.dimension == 1:
        return disc.shape, np.arange(disc.n_unknowns)
    plane = int(np.prod(disc.shape[1:]))
    if disc.stuck_map is not None:
        # the (v, x, u) form keeps its stuck density on its own (f, u) grid: packed flat into
        # as many leading planes as it needs
        n_planes = -(-disc.n_stuck // plane)
        shape = (disc.shape[0] + n_planes, *disc.shape[1:])
        pos = np.empty(disc.n_unknowns, np.int64)
        pos[: disc.n_moving] = n_planes * plane + np.arange(disc.n_moving)
        pos[disc.n_moving :] = np.arange(disc.n_stuck)
        return shape, pos
    shape = (disc.shape[0] + 1, *disc.shape[1:])
    pos = np.empty(disc.n_unknowns, np.int64)
    pos[: disc.n_moving] = plane + np.arange(disc.n_moving)
    pos[disc.n_moving :] = np.flatnonzero(disc.stuck_mask.ravel())
    return shape, pos


def _embed(disc: Discretisation) -> tuple[tuple[int, ...], np.ndarray, sp.csr_matrix]:
    shape, pos = field_layout(disc)
    n = int(np.prod(shape))
    P = sp.csr_matrix((np.ones(pos.size), (pos, np.arange(pos.size))), shape=(n, pos.size))
    G = (P @ disc.generator @ P.T).tocsr()
    G.sort_indices()
    return shape, pos, G


def _make_csr_matvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, shape):
    """A numba-compiled ``y = G x`` on field data of ``shape`` (arrays frozen in the closure)."""
    n = indptr.size - 1

    @numba.njit(cache=False)
    def rate(state_data, t):
        x = state_data.ravel()
        out = np.empty(n)
        for r in range(n):
            s = 0.0
            for k in range(indptr[r], indptr[r + 1]):
                s += data[k] * x[indices[k]]
            out[r] = s
        return out.reshape(shape)

    return rate


def _make_defect(ho: dict[str, np.ndarray], n: int):
    """numba twin of :func:`~stickslip.fokker_planck.discretisation.high_order_defect` on
    vectors of length ``n`` (the face lists index them): the limited second-order flux
    corrections, van Albada limiter."""
    up, dn, uu = ho["up"], ho["dn"], ho["uu"]
    c1, c2 = ho["c1"].astype(float), ho["c2"].astype(float)
    nf = up.size

    @numba.njit(cache=False)
    def defect(x):
        out = np.zeros(n)
        for i in range(nf):
            mu, md, muu = x[up[i]], x[dn[i]], x[uu[i]]
            dd = md - mu
            du = mu - muu
            slope = du * dd * (du + dd) / (du * du + dd * dd) if du * dd > 0.0 else 0.0
            corr = c2[i] * (mu + 0.5 * slope) - c1[i] * mu
            out[dn[i]] += corr
            out[up[i]] -= corr
        return out

    return defect


try:
    from pde import PDEBase as _PDEBase
except ImportError:  # pragma: no cover - py-pde is a dependency
    _PDEBase = object


class FokkerPlanckPDE(_PDEBase):
    """py-pde equation ``dm/dt = G m + C(m)`` for the discrete Fokker-Planck generator.

    ``G`` is the first-order (monotone) generator and ``C`` the limited second-order transport
    correction of the discretisation, when it has one (``disc.info["high_order"]``): the same
    fluxes whose stationary point :func:`~stickslip.fokker_planck.solve_stationary` finds.

    Parameters
    ----------
    disc : Discretisation
        The discretisation (see :func:`~stickslip.fokker_planck.discretisation.discretise`).
    """

    check_implementation = True  # py-pde compares the numba rate with evolution_rate once

    def __init__(self, disc: Discretisation):
        super().__init__()
        self.disc = disc
        self.field_shape, self.positions, self.G = _embed(disc)
        ho = disc.info.get("high_order")
        self._ho = None if ho is None else {
            **{k: self.positions[ho[k]] for k in ("up", "dn", "uu")},
            "c1": ho["c1"], "c2": ho["c2"]}

    @property
    def jacobian(self):
        """Jacobian of the rate in the field layout, 1/s: the generator (a constant sparse
        matrix) for the first-order rate; with the limited correction, a callable
        ``jac(t, y) = G + dC/dm(y)`` (exact, :func:`~.discretisation.high_order_jacobian`)."""
        if self._ho is None:
            return self.G.tocsc()
        from .discretisation import high_order_jacobian

        G, ho = self.G, self._ho

        def jac(t, y):
            return (G + high_order_jacobian(ho, np.ravel(y))).tocsc()

        return jac

    def rate_data(self, data: np.ndarray) -> np.ndarray:
        """numpy rate ``G m + C(m)`` on flat field data."""
        from .discretisation import high_order_defect

        x = np.ravel(data)
        y = self.G @ x
        if self._ho is not None:
            y = y + high_order_defect(self._ho, x)
        return y.reshape(np.shape(data))

    def evolution_rate(self, state, t: float = 0):
        """numpy evolution rate (used by py-pde's consistency check)."""
        out = state.copy()
        out.data[...] = self.rate_data(state.data)
        return out

    def make_evolution_rate(self, state, backend):
        """numba rate for py-pde's numba backend: a CSR mat-vec with the generator, plus the
        limited correction when the discretisation has one."""
        matvec = _make_csr_matvec(self.G.indptr.astype(np.int64),
                                  self.G.indices.astype(np.int64),
                                  self.G.data.astype(float), self.field_shape)
        if self._ho is None:
            return matvec
        defect = _make_defect(self._ho, self.G.shape[0])  # faces already in field positions
        shape = self.field_shape

        @numba.njit(cache=False)
        def rate(state_data, t):
            return matvec(state_data, t) + defect(state_data.ravel()).reshape(shape)

        return rate

    # --- conversions ----------------------------------------------------------------------
    def make_grid(self):
        """A CartesianGrid in cell-index coordinates with the field shape."""
        import pde

        return pde.CartesianGrid([(0.0, float(n)) for n in self.field_shape], list(self.field_shape))

    def to_field(self, masses: np.ndarray):
        """ScalarField holding the unknowns ``masses`` in the field layout."""
        import pde

        data = np.zeros(int(np.prod(self.field_shape)))
        data[self.positions] = masses
        return pde.ScalarField(self.make_grid(), data.reshape(self.field_shape), label="mass")

    def from_field(self, fld) -> np.ndarray:
        """Unknown vector from a field (masses)."""
        return np.asarray(fld.data).ravel()[self.positions].copy()


try:
    from pde.solvers.base import SolverBase as _SolverBase
except ImportError:  # pragma: no cover - py-pde is a dependency
    _SolverBase = object


#: Stop of each implicit-Euler step's fixed point on a grid with the limited correction:
#: |change|_1 <= this times the mass (the stationary defect correction stops at 1e-9 of it).
EULER_DC_TOL = 1e-11
#: Sweeps allowed per step before the step is refused (RuntimeError naming dt).
EULER_DC_MAXITER = 200


class GeneratorEulerSolver(_SolverBase):
    """py-pde solver: implicit Euler steps of fixed size ``dt`` for the linear rate ``G m``.

    ``(I - dt G) m_{n+1} = m_n`` with one factorisation of ``I - dt G`` for the whole run.
    For a generator (off-diagonal rates >= 0, zero column sums) ``I - dt G`` is an M-matrix
    with unit column sums, so every step keeps the mass and the density non-negative, at any
    ``dt``; the error is first order in ``dt`` (measured slope 0.997).  The mass is kept to
    the rounding of G's column sums, which are zero to ~3e-16 of rates up to ~1e11 /s
    (measured drift 2e-10 over 400 steps on 5.4e4 (v, x, u) unknowns).  BDF through the
    ``scipy`` solver refactorises as its step changes (COLAMD order, slow in 3-D) and keeps
    neither property exactly.

    With the limited second-order correction ``C`` (``order = 2``, the default of the 3-D
    form) each step solves ``(I - dt G) m_{n+1} - dt C(m_{n+1}) = m_n`` by the fixed point
    ``m = (I - dt G)^{-1} (m_n + dt C(m))`` on the same factorisation, Anderson-accelerated
    (:func:`~.stationary.anderson_fixed_point`) to a change of :data:`EULER_DC_TOL` of the
    mass; ``C`` only moves mass across faces, so the mass is kept as before, but the limited
    correction may leave round-off-sized negative masses, which ``min_density`` reports.
    ``info`` counts the sweeps (``dc_sweeps``, ``dc_sweeps_max`` per step).

    Parameters
    ----------
    pde : FokkerPlanckPDE
        The equation.
    backend : str
        Ignored (the steps are sparse solves); accepted for py-pde's solver interface.
    """

    name = "generator_euler"

    def make_stepper(self, state, dt: float | None = None):
        from .stationary import _direct

        if dt is None or not dt > 0.0:
            raise ValueError(f"dt = {dt}: implicit Euler needs a fixed step dt > 0 (s)")
        dt = float(dt)
        n = self.pde.G.shape[0]
        t0 = time.perf_counter()
        A = (sp.identity(n, format="csc") - dt * self.pde.G).tocsc()
        solve, lu_info = _direct(A, {})
        self.info.update(dt=dt, steps=0, dt_adaptive=False, stochastic=False,
                         factor_time=time.perf_counter() - t0, lu_nnz=lu_info["lu_nnz"])
        shape = state.data.shape
        ho = getattr(self.pde, "_ho", None)
        if ho is None:
            step = solve
        else:
            from .discretisation import high_order_defect
            from .stationary import anderson_fixed_point

            self.info.update(dc_sweeps=0, dc_sweeps_max=0, dc_change_max=0.0)

            def step(x):
                # start from the correction at m_n (one semi-implicit step: its error is
                # O(dt^2), the first-order step's O(dt)); m = S (m_n + dt C(m)) from there
                tol = EULER_DC_TOL * float(np.abs(x).sum())
                m, sweeps, change = anderson_fixed_point(
                    lambda m, _accept: solve(x + dt * high_order_defect(ho, m)),
                    solve(x + dt * high_order_defect(ho, x)), tol, EULER_DC_MAXITER)
                if not change <= tol:
                    raise RuntimeError(
                        f"implicit Euler with the limited correction: the step's fixed point "
                        f"stopped at a change {change:.2g} > {tol:.2g} after {sweeps} sweeps; "
                        f"use a smaller dt (now {dt:g} s) or a grid with order = 1")
                self.info["dc_sweeps"] += sweeps
                self.info["dc_sweeps_max"] = max(self.info["dc_sweeps_max"], sweeps)
                self.info["dc_change_max"] = max(self.info["dc_change_max"], change)
                return m

        def stepper(state, t_start: float, t_end: float) -> float:
            steps = max(1, round((t_end - t_start) / dt))
            x = np.ravel(state.data)
            for _ in range(steps):
                x = step(x)
            state.data[...] = x.reshape(shape)
            self.info["steps"] += steps
            return t_start + steps * dt

        return stepper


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


@single_blas_thread
def evolve(scene, t_range: float | tuple[float, float], V: float | None = None, *,
           initial: str | np.ndarray | FokkerPlanckSolution = "stuck",
           grid: dict[str, Any] | None = None, interval: float | None = None,
           tracker: Any = None, steady_tol: float | None = None, method: str = "BDF",
           rtol: float = 1e-6, atol: float = 1e-10, dt: float | None = None,
           disc: Discretisation | None = None) -> EvolutionResult:
    """Evolve the Fokker-Planck density from a start with py-pde.

    Parameters
    ----------
    scene : stickslip.scene.Scene, str or Path
        The scene, or a preset name / TOML path (form and grid as in :func:`solve_stationary`).
    t_range : float or (float, float)
        End time, or (start, end), in s.
    V : float, optional
        Drive (rad/s), default the scene's first.
    initial : {"stuck", "uniform"}, ndarray or FokkerPlanckSolution
        ``"stuck"``: all mass stuck just before the release line (1-D: at the cell nearest V);
        ``"uniform"``: equal mass in every unknown; an array of unknown masses; or a solution
        on the same grid.
    grid : dict, optional
        Grid overrides (ignored when ``disc`` is given).  The full model (a > 0) evolves in
        the (v, x, u) finite-volume form (``coords = "xu"``): the Hermite form, its
        stationary default, has no time stepper.
    interval : float, optional
        Storage/tracker interval, s (default: 1/50 of the time span).
    tracker : py-pde tracker or list, optional
        Extra trackers (e.g. ``"progress"``).
    steady_tol : float, optional
        If given, a ``pde.SteadyStateTracker`` checked every ``interval`` stops the run once
        ``max |G m| <= steady_tol`` (mass per second, using the exact rate of the generator).
    method : {"BDF", "Radau", "LSODA", "implicit-euler", "explicit"}
        ``solve_ivp`` method of py-pde's ``scipy`` solver (``"BDF"``, ``"Radau"``); the sparse
        generator is given as the Jacobian.  ``"implicit-euler"``: :class:`GeneratorEulerSolver`
        (fixed ``dt``, one factorisation, exact mass; first order; on a grid with the limited
        correction each step is a fixed point on that factorisation), the practical choice
        for 3-D grids.  ``"explicit"`` uses
        py-pde's adaptive explicit solver (only for tiny, non-stiff grids).
    rtol, atol : float
        Tolerances of the adaptive ODE solvers (atol in mass units).
    dt : float, optional
        Step of ``"implicit-euler"`` (s; required there).
    disc : Discretisation, optional
        Reuse a discretisation (e.g. the one of a stationary solution).

    Returns
    -------
    EvolutionResult

    Raises
    ------
    SceneError
        A bad argument (:class:`~stickslip.errors.InputTypeError` for one of the wrong kind),
        see :mod:`stickslip.inputs`; ``method`` must be one of
        :data:`stickslip.inputs.EVOLVE_METHODS`.
    """
    scene, t_range, V, grid = evolve_arguments(scene, t_range, V, initial, grid, interval,
                                               steady_tol, method, rtol, atol, dt, disc)
    import pde

    if disc is None:
        grid = dict(grid or {})
        if choose_dimension(scene) == 3 and full_model_form(scene, grid) == "hermite":
            # the Hermite form is a stationary solver only: evolve the (v, x, u) finite volumes
            grid["coords"] = "xu"
        disc = discretise(scene, V, grid)
    eq = FokkerPlanckPDE(disc)
    if isinstance(initial, FokkerPlanckSolution):
        m0 = initial.masses.copy()
    elif isinstance(initial, str):
        m0 = np.zeros(disc.n_unknowns)
        if initial == "stuck":
            m0[disc.pin] = 1.0
        elif initial == "uniform":
            m0[:] = 1.0 / disc.n_unknowns
        else:
            raise ValueError(f"initial = {initial!r}: use 'stuck', 'uniform' or an array")
    else:
        m0 = np.asarray(initial, float).copy()
        if m0.shape != (disc.n_unknowns,):
            raise ValueError(f"initial has shape {m0.shape}, expected ({disc.n_unknowns},)")
    m0 /= m0.sum()
    state = eq.to_field(m0)
    t0, t1 = (0.0, float(t_range)) if np.isscalar(t_range) else map(float, t_range)
    interval = (t1 - t0) / 50.0 if interval is None else float(interval)
    storage = pde.MemoryStorage()
    trackers = [storage.tracker(interval)]
    if tracker is not None:
        trackers += list(tracker) if isinstance(tracker, (list, tuple)) else [tracker]
    if steady_tol is not None:
        def exact_rate(data, t):
            return eq.rate_data(data)

        trackers.append(pde.SteadyStateTracker(interval, atol=float(steady_tol), rtol=0.0,
                                               evolution_rate=exact_rate))
    wall = time.perf_counter()
    if method == "implicit-euler":
        final, info = eq.solve(state, t_range=(t0, t1), dt=dt, tracker=trackers,
                               solver=GeneratorEulerSolver, ret_info=True)
    elif method == "explicit":
        final, info = eq.solve(state, t_range=(t0, t1), tracker=trackers, backend="numba",
                               solver="explicit", adaptive=True, tolerance=rtol, ret_info=True)
    else:
        final, info = eq.solve(state, t_range=(t0, t1), tracker=trackers, backend="numba",
                               solver="scipy", method=method, jac=eq.jacobian, rtol=rtol,
                               atol=atol, ret_info=True)
    wall = time.perf_counter() - wall
    times = np.asarray(storage.times, float)
    sf, mv = [], []
    for fld in storage:
        s = FokkerPlanckSolution(disc, eq.from_field(fld))
        sf.append(s.stuck_fraction)
        mv.append(s.mean_velocity)
    m = eq.from_field(final)
    out = FokkerPlanckSolution(disc, m)
    out.stats = {
        "dimension": disc.dimension, "unknowns": disc.n_unknowns, "t_end": float(t1),
        "wall_time": wall, "mass_error": float(abs(m.sum() - 1.0)),
        "min_density": float(m.min()),
        "t_reached": float(times[-1]) if times.size else t0,
        "solver": {"explicit": "py-pde explicit",
                   "implicit-euler": "py-pde GeneratorEulerSolver"}.get(
                       method, "py-pde scipy/" + method),
    }
    return EvolutionResult(final=out, storage=storage, times=times,
                           stuck_fraction=np.asarray(sf), mean_velocity=np.asarray(mv),
                           info=info)

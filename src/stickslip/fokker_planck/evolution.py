"""Time evolution of the Fokker-Planck density with py-pde.

The state is one :class:`pde.ScalarField` on a :class:`pde.CartesianGrid` in *cell-index*
coordinates (py-pde grids are uniform; the physical v grid is graded, so the grid carries the
layout and the physics lives in the generator).  Its data are cell masses with the layout

* 1-D: ``(nv,)`` — the moving cells;
* 2-D: ``(nv + 1, nu)`` — plane 0 is the stuck density q(u) (zero where u >= F0), planes
  1..nv the moving cells;
* 3-D (v, x, u): ``(nv + n_q, nx, nu)``, the stuck unknowns of its (f, u) grid packed flat
  into the first ``n_q`` planes;
* the Hermite form of the full model: ``(N + 1, nv + 1, nu)`` — plane n is the masses of
  Hermite mode n in the 2-D (v, u) layout above (plane 0 the (v, u) marginal).

The evolution rate is the same sparse generator as the stationary solve, applied by a numba
CSR mat-vec in :meth:`FokkerPlanckPDE.make_evolution_rate` (the py-pde 0.59 hook).  The problem
is stiff (cells of 1e-8 rad/s near v = 0, rates up to ~1e11 /s), so the default solver
(``method = "auto"``, :class:`AdaptiveEulerSolver`) is linearly implicit Euler with a
factorised ``I - dt G`` reused over steps, steps on a ladder of powers of two grown as the
density settles, and a stop once the density is stationary.  py-pde's own implicit and
Crank-Nicolson solvers are fixed-point iterations and do not cope with this stiffness; its
``scipy`` solver (BDF, Radau) with the sparse Jacobian works but refactorises at every step
change.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import scipy.sparse as sp

from ..blas import single_blas_thread
from ..errors import SceneError
from ..inputs import check_positive, evolve_arguments
from .discretisation import Discretisation, discretise
from .forms.hermite import HermiteDiscretisation, HermiteSolution
from .stationary import FokkerPlanckSolution

__all__ = ["FokkerPlanckPDE", "EvolutionResult", "GeneratorEulerSolver", "AdaptiveEulerSolver",
           "evolve", "field_layout"]


def field_layout(disc: Discretisation) -> tuple[tuple[int, ...], np.ndarray]:
    """Field shape and, for each unknown, its flat index in the field data."""
    if isinstance(disc, HermiteDiscretisation):
        # unknown cell * (N + 1) + n (interleaved) -> plane n of the block's own layout
        bshape, bpos = field_layout(disc.base)
        M = disc.modes + 1
        pos = (np.arange(M)[None, :] * int(np.prod(bshape)) + bpos[:, None]).ravel()
        return (M, *bshape), pos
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
    """numba twin of :func:`~stickslip.fokker_planck.fluxes.high_order_defect` on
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


def _high_order(disc) -> dict | None:
    """The limited second-order faces of a discretisation (None: first order only)."""
    if isinstance(disc, HermiteDiscretisation):
        return disc.high_order
    return disc.info.get("high_order")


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
        ho = _high_order(disc)
        self._ho = None if ho is None else {
            **{k: self.positions[ho[k]] for k in ("up", "dn", "uu")},
            "c1": ho["c1"], "c2": ho["c2"]}

    @property
    def jacobian(self):
        """Jacobian of the rate in the field layout, 1/s: the generator (a constant sparse
        matrix) for the first-order rate; with the limited correction, a callable
        ``jac(t, y) = G + dC/dm(y)`` (exact, :func:`~.fluxes.high_order_jacobian`)."""
        if self._ho is None:
            return self.G.tocsc()
        from .fluxes import high_order_jacobian

        G, ho = self.G, self._ho

        def jac(t, y):
            return (G + high_order_jacobian(ho, np.ravel(y))).tocsc()

        return jac

    def rate_data(self, data: np.ndarray) -> np.ndarray:
        """numpy rate ``G m + C(m)`` on flat field data."""
        from .fluxes import high_order_defect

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
            from .fluxes import high_order_defect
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


#: Unknowns up to which the steps of :class:`AdaptiveEulerSolver` use SuperLU of
#: ``I - dt G``; above, GMRES preconditioned by an incomplete LU of it (the stationary solves'
#: limit: a 3-D LU beyond it costs minutes and gigabytes).
ADAPTIVE_DIRECT_LIMIT = 60_000
#: Rate-scaled residual ``|A x - b|_1 / (|diag A| |x|)_1`` at which a GMRES step solve stops.
STEP_ACCEPT = 1e-11
#: GMRES steps of one solve above which the incomplete LU (made at an earlier dt) is redone
#: at the current dt.
REFACTOR_STEPS = 20
#: GMRES steps of one solve with the incomplete LU of another step size after which it is
#: redone at the next solve's step size.
STALE_STEPS = 40
#: Default local-error tolerance of a step of :class:`AdaptiveEulerSolver`: L1 change of the
#: masses (which sum to one) that the step's first-order error may reach.  Set for reaching
#: the stationary state (steps ~ tol^-1/2: 108 / 233 steps at 5e-2 / 1e-2 on the small
#: (v, x, u) test grid); a transient to plot wants rtol = 1e-3.
EULER_TOL = 5e-2
#: Default stationarity stop: L1 distance of the masses from the stationary ones, estimated
#: from the contraction of successive changes.  The estimate is optimistic where the limited
#: correction's fixed point converges slowly: at 1e-8 the (v, x, u) test grid ended 1.2e-7
#: from the stationary solve, at 1e-9 within 1e-8 (3 more steps).
STATIONARY_TOL = 1e-9
#: Default first step of :class:`AdaptiveEulerSolver`, s (2^-10: the ladder's base; the
#: error control shrinks or grows it from there).
DT_FIRST = 2.0 ** -10
#: First step without error control (s): the transient is not followed, and what costs is
#: the number of steps from the first to the slowest relaxation time (1e3 .. 1e4 s in the
#: couette scenes); from 2^-10 s three more steps (one each 16-fold growth).
DT_FIRST_STATIONARY = 1.0
#: Without error control, GMRES steps of a solve (one cycle, or in all) with the incomplete LU
#: of another step size before it is redone (20 with error control): the long steps' systems
#: differ little (Hermite default grids: 1-5 incomplete LUs a run; history in
#: docs/fokker_planck.md).
REFACTOR_STEPS_UNCONTROLLED = 40
#: Without error control, the step stops growing once the estimated L1 distance from the
#: stationary density is below this: the slow modes are damped, and on the Hermite default
#: grid a fixed point at dt ~ 7e10 s did not converge where the ones at 4e9 s had.
DT_HOLD_DISTANCE = 1e-6
#: Largest growth of the step per accepted step (a power of two: the step ladder).
DT_GROWTH_MAX = 4
#: Growth of the step per step without error control (``tolerance=None``, the "until
#: stationary" runs of :func:`evolve`; a power of two): implicit Euler damps every mode at
#: any step, so only the number of steps to the slowest relaxation time matters.
DT_GROWTH_STATIONARY = 16
#: Fixed-point tolerance of the limited correction in a step without error control, before a
#: change to scale it by exists (L1 of the masses).  Not looser: the semi-implicit step alone
#: (the correction explicit) relaxes at the pace of an unaccelerated defect correction
#: (L1 0.036 after 7 steps on the Hermite test grid, against 1.9e-4 with the fixed point).
DC_TOL_UNCONTROLLED = 1e-3
#: Without error control, the step solves stop at this many times the fixed point's
#: tolerance in the rate-scaled residual, within [STEP_ACCEPT, STEP_ACCEPT_LOOSE].
ACCEPT_PER_DC_TOL = 1e-3
#: Loosest rate-scaled residual of a step solve (the first steps without error control).
STEP_ACCEPT_LOOSE = 1e-6


class _ShiftedSolves:
    """Solves of ``(I - dt G) x = b`` for the steps ``dt`` of a ladder.

    Up to :data:`ADAPTIVE_DIRECT_LIMIT` unknowns one SuperLU per step size (the last two kept);
    above it, GMRES (:func:`~.stationary.gmres_rate_scaled`) preconditioned by an incomplete LU
    (:func:`~.stationary.incomplete_lu`) made at one step size and kept for the others while
    a solve takes at most :data:`REFACTOR_STEPS` GMRES steps.  ``order`` (field indices, the
    unknowns first) is the order the incomplete LU is made in: the stationary solve's layout
    (for the Hermite form the modes of a cell together, not the field's mode planes);
    ``single``: that factor in single precision.
    """

    def __init__(self, G: sp.csr_matrix, info: dict, direct_limit: int | None = None,
                 order: np.ndarray | None = None, single: bool = False,
                 pin: int | None = None, mass_pos: np.ndarray | None = None):
        self.G = G.tocsr()
        self.n = G.shape[0]
        self.info = info
        self.direct = self.n <= (ADAPTIVE_DIRECT_LIMIT if direct_limit is None else direct_limit)
        self.lus: dict[float, Any] = {}
        self.ilu = None
        self.ilu_dt = None
        self.order = None
        self.single = single
        self.pin = pin
        self.mass_pos = mass_pos
        self._w: dict[float, np.ndarray] = {}
        self.pin_scale = 1.0
        self.accept = STEP_ACCEPT  # the rate-scaled residual a GMRES solve stops at
        self.stale = False  # the incomplete LU is to be redone at the next solve
        self.refactor_steps, self.stale_steps = REFACTOR_STEPS, STALE_STEPS
        if order is not None and not self.direct:
            rest = np.setdiff1d(np.arange(self.n), order)  # field entries of no unknown
            self.order = np.concatenate([np.asarray(order, np.int64), rest])
        self._A: tuple[float, sp.csr_matrix] | None = None
        info.update(linear_solver="direct" if self.direct else "krylov", factorisations=0,
                    factor_time=0.0, solves=0, gmres_steps=0)

    def _matrix(self, dt: float) -> sp.csr_matrix:
        """I - dt G, with equation ``pin`` (when given) replaced by ``s y[pin] = b[pin]``,
        ``s`` its diagonal entry (so the row keeps the scale of the others)."""
        if self._A is None or self._A[0] != dt:  # the last step size's, kept
            A = (sp.identity(self.n, format="csr") - dt * self.G).tocsr()
            if self.pin is not None:
                s = float(A[self.pin, self.pin])
                A.data[A.indptr[self.pin]: A.indptr[self.pin + 1]] = 0.0
                A = A + sp.csr_matrix(([s], ([self.pin], [self.pin])), shape=A.shape)
                A.eliminate_zeros()
                self.pin_scale = s
            self._A = (dt, A.tocsr())
        return self._A[1]

    def _precond(self, y: np.ndarray) -> np.ndarray:
        if self.order is None:
            return self.ilu.solve(y)
        out = np.empty_like(y)
        out[self.order] = self.ilu.solve(y[self.order])
        return out

    def _factor(self, dt: float):
        t0 = time.perf_counter()
        A = self._matrix(dt).tocsc()
        if self.direct:
            from .stationary import _direct

            solve, _ = _direct(A, {})
            if len(self.lus) >= 2:  # keep memory bounded: the current and one other size
                self.lus.pop(next(iter(self.lus)))
            self.lus[dt] = solve
        else:
            from .stationary import incomplete_lu

            if self.order is not None:
                A = A[self.order][:, self.order].tocsc()
            self.ilu, _ = incomplete_lu(A, f"the incomplete LU of I - dt G (dt = {dt:g} s)",
                                        self.single)
            self.ilu_dt = dt
        self.info["factorisations"] += 1
        self.info["factor_time"] += time.perf_counter() - t0

    def _solve(self, dt: float, b: np.ndarray, x0: np.ndarray | None) -> np.ndarray:
        """``A x = b`` for the (pinned) matrix of :meth:`_matrix` (direct), or with the pinned
        equation the mass ``sum(x[mass_pos]) = b[pin]`` (GMRES, :class:`_MassRow`)."""
        self.info["solves"] += 1
        if self.direct:
            if dt not in self.lus:
                self._factor(dt)
            return self.lus[dt](b)
        from .stationary import gmres_rate_scaled

        if self.ilu is None or (self.stale and self.ilu_dt != dt):
            self._factor(dt)
        self.stale = False
        A = self._matrix(dt)
        if self.pin is not None:
            A = _MassRow(A, self.pin, self.mass_pos)

        def refactor(steps):
            if steps > self.refactor_steps and self.ilu_dt != dt:
                self._factor(dt)  # the preconditioner of another step size no longer does

        x, steps, _ = gmres_rate_scaled(
            A, b, b if x0 is None else x0, self._precond, self.accept,
            rtol=1e-6, tighten=1e-2, max_cycles=40, restart=60, on_cycle=refactor,
            what=f"I - dt G at dt = {dt:g} s", advice="use a smaller rtol or dt_max")
        self.info["gmres_steps"] += steps
        # a preconditioner of another step size that needed many steps is redone next time
        self.stale = steps > self.stale_steps and self.ilu_dt != dt
        return x

    def __call__(self, dt: float, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """``(I - dt G) y = b`` (``x0``: a start for GMRES).

        With ``pin``, the pinned equation is replaced by the mass (the sum over
        ``mass_pos``), which ``I - dt G`` keeps: exact as the plain solve, but the rounding
        of G's column sums (~1e-16 of rates up to ~1e11 /s) no longer acts as a leak ``dt``
        times larger (the plain system's error grew with ``dt``: L1 1e-5 at dt = 4e6 s,
        2e-2 at 4e12 s on the Hermite test grid).  GMRES takes the mass row as it is
        (:class:`_MassRow`, preconditioned by the factor of the pinned matrix: a rank-one
        difference); the direct solves write ``y = y' + c w`` with ``A y' = b'`` (``b'[pin]``
        a guess of ``y[pin]``) and ``A w = e_pin`` (one more back-substitution per step size),
        the other equations holding for every ``c`` and the mass fixing it.
        """
        if self.pin is None:
            return self._solve(dt, b, x0)
        pin, mp = self.pin, self.mass_pos
        self._matrix(dt)  # (its pin_scale)
        if not self.direct:
            bm = b.copy()
            bm[pin] = self.pin_scale * float(b[mp].sum())
            return self._solve(dt, bm, x0)
        start = b if x0 is None else x0
        bp = b.copy()
        bp[pin] = self.pin_scale * start[pin]
        y = self._solve(dt, bp, x0)
        if dt not in self._w:
            e = np.zeros(self.n)
            e[pin] = 1.0
            if len(self._w) >= 2:
                self._w.pop(next(iter(self._w)))
            self._w[dt] = self._solve(dt, e, None)
        w = self._w[dt]
        return y + (float(b[mp].sum()) - float(y[mp].sum())) / float(w[mp].sum()) * w


class _MassRow:
    """The pinned matrix ``A`` (row ``pin`` a multiple of the unit row) with row ``pin`` that
    multiple of the mass row (ones at ``mass_pos``) instead: ``@`` and ``diagonal()`` for :func:`~.stationary.gmres_rate_scaled`."""

    def __init__(self, A: sp.csr_matrix, pin: int, mass_pos: np.ndarray):
        self.A, self.pin, self.mass_pos = A, pin, mass_pos
        self.scale = float(A[pin, pin])  # the row's scale, that of the pinned row

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        y = self.A @ x
        y[self.pin] = self.scale * float(x[self.mass_pos].sum())
        return y

    def diagonal(self) -> np.ndarray:
        return self.A.diagonal()


class AdaptiveEulerSolver(_SolverBase):
    """py-pde solver: linearly implicit Euler with adaptive steps and a stationarity stop.

    Each step solves ``(I - dt G) m_{n+1} - dt C(m_{n+1}) = m_n`` on a factorisation of
    ``I - dt G`` reused by every step of that size: one linear solve without the limited
    second-order correction ``C``; with it, the fixed point ``m = (I - dt G)^{-1} (m_n +
    dt C(m))`` started from the semi-implicit step and Anderson-accelerated
    (:func:`~.stationary.anderson_fixed_point`) to a tenth of ``stationary_tol`` (the plain
    semi-implicit step stalls near the stationary state at ~1e-6 in L1, the limiter's cycle).
    Its stationary point is ``G m + C(m) = 0``, the one
    :func:`~stickslip.fokker_planck.solve_stationary` finds; with ``C = 0`` and a Markov
    generator every step keeps the sign of the density; the mass is kept by rescaling (the
    rounding of the column sums leaks ~1e-8 /s at the long steps).
    The local error ``dt^2 |m''| / 2`` is estimated from the last two changes (no extra solve);
    a step with an error above ``tolerance`` is redone at half the size, and the size grows
    by powers of two (at most :data:`DT_GROWTH_MAX` per step) while the error is small, so
    only a few sizes are factorised and the step grows geometrically as the density settles.
    States at the tracker times are linear interpolations between steps (first order, as the
    steps).  Once the estimated L1 distance from the stationary density,
    ``|dm_n| r / (1 - r)`` with ``r = |dm_n| / |dm_{n-1}|`` the contraction of the changes, is
    below ``stationary_tol``, the run ends with the density of that step (see ``t_final``);
    ``info["stationary"]``, ``"t_stationary"`` say so.

    ``info`` counts ``steps``, ``rejected``, ``factorisations``, ``solves``, ``gmres_steps``
    and holds ``dt_last`` (s) and ``distance`` (the last stationarity estimate).

    Parameters
    ----------
    pde : FokkerPlanckPDE
        The equation.
    backend : str
        Ignored (the steps are sparse solves); accepted for py-pde's solver interface.
    tolerance : float
        Local error allowed per step (L1 change of the masses); default :data:`EULER_TOL`.
    stationary_tol : float or None
        Stationarity stop (L1 distance); None runs to the end time.
    dt_max : float
        Largest step, s (default unbounded).
    t_final : float
        End of the run, s: once stationary the state is returned at it (the density no
        longer changes; ``info["t_stationary"]`` says when it stopped changing); unbounded:
        the run stops there (py-pde ``FinishedSimulation``).
    """

    name = "generator_adaptive"
    #: a list to append (t, dt, error estimate) of every accepted step to (diagnostics)
    trace: list | None = None

    def __init__(self, pde, *, backend: str = "auto", tolerance: float | None = EULER_TOL,
                 stationary_tol: float | None = STATIONARY_TOL, dt_max: float = math.inf,
                 t_final: float = math.inf):
        super().__init__(pde, backend=backend)
        self.t_final = float(t_final)
        self.tolerance = None if tolerance is None else float(tolerance)
        self.stationary_tol = stationary_tol
        self.dt_max = float(dt_max)

    def make_stepper(self, state, dt: float | None = None):
        from pde.trackers.base import FinishedSimulation

        from .fluxes import high_order_defect
        from .stationary import DC_TOL, anderson_fixed_point

        eq = self.pde
        ho = eq._ho
        shape = state.data.shape
        info = self.info
        trace = self.trace
        info.update(dt_adaptive=True, stochastic=False, steps=0, rejected=0, stationary=False,
                    dc_sweeps=0,
                    distance=math.inf, tolerance=self.tolerance)
        hermite = isinstance(eq.disc, HermiteDiscretisation)
        stride = eq.disc.modes + 1 if hermite else 1
        # the mass in the field layout: mode 0's plane for the Hermite form, else everything;
        # the steps' solves replace the stationary solve's pinned equation by the mass
        mass_pos = eq.positions[0::stride]
        pin = int(eq.positions[eq.disc.pin])
        if hermite:  # the stationary solve's incomplete LU: its order and precision
            from .forms.hermite import ILU_SINGLE, ilu_order

            order = ilu_order(eq.disc)
            solves = _ShiftedSolves(eq.G, info, single=ILU_SINGLE, order=eq.positions
                                    if order is None else eq.positions[order],
                                    pin=pin, mass_pos=mass_pos)
        else:
            solves = _ShiftedSolves(eq.G, info, pin=pin, mass_pos=mass_pos)
        # the step dt = dt_base 2^j, from the first step (given, or DT_FIRST): j an integer
        # (a ladder of powers of two) where each size is a factorisation (SuperLU); any real
        # where the incomplete LU of one size preconditions the others
        dt_base = float(dt) if dt else DT_FIRST if self.tolerance is not None \
            else DT_FIRST_STATIONARY
        ladder = solves.direct
        mass = 1.0
        run = {"j": 0, "t": None, "x": None, "t_prev": None, "x_prev": None, "dx": None}


        def mass_of(x):
            return float(x[mass_pos].sum())

        # the step's fixed point in the limited correction is solved to 10 % of the last change
        # (so the changes the stop compares are not its residue), within [a tenth of the
        # stationarity stop, 10 % of the step tolerance]
        dc_floor = 0.1 * (self.stationary_tol or EULER_DC_TOL * 10.0)
        if self.tolerance is None:  # the long steps' fixed point is the stationary one
            dc_floor = max(dc_floor, DC_TOL)
        # without error control: the fixed point to DC_TOL_UNCONTROLLED, then to 10 % of the
        # last change (the stationarity stop compares the changes)
        controlled = self.tolerance is not None
        dc_cap = 0.1 * self.tolerance if controlled else DC_TOL_UNCONTROLLED
        dc = {"tol": max(dc_floor, dc_cap)}
        if not controlled:
            solves.refactor_steps = solves.stale_steps = REFACTOR_STEPS_UNCONTROLLED
            solves.accept = min(STEP_ACCEPT_LOOSE, max(STEP_ACCEPT, ACCEPT_PER_DC_TOL * dc["tol"]))

        def one_step(x, h):
            """(I - h G) y - h C(y) = x: None when its fixed point does not converge."""
            if ho is None:
                return solves(h, x, x)

            def sweep(m):
                # each sweep keeps the mass: the rounding of G's column sums (~3e-5 /s on the
                # Hermite test grid) times a long step would otherwise move the fixed point
                y = solves(h, x + h * high_order_defect(ho, m), m)
                return y * (mass / mass_of(y))

            y, sweeps, change = anderson_fixed_point(
                lambda m, _accept: sweep(m), sweep(x), dc["tol"] * mass, EULER_DC_MAXITER)
            info["dc_sweeps"] += sweeps
            return y if change <= dc["tol"] * mass else None

        def advance():
            """One accepted step from run["x"] at run["t"] (rejections redone smaller)."""
            x, t = run["x"], run["t"]
            while True:
                h = min(dt_base * 2.0 ** run["j"], self.dt_max)
                y = one_step(x, h)
                if y is None:  # the limited correction's fixed point did not converge
                    info["rejected"] += 1
                    run["j"] -= 1
                    continue
                # the rounding of the generator's column sums (~1e-16 of rates up to 1e11 /s)
                # leaks mass at long steps: the step keeps the mass it started with
                y *= mass / mass_of(y)
                dx = y - x
                if run["dx"] is None:  # the first step: no previous change to compare with
                    err = 0.0
                else:
                    h0 = t - run["t_prev"]
                    err = h * h / (h + h0) * float(np.abs(dx / h - run["dx"] / h0).sum())
                if not controlled or err <= self.tolerance or h <= dt_base * 2.0 ** -60:
                    break
                info["rejected"] += 1
                cut = 0.5 * math.log2(err / self.tolerance) + 0.15  # to ~0.8 of the tolerance
                run["j"] -= max(1, math.ceil(cut)) if ladder else max(cut, 1.0)
            info["steps"] += 1
            info["dt_last"] = h
            if trace is not None:
                trace.append((t, h, err))
            change = float(np.abs(dx).sum())
            last = None if run["dx"] is None else float(np.abs(run["dx"]).sum())
            run.update(t_prev=t, x_prev=x, t=t + h, x=y, dx=dx)
            dc["tol"] = min(dc_cap, max(dc_floor, 0.1 * change / mass))
            if not controlled:
                solves.accept = min(STEP_ACCEPT_LOOSE,
                                    max(STEP_ACCEPT, ACCEPT_PER_DC_TOL * dc["tol"]))
            if last is not None and last > 0.0 and change < last:
                r = change / last
                info["distance"] = change * r / (1.0 - r)
            else:
                info["distance"] = math.inf
            if not controlled:  # geometric steps: no error to keep them small, until the
                # density is near stationary (longer steps only make the fixed point harder)
                run["hold"] = run.get("hold", False) or info["distance"] <= DT_HOLD_DISTANCE
                grow = 0.0 if run["hold"] else math.log2(DT_GROWTH_STATIONARY)
            else:  # grow by the factor the error allows (error ~ dt^2), a power of two
                ratio = max(err / self.tolerance, 1e-30)
                grow = min(max(math.log2(0.9 / math.sqrt(ratio)), 0), math.log2(DT_GROWTH_MAX))
                if ladder:
                    grow = math.floor(grow)
            if h < self.dt_max:
                run["j"] += grow
            if (self.stationary_tol is not None and info["distance"] <= self.stationary_tol):
                info.update(stationary=True, t_stationary=run["t"])
                return True
            return False

        def stepper(state, t_start: float, t_end: float) -> float:
            nonlocal mass
            if run["x"] is None:
                run.update(t=t_start, x=np.ravel(state.data).copy())
                mass = mass_of(run["x"])
            while run["t"] < t_end:
                if advance():
                    # stationary: the density stays as it is up to the end of the run
                    state.data[...] = run["x"].reshape(shape)
                    if math.isfinite(self.t_final):
                        info["t_reached"] = max(t_end, self.t_final)
                        return info["t_reached"]
                    info["t_reached"] = run["t"]
                    raise FinishedSimulation(f"stationary at t = {run['t']:g} s")
            # the state at t_end between the last two steps
            w = (t_end - run["t_prev"]) / (run["t"] - run["t_prev"])
            state.data[...] = ((1.0 - w) * run["x_prev"] + w * run["x"]).reshape(shape)
            info["t_reached"] = t_end
            return t_end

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
            full[0:: disc.modes + 1] = m0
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
        return float(m[0:: disc.modes + 1].sum())
    return float(m.sum())


def _solution(disc, m: np.ndarray) -> FokkerPlanckSolution:
    """The density of the unknowns ``m`` as a solution (the Hermite form's: with its modes)."""
    if isinstance(disc, HermiteDiscretisation):
        modes = disc.mode_masses(m).copy()
        return HermiteSolution(disc, modes[0].copy(), modes=modes)
    return FokkerPlanckSolution(disc, m)


@single_blas_thread
def evolve(scene, t_range: float | tuple[float, float] | None = None, V: float | None = None, *,
           initial: str | np.ndarray | FokkerPlanckSolution = "stuck",
           grid: dict[str, Any] | None = None, interval: float | None = None,
           tracker: Any = None, steady_tol: float | None = None, method: str = "auto",
           rtol: float | None = None, atol: float = 1e-10, dt: float | None = None,
           stationary_tol: float | None = STATIONARY_TOL, dt_max: float | None = None,
           disc: Discretisation | None = None) -> EvolutionResult:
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
    scene, t_range, V, grid = evolve_arguments(scene, t_range, V, initial, grid, interval,
                                               steady_tol, method, rtol, atol, dt, disc)
    check_positive("stationary_tol", stationary_tol, "mass", optional=True)
    check_positive("dt_max", dt_max, "s", optional=True)
    until_stationary = not math.isfinite(t_range[1])
    if until_stationary and stationary_tol is None:
        raise SceneError("stationary_tol = None: a run without an end time (t_range = None) "
                         "stops on stationarity; give stationary_tol, a finite float > 0 "
                         "(mass), or an end time", "stationary_tol")
    import pde

    if disc is None:
        disc = discretise(scene, V, grid)
    eq = FokkerPlanckPDE(disc)
    m0 = _start(disc, initial)
    state = eq.to_field(m0)
    t0, t1 = t_range
    if interval is not None:
        interval = float(interval)
    elif until_stationary:  # the start, then times growing as the steps do (to ~1e290 s)
        first = float(dt) if dt else DT_FIRST if rtol is not None else DT_FIRST_STATIONARY
        interval = [t0, *(first * float(DT_GROWTH_STATIONARY) ** np.arange(240.0))]
    else:
        interval = (t1 - t0) / 50.0
    storage = pde.MemoryStorage()
    trackers = [storage.tracker(interval)]
    if tracker is not None:
        trackers += list(tracker) if isinstance(tracker, (list, tuple)) else [tracker]
    if steady_tol is not None:
        def exact_rate(data, t):
            return eq.rate_data(data)

        trackers.append(pde.SteadyStateTracker(interval, atol=float(steady_tol), rtol=0.0,
                                               evolution_rate=exact_rate))
    wall, cpu = time.perf_counter(), time.process_time()
    if method == "auto":
        final, info = eq.solve(state, t_range=(t0, t1), dt=dt, tracker=trackers,
                               solver=AdaptiveEulerSolver, ret_info=True,
                               tolerance=(None if until_stationary else EULER_TOL)
                               if rtol is None else rtol,
                               stationary_tol=stationary_tol,
                               dt_max=math.inf if dt_max is None else dt_max, t_final=t1)
    elif method == "implicit-euler":
        final, info = eq.solve(state, t_range=(t0, t1), dt=dt, tracker=trackers,
                               solver=GeneratorEulerSolver, ret_info=True)
    elif method == "explicit":
        final, info = eq.solve(state, t_range=(t0, t1), tracker=trackers, backend="numba",
                               solver="explicit", adaptive=True,
                               tolerance=1e-6 if rtol is None else rtol, ret_info=True)
    else:
        final, info = eq.solve(state, t_range=(t0, t1), tracker=trackers, backend="numba",
                               solver="scipy", method=method, jac=eq.jacobian,
                               rtol=1e-6 if rtol is None else rtol, atol=atol, ret_info=True)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    solver_info = info.get("solver", {})
    stationary = bool(solver_info.get("stationary", False))
    m = eq.from_field(final)
    t_reached = float(solver_info.get("t_reached", info.get("controller", {}).get(
        "t_final", t1)))
    times = np.asarray(storage.times, float)
    sf, mv = [], []
    for fld in storage:
        s = _solution(disc, eq.from_field(fld))
        sf.append(s.stuck_fraction)
        mv.append(s.mean_velocity)
    out = _solution(disc, m)
    mass = _mass(disc, m)
    out.stats = {
        "dimension": disc.dimension, "unknowns": disc.n_unknowns, "t_end": float(t1),
        "wall_time": wall, "cpu_time": cpu, "mass_error": float(abs(mass - 1.0)),
        "min_density": float(out.masses.min()),
        "t_reached": t_reached, "stationary": stationary,
        "t_stationary": solver_info.get("t_stationary"),
        "steps": int(solver_info.get("steps", 0) or solver_info.get("steps_total", 0) or 0),
        "solver": {"auto": "py-pde AdaptiveEulerSolver", "explicit": "py-pde explicit",
                   "implicit-euler": "py-pde GeneratorEulerSolver"}.get(
                       method, "py-pde scipy/" + method),
    }
    if isinstance(disc, HermiteDiscretisation):
        out.stats["form"] = disc.info["form"]
    return EvolutionResult(final=out, storage=storage, times=times,
                           stuck_fraction=np.asarray(sf), mean_velocity=np.asarray(mv),
                           info=info)

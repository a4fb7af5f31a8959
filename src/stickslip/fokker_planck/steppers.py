"""py-pde steppers of the Fokker-Planck equation: implicit Euler, fixed and adaptive steps.

:class:`GeneratorEulerSolver` takes fixed steps on one factorisation of ``I - dt G``;
:class:`AdaptiveEulerSolver` (the default of :func:`~.evolution.evolve`) grows its steps on a
ladder of powers of two, with or without step error control, and stops once the density is
stationary.  Both solve each step's limited second-order correction ``C`` as a fixed point on
the step's linear solve (:func:`corrected_step`); the solves of the adaptive stepper are
:class:`~.shifted.ShiftedSolves`.  py-pde's own implicit and Crank-Nicolson solvers are
fixed-point iterations and do not cope with the stiffness (cells of 1e-8 rad/s near v = 0,
rates up to ~1e11 /s).
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.sparse as sp

from .shifted import STEP_ACCEPT, ShiftedSolves

try:
    from pde.solvers.base import SolverBase as _SolverBase
except ImportError:  # pragma: no cover - py-pde is a dependency
    _SolverBase = object

__all__ = ["AdaptiveEulerSolver", "GeneratorEulerSolver", "corrected_step", "first_step"]

#: Stop of each implicit-Euler step's fixed point on a grid with the limited correction:
#: |change|_1 <= this times the mass (the stationary defect correction stops at 1e-9 of it).
EULER_DC_TOL = 1e-11
#: Sweeps allowed per step before the step is refused (fixed steps: RuntimeError naming dt).
EULER_DC_MAXITER = 200
#: Default local-error tolerance of an adaptive step: the L1 change of the masses (which sum
#: to one) its first-order error may reach; set for reaching the stationary state.
EULER_TOL = 5e-2
#: Default stationarity stop: L1 distance of the masses from the stationary ones, estimated
#: from the contraction of successive changes (optimistic by up to ~10x, so 1e-9 for 1e-8).
STATIONARY_TOL = 1e-9
#: Default first step with error control, s (2^-10: the ladder's base).
DT_FIRST = 2.0**-10
#: Default first step without error control, s: the transient is not followed, and steps
#: from it to the slowest relaxation time (1e3 .. 1e4 s) are what costs.
DT_FIRST_STATIONARY = 1.0
#: Without error control, GMRES steps of a solve with the incomplete LU of another step size
#: before it is redone (20 with error control): the long steps' systems differ little.
REFACTOR_STEPS_UNCONTROLLED = 40
#: Without error control, the step stops growing once the estimated L1 distance from the
#: stationary density is below this: the slow modes are damped, longer steps only make the
#: fixed point harder.
DT_HOLD_DISTANCE = 1e-6
#: Largest growth of the step per accepted step (a power of two: the step ladder).
DT_GROWTH_MAX = 4
#: Growth of the step per step without error control (a power of two): implicit Euler damps
#: every mode at any step, so only the number of steps to the slowest relaxation time matters.
DT_GROWTH_STATIONARY = 16
#: Fixed-point tolerance of the limited correction in a step without error control, before a
#: change to scale it by exists (L1 of the masses): the semi-implicit step alone is too slow.
DC_TOL_UNCONTROLLED = 1e-3
#: Without error control, the step solves stop at this many times the fixed point's
#: tolerance in the rate-scaled residual, within [STEP_ACCEPT, STEP_ACCEPT_LOOSE].
ACCEPT_PER_DC_TOL = 1e-3
#: Loosest rate-scaled residual of a step solve (the first steps without error control).
STEP_ACCEPT_LOOSE = 1e-6


def first_step(dt: float | None, controlled: bool) -> float:
    """The first step of an adaptive run, s: ``dt`` when given, else :data:`DT_FIRST` with
    step error control and :data:`DT_FIRST_STATIONARY` without."""
    return float(dt) if dt else DT_FIRST if controlled else DT_FIRST_STATIONARY


def step_accept(dc_tol: float) -> float:
    """Rate-scaled residual a step solve without error control stops at, for the fixed-point
    tolerance ``dc_tol``: :data:`ACCEPT_PER_DC_TOL` of it, within [:data:`STEP_ACCEPT`,
    :data:`STEP_ACCEPT_LOOSE`]."""
    return min(STEP_ACCEPT_LOOSE, max(STEP_ACCEPT, ACCEPT_PER_DC_TOL * dc_tol))


def corrected_step(
    solve, x: np.ndarray, dt: float, ho: dict, tol: float
) -> tuple[np.ndarray, int, float]:
    """One implicit-Euler step with the limited correction: ``(I - dt G) m - dt C(m) = x``.

    The fixed point ``m = solve(x + dt C(m), m)`` (``solve(b, start)`` applies
    ``(I - dt G)^{-1}``), started from the semi-implicit step ``solve(x + dt C(x), x)``
    (error O(dt^2), the first-order step's O(dt)) and Anderson-accelerated
    (:func:`~.stationary.anderson_fixed_point`) to an L1 change ``tol`` (mass units).

    Parameters
    ----------
    solve : callable
        ``solve(b, start) -> m``.
    x : ndarray
        The masses at the start of the step.
    dt : float
        The step, s.
    ho : dict
        The limited second-order faces (:func:`~.fluxes.high_order_defect`).
    tol : float
        Stop at this L1 change, mass units.

    Returns
    -------
    (ndarray, int, float)
        The masses, the sweeps, the last change.
    """
    from .fluxes import high_order_defect
    from .stationary import anderson_fixed_point

    def sweep(m):
        return solve(x + dt * high_order_defect(ho, m), m)

    return anderson_fixed_point(lambda m, _accept: sweep(m), sweep(x), tol, EULER_DC_MAXITER)


class GeneratorEulerSolver(_SolverBase):
    """py-pde solver: implicit Euler steps of fixed size ``dt`` for the linear rate ``G m``.

    ``(I - dt G) m_{n+1} = m_n`` with one factorisation of ``I - dt G`` for the whole run.
    For a generator (off-diagonal rates >= 0, zero column sums) ``I - dt G`` is an M-matrix
    with unit column sums, so every step keeps the mass and the density non-negative, at any
    ``dt``; the error is first order in ``dt``.  The mass is kept to the rounding of G's
    column sums, which are zero to ~3e-16 of rates up to ~1e11 /s.  BDF through the
    ``scipy`` solver refactorises as its step changes (COLAMD order, slow in 3-D) and keeps
    neither property exactly.

    With the limited second-order correction ``C`` (``order = 2``, the default of the 3-D
    form) each step is :func:`corrected_step` on the same factorisation, to a change of
    :data:`EULER_DC_TOL` of the mass; ``C`` only moves mass across faces, so the mass is kept
    as before, but the limited correction may leave round-off-sized negative masses, which
    ``min_density`` reports.  ``info`` counts the sweeps (``dc_sweeps``, ``dc_sweeps_max``
    per step).

    Parameters
    ----------
    pde : FokkerPlanckPDE
        The equation.
    backend : str
        Ignored (the steps are sparse solves); accepted for py-pde's solver interface.
    """

    name = "generator_euler"

    def make_stepper(self, state, dt: float | None = None):
        """The py-pde stepper: whole steps of ``dt`` (s) from ``t_start`` to ``t_end``."""
        from .linear import _direct

        if dt is None or not dt > 0.0:
            raise ValueError(f"dt = {dt}: implicit Euler needs a fixed step dt > 0 (s)")
        dt = float(dt)
        n = self.pde.G.shape[0]
        t0 = time.perf_counter()
        A = (sp.identity(n, format="csc") - dt * self.pde.G).tocsc()
        solve, lu_info = _direct(A, {})
        self.info.update(
            dt=dt,
            steps=0,
            dt_adaptive=False,
            stochastic=False,
            factor_time=time.perf_counter() - t0,
            lu_nnz=lu_info["lu_nnz"],
        )
        shape = state.data.shape
        ho = getattr(self.pde, "_ho", None)
        step = solve if ho is None else self._corrected(solve, dt, ho)

        def stepper(state, t_start: float, t_end: float) -> float:
            steps = max(1, round((t_end - t_start) / dt))
            x = np.ravel(state.data)
            for _ in range(steps):
                x = step(x)
            state.data[...] = x.reshape(shape)
            self.info["steps"] += steps
            return t_start + steps * dt

        return stepper

    def _corrected(self, solve, dt: float, ho: dict):
        """The step with the limited correction: :func:`corrected_step` to
        :data:`EULER_DC_TOL` of the mass, refused (RuntimeError naming dt) beyond
        :data:`EULER_DC_MAXITER` sweeps."""
        self.info.update(dc_sweeps=0, dc_sweeps_max=0, dc_change_max=0.0)

        def step(x):
            tol = EULER_DC_TOL * float(np.abs(x).sum())
            m, sweeps, change = corrected_step(lambda b, _start: solve(b), x, dt, ho, tol)
            if not change <= tol:
                raise RuntimeError(
                    f"implicit Euler with the limited correction: the step's fixed point "
                    f"stopped at a change {change:.2g} > {tol:.2g} after {sweeps} sweeps; "
                    f"use a smaller dt (now {dt:g} s) or a grid with order = 1"
                )
            self.info["dc_sweeps"] += sweeps
            self.info["dc_sweeps_max"] = max(self.info["dc_sweeps_max"], sweeps)
            self.info["dc_change_max"] = max(self.info["dc_change_max"], change)
            return m

        return step


class AdaptiveEulerSolver(_SolverBase):
    """py-pde solver: linearly implicit Euler with adaptive steps and a stationarity stop.

    Each step solves ``(I - dt G) m_{n+1} - dt C(m_{n+1}) = m_n`` on a factorisation of
    ``I - dt G`` reused by every step of that size: one linear solve without the limited
    second-order correction ``C``; with it, :func:`corrected_step` to a tenth of the last
    change, within [a tenth of ``stationary_tol``, a tenth of ``tolerance``] (the plain
    semi-implicit step stalls near the stationary state at ~1e-6 in L1, the limiter's cycle).
    Its stationary point is ``G m + C(m) = 0``, the one
    :func:`~stickslip.fokker_planck.solve_stationary` finds; with ``C = 0`` and a Markov
    generator every step keeps the sign of the density.  The mass: the solves replace the
    pinned equation by it (:class:`~.shifted.ShiftedSolves`: the state then does not drift
    with the rounding of G's column sums times dt), and each step is rescaled to the mass it
    started with (against the rounding of ``h C(m)`` and the GMRES stop).
    The local error ``dt^2 |m''| / 2`` is estimated from the last two changes (no extra solve);
    a step with an error above ``tolerance`` is redone smaller, and the size grows
    by powers of two (at most :data:`DT_GROWTH_MAX` per step) while the error is small, so
    only a few sizes are factorised and the step grows geometrically as the density settles.
    Without error control (``tolerance = None``) the step grows :data:`DT_GROWTH_STATIONARY`-fold
    a step until the density is within :data:`DT_HOLD_DISTANCE` of stationary.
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
    tolerance : float or None
        Local error allowed per step (L1 change of the masses); default :data:`EULER_TOL`;
        None: no step error control.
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

    def __init__(
        self,
        pde,
        *,
        backend: str = "auto",
        tolerance: float | None = EULER_TOL,
        stationary_tol: float | None = STATIONARY_TOL,
        dt_max: float = math.inf,
        t_final: float = math.inf,
    ):
        super().__init__(pde, backend=backend)
        self.t_final = float(t_final)
        self.tolerance = None if tolerance is None else float(tolerance)
        self.stationary_tol = stationary_tol
        self.dt_max = float(dt_max)

    def make_stepper(self, state, dt: float | None = None):
        """The py-pde stepper: adaptive steps from ``t_start`` to ``t_end`` (``dt``: the
        first step, s, default :func:`first_step`)."""
        self.info.update(
            dt_adaptive=True,
            stochastic=False,
            steps=0,
            rejected=0,
            stationary=False,
            dc_sweeps=0,
            distance=math.inf,
            tolerance=self.tolerance,
        )
        return _AdaptiveRun(self, state.data.shape, dt).stepper


def _step_solves(eq, info: dict) -> ShiftedSolves:
    """The step solves of ``eq``: the stationary solve's pinned equation replaced by the mass;
    for the Hermite form the stationary solve's incomplete LU order and precision."""
    from .forms.hermite import HermiteDiscretisation

    pin = int(eq.positions[eq.disc.pin])
    if not isinstance(eq.disc, HermiteDiscretisation):
        return ShiftedSolves(eq.G, info, pin=pin, mass_pos=eq.mass_positions)
    from .forms.hermite_solve import ILU_SINGLE, ilu_order

    order = ilu_order(eq.disc)
    return ShiftedSolves(
        eq.G,
        info,
        single=ILU_SINGLE,
        order=eq.positions if order is None else eq.positions[order],
        pin=pin,
        mass_pos=eq.mass_positions,
    )


class _AdaptiveRun:
    """The state of one run of :class:`AdaptiveEulerSolver`: the step ``dt = dt_base 2^j``
    (``j`` an integer, a ladder of powers of two, where each size is a SuperLU factorisation;
    any real where the incomplete LU of one size preconditions the others), the last two
    states and the fixed-point tolerance of the limited correction."""

    def __init__(self, solver: AdaptiveEulerSolver, shape: tuple[int, ...], dt: float | None):
        from .stationary import DC_TOL

        self.solver, self.shape, self.info = solver, shape, solver.info
        self.ho = solver.pde._ho
        self.mass_pos = solver.pde.mass_positions
        self.solves = _step_solves(solver.pde, self.info)
        self.controlled = solver.tolerance is not None
        self.dt_base = first_step(dt, self.controlled)
        self.ladder = self.solves.direct
        self.mass = 1.0
        self.j = 0
        self.t = self.x = self.t_prev = self.x_prev = self.dx = None
        self.hold = False
        # the fixed point is solved to 10 % of the last change (so the changes the stop
        # compares are not its residue), within [dc_floor, dc_cap]
        self.dc_floor = 0.1 * (solver.stationary_tol or EULER_DC_TOL * 10.0)
        if not self.controlled:  # the long steps' fixed point is the stationary one
            self.dc_floor = max(self.dc_floor, DC_TOL)
        self.dc_cap = 0.1 * solver.tolerance if self.controlled else DC_TOL_UNCONTROLLED
        self.dc_tol = max(self.dc_floor, self.dc_cap)
        if not self.controlled:
            self.solves.refactor_steps = self.solves.stale_steps = REFACTOR_STEPS_UNCONTROLLED
            self.solves.accept = step_accept(self.dc_tol)

    def mass_of(self, x: np.ndarray) -> float:
        """Total mass of the field data ``x``."""
        return float(x[self.mass_pos].sum())

    def one_step(self, x: np.ndarray, h: float) -> np.ndarray | None:
        """(I - h G) y - h C(y) = x: None when its fixed point does not converge."""
        if self.ho is None:
            return self.solves(h, x, x)
        tol = self.dc_tol * self.mass
        y, sweeps, change = corrected_step(lambda b, m: self.solves(h, b, m), x, h, self.ho, tol)
        self.info["dc_sweeps"] += sweeps
        return y if change <= tol else None

    def accepted_step(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        """One step from ``x`` at ``t`` whose error estimate is within the tolerance (others
        redone smaller): its size, the new state, the change and the error estimate."""
        x, t, solver = self.x, self.t, self.solver
        while True:
            h = min(self.dt_base * 2.0**self.j, solver.dt_max)
            y = self.one_step(x, h)
            if y is None:  # the limited correction's fixed point did not converge
                self.info["rejected"] += 1
                self.j -= 1
                continue
            # the solves keep their right side's mass, which h C(m) moves by h times its
            # rounding (and GMRES by its stop): the step keeps the mass it started with
            y *= self.mass / self.mass_of(y)
            dx = y - x
            if self.dx is None:  # the first step: no previous change to compare with
                err = 0.0
            else:
                h0 = t - self.t_prev
                err = h * h / (h + h0) * float(np.abs(dx / h - self.dx / h0).sum())
            if not self.controlled or err <= solver.tolerance or h <= self.dt_base * 2.0**-60:
                return h, y, dx, err
            self.info["rejected"] += 1
            cut = 0.5 * math.log2(err / solver.tolerance) + 0.15  # to ~0.8 of the tolerance
            self.j -= max(1, math.ceil(cut)) if self.ladder else max(cut, 1.0)

    def growth(self, err: float) -> float:
        """The increase of ``j`` after an accepted step with error estimate ``err``."""
        if not self.controlled:  # geometric steps: no error to keep them small, until the
            # density is near stationary (longer steps only make the fixed point harder)
            self.hold = self.hold or self.info["distance"] <= DT_HOLD_DISTANCE
            return 0.0 if self.hold else math.log2(DT_GROWTH_STATIONARY)
        # grow by the factor the error allows (error ~ dt^2), a power of two
        ratio = max(err / self.solver.tolerance, 1e-30)
        grow = min(max(math.log2(0.9 / math.sqrt(ratio)), 0), math.log2(DT_GROWTH_MAX))
        return math.floor(grow) if self.ladder else grow

    def advance(self) -> bool:
        """One accepted step; True once the density is stationary."""
        info, t, x = self.info, self.t, self.x
        h, y, dx, err = self.accepted_step()
        info["steps"] += 1
        info["dt_last"] = h
        if self.solver.trace is not None:
            self.solver.trace.append((t, h, err))
        change = float(np.abs(dx).sum())
        last = None if self.dx is None else float(np.abs(self.dx).sum())
        self.t_prev, self.x_prev, self.t, self.x, self.dx = t, x, t + h, y, dx
        self.dc_tol = min(self.dc_cap, max(self.dc_floor, 0.1 * change / self.mass))
        if not self.controlled:
            self.solves.accept = step_accept(self.dc_tol)
        if last is not None and last > 0.0 and change < last:
            r = change / last
            info["distance"] = change * r / (1.0 - r)
        else:
            info["distance"] = math.inf
        grow = self.growth(err)
        if h < self.solver.dt_max:
            self.j += grow
        stol = self.solver.stationary_tol
        if stol is not None and info["distance"] <= stol:
            info.update(stationary=True, t_stationary=self.t)
            return True
        return False

    def stepper(self, state, t_start: float, t_end: float) -> float:
        """py-pde's stepper: advance to ``t_end`` and set ``state`` there (interpolated
        between the last two steps), or stop once stationary."""
        from pde.trackers.base import FinishedSimulation

        info, t_final = self.info, self.solver.t_final
        if self.x is None:
            self.t, self.x = t_start, np.ravel(state.data).copy()
            self.mass = self.mass_of(self.x)
        while self.t < t_end:
            if self.advance():
                # stationary: the density stays as it is up to the end of the run
                state.data[...] = self.x.reshape(self.shape)
                if math.isfinite(t_final):
                    info["t_reached"] = max(t_end, t_final)
                    return info["t_reached"]
                info["t_reached"] = self.t
                raise FinishedSimulation(f"stationary at t = {self.t:g} s")
        # the state at t_end between the last two steps
        w = (t_end - self.t_prev) / (self.t - self.t_prev)
        state.data[...] = ((1.0 - w) * self.x_prev + w * self.x).reshape(self.shape)
        info["t_reached"] = t_end
        return t_end

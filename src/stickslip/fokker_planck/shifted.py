"""Solves of the implicit-Euler systems ``(I - dt G) x = b`` for the step sizes of a run.

One class, :class:`ShiftedSolves`: SuperLU per step size on small systems, GMRES with an
incomplete LU kept across step sizes on large ones, and the pinned equation replaced by the
mass (:class:`~.linear.MassRow`), which ``I - dt G`` keeps.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from .linear import MassRow, pinned_matrix

__all__ = ["ShiftedSolves"]

#: Unknowns up to which the steps use SuperLU of ``I - dt G``; above, GMRES with an incomplete
#: LU (the stationary solves' limit: beyond it a 3-D LU costs minutes and gigabytes).
ADAPTIVE_DIRECT_LIMIT = 60_000
#: Rate-scaled residual ``|A x - b|_1 / (|diag A| |x|)_1`` at which a GMRES step solve stops.
STEP_ACCEPT = 1e-11
#: GMRES steps of one cycle above which the incomplete LU of another dt is redone at this dt.
REFACTOR_STEPS = 20
#: GMRES steps of one solve with the incomplete LU of another dt after which it is redone at
#: the next solve's dt.
STALE_STEPS = 40


class ShiftedSolves:
    """Solves of ``(I - dt G) x = b`` for the steps ``dt`` of a ladder.

    Up to :data:`ADAPTIVE_DIRECT_LIMIT` unknowns one SuperLU per step size (the last two kept);
    above it, GMRES (:func:`~.krylov.gmres_rate_scaled`) preconditioned by an incomplete LU
    (:func:`~.linear.incomplete_lu`) made at one step size and kept for the others while
    a solve takes at most :data:`REFACTOR_STEPS` GMRES steps a cycle.

    Parameters
    ----------
    G : scipy.sparse matrix
        The generator in the field layout, 1/s.
    info : dict
        Counters to update: ``linear_solver``, ``factorisations``, ``factor_time`` (s),
        ``solves``, ``gmres_steps``.
    direct_limit : int, optional
        Unknowns up to which the solves are direct (default :data:`ADAPTIVE_DIRECT_LIMIT`).
    order : ndarray of int, optional
        Field indices, the unknowns first, in the order the incomplete LU is made in: the
        stationary solve's layout (for the Hermite form the modes of a cell together, not the
        field's mode planes).
    single : bool
        The incomplete LU in single precision.
    pin, mass_pos : int and ndarray of int, optional
        The equation replaced by the mass, and the field indices whose sum is the mass.
    """

    def __init__(
        self,
        G: sp.csr_matrix,
        info: dict,
        direct_limit: int | None = None,
        order: np.ndarray | None = None,
        single: bool = False,
        pin: int | None = None,
        mass_pos: np.ndarray | None = None,
    ):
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
        info.update(
            linear_solver="direct" if self.direct else "krylov",
            factorisations=0,
            factor_time=0.0,
            solves=0,
            gmres_steps=0,
        )

    def _matrix(self, dt: float) -> sp.csr_matrix:
        """I - dt G, with equation ``pin`` (when given) replaced by ``s y[pin] = b[pin]``,
        ``s`` its diagonal entry (so the row keeps the scale of the others)."""
        if self._A is None or self._A[0] != dt:  # the last step size's, kept
            A = (sp.identity(self.n, format="csr") - dt * self.G).tocsr()
            if self.pin is not None:
                self.pin_scale = float(A[self.pin, self.pin])
                A = pinned_matrix(A, self.pin, self.pin_scale)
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
            from .linear import _direct

            solve, _ = _direct(A, {})
            if len(self.lus) >= 2:  # keep memory bounded: the current and one other size
                self.lus.pop(next(iter(self.lus)))
            self.lus[dt] = solve
        else:
            from .linear import incomplete_lu

            if self.order is not None:
                A = A[self.order][:, self.order].tocsc()
            self.ilu, _ = incomplete_lu(
                A, f"the incomplete LU of I - dt G (dt = {dt:g} s)", self.single
            )
            self.ilu_dt = dt
        self.info["factorisations"] += 1
        self.info["factor_time"] += time.perf_counter() - t0

    def _solve(self, dt: float, b: np.ndarray, x0: np.ndarray | None) -> np.ndarray:
        """``A x = b`` for the (pinned) matrix of :meth:`_matrix` (direct), or with the pinned
        equation the mass ``sum(x[mass_pos]) = b[pin]`` (GMRES, :class:`~.linear.MassRow`)."""
        self.info["solves"] += 1
        if self.direct:
            if dt not in self.lus:
                self._factor(dt)
            return self.lus[dt](b)
        from .krylov import gmres_rate_scaled

        if self.ilu is None or (self.stale and self.ilu_dt != dt):
            self._factor(dt)
        self.stale = False
        A = self._matrix(dt)
        if self.pin is not None:
            A = MassRow(A, self.pin, self.mass_pos)

        def refactor(steps):
            if steps > self.refactor_steps and self.ilu_dt != dt:
                self._factor(dt)  # the preconditioner of another step size no longer does

        x, steps, _ = gmres_rate_scaled(
            A,
            b,
            b if x0 is None else x0,
            self._precond,
            self.accept,
            rtol=1e-6,
            tighten=1e-2,
            max_cycles=40,
            restart=60,
            on_cycle=refactor,
            what=f"I - dt G at dt = {dt:g} s",
            advice="use a smaller rtol or dt_max",
        )
        self.info["gmres_steps"] += steps
        # a preconditioner of another step size that needed many steps is redone next time
        self.stale = steps > self.stale_steps and self.ilu_dt != dt
        return x

    def _unit_response(self, dt: float) -> np.ndarray:
        """``w`` with ``A w = e_pin`` for the pinned matrix at ``dt`` (the last two kept)."""
        if dt not in self._w:
            e = np.zeros(self.n)
            e[self.pin] = 1.0
            if len(self._w) >= 2:
                self._w.pop(next(iter(self._w)))
            self._w[dt] = self._solve(dt, e, None)
        return self._w[dt]

    def __call__(self, dt: float, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """``(I - dt G) y = b`` (``x0``: a start for GMRES).

        With ``pin``, the pinned equation is replaced by the mass (the sum over
        ``mass_pos``), which ``I - dt G`` keeps: exact as the plain solve, but the rounding
        of G's column sums (~1e-16 of rates up to ~1e11 /s) no longer acts as a leak ``dt``
        times larger.  GMRES takes the mass row as it is (:class:`~.linear.MassRow`,
        preconditioned by the factor of the pinned matrix: a rank-one difference); the direct
        solves write ``y = y' + c w`` with ``A y' = b'`` (``b'[pin]`` a guess of ``y[pin]``)
        and ``A w = e_pin`` (one more back-substitution per step size), the other equations
        holding for every ``c`` and the mass fixing it.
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
        w = self._unit_response(dt)
        return y + (float(b[mp].sum()) - float(y[mp].sum())) / float(w[mp].sum()) * w

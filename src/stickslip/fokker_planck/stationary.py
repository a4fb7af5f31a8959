"""Stationary solve: the null vector of the discrete generator, and the observables from it."""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..blas import single_blas_thread
from ..errors import ResolutionError, ResolutionWarning
from ..inputs import stationary_arguments
from .discretisation import Discretisation, discretise, grid_spec, mean_velocity_identity_defect
from .grids import GridSpec

__all__ = ["FokkerPlanckSolution", "solve_stationary", "stationary_masses", "log_edges",
           "BOUNDARY_MASS_TOL"]

#: Largest mass allowed in the outermost two cells of any side before the domain is widened
#: (automatic bounds) or a warning is issued (bounds given): the truncation error it measures.
BOUNDARY_MASS_TOL = 1e-5

#: Above this many unknowns the automatic method is Krylov (GMRES + ILU) instead of SuperLU, for
#: a 3-D form that sets no limit of its own (``disc.info["direct_limit"]``, as (v, x, u) does).
DIRECT_LIMIT = 30_000
#: The same for the 1-D and 2-D forms, whose sparse LU stays cheap (band-like fill) while the
#: graded u grid of the 2-D form makes ILU-GMRES slow.
DIRECT_LIMIT_2D = 400_000


def log_edges(v_min: float, v_max: float, bins_per_decade: int) -> np.ndarray:
    """Logarithmic velocity-histogram edges from v_min to v_max (rad/s).

    ``round(bins_per_decade * log10(v_max / v_min))`` bins (at least 1), the same convention
    as the Monte Carlo histograms.
    """
    nb = max(1, int(round(bins_per_decade * np.log10(v_max / v_min))))
    return np.geomspace(v_min, v_max, nb + 1)


def _pinned_system(G: sp.csc_matrix, pin: int) -> tuple[sp.csc_matrix, np.ndarray]:
    """Replace equation ``pin`` of ``G m = 0`` by ``m[pin] = 1`` (:func:`~.linear.pinned_matrix`)."""
    from .linear import pinned_matrix

    b = np.zeros(G.shape[0])
    b[pin] = 1.0
    return pinned_matrix(G, pin).tocsc(), b


#: Drop tolerance of the incomplete LU preconditioner of the Krylov method (divided by 10 while
#: the factor comes out singular, down to KRYLOV_DROP_MIN).  Measured, whole solve of
#: couette-2006 at V = 0.01 (25 defect-correction sweeps): 1.07e5 (v, x, u) unknowns, drop
#: 1e-2 / 3e-3 / 1e-3: 8.9 / 7.0 / 6.4 s (669 / 421 / 277 GMRES steps; SuperLU 11-14 s);
#: 9.7e5 unknowns, 3e-3 / 1e-3: 129 / 134 s (629 / 394 steps).  The smaller tolerance keeps
#: the iteration counts lower, for harder scenes.
KRYLOV_DROP_TOL = 1e-3
KRYLOV_DROP_MIN = 1e-8
#: Fill allowed in the incomplete factor, in multiples of the matrix's non-zeros (1e-3 uses
#: ~3.6).
KRYLOV_FILL_FACTOR = 10
#: Accuracy of a Krylov solve: GMRES's own relative residual tolerance, and the bound on the
#: rate-scaled residual ``|A x - b|_1 / (|diag A| |x|)_1`` checked after each of its cycles
#: (measured 1e-16 .. 3e-9 at relative tolerances 1e-12 .. 1e-4, so the bound has held after
#: the first cycle); 1e3 x below the defect correction's target change.
KRYLOV_ACCEPT = 1e-12
#: The defect correction's stopping change |Phi(m) - m|_1 (masses summing to one): the
#: accuracy a limited second-order stationary solution is converged to.
DC_TOL = 1e-9
#: GMRES restart length and the most restart cycles of one solve.
KRYLOV_RESTART = 60
KRYLOV_MAX_CYCLES = 10

#: Below this many unknowns SuperLU's own COLAMD ordering is used (nested dissection pays
#: from a few thousand unknowns up).
ND_MIN = 4000


def fill_reducing_order(A: sp.spmatrix) -> np.ndarray:
    """Nested-dissection order (METIS, via pymetis) of the symmetrised pattern of ``A``.

    SuperLU's column orderings (COLAMD, minimum degree) are local; on the 3-D generators
    nested dissection gives 2-3x less fill and 3-5x faster factorisations (measured:
    3.6e4 unknowns 3.2 s COLAMD, 1.7 s MMD(A'+A), 0.6 s nested dissection).
    """
    import pymetis

    S = (abs(A) + abs(A.T)).tocsr()
    S.setdiag(0.0)
    S.eliminate_zeros()
    S.sort_indices()
    perm, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(S.indptr, S.indices))
    return np.asarray(perm, np.int64)


def _direct(A: sp.csc_matrix, info: dict[str, Any]):
    """SuperLU of ``A`` with a nested-dissection ordering applied symmetrically (so the
    diagonal, where the generator's pivots sit, stays on the diagonal)."""
    n = A.shape[0]
    t0 = time.perf_counter()
    if n < ND_MIN:
        lu = spla.splu(A, permc_spec="COLAMD")
        info["factor_time"] = time.perf_counter() - t0
        info["lu_nnz"] = int(lu.L.nnz + lu.U.nnz)
        info["ordering"] = "COLAMD"
        return (lambda b, x0=None, accept=None: lu.solve(np.asarray(b, float))), info
    perm = fill_reducing_order(A)
    lu = spla.splu(A[perm][:, perm].tocsc(), permc_spec="NATURAL")
    info["factor_time"] = time.perf_counter() - t0
    info["lu_nnz"] = int(lu.L.nnz + lu.U.nnz)
    info["ordering"] = "nested dissection"

    def solve(b, x0=None, accept=None):  # (a start and an accuracy are for iterative solves)
        x = np.empty(n)
        x[perm] = lu.solve(np.asarray(b, float)[perm])
        return x

    return solve, info


def rate_scaled_residual(r: np.ndarray, diag: np.ndarray, x: np.ndarray) -> float:
    """|r|_1 / |diag x|_1: a residual ``r`` of the generator's equations at ``x`` in units of
    the rates that leave each unknown (``diag``, the generator's diagonal), so that cells whose
    rates differ by 1e10 count alike (the solves' stop and the reported ``residual``)."""
    return float(np.abs(r).sum() / max(np.abs(diag * x).sum(), 1e-300))


def incomplete_lu(A: sp.csc_matrix, what: str = "the incomplete LU", single: bool = False,
                  compiled: bool = False, drop_tol: float | None = None):
    """ILU of a pinned generator in its own order, without pivoting, at drop tolerance
    :data:`KRYLOV_DROP_TOL`, cut tenfold while a zero pivot appears.  Returns (ilu, drop).

    No pivoting: -A, its pinned row's sign flipped (a row scaling, which does not change
    whether factors exist), is an M-matrix (off-diagonal rates >= 0, column sums 0, one row
    pinned), whose incomplete factors exist for any dropping (Meijerink & van der Vorst 1977);
    SuperLU's threshold pivoting instead met exact zero pivots after dropping.
    ``single``: the factor in single precision (half the memory traffic of its triangular
    solves; a preconditioner dropping at 1e-3 loses nothing to rounding at 6e-8), its
    ``solve`` taking and giving double.  ``compiled``: the factor as a
    :class:`CompiledFactor` (its triangular solves compiled, in double precision, the
    SuperLU object freed).  ``drop_tol``: the first drop tolerance (default
    :data:`KRYLOV_DROP_TOL`).

    Raises
    ------
    ResolutionError
        Still singular below :data:`KRYLOV_DROP_MIN`.
    """
    drop = KRYLOV_DROP_TOL if drop_tol is None else drop_tol
    if single:
        A = A.astype(np.float32)
    while True:
        try:
            ilu = spla.spilu(A, drop_tol=drop, fill_factor=KRYLOV_FILL_FACTOR,
                             permc_spec="NATURAL", diag_pivot_thresh=0.0)
        except RuntimeError as exc:  # a zero pivot after dropping: keep more of the fill
            drop *= 0.1
            if drop < KRYLOV_DROP_MIN:
                raise ResolutionError(
                    f"Fokker-Planck: {what} is singular down to drop tolerance "
                    f"{drop * 10:g} ({exc}); use fp.method = direct") from None
            continue
        if compiled:  # L and U copied out, then SuperLU's own copy freed before CSC work
            L, U, perm_r, perm_c = ilu.L, ilu.U, ilu.perm_r, ilu.perm_c
            del ilu
            return CompiledFactor(L, U, perm_r, perm_c), drop
        if single:
            ilu = _SinglePrecisionFactor(ilu)
        return ilu, drop


def _lu_solve(Lp, Li, Lx, Up, Ui, Ux, Ud, order, b, out):  # pragma: no cover (compiled)
    """``out[order] = U^-1 L^-1 b[order]``: L unit lower triangular, U upper with its
    diagonal ``Ud``, both CSC (their diagonal entries skipped); accumulated in double."""
    n = b.size
    x = np.empty(n)
    for i in range(n):
        x[i] = b[order[i]]
    for j in range(n):
        xj = x[j]
        if xj != 0.0:
            for k in range(Lp[j], Lp[j + 1]):
                i = Li[k]
                if i != j:
                    x[i] -= Lx[k] * xj
    for j in range(n - 1, -1, -1):
        xj = x[j] / Ud[j]
        x[j] = xj
        if xj != 0.0:
            for k in range(Up[j], Up[j + 1]):
                i = Ui[k]
                if i != j:
                    x[i] -= Ux[k] * xj
    for i in range(n):
        out[order[i]] = x[i]
    return out


_lu_solve_compiled = None


def _compiled_lu_solve():
    """The compiled :func:`_lu_solve` of this process (disk-cached as the kernels are)."""
    global _lu_solve_compiled
    if _lu_solve_compiled is None:
        import numba

        from .. import cache as kernel_cache

        _lu_solve_compiled = kernel_cache.shared_kernel(numba.njit(_lu_solve),
                                                        ("incomplete LU solve",))
    return _lu_solve_compiled


class CompiledFactor:
    """An incomplete LU factor (SuperLU's, made without row or column permutation) applied by
    compiled triangular solves: the entries in the factor's own precision, the arithmetic in
    double, one sequential pass each way (so the same numbers whatever the threads), about
    1.6x faster than SuperLU's own solve and without its second copy of the factor.

    Attributes
    ----------
    nnz : int
        Entries of L and U (L's unit diagonal included, as SuperLU counts it).
    """

    def __init__(self, L: sp.csc_matrix, U: sp.csc_matrix, perm_r: np.ndarray,
                 perm_c: np.ndarray):
        n = L.shape[0]
        ident = np.arange(n)
        if not (np.array_equal(perm_r, ident) and np.array_equal(perm_c, ident)):
            raise ValueError("CompiledFactor: the factor has a row or column permutation")
        self.nnz = int(L.nnz + U.nnz)
        self._arrays = (L.indptr, L.indices, L.data, U.indptr, U.indices, U.data,
                        U.diagonal())
        self._ident = ident
        self.n = n

    def solve(self, b: np.ndarray, order: np.ndarray | None = None) -> np.ndarray:
        """``(L U)^-1 b`` (double); with ``order``, of the factor made in the order ``order``
        of the unknowns: ``out[order] = (L U)^-1 b[order]``."""
        out = np.empty(self.n)
        return _compiled_lu_solve()(*self._arrays, self._ident if order is None else order,
                                    np.asarray(b, float), out)


class _SinglePrecisionFactor:
    """A single-precision SuperLU factor applied to double vectors (``solve``, ``L``, ``U``)."""

    def __init__(self, lu):
        self.lu, self.L, self.U = lu, lu.L, lu.U

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self.lu.solve(np.asarray(b, np.float32)).astype(float)


#: Second Gram-Schmidt pass of a GMRES step when the first leaves less than this fraction of
#: the vector's norm (Daniel, Gragg, Kaufman & Stewart 1976: then orthogonality is lost).
REORTHOGONALISE = 0.7


#: Steps of a flexible GMRES cycle after which its true rate-scaled residual is checked
#: against ``accept``: every one of the first four (a warm start often needs one or two), then
#: every fourth (a check costs a matrix-vector product, a tenth of a Hermite step).
CHECK_EARLY, CHECK_EVERY = 4, 4


#: Orthogonalisation of a GMRES step: "modified" (MGS, one vector of the basis at a time,
#: each read once while it is in cache; backward stable for GMRES without a second pass,
#: Paige, Rozloznik & Strakos 2006) or "classical" (two passes over the whole basis where
#: the first cancels, :data:`REORTHOGONALISE`).
GRAM_SCHMIDT = "modified"


def _modified_gram_schmidt(Vb: np.ndarray, k: int, w: np.ndarray) -> np.ndarray:
    """``w`` made orthogonal to the rows ``Vb[:k]`` in place, one row at a time; returns the
    k coefficients."""
    from scipy.linalg.blas import daxpy, ddot

    h = np.empty(k)
    for i in range(k):
        v = Vb[i]
        h[i] = ddot(v, w)
        daxpy(v, w, a=-h[i])
    return h


def _combine(y: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """``y @ Z`` in double precision for a basis ``Z`` stored in any precision, in blocks of
    rows (so a single-precision basis is not copied whole to double)."""
    out = np.zeros(Z.shape[1])
    for i in range(0, y.size, 8):
        out += y[i:i + 8] @ Z[i:i + 8].astype(float, copy=False)
    return out


def gmres_cycle(A, b, x, precond, rtol: float, restart: int, scale: float | None = None, *,
                flexible=None, stop=None):
    """One restarted cycle of right-preconditioned GMRES from ``x``: Arnoldi with classical
    Gram-Schmidt, repeated where the first pass cancels (:data:`REORTHOGONALISE`; matrix-vector
    products with the basis, so the cost of a step is the preconditioner, not Python loops),
    stopped at the residual ``rtol``
    times ``scale`` (default: the cycle's starting residual) or after ``restart`` steps.

    ``flexible``: a dtype (``np.float32`` for a single-precision preconditioner, whose output
    it holds exactly) in which the preconditioned vectors ``z_j = M^-1 v_j`` are kept, and
    the update is ``Z y`` (flexible GMRES, Saad 1993): the Arnoldi relation then holds for the
    ``z_j`` actually applied, so the true residual follows the recurrence's below the
    preconditioner's own rounding (a single-precision ILU otherwise floors a cycle at a
    rate-scaled residual ~5e-8, and each cycle after it restarts the Krylov space).
    ``stop``: with ``flexible``, ``stop(x) -> bool`` is asked at the steps of
    :data:`CHECK_EARLY` / :data:`CHECK_EVERY` and ends the cycle when true.
    Returns (x, steps)."""
    r = b - A @ x
    beta = float(np.linalg.norm(r))
    target = rtol * (beta if scale is None else scale)
    if beta == 0.0:
        return x, 0
    n = b.size
    Vb = np.empty((restart + 1, n))
    Z = None if flexible is None else np.empty((restart, n), flexible)
    H = np.zeros((restart + 1, restart))
    Vb[0] = r / beta
    cs, sn = np.zeros(restart), np.zeros(restart)
    g = np.zeros(restart + 1)
    g[0] = beta
    j = 0
    for j in range(restart):
        if Z is None:
            w = A @ precond(Vb[j])
        else:
            Z[j] = precond(Vb[j])
            w = A @ Z[j].astype(float)
        if GRAM_SCHMIDT == "modified":
            h = _modified_gram_schmidt(Vb, j + 1, w)
            hn = float(np.linalg.norm(w))
        else:
            wn = float(np.linalg.norm(w))
            h = Vb[: j + 1] @ w
            w -= h @ Vb[: j + 1]
            hn = float(np.linalg.norm(w))
            if hn < REORTHOGONALISE * wn:  # cancellation: a second pass restores orthogonality
                h2 = Vb[: j + 1] @ w
                w -= h2 @ Vb[: j + 1]
                h += h2
                hn = float(np.linalg.norm(w))
        H[: j + 1, j] = h
        H[j + 1, j] = hn
        for i in range(j):  # the previous Givens rotations on the new column
            t = cs[i] * H[i, j] + sn[i] * H[i + 1, j]
            H[i + 1, j] = -sn[i] * H[i, j] + cs[i] * H[i + 1, j]
            H[i, j] = t
        den = math.hypot(H[j, j], hn)
        cs[j], sn[j] = (H[j, j] / den, hn / den) if den > 0.0 else (1.0, 0.0)
        H[j, j] = den
        H[j + 1, j] = 0.0
        g[j + 1] = -sn[j] * g[j]
        g[j] *= cs[j]
        if hn == 0.0 or abs(g[j + 1]) <= target:
            break
        k = j + 1
        if stop is not None and Z is not None and k < restart and (
                k <= CHECK_EARLY or k % CHECK_EVERY == 0):
            xk = x + _combine(np.linalg.solve(np.triu(H[:k, :k]), g[:k]), Z[:k])
            if stop(xk):
                return xk, k
        Vb[j + 1] = w / hn
    k = j + 1
    y = np.linalg.solve(np.triu(H[:k, :k]), g[:k])
    if Z is not None:
        return x + _combine(y, Z[:k]), k
    return x + precond(y @ Vb[:k]), k


def gmres_rate_scaled(A, b, x0, precond, accept: float, *, rtol: float, tighten: float,
                      max_cycles: int, restart: int | None = None, adiag=None,
                      of_b: bool = False, on_cycle=None, what: str = "the pinned system",
                      advice: str = "use fp.method = direct", flexible=None):
    """Restarted GMRES (:func:`gmres_cycle`) stopped on the rate-scaled residual.

    The one Krylov driver of the solver (the stationary solves of every form and the implicit
    steps of :func:`~stickslip.fokker_planck.evolve`): cycles of right-preconditioned GMRES,
    each ending at its relative residual ``rtol`` (of the cycle's start) or after ``restart``
    steps, until :func:`rate_scaled_residual` ``|A x - b|_1 / (|diag A| |x|)_1`` is at most
    ``accept``.  The rates span ~1e10 (cells of 1e-8 rad/s next to 1 rad/s), so the plain
    ``|A x - b| / |b|`` stalls at 1e-12 .. 1e-6 by rounding while the solution is converged;
    the scaled residual is the measure reported as ``residual``.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
        The system (1/s for a pinned generator; dimensionless for ``I - dt G``).
    b : ndarray
        Right-hand side.
    x0 : ndarray or None
        Start (default zero).
    precond : callable
        ``y -> M^-1 y`` (read at every step, so ``on_cycle`` may swap what it applies).
    accept : float
        Bound on the rate-scaled residual (dimensionless).
    rtol : float
        Relative residual the first cycle aims at: of the cycle's start, or with ``of_b``
        of ``|b|`` (a warm start close to the solution then needs few steps).
    tighten : float
        Factor on ``rtol`` after a cycle that ends above ``accept`` (floored at 1e-14); 1
        keeps it.
    max_cycles : int
        Most cycles; a cycle of no step (GMRES's own test met at its start) ends the solve.
    restart : int, optional
        Steps per cycle (default :data:`KRYLOV_RESTART`, read at every call).
    adiag : ndarray, optional
        ``|diag A|`` (default: computed from ``A``).
    on_cycle : callable, optional
        ``on_cycle(steps)`` after every cycle ending above ``accept``, with the steps so far
        (e.g. to redo a preconditioner that no longer does).
    what, advice : str
        The system and the remedy, for the error message.
    flexible : dtype, optional
        Flexible cycles (see :func:`gmres_cycle`) keeping the preconditioned basis in this
        dtype, each also ending as soon as its true rate-scaled residual is at most
        ``accept``.

    Returns
    -------
    x : ndarray
    steps : int
        GMRES steps done.
    scaled : float
        The final rate-scaled residual.

    Raises
    ------
    ResolutionError
        ``accept`` not reached within ``max_cycles`` cycles.
    """
    b = np.asarray(b, float)
    x = np.zeros_like(b) if x0 is None else np.array(x0, float)
    if adiag is None:
        adiag = np.abs(A.diagonal())
    if restart is None:
        restart = KRYLOV_RESTART
    scaled, steps = np.inf, 0
    bnorm = float(np.linalg.norm(b)) if of_b else None

    def met(y):
        return rate_scaled_residual(A @ y - b, adiag, y) <= accept

    for _ in range(max_cycles):
        x, k = gmres_cycle(A, b, x, precond, rtol, restart, bnorm, flexible=flexible,
                           stop=met if flexible is not None else None)
        steps += k
        scaled = rate_scaled_residual(A @ x - b, adiag, x)
        if scaled <= accept or k == 0:
            break
        if on_cycle is not None:
            on_cycle(steps)
        rtol = max(rtol * tighten, 1e-14)
    if not scaled <= accept:
        raise ResolutionError(
            f"Fokker-Planck: GMRES did not converge on {what} (scaled residual {scaled:.2g} "
            f"after {steps} steps); {advice}")
    return x, steps, scaled


def krylov_solver(A: sp.spmatrix, info: dict[str, Any], precond, *, rtol: float,
                  tighten: float, cycles: int, what: str, advice: str, of_b: bool = False,
                  flexible=None, restart: int | None = None):
    """``solve(b, x0=None, accept=KRYLOV_ACCEPT)`` of the pinned system ``A`` by
    :func:`gmres_rate_scaled` with the preconditioner ``precond``, adding its steps and solves
    to ``info["iterations"]`` and ``info["solves"]``.  The restart policy: the first cycle
    aims at the relative residual ``max(rtol, accept)``, each further one ``tighten`` times
    lower (relative to each cycle's start, or with ``of_b`` to ``|b|``), at most ``cycles``
    times :data:`KRYLOV_MAX_CYCLES` cycles (read at every solve); ``flexible`` and
    ``restart`` (default :data:`KRYLOV_RESTART`) as for :func:`gmres_rate_scaled`."""
    A = A.tocsr()
    adiag = np.abs(A.diagonal())

    def solve(b, x0=None, accept=KRYLOV_ACCEPT):
        accept = max(accept, KRYLOV_ACCEPT)
        info["solves"] = info.get("solves", 0) + 1
        x, steps, _ = gmres_rate_scaled(
            A, b, x0, precond, accept, rtol=max(rtol, accept), tighten=tighten,
            max_cycles=cycles * KRYLOV_MAX_CYCLES, adiag=adiag, of_b=of_b, what=what,
            advice=advice, flexible=flexible, restart=restart)
        info["iterations"] += steps
        return x

    solve.iterative = True
    return solve


def _factorise(G: sp.spmatrix, pin: int, method: str, tol: float = 1e-12):
    """A solver ``x = solve(b)`` of the pinned system (equation ``pin`` replaced by
    ``m[pin] = b[pin]``), factorised once and reused (defect correction)."""
    A, _ = _pinned_system(G.tocsc(), pin)
    info: dict[str, Any] = {"method": method, "iterations": 0}
    if method == "direct":
        return _direct(A, info)
    if method != "krylov":
        raise ValueError(f"unknown method {method!r}")
    # ILU in the layout's own order (v outermost, u innermost), not a fill-reducing one: the
    # generator is transport along v and x plus a u chain, and in this order the dropped fill
    # is small, so the incomplete factor is nearly exact (measured, 1.07e5 (v, x, u) unknowns:
    # 33 GMRES steps to rtol 1e-12 against 600+ with the nested-dissection order of the LU)
    t0 = time.perf_counter()
    ilu, drop = incomplete_lu(A)
    info["factor_time"] = time.perf_counter() - t0
    info["ilu_nnz"] = int(ilu.L.nnz + ilu.U.nnz)
    info["ilu_drop_tol"] = drop
    info["ordering"] = "natural"
    # the accuracy asked for (floored at tol) relative to |b|, as scipy's GMRES did here: a
    # warm start near the solution needs few steps; 1000x lower in a cycle after a miss
    solve = krylov_solver(A, info, ilu.solve, rtol=tol, tighten=1e-3, cycles=1, of_b=True,
                          what="the pinned system",
                          advice="use fp.method = direct or a coarser grid")
    return solve, info


def _restrict(G: sp.spmatrix, pin: int, high_order: dict | None, active: np.ndarray):
    """The closed sub-generator on ``active``, with the pinned unknown and the high-order face
    lists renumbered into it (all three cells of every face stencil are active)."""
    n = G.shape[0]
    sub = G.tocsc()[:, active]
    inside = np.zeros(n, bool)
    inside[active] = True
    outflow = sub[~inside]
    if outflow.nnz and np.abs(outflow.data).max() > 0.0:
        raise AssertionError("active set is not closed")  # a bug, not input
    where = np.full(n, -1, np.int64)
    where[active] = np.arange(active.size)
    if where[pin] < 0:
        raise AssertionError("pinned unknown is not active")
    ho = None
    if high_order is not None:
        ho = dict(high_order)
        for key in ("uu", "up", "dn"):
            ho[key] = where[high_order[key]]
            if ho[key].size and ho[key].min() < 0:
                raise AssertionError("high-order stencil leaves the active set")
    return sub[active].tocsc(), int(where[pin]), ho


@single_blas_thread
def stationary_masses(G: sp.spmatrix, pin: int, method: str = "direct",
                      tol: float = 1e-12, high_order: dict | None = None,
                      dc_tol: float = DC_TOL, dc_maxiter: int = 200,
                      active: np.ndarray | None = None
                      ) -> tuple[np.ndarray, dict[str, Any]]:
    """Null vector of the generator, normalised to unit mass.

    Parameters
    ----------
    G : sparse matrix
        Generator (columns summing to zero).
    pin : int
        Unknown fixed to 1 in place of its equation (must be recurrent, i.e. carry mass).
    method : {"direct", "krylov"}
        SuperLU (``splu``, nested-dissection order) or GMRES preconditioned by an incomplete
        LU in the layout's order (drop tolerance :data:`KRYLOV_DROP_TOL`).
    tol : float
        Smallest relative residual a GMRES cycle aims at; a Krylov solve stops once its
        rate-scaled residual is below :data:`KRYLOV_ACCEPT` (or, inside the defect
        correction, :data:`DC_FORCING` times the last change).
    high_order : dict, optional
        Face lists of the limited second-order transport correction (see
        :func:`~stickslip.fokker_planck.discretisation.high_order_defect`).  Then the
        nonlinear stationary equation ``G m + C(m) = 0`` is solved by defect correction
        ``G m_{k+1} = -C(m_k)`` from the first-order null vector, with the factorisation of
        ``G`` reused and Anderson acceleration, until ``|m_{k+1} - m_k|_1 <= dc_tol``.
    active : ndarray of int, optional
        The unknowns that can carry mass (the rest are transient: no transition leads from
        these into them); the solve is restricted to them and the rest get zero mass.

    Returns
    -------
    m : ndarray
        Masses summing to one (before clipping of round-off negatives).
    info : dict
        ``method``, ``iterations`` (Krylov), ``dc_iterations``, ``dc_change``, ``min_raw``.
    """
    n = G.shape[0]
    if active is not None and active.size < n:
        # solve (factorisation, defect correction, Anderson history) on the active cells only
        active = np.asarray(active, np.int64)
        Ga, pin_a, ho_a = _restrict(G, pin, high_order, active)
        m_a, info = _null_vector(Ga, pin_a, method, tol, ho_a, dc_tol, dc_maxiter)
        m = np.zeros(n)
        m[active] = m_a
        return m, info
    return _null_vector(G, pin, method, tol, high_order, dc_tol, dc_maxiter)


def _null_vector(G, pin, method, tol, high_order, dc_tol, dc_maxiter):
    n = G.shape[0]
    solve, info = _factorise(G, pin, method, tol)
    b = np.zeros(n)
    b[pin] = 1.0
    m = solve(b)
    if not np.all(np.isfinite(m)):
        raise ResolutionError("Fokker-Planck: the pinned system is singular (no recurrent "
                              "pinned cell); try a different grid")
    m0 = m / m.sum()
    m = m0
    if high_order is not None:
        m, info["dc_iterations"], info["dc_change"] = _defect_correction(
            solve, high_order, m0, pin, dc_tol, dc_maxiter)
        if info["dc_change"] > 1e3 * dc_tol:
            warnings.warn(f"Fokker-Planck: defect correction stopped at a change "
                          f"{info['dc_change']:.2g} after {info['dc_iterations']} iterations",
                          RuntimeWarning, stacklevel=4)
    info["min_raw"] = float(m.min())
    return m, info


def clip_negative_masses(m: np.ndarray, limited: bool) -> tuple[np.ndarray, float]:
    """The masses of a stationary solve with their negative entries set to zero, or an error.

    Parameters
    ----------
    m : ndarray
        Raw masses (summing to one).
    limited : bool
        Whether ``m`` is the fixed point of the limited second-order scheme (defect
        correction) rather than the null vector of the first-order generator.

    Returns
    -------
    m : ndarray
        The masses with negatives clipped (not renormalised).
    negative_mass : float
        The total clipped, i.e. the sum of the negative entries' magnitudes.

    Raises
    ------
    ResolutionError
        First order: an entry below -1e-10 times the largest mass (the generator's null vector
        is non-negative exactly, so only round-off of the linear solve may be negative).
        Limited: a clipped total above :data:`DC_TOL`.  That fixed point need not be
        non-negative exactly and is converged only to DC_TOL in l1, so negatives within that
        accuracy are the method's, not a failed solve (measured: -2.6e-13 in one cell against
        a largest mass of 6.8e-4, k = 0.9 on a 3-D grid of 1.9e7 cells, which the per-entry
        first-order bound rejected after 91 min of solving).
    """
    negative_mass = float(-m[m < 0.0].sum())
    if limited:
        if negative_mass > DC_TOL:
            raise ResolutionError(
                f"Fokker-Planck: the limited (second-order) stationary solution has a negative "
                f"mass {negative_mass:.3g} in total, above its convergence tolerance {DC_TOL:.0e} "
                f"(the first-order grid, grid['order'] = 1, is non-negative exactly)")
    elif m.min() < -1e-10 * m.max():
        raise ResolutionError(
            f"Fokker-Planck: stationary solve gave a negative mass {m.min():.3g} (max "
            f"{m.max():.3g}); the linear solve is inaccurate (try fp.method = direct)")
    return np.maximum(m, 0.0), negative_mass


#: Depth of the Anderson acceleration of the defect correction (previous iterates kept).
ANDERSON_DEPTH = 8
#: Accuracy of an iterative inner solve of the defect correction, as a rate-scaled residual
#: per unit of the last change |Phi(m) - m|_1 (floored at KRYLOV_ACCEPT): early sweeps, whose
#: change is far above the target, need no 1e-12 solves.
DC_FORCING = 1e-4


def _defect_correction(solve, ho: dict, m0: np.ndarray, pin: int, tol: float, maxiter: int):
    """Solve ``G m + C(m) = 0``, sum m = 1, by the fixed point ``m = Phi(m)``,
    ``G Phi(m) = -C(m)`` (factorisation of G reused), with Anderson acceleration
    (:func:`anderson_fixed_point`).  The limited correction ``C`` makes the plain iteration a
    slow contraction (80-200 iterations on the 3-D grids); Anderson mixing cuts that to a few
    tens.  Returns (m, iterations, last change |Phi(m) - m|_1).
    """
    from .fluxes import high_order_defect

    last = [None]

    def phi(m, accept):
        rhs = -high_order_defect(ho, m)
        rhs[pin] = 0.0
        # for an iterative solve: the previous sweep's solution as the start (consecutive
        # right-hand sides differ little) and an accuracy that follows the iteration's change
        # (a direct solve ignores both)
        x = last[0] = solve(rhs, last[0], accept)
        return x + (1.0 - x.sum()) * m0  # the null direction fixed by unit mass

    return anderson_fixed_point(phi, m0, tol, maxiter, getattr(solve, "iterative", False))


def anderson_fixed_point(phi, m0: np.ndarray, tol: float, maxiter: int,
                         iterative: bool = False):
    """Fixed point ``m = phi(m)`` by Anderson mixing (Walker & Ni 2011, type II) of the last
    :data:`ANDERSON_DEPTH` iterates, stopped at ``|phi(m) - m|_1 <= tol``.

    ``phi(m, accept)`` evaluates the map; ``accept`` is the accuracy an iterative inner solve
    may stop at (:data:`DC_FORCING` times the last change, floored at
    :data:`KRYLOV_ACCEPT`; ``iterative = True`` re-judges the stop on a full-accuracy
    evaluation).  A mixed step whose change grows by more than 2x is dropped for the plain
    one and the history restarted, so the iteration never does worse than the plain fixed
    point.  Returns (m, iterations, last change).
    """
    m = m0
    n = m0.size
    # history of differences in ring buffers (rows), with their Gram matrix kept up to date:
    # each step costs O(depth n) instead of an O(depth^2 n) least-squares solve of n x depth
    dF = np.zeros((ANDERSON_DEPTH, n))
    dG = np.zeros((ANDERSON_DEPTH, n))
    gram = np.zeros((ANDERSON_DEPTH, ANDERSON_DEPTH))
    stored = head = 0
    f_old = g_old = None
    change = np.inf
    best = np.inf
    it = 0
    for it in range(1, maxiter + 1):
        accept = max(DC_FORCING * min(change, 1.0), KRYLOV_ACCEPT)
        g = phi(m, accept)
        f = g - m
        change = float(np.abs(f).sum())
        if change <= tol and iterative and accept > KRYLOV_ACCEPT:
            # the stop is judged on a solve at full accuracy (Anderson can cut the change
            # 100-fold in one sweep, so the last solve's looser tolerance may not do)
            g = phi(m, KRYLOV_ACCEPT)
            f = g - m
            change = float(np.abs(f).sum())
        if change <= tol:
            m = g
            break
        if f_old is not None:
            np.subtract(f, f_old, out=dF[head])
            np.subtract(g, g_old, out=dG[head])
            gram[head, :] = gram[:, head] = dF @ dF[head]
            head = (head + 1) % ANDERSON_DEPTH
            stored = min(stored + 1, ANDERSON_DEPTH)
        f_old, g_old = f, g
        if change > 2.0 * best:  # mixing diverging: plain step, fresh history
            stored = head = 0
            m = g
            continue
        best = min(best, change)
        if stored:
            # min |f - dF^T gam|: normal equations, solved by least squares so that nearly
            # dependent history columns (late iterations) do not blow up gam; rcond 1e-12 on
            # the Gram matrix drops directions below 1e-6 of dF's largest singular value
            gam, *_ = np.linalg.lstsq(gram[:stored, :stored], dF[:stored] @ f, rcond=1e-12)
            m = g - gam @ dG[:stored]
        else:
            m = g
    return m, it, change


def _has_sliding_f_law(disc: Discretisation) -> bool:
    """Whether f can be read off the cells (the 3-D (v, x, u) form: f = k x - u)."""
    return disc.dimension == 3 and disc.coords[1:] == ("x", "u")


@dataclass
class FokkerPlanckSolution:
    """Stationary (or evolved) Fokker-Planck density of one scene at one drive.

    Attributes
    ----------
    disc : Discretisation
        Grid, generator and layout.
    masses : ndarray
        Probability in each unknown (moving cells, then stuck cells); sums to 1.
    stats : dict
        Solver information: ``dimension``, ``form``, ``grid`` (cells per axis), ``unknowns``,
        ``nnz``, ``method``, ``wall_time`` (s), ``residual`` (``|G m|_1 / |diag(G) m|_1``),
        ``mass_error`` (``|sum m - 1|``), ``min_density`` (smallest mass before clipping),
        ``negative_mass`` (total clipped, see :func:`clip_negative_masses`),
        ``boundary_mass`` (per side), ``mean_velocity_defect``.
    """

    disc: Discretisation
    masses: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)

    # --- basic quantities ---------------------------------------------------------------
    @property
    def V(self) -> float:
        """Drive velocity (rad/s)."""
        return float(self.disc.params["V"])

    @property
    def dimension(self) -> int:
        return self.disc.dimension

    @property
    def coords(self) -> tuple[str, ...]:
        """Axis names of the moving density (``("v",)``, ``("v", "u")`` or ``("v", "f", "x")``)."""
        return self.disc.coords

    def edges(self, name: str) -> np.ndarray:
        """Cell edges of axis ``name`` (v in rad/s, f and u in N m, x in rad)."""
        return self.disc.axes[name].edges

    def centers(self, name: str) -> np.ndarray:
        """Cell centres of axis ``name``."""
        return self.disc.axes[name].centers

    @property
    def moving(self) -> np.ndarray:
        """Moving masses, array over the axes ``coords`` (dimensionless, time fraction)."""
        return self.disc.split(self.masses)[0]

    @property
    def stuck(self) -> np.ndarray | None:
        """Stuck masses over the transverse axes (``coords[1:]``); None in 1-D."""
        return self.disc.split(self.masses)[1]

    @property
    def joint_density(self) -> np.ndarray:
        """Moving density per unit cell volume (units 1/(rad/s * [f] * [x]))."""
        vol = np.ones(self.moving.shape)
        for i, name in enumerate(self.coords):
            w = self.disc.axes[name].widths
            shape = [1] * vol.ndim
            shape[i] = w.size
            vol = vol * w.reshape(shape)
        return self.moving / vol

    @property
    def stuck_fraction(self) -> float:
        """Fraction of time at v = 0 (the atom of the velocity distribution); 0 in 1-D,
        where the overdamped plate has no finite stick phase."""
        q = self.stuck
        return 0.0 if q is None else float(q.sum())

    @property
    def mean_velocity(self) -> float:
        """Time-averaged velocity, rad/s (stuck time counts as v = 0)."""
        p = self.moving
        pv = p.reshape(p.shape[0], -1).sum(axis=1)
        return float(np.dot(self.disc.v_mean, pv))

    # --- distributions ------------------------------------------------------------------
    def velocity_cdf_moving(self, v: float | np.ndarray) -> float | np.ndarray:
        """Moving mass below v (rad/s): the fraction of all time spent moving slower than v.

        Exact at the v cell edges (the cell masses); in between, the monotone cubic (PCHIP)
        through those values in log v, so the density it implies is non-negative and smooth
        across cells.  A piecewise-uniform density instead makes P(v) on bins finer than the
        cells alternate by +-10 % from bin to bin (the mapped v cells near 1e-3 rad/s span
        about two of the Monte Carlo's 10-per-decade bins).  The first cell [0, v_lo] is
        uniform.
        """
        from scipy.interpolate import PchipInterpolator

        p = self.moving
        pv = p.reshape(p.shape[0], -1).sum(axis=1)
        e = self.disc.axes["v"].edges
        cum = np.concatenate([[0.0], np.cumsum(pv)])
        shape = np.shape(v)
        v = np.atleast_1d(np.asarray(v, float))
        out = np.interp(v, e[:2], cum[:2])
        hi = v > e[1]
        if np.any(hi):
            cdf = PchipInterpolator(np.log(e[1:]), cum[1:], extrapolate=False)
            out[hi] = cdf(np.log(np.minimum(v[hi], e[-1])))
        return float(out[0]) if shape == () else out.reshape(shape)

    def velocity_pdf(self, edges: np.ndarray) -> np.ndarray:
        """Continuous part of the velocity distribution averaged over bins.

        Parameters
        ----------
        edges : array_like
            Bin edges in rad/s (ascending, > 0 for logarithmic bins).

        Returns
        -------
        ndarray
            Density per unit v (s/rad) as a fraction of *all* time, so that
            ``sum(density * diff(edges)) + stuck_fraction = 1`` up to the moving mass outside
            the edges.
        """
        edges = np.asarray(edges, float)
        return np.diff(self.velocity_cdf_moving(edges)) / np.diff(edges)

    def marginal(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Marginal density of one coordinate, moving plus stuck mass.

        Parameters
        ----------
        name : str
            ``"v"`` (moving part only; the stuck atom is :attr:`stuck_fraction`), or one of
            :attr:`coords` (``"u"`` in 2-D, ``"x"`` or ``"u"`` in the 3-D (v, x, u) form); the
            Hermite form's solution also gives ``"f"`` and ``"x"`` (from its modes). Another
            name raises ``KeyError`` naming the coordinates there are.

        Returns
        -------
        edges, density : ndarray
            Cell edges and density per unit of the coordinate, total integral 1 (v: 1 minus
            the stuck fraction).
        """
        if name not in self.coords:
            raise KeyError(f"no coordinate {name!r}; this {self.dimension}-D solution has "
                           f"{', '.join(self.coords)}")
        i = self.coords.index(name)
        p = self.moving
        axes = tuple(j for j in range(p.ndim) if j != i)
        mass = p.sum(axis=axes) if axes else p.copy()
        if name != "v" and self.stuck is not None:
            q = self.stuck
            qaxes = tuple(j for j in range(q.ndim) if j != i - 1)
            mass = mass + (q.sum(axis=qaxes) if qaxes else q)
        ax = self.disc.axes[name]
        return ax.edges.copy(), mass / ax.widths

    def stuck_marginal(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Density of the stuck mass along one transverse coordinate."""
        if self.stuck is None or name == "v":
            raise KeyError(f"no stuck density along {name!r}")
        i = self.coords.index(name) - 1
        q = self.stuck
        qaxes = tuple(j for j in range(q.ndim) if j != i)
        mass = q.sum(axis=qaxes) if qaxes else q
        ax = self.disc.axes[name]
        return ax.edges.copy(), mass / ax.widths

    def sliding_f_moments(self) -> tuple[float, float, float]:
        """Mean and variance of the random friction per unit slip, and the variance's relative
        error against the exact law (3-D forms).

        In the slip angle theta (d theta = v dt) the random friction is an Ornstein-Uhlenbeck
        process, ``df = -a f d theta + sqrt(D) dW_theta``, whatever v does; so f weighted by
        the velocity, ``sum v m g(f) / sum v m``, is exactly N(0, D / 2a).  The excess variance
        measures how much the grid smears f (the x flux and u chain of the (v, x, u) form).

        Returns
        -------
        mean : float
            N m.
        variance : float
            (N m)^2.
        variance_error : float
            ``variance / (D / 2a) - 1``.
        """
        d = self.disc
        if not _has_sliding_f_law(d):
            raise ValueError(f"sliding_f_moments needs a 3-D (v, x, u) solution, "
                             f"not {d.coords}")
        k, D, a = d.params["k"], d.params["D"], d.params["a"]
        c1, c2 = d.axes[d.coords[1]].centers, d.axes["u"].centers
        f = k * c1[:, None] - c2[None, :] if d.coords[1] == "x" else \
            np.broadcast_to(c1[:, None], (c1.size, c2.size))
        w = np.tensordot(d.axes["v"].centers, self.moving, axes=(0, 0))  # v-weighted, (n1, n2)
        W = w.sum()
        mean = float((w * f).sum() / W)
        var = float((w * (f - mean) ** 2).sum() / W)
        return mean, var, var / (D / (2.0 * a)) - 1.0

    def boundary_mass(self) -> dict[str, float]:
        """Mass in the two outermost cells of each truncated side."""
        return {side: float(self.masses[ix].sum()) for side, ix in self.disc.boundary.items()}


def _run(disc: Discretisation, method: str) -> FokkerPlanckSolution:
    from .forms.hermite import HermiteDiscretisation, solve_hermite_robust

    if isinstance(disc, HermiteDiscretisation):
        return solve_hermite_robust(disc, method)
    G = disc.generator
    n = G.shape[0]
    auto = method == "auto"
    if auto:
        limit = disc.info.get("direct_limit")
        if limit is None:
            limit = DIRECT_LIMIT_2D if disc.dimension <= 2 else DIRECT_LIMIT
        n_solved = n if disc.active is None else len(disc.active)
        method = "direct" if n_solved <= limit else "krylov"
    t0 = time.perf_counter()
    ho = disc.info.get("high_order")
    failure = None

    def masses():
        nonlocal method, failure
        try:
            return stationary_masses(G, disc.pin, method, high_order=ho, active=disc.active)
        except ResolutionError as exc:
            if not (auto and method == "krylov"):
                raise
            # the automatic choice falls back on the direct solve, which cannot fail this way
            # (but needs far more memory on large grids, hence the warning)
            method, failure = "direct", str(exc)
            warnings.warn(f"{exc}; solving directly instead (SuperLU)", RuntimeWarning,
                          stacklevel=5)
            return stationary_masses(G, disc.pin, method, high_order=ho, active=disc.active)

    m, info = masses()
    # a pinned cell with almost no mass makes the system ill-conditioned: re-pin at the maximum
    if m[disc.pin] < 1e-8 * m.max():
        disc.pin = int(np.argmax(m))
        m, info = masses()
        info["repinned"] = True
    if failure is not None:
        info["krylov_failure"] = failure
    wall = time.perf_counter() - t0
    Gm = G @ m
    if ho is not None:
        from .fluxes import high_order_defect

        Gm = Gm + high_order_defect(ho, m)
    resid = rate_scaled_residual(Gm, G.diagonal(), m)
    min_raw = info.pop("min_raw")
    m, negative_mass = clip_negative_masses(m, limited=ho is not None)
    m /= m.sum()
    sol = FokkerPlanckSolution(disc, m)
    grid = {name: ax.n for name, ax in disc.axes.items()}
    sol.stats = {
        "dimension": disc.dimension,
        "form": disc.info.get("form"),
        "grid": grid,
        "refine": float(disc.info.get("refine", 1.0)),
        "unknowns": int(n),
        # cells that can carry stationary mass (the (v, x, u) band; all cells otherwise)
        "active_unknowns": int(n if disc.active is None else len(disc.active)),
        "moving_unknowns": int(disc.n_moving),
        "stuck_unknowns": int(disc.n_stuck),
        "nnz": int(G.nnz),
        "method": method,
        "wall_time": wall,
        "residual": resid,
        "mass_error": float(abs(m.sum() - 1.0)),
        "min_density": min_raw,
        "negative_mass": negative_mass,
        "boundary_mass": sol.boundary_mass(),
        "mean_velocity_defect": mean_velocity_identity_defect(disc, m),
        **{k: v for k, v in info.items() if k != "method"},
    }
    if _has_sliding_f_law(disc):
        # exact-law check of f per unit slip: the grid's smearing of f (see sliding_f_moments)
        sol.stats["f_variance_error"] = sol.sliding_f_moments()[2]
    return sol


@single_blas_thread
def solve_stationary(scene, V: float | None = None, grid: dict[str, Any] | None = None,
                     method: str | None = None, check: str = "auto") -> FokkerPlanckSolution:
    """Stationary Fokker-Planck density of a scene at one drive.

    Parameters
    ----------
    scene : stickslip.scene.Scene, str or Path
        The scene (or a preset name / TOML path, loaded with :func:`~stickslip.load_scene`);
        its effects choose the form (1-D CIR, 2-D (v, u), 3-D (v, x, u)) and ``scene.fp`` the
        grid (0 = automatic).
    V : float, optional
        Drive velocity in rad/s, finite and > 0 (default: the scene's first drive).
    grid : dict, optional
        Grid overrides, see :func:`~stickslip.fokker_planck.discretisation.discretise`.
    method : {"auto", "direct", "krylov"}, optional
        Linear solver; default the scene's ``fp.method``.
    check : {"auto", "warn", "off"}
        Boundary-mass check.  ``"auto"``: with automatic bounds, widen any side holding more
        than :data:`BOUNDARY_MASS_TOL` of the mass or holding back more than
        :data:`LEAK_TOL` of V (up to 4 times), then warn; with given bounds, warn.  The f
        band of the (v, x, u) form is not widened when f is smeared from the start
        (:data:`F_WIDEN_FUTILE`) or once a widening failed to cut an f side's excess
        :data:`F_WIDEN_GAIN`-fold (smearing, not truncation); its edges warn above
        :data:`F_EDGE_TOL` and name the grid to refine.

    Returns
    -------
    FokkerPlanckSolution
        ``stats["form_answered"]`` names the form whose solution this is (``"cir"``,
        ``"vu"``, ``"hermite"`` or ``"xu"``) and ``stats["form_reason"]`` why.  The full
        model's automatic form (``fp.form = auto``) is the Hermite form; where its density's
        negative mode-0 mass stays above :data:`~.hermite.NEGATIVE_MASS_TOL` after its paired
        coupling, the scene is solved again with the (v, x, u) finite volumes on their
        automatic grid (``fp.nv`` and ``fp.refine`` kept), which are non-negative by
        construction, and ``stats["hermite_attempt"]`` records the discarded Hermite solve
        (its negative mass, couplings and time).

    Raises
    ------
    SceneError
        A bad argument (:class:`~stickslip.errors.InputTypeError` for one of the wrong kind),
        see :mod:`stickslip.inputs`.
    ResolutionError
        If the scene has no Fokker-Planck form here, or the grid is unusable.
    """
    from .discretisation import choose_dimension

    scene, V, grid, method = stationary_arguments(scene, V, grid, method, check)
    t0 = time.perf_counter()
    auto_form = (choose_dimension(scene) == 3 and not (grid or {}).get("coords")
                 and (scene.fp.get("form") or "auto") == "auto")
    if not auto_form:
        sol = _solve_checked(scene, V, grid, method, check)
        sol.stats.setdefault("form_reason", "the form asked for (fp.form, grid coords) or "
                                            "the only form of the scene's effects")
    else:
        sol = _solve_auto_full_model(scene, V, grid, method, check)
    sol.stats["total_time"] = time.perf_counter() - t0
    return sol


#: Grid keys of the Hermite form that the (v, x, u) fallback of the automatic form drops
#: (their meaning differs there, or they do not exist).
_HERMITE_ONLY_KEYS = ("nu", "modes", "coupling")
#: Appended to the warnings of the automatic form's (v, x, u) fallback, whose keys they name.
FALLBACK_NOTE = (" (in the (v, x, u) finite volumes that answered for the automatic form, "
                 "whose Hermite density was negative; set fp.form = xu to use their keys)")


def _solve_auto_full_model(scene, V, grid, method, check) -> FokkerPlanckSolution:
    """The automatic full-model form: the Hermite form, and the (v, x, u) finite volumes where
    the Hermite density stays negative beyond NEGATIVE_MASS_TOL or its solve fails (a
    :class:`ResolutionError`, e.g. GMRES not converging at a hard corner; its warnings are
    then dropped)."""
    import dataclasses
    from types import MappingProxyType

    from .forms.hermite import NEGATIVE_MASS_TOL

    c0, w0 = time.process_time(), time.perf_counter()
    asked = dict(grid or {})
    failure = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            sol = _solve_checked(scene, V, grid, method, check)
        except ResolutionError as exc:
            failure = " ".join(str(exc).split())
    negative = None if failure else sol.stats["negative_mass"]
    if failure is None and negative <= NEGATIVE_MASS_TOL:
        for w in caught:  # the Hermite answer stands: its warnings are the user's
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        first = sol.stats.get("central_negative_mass")
        sol.stats["form_reason"] = (
            "automatic: the Hermite form, its negative mode-0 mass "
            f"{negative:.2g} within {NEGATIVE_MASS_TOL:g}"
            + (f" (paired coupling; the central one gave {first:.2g})" if first is not None
               else ""))
        return sol
    if failure is None:
        attempt = {"negative_mass": negative,
                   "central_negative_mass": sol.stats.get("central_negative_mass"),
                   "coupling": sol.disc.info.get("coupling"),
                   "joint_density_min_relative": sol.stats.get("joint_density_min_relative"),
                   "unknowns": sol.stats["unknowns"], "grid": sol.stats["grid"]}
        why = (f"the Hermite form's density stayed negative (mode-0 mass {negative:.2g} > "
               f"{NEGATIVE_MASS_TOL:g}, {attempt['coupling']} coupling)")
    else:
        attempt = {"error": failure}
        why = f"the Hermite solve failed ({failure})"
    attempt.update(wall_time=time.perf_counter() - w0, cpu_time=time.process_time() - c0)
    fp = {k: v for k, v in scene.fp.items() if k not in _HERMITE_ONLY_KEYS}
    fp["form"] = "xu"
    scene_xu = dataclasses.replace(scene, fp=MappingProxyType(fp))
    grid_xu = {k: v for k, v in asked.items() if k not in _HERMITE_ONLY_KEYS}
    grid_xu["coords"] = "xu"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = _solve_checked(scene_xu, V, grid_xu, method, check)
    for w in caught:  # the fallback's own warnings name the (v, x, u) keys: say whose they are
        warnings.warn_explicit(f"{w.message}{FALLBACK_NOTE}", w.category, w.filename, w.lineno)
    sol.stats["hermite_attempt"] = attempt
    sol.stats["form_reason"] = (f"automatic: {why}, so the (v, x, u) finite volumes answered "
                                "(non-negative by construction)")
    return sol


def _solve_checked(scene, V, grid, method, check) -> FokkerPlanckSolution:
    """One form's stationary solve with the boundary checks of :func:`solve_stationary`."""
    grid = grid_spec(scene, grid)  # the checked grid, which the widening replaces
    disc = discretise(scene, V, grid)
    sol = _run(disc, method)
    if check != "off":
        # the f band of the (v, x, u) form: not widened for an f law smeared from the start
        # (F_WIDEN_FUTILE), nor once a widening of it did not cut the f sides' excess
        # F_WIDEN_GAIN-fold (smearing, not truncation); a widening of it that raised that
        # excess is undone (V = 1e-5 on the stability grid: f_min leak 3.3 % -> 5.8 % of V)
        band = disc.coords == ("v", "x", "u")
        fvar0 = sol.stats.get("f_variance_error")
        keep_f = band and fvar0 is not None and fvar0 > F_WIDEN_FUTILE
        f_widened = 0.0  # the f excess before a widening of the f band (0: none)
        before = None
        for attempt in range(4):
            bad = _edge_excess(sol)
            f_now = _f_sum(bad)
            if band and f_widened > 0.0 and f_now > f_widened / F_WIDEN_GAIN:
                keep_f = True
                if f_now > f_widened:  # worse: back to the solve before that widening
                    disc, sol, grid = before
                    bad = _edge_excess(sol)
            if keep_f:
                bad = {s: m for s, m in bad.items() if not s.startswith("f_")}
            if not bad:
                break
            f_widened = _f_sum(bad)
            before = (disc, sol, grid)
            wider = _widen(disc, grid, bad) if check == "auto" else None
            if wider is None:
                break
            grid = wider
            disc = discretise(scene, V, grid)
            sol = _run(disc, method)
        bad, smeared = _boundary_excess(sol)
        if bad:
            warnings.warn(
                "Fokker-Planck: mass near the domain boundary exceeds "
                f"{BOUNDARY_MASS_TOL:g}: " + ", ".join(f"{s} {m:.2g}" for s, m in bad.items())
                + "; widen the domain (grid v_max / f_max / x_range / u_range)",
                ResolutionWarning, stacklevel=4,
            )
        leaky = _leaky_sides(sol)
        fvar = sol.stats.get("f_variance_error")
        unresolved = fvar is not None and fvar > F_VARIANCE_TOL
        f_leak = any(s.startswith("f_") for s in leaky)
        if unresolved or smeared or f_leak:
            by, knob = _smearing(sol)
        if leaky:
            warnings.warn(
                f"Fokker-Planck: the closed domain edges hold back more than {LEAK_TOL:g} of "
                "the mean velocity V: " + ", ".join(f"{s} {m:.2g}" for s, m in leaky.items())
                + ("; f is smeared by " + by + " onto its band edge: raise " + knob
                   if f_leak else "")
                + ("; widen the domain (grid x_range / u_range)"
                   if any(not s.startswith("f_") for s in leaky) else ""),
                ResolutionWarning, stacklevel=4)
        if unresolved:
            warnings.warn(
                f"Fokker-Planck: the random friction per unit slip has {1.0 + fvar:.3g} times "
                f"its exact variance D/2a (limit {1.0 + F_VARIANCE_TOL:g}): f is smeared by "
                f"{by}; this grid cannot resolve the scene: raise {knob}",
                ResolutionWarning, stacklevel=4)
        if smeared:
            warnings.warn(
                "Fokker-Planck: mass at the f band edge exceeds "
                f"{F_EDGE_TOL:g}: " + ", ".join(f"{s} {m:.2g}" for s, m in smeared.items())
                + f"; f is smeared by {by}: raise {knob}", ResolutionWarning, stacklevel=4,
            )
    sol.stats["form_answered"] = _form_name(sol.disc)
    return sol


def _form_name(disc) -> str:
    """Short name of a solution's form: "cir", "vu", "xu" or "hermite"."""
    from .forms.hermite import HermiteDiscretisation

    if isinstance(disc, HermiteDiscretisation):
        return "hermite"
    return {1: "cir", 2: "vu"}.get(disc.dimension, "xu")


def _smearing(sol: FokkerPlanckSolution) -> tuple[str, str]:
    """Which grid direction smears f in the (v, x, u) form, from first-order estimates of the
    numerical diffusion along f at the slip-weighted velocity v_s = <v^2>/<v>: the upwind x
    flux, ``k^2 |V - v_s| h_x / 2``, and the Scharfetter-Gummel u chain at Peclet number
    ``Pe = b h_u / d`` (drift ``b = k |V - v_s| + a sigma_f v_s``, diffusion ``d = D v_s / 2``),
    ``d (Pe/2 coth(Pe/2) - 1)``.  Returns (a description, the scene key(s) to raise:
    ``fp.nx`` and/or ``fp.nu``; ``fp.nu`` for the other forms)."""
    d = sol.disc
    if d.coords[1:] != ("x", "u"):
        return "the grid", "fp.nu"
    p = d.params
    k, V, D, a = p["k"], p["V"], p["D"], p["a"]
    w = sol.moving.reshape(d.shape[0], -1).sum(axis=1)
    vc = d.axes["v"].centers
    vs = float((vc * vc * w).sum() / max((vc * w).sum(), 1e-300))
    # (first-order estimate: the default limited x flux removes part of it, so x is named
    # only where it dominates by 2x or more)
    diff_x = k * k * abs(V - vs) * d.info["h_x"] / 2.0
    b = k * abs(V - vs) + a * np.sqrt(D / (2.0 * a)) * vs
    dd = D * vs / 2.0
    pe = b * d.info["h_u"] / max(dd, 1e-300)
    diff_u = dd * (0.5 * pe / np.tanh(0.5 * pe) - 1.0) if pe > 1e-6 else 0.0
    if diff_u > 2.0 * diff_x:
        return "the u grid (numerical diffusion of the u chain)", "fp.nu"
    if diff_x > 2.0 * diff_u:
        return "the x grid (numerical diffusion of the x flux)", "fp.nx"
    return "the x and u grids (numerical diffusion)", "fp.nx and fp.nu"


#: Largest mass in the band-edge cells ``|f| > f_max - 2 max(k h_x, h_u)`` of the (v, x, u) form
#: before a warning.  Not truncation: f_max is 6 standard deviations of the exact law of f per
#: unit slip, N(0, D / 2a), so that law puts ~1e-6 there; the excess is f smeared by the
#: x grid, and at 1e-3 it moved the stuck fraction by < 0.003 in the couette-2006 cases.
F_EDGE_TOL = 1e-3


#: Largest relative excess of the velocity-weighted variance of f over its exact value D/2a
#: (:meth:`FokkerPlanckSolution.sliding_f_moments`) before a warning: up to 1 (twice the
#: variance) the couette-2006 stuck fractions stayed within 0.004 of the Monte Carlo's (V = 1e-3
#: at nx = 48: 0.69); V = 1e-5 on a 24 x 48 grid gave 1.0-3.3 and a 1.7-15 % <v> defect.
F_VARIANCE_TOL = 1.0


#: Relative variance excess of f (as F_VARIANCE_TOL) of the first solve above which the f band
#: is not widened: the law of f is then mostly the grid's numerical diffusion, so the mass at
#: the band edges is smearing, not truncation, and widening only costs.  Measured: k = 100,
#: I = 3e-7 on the stability grid starts at 9.5; four widenings took 2 s -> 44 s and left the
#: stuck fraction and <v> as they were (0.8231 -> 0.8230, 0.9997 -> 1.0000) while the variance
#: error grew to 48.  Below it widening pays: the small 3-D test grid starts at 2.0 and its
#: widenings bring |<v>/V - 1| from 4.6 % to < 6e-4.
F_WIDEN_FUTILE = 4.0


#: Factor by which one widening of the f band (1.3x) must cut the excess (boundary mass or
#: leak) of a widened f side for the next: a law truncated near 6 sigma loses ~1e-5 of its tail
#: mass per 1.3x.  Measured: D = 1 on the stability grid cut its f_min leak 1.7x per widening
#: (4.0 % -> 0.55 % of V in four, 2.6 s -> 34 s) and V = 1e-5 raised it (3.3 % -> 5.8 %): f
#: smeared by the grid onto the band edge, which a wider band only follows.
F_WIDEN_GAIN = 10.0


def _edge_excess(sol: FokkerPlanckSolution) -> dict[str, float]:
    """The sides to widen: truncated (boundary mass) and leaky (held-back x drift) ones."""
    bad, _ = _boundary_excess(sol)
    bad.update(_leaky_sides(sol))
    return bad


def _f_sum(excess: dict[str, float]) -> float:
    """Total excess of the f band's sides."""
    return sum(m for s, m in excess.items() if s.startswith("f_"))


def _boundary_excess(sol: FokkerPlanckSolution) -> tuple[dict[str, float], dict[str, float]]:
    """Sides whose boundary mass exceeds its tolerance: (truncated sides, smeared f edges).

    The f band edges of the (v, x, u) form are not widened (see :data:`F_EDGE_TOL`)."""
    xu = sol.disc.coords == ("v", "x", "u")
    bad, smeared = {}, {}
    for side, m in sol.boundary_mass().items():
        if xu and side.startswith("f_"):
            if m > F_EDGE_TOL:
                smeared[side] = m
        elif m > BOUNDARY_MASS_TOL:
            bad[side] = m
    return bad, smeared


#: Largest relative mean-velocity defect |V - <v>| / V due to the closed x (u) boundary.
LEAK_TOL = 1e-4


def _leaky_sides(sol: FokkerPlanckSolution) -> dict[str, float]:
    disc = sol.disc
    if disc.leak is None:
        return {}
    out = {}
    sides = [s for s in disc.boundary if s != "v_max"] if disc.coords == ("v", "x", "u") \
        else (f"{disc.coords[-1]}_min", f"{disc.coords[-1]}_max")
    for side in sides:
        ix = disc.boundary[side]
        d = abs(float(disc.leak[ix] @ sol.masses[ix])) / sol.V
        if d > LEAK_TOL:
            out[side] = d
    return out


def _widen(disc: Discretisation, grid: GridSpec, bad: dict[str, float]) -> GridSpec | None:
    """``grid`` with its automatic bounds widened on the offending sides ``bad`` (a bound the
    user gave stays); None if there is none to widen."""
    import dataclasses

    new: dict[str, Any] = {}
    for side in bad:
        if side == "v_max":
            if grid.automatic("v_max"):
                new["v_max"] = 1.5 * disc.axes["v"].edges[-1]
        elif side.startswith("f_"):
            if grid.automatic("f_max"):
                fm = disc.axes["f"].edges[-1] if "f" in disc.axes else disc.info["f_max"]
                new["f_max"] = 1.3 * fm
        else:
            key = "x_range" if side.startswith("x_") else "u_range"
            if not grid.automatic(key):
                continue
            lo, hi = _axis_range(disc, side)
            span = hi - lo
            if side.endswith("_min"):
                lo -= 0.3 * span
            else:
                hi += 0.3 * span
            new[key] = (lo, hi)
    if not new:
        return None
    return dataclasses.replace(grid, widened=grid.widened | set(new), **new)


def _axis_range(disc: Discretisation, side: str) -> tuple[float, float]:
    """The (low, high) edges of the axis of a boundary side (``"u_min"`` -> the u axis)."""
    e = disc.axes[side[0] if side[0] in disc.axes else disc.coords[-1]].edges
    return float(e[0]), float(e[-1])

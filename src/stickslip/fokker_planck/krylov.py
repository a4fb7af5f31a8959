"""GMRES for the Fokker-Planck systems: restarted cycles (flexible or not) with a rate-scaled
residual check, the stopping rule that holds the stationary masses to their accuracy."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ResolutionError


#: Accuracy of a Krylov solve: GMRES's own relative residual tolerance, and the bound on the
#: rate-scaled residual ``|A x - b|_1 / (|diag A| |x|)_1`` checked after each of its cycles
#: (measured 1e-16 .. 3e-9 at relative tolerances 1e-12 .. 1e-4, so the bound has held after
#: the first cycle); 1e3 x below the defect correction's target change.
KRYLOV_ACCEPT = 1e-12


#: GMRES restart length and the most restart cycles of one solve.
KRYLOV_RESTART = 60


KRYLOV_MAX_CYCLES = 10


def rate_scaled_residual(r: np.ndarray, diag: np.ndarray, x: np.ndarray) -> float:
    """|r|_1 / |diag x|_1: a residual ``r`` of the generator's equations at ``x`` in units of
    the rates that leave each unknown (``diag``, the generator's diagonal), so that cells whose
    rates differ by 1e10 count alike (the solves' stop and the reported ``residual``)."""
    return float(np.abs(r).sum() / max(np.abs(diag * x).sum(), 1e-300))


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
        out += y[i : i + 8] @ Z[i : i + 8].astype(float, copy=False)
    return out


def _orthogonalise(Vb: np.ndarray, k: int, w: np.ndarray) -> tuple[np.ndarray, float]:
    """``w`` orthogonalised in place against the first ``k`` basis vectors ``Vb[:k]``
    (:data:`GRAM_SCHMIDT`; classical repeated where it cancels); returns (h, |w|)."""
    if GRAM_SCHMIDT == "modified":
        h = _modified_gram_schmidt(Vb, k, w)
        return h, float(np.linalg.norm(w))
    wn = float(np.linalg.norm(w))
    h = Vb[:k] @ w
    w -= h @ Vb[:k]
    hn = float(np.linalg.norm(w))
    if hn < REORTHOGONALISE * wn:  # cancellation: a second pass restores orthogonality
        h2 = Vb[:k] @ w
        w -= h2 @ Vb[:k]
        h += h2
        hn = float(np.linalg.norm(w))
    return h, hn


def _givens_column(H, cs, sn, g, j: int, h: np.ndarray, hn: float) -> None:
    """Column ``j`` of the Hessenberg matrix ``H`` set to (h, hn) and reduced to upper triangular
    in place: the previous Givens rotations ``cs, sn`` applied, the new one made, and the
    least-squares right-hand side ``g`` rotated (``|g[j + 1]|`` the new residual norm)."""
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


def gmres_cycle(
    A,
    b,
    x,
    precond,
    rtol: float,
    restart: int,
    scale: float | None = None,
    *,
    flexible=None,
    stop=None,
):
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
        h, hn = _orthogonalise(Vb, j + 1, w)
        _givens_column(H, cs, sn, g, j, h, hn)
        if hn == 0.0 or abs(g[j + 1]) <= target:
            break
        k = j + 1
        if (
            stop is not None
            and Z is not None
            and k < restart
            and (k <= CHECK_EARLY or k % CHECK_EVERY == 0)
        ):
            xk = x + _combine(np.linalg.solve(np.triu(H[:k, :k]), g[:k]), Z[:k])
            if stop(xk):
                return xk, k
        Vb[j + 1] = w / hn
    k = j + 1
    y = np.linalg.solve(np.triu(H[:k, :k]), g[:k])
    if Z is not None:
        return x + _combine(y, Z[:k]), k
    return x + precond(y @ Vb[:k]), k


def _rate_scaled_cycles(
    A, b, x, precond, accept, rtol, tighten, max_cycles, restart, adiag, bnorm, on_cycle, flexible
):
    """The cycles of :func:`gmres_rate_scaled` from ``x``, until the rate-scaled residual is at
    most ``accept``, a cycle does no step, or ``max_cycles``; returns (x, steps, scaled)."""
    scaled, steps = np.inf, 0

    def met(y):
        return rate_scaled_residual(A @ y - b, adiag, y) <= accept

    for _ in range(max_cycles):
        x, k = gmres_cycle(
            A,
            b,
            x,
            precond,
            rtol,
            restart,
            bnorm,
            flexible=flexible,
            stop=met if flexible is not None else None,
        )
        steps += k
        scaled = rate_scaled_residual(A @ x - b, adiag, x)
        if scaled <= accept or k == 0:
            break
        if on_cycle is not None:
            on_cycle(steps)
        rtol = max(rtol * tighten, 1e-14)
    return x, steps, scaled


def gmres_rate_scaled(
    A,
    b,
    x0,
    precond,
    accept: float,
    *,
    rtol: float,
    tighten: float,
    max_cycles: int,
    restart: int | None = None,
    adiag=None,
    of_b: bool = False,
    on_cycle=None,
    what: str = "the pinned system",
    advice: str = "use fp.method = direct",
    flexible=None,
):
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
    bnorm = float(np.linalg.norm(b)) if of_b else None
    x, steps, scaled = _rate_scaled_cycles(
        A,
        b,
        x,
        precond,
        accept,
        rtol,
        tighten,
        max_cycles,
        restart,
        adiag,
        bnorm,
        on_cycle,
        flexible,
    )
    if not scaled <= accept:
        raise ResolutionError(
            f"Fokker-Planck: GMRES did not converge on {what} (scaled residual {scaled:.2g} "
            f"after {steps} steps); {advice}"
        )
    return x, steps, scaled


def krylov_solver(
    A: sp.spmatrix,
    info: dict[str, Any],
    precond,
    *,
    rtol: float,
    tighten: float,
    cycles: int,
    what: str,
    advice: str,
    of_b: bool = False,
    flexible=None,
    restart: int | None = None,
):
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
            A,
            b,
            x0,
            precond,
            accept,
            rtol=max(rtol, accept),
            tighten=tighten,
            max_cycles=cycles * KRYLOV_MAX_CYCLES,
            adiag=adiag,
            of_b=of_b,
            what=what,
            advice=advice,
            flexible=flexible,
            restart=restart,
        )
        info["iterations"] += steps
        return x

    solve.iterative = True
    return solve

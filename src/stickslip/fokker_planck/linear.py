"""The linear algebra of the Fokker-Planck systems below the Krylov iteration: the pinned system
of a generator, the fill-reducing order and the direct LU, and the incomplete LU
preconditioners (SuperLU's, in single precision, or applied by compiled triangular solves).

A Markov generator ``G`` is singular (its columns sum to zero), so the stationary solve pins
one unknown (``m[pin] = 1``) and the implicit-Euler steps' matrices ``I - dt G`` replace the
same equation by the mass (:class:`MassRow`); both start from :func:`pinned_matrix`.  The
Krylov iteration itself is :mod:`.krylov`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ResolutionError
from .krylov import krylov_solver

__all__ = ["CompiledFactor", "MassRow", "fill_reducing_order", "incomplete_lu", "pinned_matrix"]


def pinned_matrix(
    A: sp.spmatrix, pin: int, scale: float = 1.0, *, in_place: bool = False
) -> sp.csr_matrix:
    """``A`` with row ``pin`` replaced by ``scale`` times the unit row ``e_pin``.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
        The system (a generator, 1/s, or ``I - dt G``, dimensionless).
    pin : int
        The row (and column) to pin.
    scale : float
        The diagonal entry of the pinned row (1: ``m[pin] = b[pin]``; the diagonal of
        ``I - dt G``: a row of the scale of the others).
    in_place : bool
        Reuse ``A`` (CSR) when its diagonal entry ``(pin, pin)`` is stored: the row's other
        entries become stored zeros and no copy of a large matrix is made.  Otherwise (and
        when that entry is not stored) a new matrix without stored zeros is returned.

    Returns
    -------
    scipy.sparse.csr_matrix
        The pinned matrix (``A`` itself when changed in place).
    """
    if in_place and A.format == "csr":
        start, end = A.indptr[pin], A.indptr[pin + 1]
        hit = np.flatnonzero(A.indices[start:end] == pin)
        if hit.size:
            A.data[start:end] = 0.0
            A.data[start + hit[0]] = scale
            return A
    A = A.tocsr(copy=True)
    A.data[A.indptr[pin] : A.indptr[pin + 1]] = 0.0
    A = A + sp.csr_matrix(([scale], ([pin], [pin])), shape=A.shape)
    A.eliminate_zeros()
    return A


class MassRow:
    """The pinned matrix ``A`` (row ``pin`` a multiple of the unit row) with row ``pin`` that
    multiple of the mass row (ones at ``mass_pos``) instead: ``@`` and ``diagonal()`` for
    :func:`~.krylov.gmres_rate_scaled`.

    Parameters
    ----------
    A : scipy.sparse.csr_matrix
        The pinned matrix (:func:`pinned_matrix`).
    pin : int
        Its pinned row.
    mass_pos : ndarray of int
        The unknowns whose sum is the mass.
    """

    def __init__(self, A: sp.csr_matrix, pin: int, mass_pos: np.ndarray):
        self.A, self.pin, self.mass_pos = A, pin, mass_pos
        self.scale = float(A[pin, pin])  # the row's scale, that of the pinned row

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        y = self.A @ x
        y[self.pin] = self.scale * float(x[self.mass_pos].sum())
        return y

    def diagonal(self) -> np.ndarray:
        """The diagonal of the pinned matrix (GMRES's rate scale)."""
        return self.A.diagonal()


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


def incomplete_lu(
    A: sp.csc_matrix,
    what: str = "the incomplete LU",
    single: bool = False,
    compiled: bool = False,
    drop_tol: float | None = None,
):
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
            ilu = spla.spilu(
                A,
                drop_tol=drop,
                fill_factor=KRYLOV_FILL_FACTOR,
                permc_spec="NATURAL",
                diag_pivot_thresh=0.0,
            )
        except RuntimeError as exc:  # a zero pivot after dropping: keep more of the fill
            drop *= 0.1
            if drop < KRYLOV_DROP_MIN:
                raise ResolutionError(
                    f"Fokker-Planck: {what} is singular down to drop tolerance "
                    f"{drop * 10:g} ({exc}); use fp.method = direct"
                ) from None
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


#: the compiled :func:`_lu_solve` of this process, made on first use
_lu_solve_compiled = None


def _compiled_lu_solve():
    """The compiled :func:`_lu_solve` of this process (disk-cached as the kernels are)."""
    global _lu_solve_compiled
    if _lu_solve_compiled is None:
        import numba

        from ..monte_carlo import kernel_cache

        _lu_solve_compiled = kernel_cache.shared_kernel(
            numba.njit(_lu_solve), ("incomplete LU solve",)
        )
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

    def __init__(self, L: sp.csc_matrix, U: sp.csc_matrix, perm_r: np.ndarray, perm_c: np.ndarray):
        n = L.shape[0]
        ident = np.arange(n)
        if not (np.array_equal(perm_r, ident) and np.array_equal(perm_c, ident)):
            raise ValueError("CompiledFactor: the factor has a row or column permutation")
        self.nnz = int(L.nnz + U.nnz)
        self._arrays = (L.indptr, L.indices, L.data, U.indptr, U.indices, U.data, U.diagonal())
        self._ident = ident
        self.n = n

    def solve(self, b: np.ndarray, order: np.ndarray | None = None) -> np.ndarray:
        """``(L U)^-1 b`` (double); with ``order``, of the factor made in the order ``order``
        of the unknowns: ``out[order] = (L U)^-1 b[order]``."""
        out = np.empty(self.n)
        return _compiled_lu_solve()(
            *self._arrays, self._ident if order is None else order, np.asarray(b, float), out
        )


class _SinglePrecisionFactor:
    """A single-precision SuperLU factor applied to double vectors (``solve``, ``L``, ``U``)."""

    def __init__(self, lu):
        self.lu, self.L, self.U = lu, lu.L, lu.U

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self.lu.solve(np.asarray(b, np.float32)).astype(float)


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
    solve = krylov_solver(
        A,
        info,
        ilu.solve,
        rtol=tol,
        tighten=1e-3,
        cycles=1,
        of_b=True,
        what="the pinned system",
        advice="use fp.method = direct or a coarser grid",
    )
    return solve, info

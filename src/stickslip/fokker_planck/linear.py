"""The pinned linear system of a generator: one equation of ``A m = b`` replaced by a scaled
unit row (the stationary solve: ``m[pin] = 1``; the implicit steps: the mass).

A Markov generator ``G`` is singular (its columns sum to zero), so the stationary solve pins
one unknown and the implicit-Euler steps' matrices ``I - dt G`` replace the same equation by
the mass (:class:`MassRow`); both start from :func:`pinned_matrix`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["MassRow", "pinned_matrix"]


def pinned_matrix(A: sp.spmatrix, pin: int, scale: float = 1.0, *,
                  in_place: bool = False) -> sp.csr_matrix:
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
    A.data[A.indptr[pin]: A.indptr[pin + 1]] = 0.0
    A = A + sp.csr_matrix(([scale], ([pin], [pin])), shape=A.shape)
    A.eliminate_zeros()
    return A


class MassRow:
    """The pinned matrix ``A`` (row ``pin`` a multiple of the unit row) with row ``pin`` that
    multiple of the mass row (ones at ``mass_pos``) instead: ``@`` and ``diagonal()`` for
    :func:`~.stationary.gmres_rate_scaled`.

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

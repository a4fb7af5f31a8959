"""Tests of the pinned system shared by the stationary solve and the implicit steps
(stickslip.fokker_planck.linear)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from stickslip.fokker_planck.linear import MassRow, pinned_matrix


def _generator(n: int = 30, seed: int = 3) -> sp.csr_matrix:
    """A random Markov generator (rates >= 0 off the diagonal, zero column sums), 1/s."""
    rng = np.random.default_rng(seed)
    R = sp.random(n, n, density=0.2, random_state=rng, format="csr")
    R.setdiag(0.0)
    R.eliminate_zeros()
    return (R - sp.diags(np.asarray(R.sum(axis=0)).ravel())).tocsr()


def test_pinned_row_is_the_scaled_unit_row_and_the_others_are_kept():
    G = _generator()
    pin, scale = 7, 2.5
    A = pinned_matrix(G, pin, scale)
    dense, ref = A.toarray(), G.toarray()
    expected = np.zeros(G.shape[0])
    expected[pin] = scale
    assert np.array_equal(dense[pin], expected)
    assert np.array_equal(np.delete(dense, pin, 0), np.delete(ref, pin, 0))
    assert not np.any(A.data == 0.0)  # a copy holds no stored zeros
    assert np.array_equal(G.toarray(), ref)  # G itself unchanged


def test_in_place_pinning_reuses_the_matrix_and_equals_the_copy():
    G = _generator()
    pin = 4
    copy = pinned_matrix(G, pin)
    A = G.copy()
    same = pinned_matrix(A, pin, in_place=True)
    assert same is A  # the diagonal entry is stored: changed in place
    assert np.array_equal(same.toarray(), copy.toarray())
    # without a stored diagonal entry a new matrix is made
    B = G.tolil()
    B[pin, pin] = 0.0
    B = B.tocsr()
    B.eliminate_zeros()
    out = pinned_matrix(B, pin, in_place=True)
    assert out is not B and out[pin, pin] == 1.0


def test_mass_row_replaces_the_pinned_row_by_the_scaled_mass():
    G = _generator()
    pin, n = 5, G.shape[0]
    A = pinned_matrix(sp.identity(n, format="csr") - 0.1 * G, pin, 3.0)
    mass_pos = np.arange(0, n, 2)
    x = np.linspace(0.0, 1.0, n)
    y = MassRow(A, pin, mass_pos) @ x
    assert y[pin] == 3.0 * x[mass_pos].sum()
    assert np.array_equal(np.delete(y, pin), np.delete(A @ x, pin))

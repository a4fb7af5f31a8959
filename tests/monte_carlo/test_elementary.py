"""The kernels' own elementary functions (:mod:`stickslip.monte_carlo.elementary`) against numpy's."""

import math

import numba as nb
import numpy as np
import pytest

from stickslip.monte_carlo.effects import Q_SERIES_MAX, _ou_coefficients, ou_coefficients
from stickslip.monte_carlo.elementary import bits_float, float_bits, fma, log1p, log1p_compiled


@nb.njit
def _log1p_many(z):
    out = np.empty(z.size)
    for j in range(z.size):
        out[j] = log1p_compiled(z[j])
    return out


@nb.njit
def _fma_many(a, b, c):
    out = np.empty(a.size)
    for j in range(a.size):
        out[j] = fma(a[j], b[j], c[j])
    return out


def _arguments(n, seed):
    """z log-uniform over the friction's range v/v0 in [1e-18, 1e3], with exact edge cases."""
    z = 10.0 ** np.random.default_rng(seed).uniform(-18.0, 3.0, n)
    edges = [
        0.0,
        5e-324,
        2.0**-60,
        2.0**-53,
        2.0**-52,
        1e-8,
        2.0**-8,
        0.5,
        1.0,
        2.0 - 2.0**-52,
        3.0,
        1000.0,
        1023.0,
    ]
    return np.concatenate([edges, z])


def test_log1p_within_a_few_ulp_over_1e7_arguments():
    z = _arguments(10**7, 1)
    ours, ref = _log1p_many(z), np.log1p(z)
    nz = ref > 0
    rel = np.abs(ours[nz] - ref[nz]) / ref[nz]
    # 1e-15 ~ 4.5 ulp: measured worst 4.4e-16 (3 ulp, numpy's own ~1 ulp included)
    assert rel.max() < 1e-15
    assert ours[0] == 0.0 and ours[1] == 5e-324  # log1p(z) = z exactly for tiny z


def test_log1p_python_and_compiled_agree_bit_for_bit():
    """The replica (stickslip.monte_carlo.numpy_replica) calls the Python source: it must round alike."""
    z = _arguments(3000, 2)
    py = np.array([log1p(float(x)) for x in z])
    assert np.array_equal(py, _log1p_many(z))


def test_fma_rounds_once_in_python_and_compiled():
    e = 2.0**-30
    # (1 + e)(1 - e) - 1 = -e^2 exactly; a separate multiply would round it to 0
    assert fma(1.0 + e, 1.0 - e, -1.0) == -(e * e)
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=2000), rng.normal(size=2000)
    c = -(a * b)  # cancellation: the result is the product's rounding error
    py = np.array([fma(x, y, w) for x, y, w in zip(a, b, c)])
    assert np.array_equal(py, _fma_many(a, b, c))
    assert np.count_nonzero(py) > 1000  # the rounding errors are seen, not zeroed


@pytest.mark.parametrize("x", [0.0, -0.0, 1.0, math.pi, 1e-300, -2.5e300])
def test_bits_round_trip(x):
    assert float_bits(x) == np.array(x).view(np.int64)
    assert bits_float(float_bits(x)) == x


@nb.njit
def _ou_many(y):
    q, s = np.empty(y.size), np.empty(y.size)
    for j in range(y.size):
        q[j], s[j] = _ou_coefficients(y[j])
    return q, s


def test_ou_coefficients_against_the_closed_form():
    """q = 1 - e^{-y} and s = sqrt((1 - e^{-2y})/(2y)) of the confined force transition, both
    sides of the series' range (y < 1/64), compiled and in Python alike."""
    y = np.concatenate(
        [
            [1e-300, 2.0**-60, Q_SERIES_MAX * (1 - 2.0**-52), Q_SERIES_MAX, 0.5, 30.0],
            10.0 ** np.random.default_rng(4).uniform(-14.0, 1.5, 10**6),
        ]
    )
    q, s = _ou_many(y)
    exact_q = -np.expm1(-y)
    exact_s = np.sqrt(-np.expm1(-2.0 * y) / (2.0 * y))
    # 1e-15 ~ 4.5 ulp: measured worst 3.2e-16 for s (the closed form rounds too)
    assert np.max(np.abs(s - exact_s) / exact_s) < 1e-15
    assert np.max(np.abs(q - exact_q) / exact_q) < 1e-15
    assert _ou_many(np.zeros(1))[1][0] == 1.0  # the limit y -> 0: no 0/0
    py = np.array([ou_coefficients(float(v)) for v in y[:2000]])
    assert np.array_equal(py, np.stack([q[:2000], s[:2000]], axis=1))

"""Tests of the physics written once (stickslip.model)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stickslip.model import deterministic_slip, mean_friction, mean_friction_slope, sigma_f

FRICTION = dict(F0=0.55, gamma=0.20, v0=0.03)


def _slip_from_release(I, k, V, F0, gamma, v0):
    """An independent integration: DOP853 started exactly at release (v = 0, k x = F0)."""

    def rhs(t, y):
        v, x = y
        return [(k * x - F0 - gamma * (v - 2 * v0 * np.log1p(v / v0))) / I, V - v]

    ev = lambda t, y: y[0]  # noqa: E731
    ev.terminal, ev.direction = True, -1
    s = solve_ivp(
        rhs,
        [0, 100 * math.sqrt(I / k) + 10 * gamma / k],
        [0.0, F0 / k],
        events=ev,
        rtol=1e-12,
        atol=1e-15,
        method="DOP853",
        max_step=0.01 * math.sqrt(I / k),
    )
    T = float(s.t_events[0][0])
    return T, F0 / k - float(s.y_events[0][0][1]) + V * T


@pytest.mark.parametrize("v0", [0.0, 0.03])
def test_mean_friction_slope_is_the_derivative(v0):
    v = np.geomspace(1e-4, 2.0, 40)
    h = 1e-4 * v
    fd = (mean_friction(v + h, 0.55, 0.2, v0) - mean_friction(v - h, 0.55, 0.2, v0)) / (2 * h)
    # central difference: truncation h^2 F'''/6 < 1e-9 relative, round-off 1e-16 F / h < 1e-7
    np.testing.assert_allclose(mean_friction_slope(v, 0.2, v0), fd, rtol=1e-7, atol=1e-7)


def test_mean_friction_has_its_minimum_at_v0():
    v = np.geomspace(1e-4, 1.0, 2001)
    F = mean_friction(v, **FRICTION)
    assert v[np.argmin(F)] == pytest.approx(FRICTION["v0"], rel=5e-3)  # the grid's spacing
    assert float(mean_friction(0.0, **FRICTION)) == FRICTION["F0"]


def test_sigma_f():
    assert sigma_f(0.01, 15.0) == pytest.approx(math.sqrt(0.01 / 30.0), rel=1e-15)
    assert sigma_f(0.01, 0.0) == math.inf  # no stationary law without confinement


@pytest.mark.parametrize("I,k,V", [(0.03, 0.36, 1e-3), (0.03, 0.12, 0.01), (1.0, 10.0, 0.01)])
def test_deterministic_slip_against_an_independent_integration(I, k, V):
    T, S = _slip_from_release(I, k, V, **FRICTION)
    fine = deterministic_slip(I, k, V, rtol=1e-12, atol=1e-15, **FRICTION)
    # both at rtol 1e-12 (measured agreement <= 4e-10 over ten parameter sets)
    assert fine.stops
    assert fine.duration == pytest.approx(T, rel=1e-8)
    assert fine.size == pytest.approx(S, rel=1e-8)
    coarse = deterministic_slip(I, k, V, **FRICTION)
    # the default rtol 1e-8 of the Fokker-Planck bounds (measured <= 1.5e-7 relative)
    assert coarse.duration == pytest.approx(T, rel=1e-6)
    assert coarse.size == pytest.approx(S, rel=1e-6)
    # the stretch grows past release while v < V, then falls by the stress drop: k x_end < F0
    assert fine.x_min <= fine.x_end < FRICTION["F0"] / k <= fine.x_max
    assert fine.stick_time == pytest.approx((FRICTION["F0"] - k * fine.x_end) / (k * V))


def test_deterministic_slip_of_steady_sliding_does_not_stop():
    # V = 1 >> v0: friction strengthening damps the release oscillation before v returns to 0
    slip = deterministic_slip(0.03, 0.36, 1.0, **FRICTION)
    assert not slip.stops
    assert slip.duration == math.inf and slip.stick_time == 0.0
    # the settled trajectory slides at V: the spring holds the friction at V
    assert 0.36 * slip.x_end == pytest.approx(float(mean_friction(1.0, **FRICTION)), rel=1e-2)


def test_the_fokker_planck_bounds_start_from_this_slip():
    from stickslip.fokker_planck import discretise
    from stickslip.scene import load_scene

    scene = load_scene(
        "couette-2006", {"effects": ["inertia", "friction", "brownian", "stick"], "V": 0.01}
    )
    disc = discretise(scene, grid={"nv": 16, "nu": 16})
    p = scene.values(0.01)
    assert disc.info["cycle"] == deterministic_slip(
        p["I"], p["k"], 0.01, p["F0"], p["gamma"], p["v0"]
    )

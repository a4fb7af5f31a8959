"""Effects: small objects that say what they add to the equation of motion.

Each effect turns its parameters into a compiled piece (a numba function made by a ``make_*``
factory). :func:`stickslip.monte_carlo.kernels.make_kernel` assembles the pieces of a scene's effects into one
kernel, so an absent effect costs nothing and the hot loop never branches on flags.

Parameter values are not baked into the compiled pieces: they are read from the parameter vector
``p`` (indices below), so a sweep over V reuses one compiled kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numba.extending import overload

from .elementary import log1p_compiled as _log1p
from ..scene import Scene

# indices into the parameter vector p (float64)
(
    P_I,
    P_K,
    P_V,
    P_F0,
    P_GAMMA,
    P_V0,
    P_A,
    P_D,
    P_DT,
    P_C_INST,
    P_C_THETA,
    P_C_NOISE,
    P_C_RELEASE,
    P_C_DRIVE,
    P_C_RELEASE_FLOOR,
) = range(15)
N_PARAMS = 15

#: Largest fraction of the local instability time I/|dF/dv| one step may span where the friction
#: weakens (v < v0): the growth of the slip must be resolved, it cannot be stepped over.
C_INSTABILITY = 0.1
#: Largest angle one step may advance, in units of the correlation angle 1/a: the random force is
#: frozen during the mechanical part of a step, so it must not decorrelate within one.
C_THETA = 0.1
#: Relative velocity error allowed from freezing the random force over a step. Over a step h
#: at velocity v the force moves by sqrt(D v h); the velocity answers with h/I of it when
#: h < I/gamma (inertial) and 1/gamma of it beyond (overdamped), so the step is limited to
#: (eps I)^{2/3} (v/D)^{1/3}, or eps^2 gamma^2 v/D in the overdamped regime.
C_NOISE = 0.2
#: The tolerance instead of C_NOISE within C_DRIVE T of a release, T = min(I k V/D, I/gamma)
#: (the drive k V t dominates the noise that long): the velocity's passage from drive- to
#: noise-dominated growth needs the tighter one (docs/monte_carlo.md, "after a release").
C_NOISE_RELEASE = 0.1
#: The window after a release in which C_NOISE_RELEASE holds, in units of T.
C_DRIVE = 4.0
#: The noise limit's floor in that window, in units of T: eps^2/2 (eps = C_NOISE_RELEASE), the
#: step from rest whose end velocity's own limit is that step; the first step's missing noise
#: biases P(v) below its end velocity by ~ h/T, so the floor must stay well below T.
C_RELEASE_FLOOR = 0.5 * C_NOISE_RELEASE**2
#: The noise limit never goes below NOISE_FLOOR times the base step: where noise dominates at
#: every scale (c = 2 gamma k V/D -> 0) the limit would shrink with v towards 0; the floor
#: bounds the cost at 1/NOISE_FLOOR times the base step count (accuracy there is then set
#: by ``dt``).
NOISE_FLOOR = 0.01
#: Below this y, 1 - e^{-y} is summed from its Taylor series to y^7 (truncation below 1e-17
#: of it: under one rounding) instead of calling libm's expm1, ~3x slower on the step's path.
Q_SERIES_MAX = 1.0 / 64.0
# the series' coefficients (-1)^(n+1)/n!, n = 1..7
_C2, _C3, _C4, _C5, _C6, _C7 = (
    -1.0 / 2.0,
    1.0 / 6.0,
    -1.0 / 24.0,
    1.0 / 120.0,
    -1.0 / 720.0,
    1.0 / 5040.0,
)


def one_minus_exp(y: float) -> float:
    """1 - e^{-y} (dimensionless) for y >= 0, to rounding.

    Used by the compiled force transitions and, as the same Python code, by
    :mod:`stickslip.monte_carlo.numpy_replica`, so both round alike. Small y (the usual angle step times a)
    takes the Taylor series in Estrin's form (fewer dependent multiplications than Horner's).
    """
    if y < Q_SERIES_MAX:
        y2 = y * y
        return y * (
            (1.0 + _C2 * y) + y2 * (_C3 + _C4 * y) + (y2 * y2) * ((_C5 + _C6 * y) + y2 * _C7)
        )
    return -math.expm1(-y)


_one_minus_exp = nb.njit(inline="always")(one_minus_exp)


@overload(one_minus_exp)
def _one_minus_exp_overload(y):  # so that compiled code calling the Python source compiles it
    return lambda y: _one_minus_exp(y)


# the series of sqrt((1 - e^{-2y}) / (2y)) to y^7 (truncation below 1e-19 at y < 1/64)
_S1, _S2, _S3, _S4 = -1.0 / 2.0, 5.0 / 24.0, -1.0 / 16.0, 79.0 / 5760.0
_S5, _S6, _S7 = -3.0 / 1280.0, 71.0 / 193536.0, -113.0 / 1935360.0


def ou_coefficients(y: float) -> tuple[float, float]:
    """(q, s) = (1 - e^{-y}, sqrt((1 - e^{-2y}) / (2y))) (dimensionless) for y >= 0.

    The Ornstein-Uhlenbeck transition over an angle dθ with y = a dθ is
    f' = f (1 - q) + sqrt(D dθ) s ξ: the standard deviation's square root sqrt(D dθ) does not
    wait for the exponential's series, which shortens the kernel's critical path (the step's
    mid force depends on v through dθ). Shared with :mod:`stickslip.monte_carlo.numpy_replica` (same rounding).
    """
    q = one_minus_exp(y)
    if y < Q_SERIES_MAX:
        y2 = y * y
        y4 = y2 * y2
        return q, ((1.0 + _S1 * y) + y2 * (_S2 + _S3 * y)) + y4 * (
            (_S4 + _S5 * y) + y2 * (_S6 + _S7 * y)
        )
    return q, math.sqrt(q * (2.0 - q) / (2.0 * y))


_ou_coefficients = nb.njit(inline="always")(ou_coefficients)


@dataclass(frozen=True)
class Inertia:
    """The plate's inertia I (kg m^2): selects the inertial integrator (velocity is a state)."""

    I: float


@dataclass(frozen=True)
class MeanFriction:
    """Rate-dependent mean friction F(v) = F0 + gamma (v - 2 v0 ln(1 + v/v0)), in N m.

    ``v0 = 0`` is linear friction F0 + gamma v, compiled without the logarithm.  The compiled
    twin of :func:`stickslip.model.mean_friction` (and of its slope,
    :func:`stickslip.model.mean_friction_slope`).
    """

    F0: float
    gamma: float
    v0: float = 0.0

    @property
    def linear(self) -> bool:
        return self.v0 == 0.0

    def make_mean_friction(self):
        """Compiled ``(v, p) -> (F(v), n, d)``, F in N m and dF/dv = n / d (d > 0) in
        N m s/rad; v >= 0 physically, continued linearly below 0.

        The slope comes as a fraction so that a kernel divides once per step for it and the
        linear solve together. The continuation below 0 (slope dF/dv at 0) only serves
        intermediate Runge-Kutta stages.
        """
        if self.linear:

            @nb.njit(inline="always")
            def mean_friction(v, p):
                return p[P_F0] + p[P_GAMMA] * v, p[P_GAMMA], 1.0

        else:

            @nb.njit(inline="always")
            def mean_friction(v, p):
                g, v0 = p[P_GAMMA], p[P_V0]
                if v < 0.0:  # C1 continuation: F0 - gamma v
                    return p[P_F0] - g * v, -g, 1.0
                # v * (1/v0): 1/v0 does not depend on v, so it is off the critical path; the
                # package's log1p (stickslip.monte_carlo.elementary) is shorter on it than libm's
                return (p[P_F0] + g * (v - 2.0 * v0 * _log1p(v * (1.0 / v0))), g * (v - v0), v + v0)

        return mean_friction


@dataclass(frozen=True)
class RandomFriction:
    """Brownian random friction along the angle, dF_f/dtheta = eta - a F_f (D in N^2 m^2/rad).

    ``a = 0`` (no confinement) is a Brownian motion in theta. The transition over an angular
    step is sampled exactly: f' = f e^{-a dθ} + sqrt(D/(2a) (1 - e^{-2a dθ})) ξ.
    """

    D: float
    a: float = 0.0

    @property
    def variance(self) -> float:
        """Stationary variance D/(2a) (N^2 m^2); infinite when a = 0."""
        return self.D / (2 * self.a) if self.a > 0 else math.inf

    def make_force_step(self):
        """Compiled ``(f, dtheta, p, rng) -> f'``: the exact transition over dtheta >= 0."""
        if self.a > 0.0:

            @nb.njit(inline="always")
            def force_step(f, dtheta, p, rng):
                # D/(2a) (1 - e^{-2a dθ}) = D dθ s^2: the square root of D dθ starts at once
                q, s = _ou_coefficients(p[P_A] * dtheta)
                return f * (1.0 - q) + (math.sqrt(p[P_D] * dtheta) * s) * rng.standard_normal()

        else:

            @nb.njit(inline="always")
            def force_step(f, dtheta, p, rng):
                return f + math.sqrt(p[P_D] * dtheta) * rng.standard_normal()

        return force_step

    def make_force_bridge(self):
        """Compiled ``(f0, fu, s, u, p, rng) -> f(s)``: F_f at angle s in [0, u] given f(0) = f0
        and f(u) = fu, drawn from the exact Gaussian bridge of the transition (one normal,
        none at the ends)."""
        confined = self.a > 0.0

        @nb.njit(inline="always")
        def var_rho(tau, p):  # variance and correlation of the transition over tau
            if confined:
                q = _one_minus_exp(p[P_A] * tau)
                return (p[P_D] / (2.0 * p[P_A])) * (q * (2.0 - q)), 1.0 - q
            return p[P_D] * tau, 1.0

        @nb.njit(inline="always")
        def force_bridge(f0, fu, s, u, p, rng):
            s1, r1 = var_rho(s, p)
            s2, r2 = var_rho(u - s, p)
            if s1 <= 0.0:
                return f0
            if s2 <= 0.0:
                return fu
            prec = 1.0 / s1 + r2 * r2 / s2
            mean = (r1 * f0 / s1 + r2 * fu / s2) / prec
            return mean + rng.standard_normal() / math.sqrt(prec)

        return force_bridge

    def make_noise_step_limit(self):
        """Compiled ``(v, released, p) -> h_max`` (s): the noise time scale limit at velocity v
        (rad/s); ``released``: within the window after a release (see :data:`C_NOISE`,
        :data:`C_NOISE_RELEASE`, :meth:`make_noise_free_velocity`)."""

        @nb.njit(inline="always")
        def noise_step_limit(v, released, p):
            I, D, g = p[P_I], p[P_D], p[P_GAMMA]
            relax = I / g
            eps, lo = p[P_C_NOISE], NOISE_FLOOR * p[P_DT]
            if released:
                eps = p[P_C_RELEASE]
                lo = max(lo, p[P_C_RELEASE_FLOOR] * min(I * p[P_K] * p[P_V] / D, relax))
            h = np.cbrt(eps * eps * I * I * v / D)  # inertial response, (eps I)^2/3 (v/D)^1/3
            if h > relax:  # overdamped response: the velocity follows the force, dv = df/gamma
                h = eps * eps * g * g * v / D
            return max(h, lo)

        return noise_step_limit

    def make_noise_free_velocity(self):
        """Compiled ``p -> (v_quiet, v_quiet_release, window)``: at v >= v_quiet (rad/s) the
        noise limit is at least the base step ``dt``, so a kernel need not evaluate it
        (v_quiet_release: the same within the window after a release); ``window`` (s) is that
        window, C_DRIVE min(I k V/D, I/gamma). Both branches of :meth:`make_noise_step_limit`
        are increasing in v; 1e-6 above their crossing of dt covers the cube root's rounding."""

        @nb.njit(inline="always")
        def quiet(eps, p):
            I, D, g, dt = p[P_I], p[P_D], p[P_GAMMA], p[P_DT]
            return (1.0 + 1e-6) * max(
                dt * dt * dt * D / (eps * eps * I * I), dt * D / (eps * eps * g * g)
            )

        @nb.njit(inline="always")
        def noise_free_velocity(p):
            I, D = p[P_I], p[P_D]
            window = p[P_C_DRIVE] * min(I * p[P_K] * p[P_V] / D, I / p[P_GAMMA])
            return quiet(p[P_C_NOISE], p), quiet(p[P_C_RELEASE], p), window

        return noise_free_velocity


@dataclass(frozen=True)
class NoRandomFriction:
    """Absent random friction: F_f stays 0 and no random number is drawn."""

    def make_force_step(self):
        @nb.njit(inline="always")
        def force_step(f, dtheta, p, rng):
            return f

        return force_step

    def make_force_bridge(self):
        @nb.njit(inline="always")
        def force_bridge(f0, fu, s, u, p, rng):
            return f0

        return force_bridge

    def make_noise_step_limit(self):
        @nb.njit(inline="always")
        def noise_step_limit(v, released, p):
            return np.inf

        return noise_step_limit

    def make_noise_free_velocity(self):
        @nb.njit(inline="always")
        def noise_free_velocity(p):
            return -np.inf, -np.inf, -np.inf  # no noise limit at any velocity, no window

        return noise_free_velocity


@dataclass(frozen=True)
class StickRule:
    """The plate never moves backwards: at v = 0 it stays while k x - f < F0.

    While stuck, theta and F_f are frozen and x grows at V, so the stick is skipped in one event:
    t_release = (F0 + f - k x)/(k V). Every scene includes it.
    """


@dataclass(frozen=True)
class Sensor:
    """A position sensor sampling theta at ``rate`` (Hz) with Gaussian error ``angle_noise``
    (rad); velocity by a finite difference over ``window`` samples, slips detected where it
    exceeds ``velocity_threshold`` (rad/s). See :class:`stickslip.monte_carlo.observers.SensorObserver`."""

    rate: float
    angle_noise: float
    velocity_threshold: float
    window: int
    record: float


def effects_of(scene: Scene) -> dict[str, object]:
    """The effect objects of a scene, keyed by role."""
    p = scene.parameters
    out: dict[str, object] = {
        "friction": MeanFriction(p["F0"], p["gamma"], p.get("v0", 0.0)),
        "stick": StickRule(),
        "random": (
            RandomFriction(p["D"], p.get("a", 0.0)) if scene.has("brownian") else NoRandomFriction()
        ),
    }
    if scene.inertial:
        out["inertia"] = Inertia(p["I"])
    if scene.sensor is not None:
        s = scene.sensor
        out["sensor"] = Sensor(
            s["rate"], s["angle_noise"], s["velocity_threshold"], s["window"], s["record"]
        )
    return out


def automatic_dt(scene: Scene, V: float) -> float:
    """The default base time step (s), from the scene's time scales.

    Inertial scenes: 1/100 of the slower of the oscillation time sqrt(I/k) and the relaxation time
    gamma/k. The damping is treated implicitly (L-stable Rosenbrock step), so I/gamma does not
    limit the step; the instability time I/|dF/dv| on the weakening branch, the correlation
    angle and the noise time at small velocity limit it locally (:data:`C_INSTABILITY`,
    :data:`C_THETA`, :data:`C_NOISE`). Overdamped scenes: gamma/k
    / 1000 (the transition is exact for ABBM; the step sets the time resolution of slips).
    """
    v = scene.values(V)
    relax = v["gamma"] / v["k"]
    if scene.inertial:
        return 0.01 * max(math.sqrt(v["I"] / v["k"]), relax)
    return 1e-3 * relax


def parameter_vector(scene: Scene, V: float, dt: float) -> np.ndarray:
    """The float64 parameter vector p read by the compiled pieces."""
    v = scene.values(V)
    p = np.zeros(N_PARAMS)
    p[P_I], p[P_K], p[P_V], p[P_F0], p[P_GAMMA] = v["I"], v["k"], V, v["F0"], v["gamma"]
    p[P_V0], p[P_A], p[P_D], p[P_DT] = v["v0"], v["a"], v["D"], dt
    p[P_C_INST], p[P_C_THETA], p[P_C_NOISE] = C_INSTABILITY, C_THETA, C_NOISE
    p[P_C_RELEASE], p[P_C_DRIVE], p[P_C_RELEASE_FLOOR] = C_NOISE_RELEASE, C_DRIVE, C_RELEASE_FLOOR
    return p

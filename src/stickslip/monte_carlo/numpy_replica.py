"""A plain numpy / pure-Python replica of the Monte-Carlo kernels, for testing.

This module re-implements, step by step and without numba, what the compiled kernels of
:mod:`stickslip.monte_carlo.kernels` and the observers of :mod:`stickslip.monte_carlo.observers` do: the inertial
integrator (ROS2 steps, the exact skipping of sticks, the Illinois location of stops) and the
overdamped exact CIR transition, together with the velocity histogram, the slip recorder and the
angle-grid force sampler. It branches on the scene with plain ``if`` statements and favours
clarity over speed (a few microseconds per step).

It draws the same random numbers in the same order as the kernels (one ``standard_normal`` of
the dynamics stream per moving step when the scene has random friction, one
``noncentral_chisquare`` per overdamped step, the bridge normals of the force sampler from the
observation stream), so on the same :class:`numpy.random.Generator` seeds it reproduces a kernel
run to rounding: numba's Generator methods return numpy's draws bit for bit.

Not reproduced: the friction-curve and sensor observers. The friction curve draws no random
numbers, so it does not matter; the sensor draws from the observation stream interleaved with the
force sampler, so with a sensor in the scene the replica's force samples are not comparable
(:func:`replica_trajectory` then returns ``force_samples=None``). The dynamics, counters, slips
and velocity histogram never depend on the observation stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import effects as E
from .elementary import log1p
from .observers import ForceSampler, SensorObserver, SlipRecorder, VelocityHistogram
from .simulation import Problem

#: gamma of the ROS2 scheme (Verwer et al. 1999), 1 + 1/sqrt(2).
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


# ---------------------------------------------------------------------------------------------
# the model pieces
# ---------------------------------------------------------------------------------------------


@dataclass
class Model:
    """The scene's physics for one drive, as plain numbers and flags.

    Attributes
    ----------
    I, k, V, F0, gamma, v0, D, a : float
        Parameters in SI units (absent effects as 0).
    dt : float
        Base time step, s.
    c_instability, c_theta, c_noise, c_release, c_drive, c_release_floor : float
        Step limits (see :mod:`stickslip.monte_carlo.effects`).
    inertial, brownian : bool
        Whether the scene has inertia and random friction.
    """

    I: float
    k: float
    V: float
    F0: float
    gamma: float
    v0: float
    D: float
    a: float
    dt: float
    c_instability: float
    c_theta: float
    c_noise: float
    c_release: float
    c_drive: float
    c_release_floor: float
    inertial: bool
    brownian: bool

    @classmethod
    def from_problem(cls, problem: Problem) -> "Model":
        """Read the numbers from ``problem.p`` and the flags from its scene."""
        from . import effects as E

        p = problem.p
        return cls(
            I=p[E.P_I],
            k=p[E.P_K],
            V=p[E.P_V],
            F0=p[E.P_F0],
            gamma=p[E.P_GAMMA],
            v0=p[E.P_V0],
            D=p[E.P_D],
            a=p[E.P_A],
            dt=p[E.P_DT],
            c_instability=p[E.P_C_INST],
            c_theta=p[E.P_C_THETA],
            c_noise=p[E.P_C_NOISE],
            c_release=p[E.P_C_RELEASE],
            c_drive=p[E.P_C_DRIVE],
            c_release_floor=p[E.P_C_RELEASE_FLOOR],
            inertial=problem.scene.inertial,
            brownian=problem.scene.has("brownian"),
        )

    def mean_friction(self, v: float) -> tuple[float, float, float]:
        """F(v) and dF/dv = n / d as (F, n, d), as the kernel's piece; below v = 0
        (Runge-Kutta stages only) continued as F0 - gamma v.  The kernel's arithmetic
        (``v * (1/v0)``) replicated; the law itself is :func:`stickslip.model.mean_friction`."""
        if self.v0 == 0.0:
            return self.F0 + self.gamma * v, self.gamma, 1.0
        if v < 0.0:
            return self.F0 - self.gamma * v, -self.gamma, 1.0
        g, v0 = self.gamma, self.v0
        return self.F0 + g * (v - 2.0 * v0 * log1p(v * (1.0 / v0))), g * (v - v0), v + v0

    def force_step(self, f: float, dtheta: float, rng: np.random.Generator) -> float:
        """The exact transition of F_f over the angle ``dtheta`` (one normal drawn if random)."""
        if not self.brownian:
            return f
        if self.a > 0.0:
            q, s = E.ou_coefficients(self.a * dtheta)  # 1 - e^{-a dθ}, see effects
            return f * (1.0 - q) + (math.sqrt(self.D * dtheta) * s) * rng.standard_normal()
        return f + math.sqrt(self.D * dtheta) * rng.standard_normal()

    def force_bridge(
        self, f0: float, fu: float, s: float, u: float, rng: np.random.Generator
    ) -> float:
        """F_f at angle s in [0, u] given f(0) = f0, f(u) = fu: the exact Gaussian bridge."""
        if not self.brownian:
            return f0

        def var_rho(tau):
            if self.a > 0.0:
                q = E.one_minus_exp(self.a * tau)
                return (self.D / (2.0 * self.a)) * (q * (2.0 - q)), 1.0 - q
            return self.D * tau, 1.0

        s1, r1 = var_rho(s)
        s2, r2 = var_rho(u - s)
        if s1 <= 0.0:
            return f0
        if s2 <= 0.0:
            return fu
        prec = 1.0 / s1 + r2 * r2 / s2
        mean = (r1 * f0 / s1 + r2 * fu / s2) / prec
        return mean + rng.standard_normal() / math.sqrt(prec)

    # -- inertial ----------------------------------------------------------------------------
    def ros2(self, v: float, x: float, f: float, h: float) -> tuple[float, float]:
        """One ROS2 step of I v' = k x - F(v) - f, x' = V - v with f frozen.

        With the Jacobian J = [[-F'(v)/I, k/I], [-1, 0]] and W = 1 - G h J:
        W K1 = r(y), W K2 = r(y + h K1) - 2 K1, y1 = y + h (3/2 K1 + 1/2 K2).
        """
        k, V, G = self.k, self.V, ROS2_GAMMA
        inv_i = 1.0 / self.I  # as the kernel: reciprocals multiplied, not divided
        F, n, d = self.mean_friction(v)  # dF/dv = n / d
        rv, rx = (k * x - F - f) * inv_i, V - v
        # W = [[w11, w12], [w21, 1]], w11 = 1 + G h (n/d)/I; as the kernel, d W is inverted
        # with one division (Cramer's rule)
        w12, w21 = -G * h * k * inv_i, G * h
        n11 = d + G * h * n * inv_i  # d w11
        inv_det = 1.0 / (n11 - d * (w12 * w21))
        c11, c12 = d * inv_det, d * w12 * inv_det
        c21, c22 = d * w21 * inv_det, n11 * inv_det
        k1v, k1x = c11 * rv - c12 * rx, c22 * rx - c21 * rv
        F2, _, _ = self.mean_friction(v + h * k1v)
        rv2 = (k * (x + h * k1x) - F2 - f) * inv_i - 2.0 * k1v
        rx2 = V - (v + h * k1v) - 2.0 * k1x
        k2v, k2x = c11 * rv2 - c12 * rx2, c22 * rx2 - c21 * rv2
        return v + h * (1.5 * k1v + 0.5 * k2v), x + h * (1.5 * k1x + 0.5 * k2x)

    def step_size(self, v: float, t: float, t_end: float, t_rel: float) -> float:
        """Base step, limited on the weakening branch, by the correlation angle and the noise
        (``t_rel``: the time of the last release, s)."""
        h = self.dt
        _, n, d = self.mean_friction(v)  # dF/dv = n / d, d > 0
        if n < 0.0 and self.c_instability * self.I * d < -n * h:  # as the kernel: divide
            h = self.c_instability * self.I * d / -n  # where the limit binds
        av = self.a * v
        if av > 0.0 and self.c_theta < av * h:
            h = self.c_theta / av
        if self.brownian:  # the noise time at small velocity (see effects.C_NOISE)
            relax = self.I / self.gamma
            drive = min(self.I * self.k * self.V / self.D, relax)  # drive-dominated time T
            eps, lo = self.c_noise, E.NOISE_FLOOR * self.dt
            if t - t_rel < self.c_drive * drive:  # just after a release
                eps = self.c_release
                lo = max(lo, self.c_release_floor * drive)
            hn = math.cbrt(eps * eps * self.I * self.I * v / self.D)  # as the kernel: one root
            if hn > relax:
                hn = eps * eps * self.gamma**2 * v / self.D
            h = min(h, max(hn, lo))
        return min(h, t_end - t)

    def locate_stop(self, v: float, x: float, f: float, h: float, v_end: float):
        """The zero of the scheme's own v(tau) on (0, h) by the Illinois method.

        Returns the last evaluated tau (stopping when the bracket is below 1e-13 h) and the
        scheme's x there.
        """
        a, b, ga, gb = 0.0, h, v, v_end
        side = 0
        c, xc = h, x
        for _ in range(100):
            c = (a * gb - b * ga) / (gb - ga)  # regula falsi point
            vc, xc = self.ros2(v, x, f, c)
            if vc < 0.0:
                b, gb = c, vc
                if side == -1:  # same side twice: halve the other end's value (Illinois)
                    ga *= 0.5
                side = -1
            elif vc > 0.0:
                a, ga = c, vc
                if side == 1:
                    gb *= 0.5
                side = 1
            else:
                break
            if b - a <= 1e-13 * h:
                break
        return c, xc

    # -- overdamped --------------------------------------------------------------------------
    def overdamped_step(self, v, x, f, h, rng):
        """One overdamped step of gamma v = k x - F0 - f; returns (v1, x1, f1, dtheta)."""
        k, V, F0, g = self.k, self.V, self.F0, self.gamma
        if not self.brownian:  # exponential relaxation to V, exact
            v1 = V + (v - V) * math.exp(-k * h / g)
            x1 = (F0 + g * v1) / k
            return v1, x1, 0.0, V * h - (x1 - x)
        # CIR: dv = kappa (theta - v) dt + sigma sqrt(v) dW, kappa = (k - a f)/gamma frozen,
        # sigma^2 = D/gamma^2; v(t+h) = c_t * noncentral chi^2(dof, lam)
        kappa = (k - self.a * f) / g
        sig2 = self.D / (g * g)
        kh = kappa * h
        if abs(kh) > 1e-10:
            ct = sig2 * (-math.expm1(-kh)) / (4.0 * kappa)
        else:
            ct = sig2 * h * (1.0 - 0.5 * kh) / 4.0
        dof = 4.0 * k * V * g / self.D
        lam = v * math.exp(-kh) / ct
        v1 = ct * rng.noncentral_chisquare(dof, lam)
        dth = 0.5 * h * (v + v1)  # trapezoidal angle
        x1 = x + V * h - dth
        return v1, x1, k * x1 - F0 - g * v1, dth


# ---------------------------------------------------------------------------------------------
# the observers
# ---------------------------------------------------------------------------------------------


class ReplicaVelocityHistogram:
    """Time per logarithmic velocity bin, below the first edge, above the last, and moving.

    Edges are ``10**(lmin + j / bpd)`` (as the kernel computes them). Within a step the time
    spent below a level b is a non-decreasing function G(b) from 0 to h; a bin receives
    G(upper edge) - G(lower edge). G comes from the step's velocity path: the linear path
    between v0 and v1, or (inertial scenes whose histogram knows the friction) the quadratic
    v0 + a0 tau + B tau^2 through v1 with the start acceleration a0, when it is monotone up to
    a relative round-off of 1e-9 (a start slope of the wrong sign within it is set to 0).
    Overdamped scenes count the end velocity of each step for the whole step.
    """

    def __init__(self, obs: VelocityHistogram, model: Model):
        self.model = model
        self.point = obs.point
        self.quadratic = (not obs.point) and getattr(obs, "friction", None) is not None
        self.nbins = len(obs.edges) - 1
        self.lmin = math.log10(obs.edges[0])
        self.bpd = float(obs.bpd)
        self.edges = 10.0 ** (self.lmin + np.arange(self.nbins + 1) / self.bpd)
        self.times = np.zeros(self.nbins)
        self.below = self.above = self.moving = 0.0

    def _bin(self, v):
        return int(math.floor((math.log10(v) - self.lmin) * self.bpd))

    def _point(self, v, h):
        if v < self.edges[0]:
            self.below += h
        elif self._bin(v) >= self.nbins:
            self.above += h
        else:
            self.times[max(self._bin(v), 0)] += h

    def _spread(self, G, h):
        g = np.array([G(b) for b in self.edges])
        self.below += g[0]
        self.times += np.diff(g)
        self.above += h - g[-1]

    def on_step(self, t, h, v0, v1, x0, x1, f0, f1, th0, dth):
        self.moving += h
        if self.point:
            self._point(v1, h)
            return
        lo, hi = min(v0, v1), max(v0, v1)
        if self.quadratic and v1 != v0:
            m = self.model
            a0 = (m.k * x0 - m.mean_friction(v0)[0] - f0) / m.I
            B = (v1 - v0 - a0 * h) / (h * h)
            s = 1.0 if v1 >= v0 else -1.0
            A, Bs = s * a0, s * B  # along the branch: |v - v0| = A tau + Bs tau^2
            tol = 1e-9 * abs(v1 - v0) / h  # a release has a0 = 0 only up to round-off
            if A >= -tol and A + 2.0 * Bs * h >= -tol:  # monotone on [0, h]
                A = max(A, 0.0)
                Bs = (abs(v1 - v0) - A * h) / (h * h)  # still through v1

                def tau(c):  # smallest tau >= 0 with A tau + Bs tau^2 = c
                    den = A + math.sqrt(max(A * A + 4.0 * Bs * c, 0.0))
                    return 2.0 * c / den if den > 0.0 else 0.0

                def G(b):  # time with v below b
                    if b <= lo:
                        return 0.0
                    if b >= hi:
                        return h
                    return tau(b - v0) if s > 0 else h - tau(v0 - b)

                self._spread(G, h)
                return
        width = hi - lo
        if width <= 1e-300 * hi or width == 0.0:
            self._point(lo, h)
            return
        self._spread(lambda b: h * min(max((b - lo) / width, 0.0), 1.0), h)


class ReplicaSlipRecorder:
    """Slips: maximal intervals with v above the threshold, as (start, T, S, peak velocity).

    Crossings of the threshold are placed by linear interpolation of v within the step. A slip
    under way when the recorder starts is not recorded (``valid`` is False).
    """

    def __init__(self, obs: SlipRecorder, in_slip: bool = False):
        self.thr = obs.threshold
        self.in_slip, self.valid = in_slip, False
        self.t_start = self.size = self.vmax = 0.0
        self.records: list[tuple] = []

    def on_step(self, t, h, v0, v1, x0, x1, f0, f1, th0, dth):
        thr = self.thr
        if self.in_slip:
            if v1 > thr:
                self.size += dth
                self.vmax = max(self.vmax, v1)
                return
            s = (v0 - thr) / (v0 - v1) if v0 > v1 else 1.0  # part of the step still in the slip
            self.size += dth * s
            self.in_slip = False
            if self.valid:
                self.records.append((self.t_start, t + s * h - self.t_start, self.size, self.vmax))
            return
        if v1 > thr:
            s = (thr - v0) / (v1 - v0) if v0 < thr else 0.0
            self.in_slip = self.valid = True
            self.t_start, self.size, self.vmax = t + s * h, dth * (1.0 - s), v1

    def array(self) -> np.ndarray:
        return np.array(self.records, dtype=float).reshape(-1, 4)


class ReplicaForceSampler:
    """F_f on the angle grid next, next + dtheta, ... (at most ``points`` samples).

    A grid angle inside a step gets a draw from the exact bridge between the step's end values
    (an Ornstein-Uhlenbeck or Brownian bridge), one observation-stream normal per sample.
    """

    def __init__(self, obs: ForceSampler, model: Model, next_theta: float):
        self.model = model
        self.dtheta, self.capacity, self.confined = obs.dtheta, obs.points, obs.confined
        self.next = next_theta
        self.samples: list[float] = []

    def _var_rho(self, tau):
        m = self.model
        if self.confined:
            return m.D * (-math.expm1(-2.0 * m.a * tau)) / (2.0 * m.a), math.exp(-m.a * tau)
        return m.D * tau, 1.0

    def on_step(self, t, h, v0, v1, x0, x1, f0, f1, th0, dth, orng):
        end = th0 + dth
        th_prev, f_prev = th0, f0
        while len(self.samples) < self.capacity and self.next <= end:
            s1, r1 = self._var_rho(self.next - th_prev)  # prior from the previous point
            s2, r2 = self._var_rho(end - self.next)  # likelihood of the step's end value
            if s1 <= 0.0:
                val = f_prev
            elif s2 <= 0.0:
                val = f1
            else:
                prec = 1.0 / s1 + r2 * r2 / s2
                mean = (r1 * f_prev / s1 + r2 * f1 / s2) / prec
                val = mean + orng.standard_normal() / math.sqrt(prec)
            self.samples.append(val)
            th_prev, f_prev = self.next, val
            self.next += self.dtheta


@dataclass
class ReplicaObservers:
    """The replica observers of one run (any of them may be None)."""

    velocity: ReplicaVelocityHistogram | None = None
    slips: ReplicaSlipRecorder | None = None
    force: ReplicaForceSampler | None = None

    def on_step(self, t, h, v0, v1, x0, x1, f0, f1, th0, dth, orng):
        args = (t, h, v0, v1, x0, x1, f0, f1, th0, dth)
        if self.velocity is not None:
            self.velocity.on_step(*args)
        if self.slips is not None:
            self.slips.on_step(*args)
        if self.force is not None:
            self.force.on_step(*args, orng)


def replica_observers(problem: Problem, state: np.ndarray | None = None) -> ReplicaObservers:
    """Replica observers for the scene's velocity histogram, slips and force samples.

    Parameters
    ----------
    problem : Problem
    state : ndarray, optional
        The state at which measurement starts (as ``Observer.start``). None gives the fresh
        accumulators used during the burn-in (not in a slip, force grid starting at theta = 0).

    Returns
    -------
    ReplicaObservers
        The force sampler is omitted when the scene also has a sensor (see the module docstring).
    """
    model = Model.from_problem(problem)
    obs = problem.observers()
    out = ReplicaObservers()
    has_sensor = any(isinstance(o, SensorObserver) for o in obs)
    for o in obs:
        if isinstance(o, VelocityHistogram):
            out.velocity = ReplicaVelocityHistogram(o, model)
        elif isinstance(o, SlipRecorder):
            out.slips = ReplicaSlipRecorder(o, in_slip=state is not None and state[1] > o.threshold)
        elif isinstance(o, ForceSampler) and not has_sensor:
            out.force = ReplicaForceSampler(o, model, 0.0 if state is None else float(state[4]))
    return out


# ---------------------------------------------------------------------------------------------
# the kernels
# ---------------------------------------------------------------------------------------------


def _inertial_steps(m, t_end, rng, orng, obs, stats, t, v, x, f, th, stuck, t_rel):
    """The inertial model's steps and stick waits of :func:`replica_advance` from the state
    ``t, v, x, f, th, stuck, t_rel`` to ``t_end`` (s); returns that state at ``t_end``."""
    while t < t_end:
        if v == 0.0 and m.k * x - f < m.F0:  # stuck: theta, f frozen, x grows at V
            wait = (m.F0 + f - m.k * x) / (m.k * m.V)
            if t + wait >= t_end:  # still stuck at t_end
                dur = t_end - t
                x += m.V * dur
                stuck += dur
                t = t_end
                break
            t += wait
            stuck += wait
            x = (m.F0 + f) / m.k  # released on k x - f = F0; its first step follows now
            t_rel = t
            stats[1] += 1
        h = m.step_size(v, t, t_end, t_rel)
        half = 0.5 * v * h  # symmetric splitting: F_f at the predicted mid-angle
        fm = m.force_step(f, half, rng)
        v1, x1 = m.ros2(v, x, fm, h)
        if v1 < 0.0:
            if v == 0.0:  # at rest with k x - f >= F0 but the step would go back: wait
                v1, x1 = 0.0, x + m.V * h
                stats[3] += 1
            else:  # the plate stops inside the step: cut it there
                h, x1 = m.locate_stop(v, x, fm, h, v1)
                v1 = 0.0
                stats[2] += 1
        dth = m.V * h - (x1 - x)  # theta = V t - x exactly
        dthp = max(dth, 0.0)  # a located stop may leave dth ~ -ulp
        if dthp >= half:
            f1 = m.force_step(fm, dthp - half, rng)
        else:  # slipped less than predicted: F_f on the bridge from f to fm
            f1 = m.force_bridge(f, fm, dthp, half, rng)
        obs.on_step(t, h, v, v1, x, x1, f, f1, th, dth, orng)
        t += h
        v, x, f, th = v1, x1, f1, th + dth
        stats[0] += 1
    return t, v, x, f, th, stuck, t_rel


def _overdamped_steps(m, t_end, rng, orng, obs, stats, t, v, x, f, th):
    """The overdamped model's fixed steps of :func:`replica_advance` from ``t, v, x, f, th`` to
    ``t_end`` (s); returns that state at ``t_end``."""
    while t < t_end:
        h = min(m.dt, t_end - t)
        v1, x1, f1, dth = m.overdamped_step(v, x, f, h, rng)
        obs.on_step(t, h, v, v1, x, x1, f, f1, th, dth, orng)
        t += h
        v, x, f, th = v1, x1, f1, th + dth
        stats[0] += 1
    return t, v, x, f, th


def replica_advance(
    problem: Problem,
    state: np.ndarray,
    t_end: float,
    rng: np.random.Generator,
    orng: np.random.Generator,
    observers: ReplicaObservers | None = None,
    stats: np.ndarray | None = None,
) -> np.ndarray:
    """Advance one trajectory to ``t_end``, in place, as the compiled kernel does.

    Parameters
    ----------
    problem : Problem
        The drive to simulate (parameters, step, scene effects).
    state : ndarray
        ``[t, v, x, f, theta, stuck_time, t_release]``, modified in place.
    t_end : float
        Time to stop at, s.
    rng, orng : numpy.random.Generator
        Dynamics stream and observation stream.
    observers : ReplicaObservers, optional
        Called after every moving step.
    stats : ndarray of int64, optional
        Counters [moving steps, stick events, located stops, rest steps], incremented.

    Returns
    -------
    ndarray
        The counters.
    """
    m = Model.from_problem(problem)
    obs = observers if observers is not None else ReplicaObservers()
    stats = stats if stats is not None else np.zeros(4, dtype=np.int64)
    t, v, x, f, th, stuck, t_rel = (float(s) for s in state[:7])
    if m.inertial:
        t, v, x, f, th, stuck, t_rel = _inertial_steps(
            m, t_end, rng, orng, obs, stats, t, v, x, f, th, stuck, t_rel
        )
    else:
        t, v, x, f, th = _overdamped_steps(m, t_end, rng, orng, obs, stats, t, v, x, f, th)
    state[0], state[1], state[2], state[3], state[4] = t, v, x, f, th
    if m.inertial:
        state[5], state[6] = stuck, t_rel
    return stats


def replica_initial_state(problem: Problem, rng: np.random.Generator) -> np.ndarray:
    """At release (inertial) or at v = V (overdamped); F_f stationary (one normal if a > 0)."""
    m = Model.from_problem(problem)
    f = 0.0
    if m.D > 0 and m.a > 0:
        f = rng.normal(0.0, math.sqrt(m.D / (2 * m.a)))
    if m.inertial:
        return np.array([0.0, 0.0, (m.F0 + f) / m.k, f, 0.0, 0.0, 0.0])
    return np.array([0.0, m.V, (m.F0 + f + m.gamma * m.V) / m.k, f, 0.0, 0.0, 0.0])


@dataclass
class ReplicaTrajectory:
    """What :func:`replica_trajectory` returns (compare with ``simulate.Trajectory``).

    Attributes
    ----------
    state0, state : ndarray
        State after the burn-in and at the end.
    stats : ndarray of int64
        Counters of the measured part.
    slips : ndarray, shape (n, 4)
        (start s, duration s, size rad, peak velocity rad/s) of each complete slip.
    velocity_times : ndarray or None
        Time per velocity bin (s); ``velocity_below``, ``velocity_above``, ``moving_time`` too.
    force_samples : ndarray or None
        F_f on the angle grid (None without spectrum or with a sensor).
    """

    state0: np.ndarray
    state: np.ndarray
    stats: np.ndarray
    slips: np.ndarray
    velocity_times: np.ndarray | None = None
    velocity_below: float = 0.0
    velocity_above: float = 0.0
    moving_time: float = 0.0
    force_samples: np.ndarray | None = field(default=None, repr=False)


def replica_trajectory(problem: Problem, seed: np.random.SeedSequence | int) -> ReplicaTrajectory:
    """One trajectory exactly as :func:`stickslip.monte_carlo.simulation.run_trajectory` runs it.

    Spawns the dynamics and observation streams from ``seed`` (``seed.spawn(2)``), draws the
    initial state, burns in until ``problem.burn_in`` with fresh observers (records discarded),
    then measures ``problem.per_trajectory``. Only these two end times cut a step: how
    ``run_trajectory`` splits the run into kernel calls (record buffers, event budgets) does not
    change the trajectory.

    Parameters
    ----------
    problem : Problem
    seed : SeedSequence or int
        Note that ``SeedSequence.spawn`` counts its children: pass a fresh SeedSequence equal to
        the one given to ``run_trajectory``, not the same object after it was used.

    Returns
    -------
    ReplicaTrajectory
    """
    if not isinstance(seed, np.random.SeedSequence):
        seed = np.random.SeedSequence(seed)
    dyn_seed, obs_seed = seed.spawn(2)
    rng, orng = np.random.default_rng(dyn_seed), np.random.default_rng(obs_seed)
    state = replica_initial_state(problem, rng)
    stats = np.zeros(4, dtype=np.int64)
    replica_advance(
        problem, state, problem.burn_in, rng, orng, replica_observers(problem, None), stats
    )
    stats[:] = 0
    state0 = state.copy()
    obs = replica_observers(problem, state0)
    replica_advance(problem, state, state0[0] + problem.per_trajectory, rng, orng, obs, stats)
    out = ReplicaTrajectory(
        state0, state, stats, obs.slips.array() if obs.slips is not None else np.zeros((0, 4))
    )
    if obs.velocity is not None:
        out.velocity_times = obs.velocity.times
        out.velocity_below, out.velocity_above = obs.velocity.below, obs.velocity.above
        out.moving_time = obs.velocity.moving
    if obs.force is not None:
        out.force_samples = np.array(obs.force.samples)
    return out


__all__ = [
    "Model",
    "ReplicaForceSampler",
    "ReplicaObservers",
    "ReplicaSlipRecorder",
    "ReplicaVelocityHistogram",
    "ReplicaTrajectory",
    "replica_advance",
    "replica_initial_state",
    "replica_observers",
    "replica_trajectory",
]

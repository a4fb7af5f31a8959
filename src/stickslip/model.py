"""The model's physics written once, in numpy: the mean friction, f's spread, the noise-free slip.

The Monte Carlo compiles its own mean friction
(:class:`stickslip.monte_carlo.effects.MeanFriction`, tied to
:meth:`stickslip.monte_carlo.numpy_replica.Model.mean_friction` by
tests/monte_carlo/test_numpy_replica.py); everything else (the Fokker-Planck grids and bounds, the fits, the validation) uses these functions.  Units:
torque N m, angle rad, time s, I kg m^2, k N m/rad, gamma N m s/rad, D N^2 m^2/rad, a 1/rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DeterministicSlip",
    "deterministic_slip",
    "mean_friction",
    "mean_friction_slope",
    "sigma_f",
]


def mean_friction(v, F0: float, gamma: float, v0: float):
    """The mean friction ``F(v) = F0 + gamma (v - 2 v0 ln(1 + v/v0))`` (Eq. 2 of the paper).

    Parameters
    ----------
    v : float or ndarray
        Angular velocity (rad/s), >= 0.
    F0 : float
        Static threshold (N m).
    gamma : float
        Friction coefficient (N m s/rad).
    v0 : float
        Velocity of the friction minimum (rad/s); 0 is linear friction ``F0 + gamma v``.

    Returns
    -------
    ndarray
        F(v) in N m (a 0-d array for a scalar ``v``).
    """
    v = np.asarray(v, float)
    if v0 > 0.0:
        return F0 + gamma * (v - 2.0 * v0 * np.log1p(v / v0))
    return F0 + gamma * v


def mean_friction_slope(v, gamma: float, v0: float):
    """The slope ``dF/dv = gamma (v - v0) / (v + v0)`` of :func:`mean_friction` (N m s/rad).

    Negative below v0 (velocity weakening), ``gamma`` for linear friction (``v0 = 0``).

    Parameters
    ----------
    v : float or ndarray
        Angular velocity (rad/s), >= 0.
    gamma : float
        Friction coefficient (N m s/rad).
    v0 : float
        Velocity of the friction minimum (rad/s).

    Returns
    -------
    float or ndarray
        dF/dv in N m s/rad.
    """
    if v0 > 0.0:
        return gamma * (v - v0) / (v + v0)
    return gamma + 0.0 * np.asarray(v, float) if np.ndim(v) else gamma


def sigma_f(D: float, a: float) -> float:
    """Standard deviation ``sqrt(D / (2 a))`` of the random friction's stationary law (N m).

    f per unit slip is an Ornstein-Uhlenbeck process (relaxation rate ``a`` per rad, noise
    strength ``D``); with a = 0 it has no stationary law and the spread is infinite.

    Parameters
    ----------
    D : float
        Noise strength (N^2 m^2 / rad).
    a : float
        Confinement (1/rad), >= 0.

    Returns
    -------
    float
        sigma_f in N m (``inf`` for a = 0).
    """
    return math.sqrt(D / (2.0 * a)) if a > 0.0 else math.inf


@dataclass(frozen=True)
class DeterministicSlip:
    """One noise-free slip from release (v = 0, ``k x = F0 + f_shift``, zero acceleration).

    ``x`` is the spring stretch (rad, drive angle minus plate angle, ``dx/dt = V - v``).

    Attributes
    ----------
    duration : float
        Slip duration T (s): release to the next v = 0 (``inf`` if the plate never stops).
    size : float
        Angle slipped S (rad) over the slip (``inf`` if it never stops).
    x_min, x_max : float
        Range of the spring stretch over the slip (rad); ``x_max`` includes the release
        stretch.  For steady sliding, the range of the settled trajectory.
    x_end : float
        Spring stretch where the plate stops (rad; the last one integrated if it does not).
    v_max : float
        Largest velocity of the slip (rad/s).
    stops : bool
        True if the plate comes to rest (stick-slip), False for steady sliding.
    threshold : float
        The static threshold of the slip, ``F0 + f_shift`` (N m).
    k, V : float
        Spring constant (N m/rad) and drive (rad/s), for :attr:`stick_time`.
    """

    duration: float
    size: float
    x_min: float
    x_max: float
    x_end: float
    v_max: float
    stops: bool
    threshold: float
    k: float
    V: float

    @property
    def stick_time(self) -> float:
        """Time stuck after the slip until ``k x`` reaches the threshold again (s)."""
        if not self.stops:
            return 0.0
        return (self.threshold - self.k * self.x_end) / (self.k * self.V)

    def __getitem__(self, key: str):
        """Attribute access by name (``slip["x_max"]``), as the bounds' dictionaries."""
        return getattr(self, key)


def _integrate_slip(I, k, V, F0, gamma, v0, t0, rtol, atol):
    """The LSODA solution of :func:`deterministic_slip`'s motion from the series start at ``t0``
    (s) to the stop event v = 0 (falling), for the shifted threshold ``F0`` (N m)."""
    from scipy.integrate import solve_ivp

    x_rel = F0 / k
    t_slip = math.sqrt(I / k)

    def rhs(t, y):
        v, x = y
        return [(k * x - float(mean_friction(max(v, 0.0), F0, gamma, v0))) / I, V - v]

    y0 = [0.5 * k * V / I * t0 * t0, x_rel + V * t0]

    def stop(t, y):
        return y[0]

    stop.terminal = True
    stop.direction = -1
    t_scale = max(t_slip, gamma / k)
    return solve_ivp(
        rhs,
        (0.0, 200.0 * t_slip + 50.0 / max(k, 1e-12)),
        y0,
        events=stop,
        method="LSODA",
        max_step=t_scale / 20.0,
        rtol=rtol,
        atol=atol,
    )


def deterministic_slip(
    I: float,
    k: float,
    V: float,
    F0: float,
    gamma: float,
    v0: float,
    f_shift: float = 0.0,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-12,
) -> DeterministicSlip:
    """Integrate one noise-free slip from release to the next stop (scipy LSODA).

    The motion ``I dv/dt = k x - F(v)``, ``dx/dt = V - v`` (:func:`mean_friction`) starts at
    release, ``v = 0``, ``k x = F0 + f_shift``, with zero acceleration; it is started on the
    leading-order series ``v = k V t^2 / (2 I)`` at ``t0 = 1e-3 sqrt(I/k)`` (the exact start is
    a degenerate fixed point) and ends at the event v = 0 (falling).  The step is bounded by
    the slow time scale ``max(sqrt(I/k), gamma/k) / 20`` (as the Monte Carlo's automatic dt
    is); LSODA switches to an implicit method where the damping I/gamma is stiff (tiny I).

    Parameters
    ----------
    I : float
        Moment of inertia (kg m^2), > 0.
    k : float
        Spring constant (N m/rad), > 0.
    V : float
        Drive velocity (rad/s), > 0.
    F0, gamma, v0 : float
        Mean friction (N m, N m s/rad, rad/s), see :func:`mean_friction`.
    f_shift : float
        A frozen random friction f added to the static threshold (N m).
    rtol, atol : float
        Tolerances of the integration; the defaults are those of the Fokker-Planck bounds,
        ``rtol=1e-12, atol=1e-15`` gives the slip to ~1e-10.

    Returns
    -------
    DeterministicSlip
    """
    F0 = F0 + f_shift
    x_rel = F0 / k
    t_slip = math.sqrt(I / k)
    t0 = 1e-3 * t_slip
    sol = _integrate_slip(I, k, V, F0, gamma, v0, t0, rtol, atol)
    v, x = sol.y
    stops = bool(sol.status == 1)
    if stops:
        T = float(t0 + sol.t_events[0][0])
        x_end = float(sol.y_events[0][0][1])
        S = x_rel - x_end + V * T  # plate angle = V t - x
    else:
        T = S = math.inf
        x_end = float(x[-1])
    return DeterministicSlip(
        duration=T,
        size=S,
        x_min=float(x.min()),
        x_max=float(max(x.max(), x_rel)),
        x_end=x_end,
        v_max=float(v.max()),
        stops=stops,
        threshold=F0,
        k=k,
        V=V,
    )

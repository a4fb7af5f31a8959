"""The fit's design and its starting point: which parameters are fitted, the statistics'
velocity bins, angle grid and lags chosen once from the signal (:func:`make_design`), and the
pilot estimates of the parameters from the same pieces."""

from __future__ import annotations

import math

import numpy as np

from ..errors import SignalError
from ..model import mean_friction
from .kinematics import angle_noise, central_kinematics, inside_slips
from .signal import signal_chunks
from .statistics import FitDesign, chunk_record

__all__ = ["FIT_PARAMETERS", "UNITS", "MIN_FIT_SLIPS", "MAX_CHUNK_SECONDS", "make_design"]

#: The parameters the fit estimates, in this order.
FIT_PARAMETERS = ("F0", "gamma", "v0", "a", "D")
#: Units of the fitted parameters.
UNITS = {"F0": "N m", "gamma": "N m s/rad", "v0": "rad/s", "a": "1/rad", "D": "N^2 m^2/rad"}
#: Fewest detected slips for a fit: below this the slip quantiles' standard errors (~1/sqrt(n))
#: no longer make the Gauss-Newton steps meaningful.
MIN_FIT_SLIPS = 50
#: Longest chunk a simulated trajectory records (the sensor's buffer holds 2e6 samples).
MAX_CHUNK_SECONDS = 2000.0
#: Lags of the friction residual's correlation, in units of the pilot correlation angle 1/a.
LAG_FRACTIONS = (0.25, 0.5, 1.0, 2.0)
#: Velocity bins of the friction curve statistic (edges at these quantiles of the data's
#: in-slip velocity) and the finer bins whose means are removed for the residual.
FRICTION_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
RESIDUAL_BINS = 24


def make_design(
    signal, I, k, V, sensor: dict, F0_fixed: float, scene_values: dict | None = None
) -> tuple[FitDesign, dict]:
    """The :class:`FitDesign` of a signal and pilot estimates of the parameters from it.

    The velocity bins come from the in-slip velocities of the signal's first chunk, the angle
    grid from its advance per moving sample; the pilot a is where the residual's correlation
    falls to 1/e on a first pass, D = 2 a times its variance, F0 the median release torque,
    v0 the velocity of the friction curve's minimum and gamma a least-squares fit of Eq. (2)
    (a pilot the first chunk cannot form is taken from ``scene_values``).
    """
    from ..detection import detect_slips

    rate = signal.rate
    w = int(sensor["window"])
    low = sensor.get("velocity_threshold_low")
    thr = float(sensor["velocity_threshold"])
    low = thr / 2 if low is None else float(low)
    t, th, tq = next(signal_chunks(signal, min(MAX_CHUNK_SECONDS, signal.duration)))
    slips = detect_slips(
        t,
        th,
        window=w,
        threshold=thr,
        low_threshold=low,
        min_duration=sensor["min_duration"],
        rate=rate,
    )
    v, _ = central_kinematics(th, rate, w)
    vm = v[inside_slips(t[w:-w], slips)]
    vm = vm[vm > 0]
    if len(slips) < 5 or len(vm) < 100 * RESIDUAL_BINS:
        raise SignalError(
            f"{signal.source}: {len(slips)} slips in its first "
            f"{t[-1] - t[0]:.4g} s; the fit needs a signal that slips (at least "
            f"{MIN_FIT_SLIPS} slips in all)"
        )
    f_edges = np.quantile(vm, FRICTION_QUANTILES)
    r_edges = np.quantile(vm, np.linspace(0.01, 0.99, RESIDUAL_BINS + 1))
    advance = float(th[-1] - th[0]) / len(vm)  # angle per moving sample
    dtheta = max(advance * w / 4, 1e-6)  # a quarter of the derivative's smoothing
    base = FitDesign(
        I=I,
        k=k,
        V=V,
        rate=rate,
        window=w,
        threshold=thr,
        low_threshold=low,
        min_duration=float(sensor["min_duration"]),
        torque=signal.torque is not None,
        F0_fixed=F0_fixed,
        friction_edges=f_edges,
        residual_edges=r_edges,
        dtheta=dtheta,
        lags=(),
        max_lag=256,
    )
    rec = chunk_record(t, th, tq, base)
    corr = rec.r_sums / np.maximum(rec.r_counts, 1) / (rec.r_sums[0] / rec.r_counts[0])
    below = np.flatnonzero(corr < math.exp(-1.0))
    m_e = int(below[0]) if below.size else base.max_lag
    a0 = 1.0 / (m_e * dtheta)
    var0 = rec.r_sums[0] / rec.r_counts[0]
    lags = tuple(sorted({max(1, int(round(fr * m_e))) for fr in LAG_FRACTIONS}))
    design = FitDesign(**{**base.__dict__, "lags": lags, "max_lag": max(64, 3 * m_e)})
    F0, gamma, v0 = _pilot_friction(rec, base, f_edges, F0_fixed)
    pilot = {
        "F0": F0,
        "gamma": max(gamma, 1e-3),
        "v0": v0,
        "a": a0,
        "D": float(2 * a0 * var0),
        "angle_noise": angle_noise(th),
    }
    for name in FIT_PARAMETERS:  # a pilot the first chunk cannot form: the scene's value
        if not (np.isfinite(pilot[name]) and pilot[name] > 0):
            pilot[name] = float(scene_values[name])
    return design, pilot


def _pilot_friction(rec, base: FitDesign, f_edges, F0_fixed: float) -> tuple[float, float, float]:
    """Pilot F0 (the median release torque, N m), gamma (N m s/rad, a least-squares fit of
    Eq. (2) to the binned friction curve) and v0 (rad/s, the velocity of its minimum)."""
    from scipy.optimize import curve_fit

    F0 = float(np.median(rec.release)) if base.torque else F0_fixed
    seen = rec.friction_counts > 0
    fc = (rec.friction_sums / np.maximum(rec.friction_counts, 1))[seen]
    centres = np.sqrt(f_edges[:-1] * f_edges[1:])[seen]
    v0 = float(centres[int(np.argmin(fc))])
    try:
        (c, g, v0f), _ = curve_fit(
            mean_friction,
            centres,
            fc,
            p0=(F0, 0.1, v0),
            bounds=([-np.inf, 1e-6, 1e-6], [np.inf, np.inf, 10.0]),
        )
        gamma = float(g)
    except (RuntimeError, ValueError):
        gamma = float(np.ptp(fc) / max(np.ptp(centres), 1e-12))
    return F0, gamma, v0

"""A measured signal analysed as a Monte-Carlo run (``stickslip analyse``): what
``summary.json`` reports for one drive, derived from the sampled angle (and torque).

What is derived (:func:`analyse_signal`), with the conventions of ``summary.json``:

- the angle noise sigma_theta, from the second differences of theta (robust: the median absolute
  deviation, which the few samples of fast acceleration do not move);
- the velocity, the derivative of the ``window``-sample moving mean of theta (the one the slip
  detector uses), and its resolution sqrt(2) sigma_theta rate / window;
- slips by the sensor's hysteresis detector (:func:`stickslip.detection.detect_slips`), the stuck
  fraction as the time outside them, and P(v) over the samples inside them;
- the friction curve torque - I dv/dt binned in v (without a torque column, k (V t - theta), whose
  offset k x(0) is unknown and set to 0);
- the spectrum of the friction's fluctuation about its mean at the same velocity, along theta,
  with a Lorentzian fit D / (a^2 + q^2) (two-sided convention) whose standard errors come from
  the scatter of independent blocks of the signal.
"""

from __future__ import annotations

import numpy as np

from .kinematics import angle_noise, inside_slips, window_velocity
from .signal import MeasuredSignal, check_drive

__all__ = [
    "analyse_signal",
    "lorentzian",
    "fit_lorentzian",
    "SPECTRUM_BLOCKS",
    "FRICTION_MIN_COUNT",
]

#: Independent blocks of the angle axis whose Lorentzian fits give the standard errors.
SPECTRUM_BLOCKS = 8
#: Fewest velocity samples in a bin for its mean friction to be reported.
FRICTION_MIN_COUNT = 20
#: Fewest spectrum points of a block in the fit range: one more than the Lorentzian's two
#: parameters, so that the least squares has a residual (and a covariance).
MIN_FIT_POINTS = 3


def lorentzian(q, D, a):
    """Two-sided spectral density D / (a^2 + q^2) of an Ornstein-Uhlenbeck process along theta
    (N^2 m^2 rad for q in 1/rad, D in N^2 m^2/rad, a in 1/rad)."""
    return D / (a**2 + q**2)


def fit_lorentzian(q: np.ndarray, S: np.ndarray, p0: tuple[float, float]) -> np.ndarray:
    """(D, a) of a Lorentzian fitted to a spectrum by least squares with relative weights,
    iterated so that the weights follow the fitted curve (a periodogram's scatter is
    proportional to its mean)."""
    from scipy.optimize import curve_fit

    p = np.array(p0, dtype=float)
    for _ in range(4):
        p, _ = curve_fit(lorentzian, q, S, p0=p, sigma=lorentzian(q, *p))
    return np.abs(p)  # the law depends on a^2 only


def _signal_info(signal: MeasuredSignal, w: int, sigma: float, resolved: dict) -> dict:
    """How a signal was measured and what it resolves: the ``signal`` entry of
    :func:`analyse_signal` (``sigma`` the angle noise, rad; ``w`` the velocity window, samples)."""
    rate = signal.rate
    return {
        "source": signal.source,
        "samples": len(signal.t),
        "rate": rate,
        "duration": signal.duration,
        "torque_measured": signal.torque is not None,
        "angle_noise": sigma,
        "velocity": f"derivative of the {w}-sample moving mean of theta ({w / rate:g} s window)",
        "velocity_noise": resolved["velocity_noise"],
        "resolution": resolved,
    }


def analyse_signal(
    signal: MeasuredSignal,
    I: float,
    k: float,
    V: float,
    *,
    window: int,
    threshold: float,
    low_threshold: float | None,
    min_duration: float,
    edges: np.ndarray,
) -> dict:
    """What a run reports, from a measured signal: one ``runs`` entry of ``summary.json``.

    Parameters
    ----------
    signal : MeasuredSignal
    I, k, V : float
        Inertia (kg m^2), spring stiffness (N m/rad) and drive (rad/s) of the apparatus.
    window, threshold, low_threshold, min_duration
        The slip detector's settings (see :func:`stickslip.detection.detect_slips`): samples of
        the velocity's window, high and low velocity thresholds (rad/s), shortest slip (s).
    edges : ndarray
        Velocity-histogram edges, rad/s (those of the velocity distribution and friction curve).

    Returns
    -------
    dict
        Keys of a Monte-Carlo run's summary (``V``, ``stuck_fraction``, ``mean_velocity``,
        ``velocity_pdf``, ``slips``, ``friction_curve``, ``force_spectrum``) plus ``signal``:
        how it was measured and what that resolves.
    """
    from ..detection import detect_slips, sensor_resolution
    from ..results import slip_statistics, slips_summary

    check_drive(signal, V)
    rate = signal.rate
    w = int(window)
    sigma = angle_noise(signal.theta)
    low = threshold / 2 if low_threshold is None else low_threshold
    resolved = sensor_resolution(rate, sigma, w, threshold, low, min_duration)
    resolution = resolved["velocity_noise"]
    tc, v = window_velocity(signal, w)
    slips = detect_slips(
        signal.t,
        signal.theta,
        window=w,
        threshold=threshold,
        low_threshold=low,
        min_duration=min_duration,
        rate=rate,
    )
    inside = inside_slips(tc, slips)
    edges = np.asarray(edges, float)
    friction_curve, spectrum = _friction_and_spectrum(signal, I, k, V, w, slips, resolution, edges)
    out = {
        "V": float(V),
        "simulated_time": signal.duration,
        # time outside detected slips: at rest, or slower than the detector's low threshold
        "stuck_fraction": float(1.0 - inside.sum() / len(v)),
        "mean_velocity": signal.mean_slope,
        "trajectories": 1,
        "status": 0,
        "message": "analysed",
        "velocity_pdf": _velocity_pdf(v, inside, edges),
        "slips": dict(slips_summary(slip_statistics(slips, low)), resolution=resolved),
        "friction_curve": friction_curve,
        "signal": _signal_info(signal, w, sigma, resolved),
    }
    if spectrum is not None:
        out["force_spectrum"] = spectrum
    return out


def _velocity_pdf(v: np.ndarray, inside: np.ndarray, edges: np.ndarray) -> dict:
    """P(v) (s/rad, a fraction of all time) over the samples inside slips, as summary.json's
    ``velocity_pdf``."""
    n = len(v)
    moving = v[inside]
    counts, _ = np.histogram(moving, bins=edges)
    return {
        "edges": edges.tolist(),
        "density": (counts / (n * np.diff(edges))).tolist(),
        "mass_below": float((moving < edges[0]).sum() / n),
        "mass_above": float((moving >= edges[-1]).sum() / n),
        "convention": "density per unit v (s/rad) as a fraction of all time over the samples "
        "inside detected slips; sum(density*width) + stuck_fraction + mass "
        "outside edges = 1",
    }


def _friction_and_spectrum(signal, I, k, V, w, slips, resolution, edges):
    """The friction curve torque - I dv/dt binned in v (N m) and the spectrum of its
    fluctuation about the bin means (or None), from one Savitzky-Golay smoothing."""
    from scipy.signal import savgol_filter

    rate = signal.rate
    # one local quadratic over 2 window + 1 samples gives theta, v and dv/dt consistently
    span = 2 * w + 1
    th_s = savgol_filter(signal.theta, span, 2, mode="interp")
    v_s = savgol_filter(signal.theta, span, 2, deriv=1, delta=1.0 / rate, mode="interp")
    a_s = savgol_filter(signal.theta, span, 2, deriv=2, delta=1.0 / rate, mode="interp")
    if signal.torque is not None:
        spring = savgol_filter(signal.torque, span, 2, mode="interp")
        offset = "measured"
    else:
        spring = k * (V * (signal.t - signal.t[0]) - (th_s - th_s[0]))
        offset = "unknown: k (V t - theta) with x(t0) = 0 (give a torque column to fix it)"
    friction = spring - I * a_s
    in_slip = inside_slips(signal.t, slips) & (v_s > 3.0 * resolution)
    fv, ff = v_s[in_slip], friction[in_slip]
    b = np.searchsorted(edges, fv, side="right") - 1
    ok = (b >= 0) & (b < len(edges) - 1)
    nb = np.bincount(b[ok], minlength=len(edges) - 1)
    sums = np.bincount(b[ok], weights=ff[ok], minlength=len(edges) - 1)
    mean_friction = np.where(nb >= FRICTION_MIN_COUNT, sums / np.maximum(nb, 1), np.nan)
    friction_curve = {
        "edges": edges.tolist(),
        "mean_friction": [None if np.isnan(m) else float(m) for m in mean_friction],
        "time": (nb / rate).tolist(),
        "offset": offset,
        "derivative": f"Savitzky-Golay quadratic over {span} samples ({span / rate:g} s)",
    }
    spectrum = _fluctuation_spectrum(th_s[in_slip], ff, b, ok, mean_friction, nb, w)
    return friction_curve, spectrum


def _fluctuation_spectrum(theta, friction, b, ok, mean_friction, nb, w):
    """Spectrum along theta of the friction minus its mean at the same velocity, with a
    Lorentzian fit per block; None when the signal's slips span too short an angle."""
    from ..results import force_spectrum

    use = ok & (nb[np.where(ok, b, 0)] >= FRICTION_MIN_COUNT)
    if use.sum() < 64 * SPECTRUM_BLOCKS:
        return None
    th = np.maximum.accumulate(theta[use])  # the angle never goes back; noise may
    r = friction[use] - mean_friction[b[use]]
    # an angle step of w samples' advance: the derivatives smooth out anything finer
    dtheta = float(w * (th[-1] - th[0]) / len(th))
    grid = np.arange(th[0], th[-1], dtheta)
    if len(grid) < 64 * SPECTRUM_BLOCKS or not dtheta > 0:
        return None
    samples = np.interp(grid, th, r)
    blocks = np.array_split(samples, SPECTRUM_BLOCKS)
    q, S, segments = force_spectrum([samples], dtheta, nperseg=len(blocks[-1]) // 4)
    qmax = 0.2 * np.pi / dtheta  # below the smoothing's roll-off
    fit = (q > 0) & (q <= qmax)
    var = float(np.var(samples))
    out = {
        "q": q.tolist(),
        "density": S.tolist(),
        "segments": segments,
        "dtheta": dtheta,
        "variance": var,
        "fit_range": [float(q[fit][0]), float(qmax)],
        "convention": "two-sided along theta: D/(a^2+q^2); the friction minus its mean at "
        "the same velocity (the mean friction removed), so it is F_f less "
        "its conditional mean <F_f | v>",
    }
    fit_ = _block_lorentzians(blocks, dtheta, qmax, var)
    if fit_ is not None:
        out["lorentzian_fit"] = fit_
    return out


def _block_lorentzians(blocks, dtheta, qmax, var):
    """The mean and standard error of (D, a) over the blocks' Lorentzian fits (None below
    two fits that converge)."""
    from ..results import force_spectrum

    est = []
    for blk in blocks:
        qb, Sb, _ = force_spectrum([blk], dtheta, nperseg=len(blocks[-1]) // 4)
        sel = (qb > 0) & (qb <= qmax)
        if sel.sum() < MIN_FIT_POINTS:  # a block too short to resolve the fit range
            continue
        a0 = 2.0 * np.pi / (len(blk) * dtheta) * 10
        try:
            est.append(fit_lorentzian(qb[sel], Sb[sel], (2 * a0 * var, a0)))
        except RuntimeError:  # no convergence in this block
            continue
    if len(est) < 2:
        return None
    est = np.array(est)
    mean, err = est.mean(0), est.std(0, ddof=1) / np.sqrt(len(est))
    return {
        "D": {"value": float(mean[0]), "stderr": float(err[0])},
        "a": {"value": float(mean[1]), "stderr": float(err[1])},
        "blocks": len(est),
    }

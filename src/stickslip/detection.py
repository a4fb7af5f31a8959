"""Slip detection in a sampled angle signal, as an experiment finds slips: the velocity over a
window of samples, two thresholds and a minimum duration, the size from the angle. Compiled, so
that the simulated sensor (:class:`stickslip.monte_carlo.observers.SensorObserver`) runs the same
detector inside the kernel as :func:`detect_slips` runs on a measured signal."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .errors import SceneError
from .results import SENSOR_COLUMNS

#: Detector state (a float64 array): rate, window, high and low thresholds, min duration,
#: samples pushed, phase, the open run's start, size, peak and end, the last event (4 values),
#: the ring's next slot (samples pushed mod window + 1, kept so that no sample divides)
DET_N = 16
#: Columns of the sensor's recorded signal (t, measured theta, measured spring torque): one per
#: name of :data:`stickslip.results.SENSOR_COLUMNS`, the list the writer and the summary use.
TRACE_COLUMNS = len(SENSOR_COLUMNS)
IDLE, _ARMED, _TRIGGERED, _CENSORED = 0.0, 1.0, 2.0, 3.0


def detector_state(
    rate: float, window: int, threshold: float, low_threshold: float, min_duration: float
) -> np.ndarray:
    """A fresh detector state for :func:`detect_slips` (see :data:`DET_N`)."""
    st = np.zeros(DET_N)
    st[0], st[1], st[2], st[3], st[4] = rate, window, threshold, low_threshold, min_duration
    return st


@nb.njit(inline="always")
def detector_push(st, ring, t, theta):
    """Push one sample (time t s, measured angle theta rad); True when a slip has ended, its
    (start s, duration s, size rad, peak velocity rad/s) then in st[11:15].

    The velocity is the finite difference over ``window`` samples, (theta_k - theta_{k-w}) rate
    / w, placed at the window's centre: it is the derivative of the ``window``-sample moving
    mean of theta, so a slip's size, the sum of velocity / rate over its samples, is the rise of
    that mean and never negative. A run of samples with velocity >= the low threshold is a slip
    if it reaches the high threshold and lasts at least the minimum duration (hysteresis: noise
    around one threshold neither starts nor splits a slip). A run under way at the first
    velocity sample is skipped (its start is unknown), as is one open at the end.
    """
    # counts stay floats (exact to 2^53): a float-int conversion per sample on the chain
    # from one sample to the next took a third of a sample's time
    rate, w = st[0], st[1]
    k = st[5]
    slot = st[15]
    ring[int(slot)] = theta
    slot = slot + 1.0 if slot < w else 0.0  # the ring's w + 1 slots: now the oldest, k - w
    st[5], st[15] = k + 1.0, slot
    if k < w:
        return False
    v = (theta - ring[int(slot)]) * rate / w
    tm = t - 0.5 * w / rate  # the window's centre
    phase = st[6]
    if v >= st[3]:
        if k == w:
            st[6] = _CENSORED
            return False
        if phase == _CENSORED:
            return False
        if phase == IDLE:
            st[6], st[7], st[8], st[9] = _ARMED, tm - 0.5 / rate, 0.0, v
        st[8] += v / rate
        st[9] = max(st[9], v)
        st[10] = tm + 0.5 / rate
        if v >= st[2]:
            st[6] = _TRIGGERED
        return False
    if phase != IDLE:
        st[6] = IDLE
    if phase == _TRIGGERED and st[10] - st[7] >= st[4]:
        st[11], st[12], st[13], st[14] = st[7], st[10] - st[7], st[8], st[9]
        return True
    return False


@nb.njit
def _detect_chunk(st, ring, t, theta, i0, out):
    """Push samples i0, i0 + 1, ... until ``out`` is full or the signal ends: (next i, events)."""
    n = 0
    i = i0
    while i < len(t) and n < out.shape[0]:
        if detector_push(st, ring, t[i], theta[i]):
            out[n, 0], out[n, 1], out[n, 2], out[n, 3] = st[11], st[12], st[13], st[14]
            n += 1
        i += 1
    return i, n


def _uniform_rate(t: np.ndarray) -> float:
    dt = np.diff(t)
    step = float(np.median(dt))
    if not step > 0 or np.max(np.abs(dt - step)) > 1e-6 * step + 1e-9 * np.max(np.abs(t)):
        raise SceneError("t must be uniformly spaced and increasing (one sample per 1/rate s)", "t")
    return 1.0 / step


def detect_slips(
    t,
    theta,
    window: int = 100,
    threshold: float = 0.01,
    low_threshold: float | None = None,
    min_duration: float = 0.05,
    rate: float | None = None,
) -> np.ndarray:
    """Slips in a sampled angle signal, detected as the sensor of the ``sensor`` effect does.

    The same code runs inside the Monte-Carlo kernel, sample by sample, and on any measured
    (t, theta) array, e.g. the ``sensor_V*.csv`` files of ``stickslip run``.

    Parameters
    ----------
    t : array_like
        Sample times, s, uniformly spaced (the rate is 1 / their spacing).
    theta : array_like
        Measured angle, rad (noise included).
    window : int
        Samples spanned by the finite-difference velocity (the derivative of the
        ``window``-sample moving mean of theta).
    threshold : float
        A slip must reach this velocity, rad/s (the high threshold).
    low_threshold : float, optional
        A slip lasts while the velocity stays at or above this, rad/s (default threshold / 2).
    min_duration : float
        Shorter slips are rejected, s.
    rate : float, optional
        Sampling rate, Hz (default: 1 / the spacing of t; give it to reproduce the kernel's
        detections to the last bit).

    Returns
    -------
    ndarray, shape (n, 4)
        Start (s), duration (s), size (rad, the rise of the moving mean of theta over the slip:
        never negative) and peak velocity (rad/s) of each slip.

    Raises
    ------
    SceneError
        (a ValueError) naming the argument that is out of range.

    See Also
    --------
    sensor_resolution : what these settings can resolve.
    """
    t = np.ascontiguousarray(t, dtype=float)
    theta = np.ascontiguousarray(theta, dtype=float)
    low = threshold / 2 if low_threshold is None else low_threshold
    if t.ndim != 1 or theta.shape != t.shape:
        raise SceneError(
            f"t and theta must be 1-D of equal length (got {t.shape}, {theta.shape})", "theta"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(theta))):
        raise SceneError("t and theta must be finite (no NaN or infinity)", "theta")
    if int(window) != window or window < 1:
        raise SceneError(f"window = {window!r}: must be an integer >= 1", "window")
    if not 0 < low <= threshold:
        raise SceneError(
            f"low_threshold = {low!r}: must be > 0 and <= threshold = {threshold!r} (rad/s)",
            "low_threshold",
        )
    if not min_duration >= 0:
        raise SceneError(f"min_duration = {min_duration!r}: must be >= 0 (s)", "min_duration")
    if len(t) <= window:
        return np.zeros((0, 4))
    if rate is None:
        rate = _uniform_rate(t)
    elif not rate > 0:
        raise SceneError(f"rate = {rate!r}: must be > 0 (Hz)", "rate")
    st = detector_state(rate, int(window), threshold, low, min_duration)
    ring = np.zeros(int(window) + 1)
    out, parts, i = np.zeros((4096, 4)), [], 0
    while i < len(t):
        i, n = _detect_chunk(st, ring, t, theta, i, out)
        parts.append(out[:n].copy())
    return np.concatenate(parts)


def sensor_velocity(t, theta, window: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """The detector's velocity: (times of the window centres s, velocity rad/s)."""
    t, theta = np.asarray(t, dtype=float), np.asarray(theta, dtype=float)
    if len(t) <= window:
        return np.zeros(0), np.zeros(0)
    rate = _uniform_rate(t)
    return 0.5 * (t[window:] + t[:-window]), (theta[window:] - theta[:-window]) * rate / window


def sensor_resolution(
    rate: float,
    angle_noise: float,
    window: int,
    threshold: float,
    low_threshold: float,
    min_duration: float,
) -> dict:
    """What a sensor with these settings resolves (SI units).

    Returns
    -------
    dict
        ``time`` (s): the window, below which rests between slips merge and durations blur;
        ``size`` (rad): threshold x window, the smallest slip shorter than the window that
        reaches the threshold; ``velocity`` (rad/s): the low threshold, below which motion is
        not seen; ``velocity_noise`` (rad/s): the standard deviation of the velocity from the
        angle error alone, sqrt(2) angle_noise rate / window; ``min_duration`` (s).
    """
    span = window / rate
    return {
        "time": span,
        "size": threshold * span,
        "velocity": low_threshold,
        "velocity_noise": math.sqrt(2.0) * angle_noise / span,
        "min_duration": min_duration,
        "threshold": threshold,
        "low_threshold": low_threshold,
    }

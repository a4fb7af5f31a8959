"""What a sampled angle says about the plate's motion: its angle noise, its velocity and
acceleration by finite differences, and which samples fall inside detected slips (shared by the
signal's analysis and the fit's statistics)."""

from __future__ import annotations

import numpy as np

__all__ = ["angle_noise", "window_velocity", "central_kinematics", "inside_slips"]


def angle_noise(theta: np.ndarray) -> float:
    """Standard deviation of white angle noise, rad, from theta's second differences.

    A second difference of white noise of variance s^2 has variance 6 s^2; the median absolute
    deviation (times 1.4826 for a normal law) ignores the minority of samples where the plate
    accelerates, so the estimate holds for any signal that is mostly smooth at the sample scale.
    """
    d2 = np.diff(np.asarray(theta, float), 2)
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / np.sqrt(6.0))


def window_velocity(signal, window: int) -> tuple[np.ndarray, np.ndarray]:
    """(times s, velocity rad/s) of a :class:`~stickslip.analysis.MeasuredSignal`:
    (theta_k - theta_{k-w}) rate / w at the window's centre.

    This is the derivative of the ``window``-sample moving mean of theta, the detector's velocity.
    """
    w = int(window)
    rate = signal.rate
    v = (signal.theta[w:] - signal.theta[:-w]) * rate / w
    return signal.t[w:] - 0.5 * w / rate, v


def central_kinematics(theta: np.ndarray, rate: float, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Central velocity (theta_{i+w} - theta_{i-w}) rate / 2w (rad/s) and acceleration
    (theta_{i+w} - 2 theta_i + theta_{i-w}) (rate / w)^2 (rad/s^2) at samples w .. n-w-1
    (``rate`` in Hz, ``w`` in samples)."""
    d_plus = theta[2 * w :] - theta[w:-w]
    d_minus = theta[w:-w] - theta[: -2 * w]
    v = (d_plus + d_minus) * (rate / (2 * w))
    acc = (d_plus - d_minus) * (rate / w) ** 2
    return v, acc


def inside_slips(tc: np.ndarray, slips: np.ndarray) -> np.ndarray:
    """Which of the times ``tc`` (s) fall inside a slip [start, start + duration) of the
    detector's ``slips`` rows (start s, duration s, ...)."""
    if not len(slips):
        return np.zeros(tc.shape, bool)
    start, end = slips[:, 0], slips[:, 0] + slips[:, 1]
    j = np.searchsorted(start, tc, side="right") - 1
    return (j >= 0) & (tc < end[np.maximum(j, 0)])

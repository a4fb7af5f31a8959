"""The experiment's sensor: the angle sampled with noise, its slips found by the detector of
:mod:`stickslip.detection` as an experiment would find them."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..effects import P_K, P_V
from ...detection import (
    DET_N,
    IDLE,
    TRACE_COLUMNS,
    detector_push,
    detector_state,
    sensor_resolution,
)
from ...scene import MAX_SIGNAL_SAMPLES
from .base import Observer


class SensorObserver(Observer):
    """The experiment's sensor: theta sampled at ``rate`` with Gaussian error, and the slips of
    that signal found by :func:`detect_slips` (two thresholds on the velocity over ``window``
    samples, a minimum duration, the size from the angle).

    Within a step theta is the cubic Hermite interpolant of the step's end values and velocities.
    Keeps the first ``record`` seconds of the sampled signal (t, measured theta, measured spring
    torque k x) and the detected slips (start s, duration s, size rad, peak velocity rad/s).  The
    spring's deflection x is read with the angle's error, so the torque's is k angle_noise.
    """

    name = "sensor"

    @classmethod
    def from_settings(cls, sensor) -> "SensorObserver":
        """The sensor of a scene's ``[sensor]`` table (``scene.sensor``: rate Hz, angle noise
        rad, thresholds rad/s, window samples, record s, min duration s)."""
        return cls(
            sensor["rate"],
            sensor["angle_noise"],
            sensor["velocity_threshold"],
            sensor["window"],
            sensor["record"],
            sensor["velocity_threshold_low"],
            sensor["min_duration"],
        )

    # header: rate, noise, t0, next sample index, trace capacity, trace count, detected count,
    # detected capacity, dropped, offsets of the ring, records and trace, skip quiet sticks
    # (1/0), -, -, -; then the detector state (DET_N), the ring (window + 1), records, trace
    HEADER = 16

    #: Largest chance per sample that the angle noise alone starts a detected slip
    #: (:meth:`false_slip_probability`) for which the middle of a stick is not sampled: 1e-3
    #: false slips in 1e12 samples (30 years at 1 kHz).
    QUIET_STICK_P = 1e-15

    def __init__(
        self,
        rate,
        angle_noise,
        threshold,
        window,
        record,
        low_threshold=None,
        min_duration=0.0,
        capacity: int = 8192,
    ):
        self.rate, self.noise, self.thr = rate, angle_noise, threshold
        self.low = threshold / 2 if low_threshold is None else low_threshold
        self.min_duration = min_duration
        self.window = int(window)
        self.trace_cap = int(min(record * rate, MAX_SIGNAL_SAMPLES))
        self.capacity = capacity
        #: Skip the samples of a stick that cannot change what is detected (see make_hooks)
        self.skip_quiet_sticks = self.false_slip_probability() <= self.QUIET_STICK_P

    def false_slip_probability(self) -> float:
        """Bound on the chance that, at rest, the angle noise alone starts a slip at a given
        sample: the velocity (n_k - n_(k-w)) noise rate / w reaching the threshold, and the
        min_duration rate - 1 following (independent) velocities staying above the low one.
        0 without noise."""
        if self.noise == 0:
            return 0.0
        scale = self.window / (2.0 * self.noise * self.rate)  # 1 / (sqrt(2) sigma_v)
        high = 0.5 * math.erfc(self.thr * scale)
        low = 0.5 * math.erfc(self.low * scale)
        return high * low ** max(0, math.floor(self.min_duration * self.rate) - 1)

    def resolution(self) -> dict:
        """:func:`sensor_resolution` of this sensor."""
        return sensor_resolution(
            self.rate, self.noise, self.window, self.thr, self.low, self.min_duration
        )

    def _layout(self):
        ring = self.HEADER + DET_N
        det = ring + self.window + 1
        trace = det + 4 * self.capacity
        return ring, det, trace

    def allocate(self):
        ring, det, trace = self._layout()
        acc = np.zeros(trace + TRACE_COLUMNS * self.trace_cap)
        acc[0], acc[1], acc[4], acc[7] = self.rate, self.noise, self.trace_cap, self.capacity
        acc[9], acc[10], acc[11] = ring, det, trace
        acc[12] = 1.0 if self.skip_quiet_sticks else 0.0
        H = self.HEADER
        acc[H : H + DET_N] = detector_state(
            self.rate, self.window, self.thr, self.low, self.min_duration
        )
        return acc

    def start(self, acc, state):
        H = self.HEADER
        acc[2], acc[3] = state[0], 0.0
        acc[5] = acc[6] = acc[8] = 0.0
        acc[H : H + DET_N] = detector_state(
            self.rate, self.window, self.thr, self.low, self.min_duration
        )

    def flush(self, acc):
        ring, det, trace = self._layout()
        n = int(acc[6])
        rec = acc[det : det + 4 * n].reshape(n, 4).copy()
        acc[6] = 0
        return rec

    def trace(self, acc):
        """The recorded signal: columns t (s), measured theta (rad), measured torque k x (N m)."""
        ring, det, trace = self._layout()
        n = int(acc[5])
        return acc[trace : trace + TRACE_COLUMNS * n].reshape(n, TRACE_COLUMNS).copy()

    def make_hooks(self, slot):
        H = self.HEADER

        @nb.njit(inline="always")
        def samples(acc, t_end, t, h, th0, v0, th1, v1, x0, V, k, orng):
            """The samples due before t_end of theta over the step [t, t + h] (cubic Hermite
            in its end values and velocities; h = 0: theta = th0 throughout, a stick) and of
            the spring torque k x, x = x0 + V (ts - t) - (theta - th0) (the drive's advance less
            the plate's since the step's start; x0 the extension at t).
            Returns True if the slip buffer is full.

            The detector's views are made once per call, not per sample: a view made per
            sample costs two atomic reference counts, most of a sample's time.

            Quiet sticks (acc[12] = 1, the noise unable to fake a slip): once a stick has
            filled the ring (w + 1 samples), no slip is open and the kept signal is full, its
            samples are taken up to the last w + 1 only. At rest every sample is theta plus
            independent noise, so the ring then holds what the skipped samples would have
            left, in law; the skipped ones could only have started a slip with probability
            :meth:`false_slip_probability` each. The observation stream draws fewer values.
            """
            rate, noise, t0 = acc[0], acc[1], acc[2]
            i = acc[3]
            ts = t0 + i / rate
            if not ts < t_end:
                return False
            ring, det, trace = int(acc[9]), int(acc[10]), int(acc[11])
            w = int(acc[H + 1])
            st = acc[H : H + DET_N]
            ringv = acc[ring : ring + w + 1]
            nt, tcap = int(acc[5]), int(acc[4])
            full = False
            skip = acc[12] > 0.0 and h == 0.0
            seen = 0
            while ts < t_end:
                if skip and seen > w and nt >= tcap and st[6] == IDLE:
                    skip = False  # one jump per stick
                    last = math.ceil((t_end - t0) * rate)  # first sample due at or after t_end
                    while last > 0 and t0 + (last - 1) / rate >= t_end:
                        last -= 1
                    while t0 + last / rate < t_end:
                        last += 1
                    if last - (w + 1) > i:
                        st[5] += last - (w + 1) - i
                        i = float(last - (w + 1))
                        ts = t0 + i / rate
                        continue
                seen += 1
                theta = th0
                if h > 0.0:
                    s = (ts - t) / h
                    s2, s3 = s * s, s * s * s
                    theta = (
                        (2 * s3 - 3 * s2 + 1) * th0
                        + (s3 - 2 * s2 + s) * h * v0
                        + (-2 * s3 + 3 * s2) * th1
                        + (s3 - s2) * h * v1
                    )
                measured = theta + noise * orng.standard_normal()
                if detector_push(st, ringv, ts, measured):
                    n = int(acc[6])
                    if n < acc[7]:
                        base = det + 4 * n
                        for c in range(4):
                            acc[base + c] = st[11 + c]
                        acc[6] = n + 1
                        full = full or n + 1 >= acc[7]
                    else:  # more slips within one step or stick than the buffer holds
                        acc[8] += 1.0
                if nt < tcap:
                    xs = x0 + V * (ts - t) - (theta - th0)
                    acc[trace + TRACE_COLUMNS * nt] = ts
                    acc[trace + TRACE_COLUMNS * nt + 1] = measured
                    acc[trace + TRACE_COLUMNS * nt + 2] = k * (xs + noise * orng.standard_normal())
                    nt += 1
                i += 1.0
                ts = t0 + i / rate
            acc[3], acc[5] = i, nt
            return full

        @nb.njit
        def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
            return samples(
                accs[slot], t + h, t, h, th0, v0, th0 + dth, v1, x0, p[P_V], p[P_K], orng
            )

        @nb.njit
        def on_stick(accs, t, dur, x, f, th, p, orng):
            return samples(accs[slot], t + dur, t, 0.0, th, 0.0, th, 0.0, x, p[P_V], p[P_K], orng)

        return on_step, on_stick

"""The slips as the simulation sees them: one record per slip (start, duration, size, peak)."""

from __future__ import annotations


import numba as nb
import numpy as np

from .base import Observer, no_stick


class SlipRecorder(Observer):
    """Records each excursion: a maximal interval with v above ``threshold`` (0 = v > 0 exactly).

    Records are (start time s, duration T s, size S rad, peak velocity rad/s); the slip
    definition (re-sticks merged, micro-slips split off) is applied to them afterwards by
    :func:`stickslip.results.slip_statistics`. The velocity is
    taken linear within a step to place threshold crossings; with threshold 0 and the stick rule
    the ends are exact (the kernel locates v = 0 inside the step). A slip already under way when
    measurement starts is not recorded (its start is unknown).
    """

    name = "slips"
    HEADER = 10  # thr, in_slip, valid, t_start, S, vmax, count, capacity, -, -
    FIELDS = ("start", "duration", "size", "peak_velocity")

    def __init__(self, threshold: float, capacity: int = 8192):
        self.threshold = threshold
        self.capacity = capacity

    def allocate(self):
        acc = np.zeros(self.HEADER + 4 * self.capacity)
        acc[0], acc[7] = self.threshold, self.capacity
        return acc

    def start(self, acc, state):
        acc[1] = 1.0 if state[1] > acc[0] else 0.0
        acc[2] = 0.0

    def flush(self, acc):
        n = int(acc[6])
        rec = acc[self.HEADER : self.HEADER + 4 * n].reshape(n, 4).copy()
        acc[6] = 0
        return rec

    def make_hooks(self, slot):
        H = self.HEADER

        @nb.njit
        def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
            acc = accs[slot]
            thr = acc[0]
            if acc[1] != 0.0:
                if v1 > thr:
                    acc[4] += dth
                    acc[5] = max(acc[5], v1)
                    return False
                s = (v0 - thr) / (v0 - v1) if v0 > v1 else 1.0  # fraction of the step in the slip
                acc[4] += dth * s
                acc[1] = 0.0
                if acc[2] != 0.0:
                    n = int(acc[6])
                    base = H + 4 * n
                    acc[base] = acc[3]
                    acc[base + 1] = t + s * h - acc[3]
                    acc[base + 2] = acc[4]
                    acc[base + 3] = acc[5]
                    acc[6] = n + 1
                    return n + 1 >= acc[7]
                return False
            if v1 > thr:
                s = (thr - v0) / (v1 - v0) if v0 < thr else 0.0
                acc[1], acc[2] = 1.0, 1.0
                acc[3] = t + s * h
                acc[4] = dth * (1.0 - s)
                acc[5] = v1
            return False

        return on_step, no_stick


# ---------------------------------------------------------------------------------------------
# friction against velocity (the paper's Fig. 4a)
# ---------------------------------------------------------------------------------------------

"""Histograms accumulated in place by the compiled hooks: the velocity distribution (time spent
per log bin, exact within a step) and the friction curve."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..effects import P_I, P_K
from .base import Observer, no_stick


def log_edges(v_min: float, v_max: float, bins_per_decade: int) -> np.ndarray:
    """Logarithmic bin edges from v_min to (at least) v_max, ``bins_per_decade`` per decade."""
    n = int(math.ceil(round(math.log10(v_max / v_min) * bins_per_decade, 9)))
    return v_min * 10.0 ** (np.arange(n + 1) / bins_per_decade)


@nb.njit(inline="always")
def _bin_index(v, lmin, bpd):
    return int(math.floor((math.log10(v) - lmin) * bpd))


@nb.njit(inline="always")
def _time_to_reach(c, A, B):
    """Smallest tau >= 0 with A tau + B tau^2 = c, for c >= 0 on an increasing branch."""
    disc = A * A + 4.0 * B * c
    if disc < 0.0:
        disc = 0.0
    den = A + math.sqrt(disc)
    return 2.0 * c / den if den > 0.0 else 0.0


@nb.njit(inline="always")
def _find_bin(acc, E, nbins, v, cache_slot):
    """Index of the bin [edge_j, edge_j+1) holding v (edge_0 <= v < edge_nbins), the edges
    being the table acc[E:E + nbins + 1]: walked from the cached bin (a step's ends lie within
    a bin or two of the last step's end, so no logarithm), every decision on the table's edges."""
    j = int(acc[cache_slot + 2])
    while j < nbins - 1 and v >= acc[E + j + 1]:
        j += 1
    while j > 0 and v < acc[E + j]:
        j -= 1
    return j


@nb.njit(inline="always")
def _set_cache(acc, E, j, cache_slot):
    acc[cache_slot], acc[cache_slot + 1], acc[cache_slot + 2] = acc[E + j], acc[E + j + 1], j


@nb.njit
def _deposit_walk(
    acc, base, E, nbins, v0, v1, a0, h, quadratic, below_slot, above_slot, cache_slot
):
    """Spread time h over the bins crossed by the step's velocity path from v0 to v1.

    The path is v(tau) = v0 + a0 tau + B tau^2 through v(h) = v1 (``quadratic``: a0 the start
    acceleration; at a release a0 = 0 and v grows as tau^2, whose time density in v is
    ~ v^(-1/2), which a linear interpolation would flatten into a plateau below the first
    step's velocity), or the straight line; a quadratic that is not monotone on [0, h] (up
    to a relative 1e-9 of round-off) falls back to the line. The bins are walked along the
    edge table acc[E:E + nbins + 1]; the bin of v1 is cached for the next step.
    """
    lo, hi = min(v0, v1), max(v0, v1)
    vmin, vmax = acc[E], acc[E + nbins]
    width = hi - lo
    if width <= 1e-300 * hi or width == 0.0:  # one velocity: the whole step at lo
        if lo < vmin:
            acc[below_slot] += h
        elif lo >= vmax:
            acc[above_slot] += h
        else:
            j = _find_bin(acc, E, nbins, lo, cache_slot)
            acc[base + j] += h
            _set_cache(acc, E, j, cache_slot)
        return
    sgn = 1.0 if v1 >= v0 else -1.0
    inv_h = 1.0 / h  # one division for the path's coefficients
    A, Bs = width * inv_h, 0.0  # the line
    if quadratic:
        inv_h2 = inv_h * inv_h
        Aq = sgn * a0
        Bq = sgn * (v1 - v0 - a0 * h) * inv_h2
        tol = 1e-9 * A  # a release has a0 = 0 only up to round-off
        if Aq >= -tol and Aq + 2.0 * Bq * h >= -tol:
            A = max(Aq, 0.0)
            Bs = (width - A * h) * inv_h2  # still through v1
    # time of reaching level b along the branch, from v0 (rising) or back from v1 (falling)
    t_lo, t_hi = (0.0, h) if sgn > 0 else (h, 0.0)
    prev_v, prev_t = lo, t_lo
    if lo < vmin:
        b = min(hi, vmin)
        tb = (
            t_hi
            if b == hi
            else (_time_to_reach(b - v0, A, Bs) if sgn > 0 else _time_to_reach(v0 - b, A, Bs))
        )
        acc[below_slot] += abs(tb - prev_t)
        prev_v, prev_t = b, tb
        j = 0
    else:
        j = _find_bin(acc, E, nbins, lo, cache_slot)
    j_lo, j_hi = j, -1
    while prev_v < hi:
        if j >= nbins:
            acc[above_slot] += abs(t_hi - prev_t)
            break
        b = min(hi, acc[E + j + 1])
        if b > prev_v:
            if b == hi:
                tb = t_hi
            else:
                tb = _time_to_reach(b - v0, A, Bs) if sgn > 0 else _time_to_reach(v0 - b, A, Bs)
            acc[base + j] += abs(tb - prev_t)
            prev_v, prev_t = b, tb
            j_hi = j
        j += 1
    if sgn > 0 and j_hi >= 0 and hi < vmax:
        _set_cache(acc, E, j_hi, cache_slot)
    elif sgn < 0 and lo >= vmin:
        _set_cache(acc, E, j_lo, cache_slot)


@nb.njit
def _deposit_point(acc, base, nbins, lmin, bpd, vmin, v, h, below_slot, above_slot):
    if v < vmin:
        acc[below_slot] += h
        return
    j = _bin_index(v, lmin, bpd)
    if j >= nbins:
        acc[above_slot] += h
    else:
        acc[base + max(j, 0)] += h


class VelocityHistogram(Observer):
    """Time spent in logarithmic velocity bins while moving (s).

    Inertial kernels: within a step the velocity is the quadratic through its end values with
    the start acceleration, and the step's time is spread over the bins it crosses. Overdamped kernels sample the exact transition at fixed steps, so
    each sample counts for one step (``point=True``), which keeps the estimate unbiased.
    """

    name = "velocity_pdf"
    #: lmin, bpd, nbins, below, above, moving_time, first edge, last edge, and the last bin
    #: a step fell in (its low and high edge, its index); then nbins bins and nbins + 1 edges
    HEADER = 11

    def __init__(self, edges: np.ndarray, bins_per_decade: int, point: bool, friction=None):
        self.edges = edges
        self.bpd = bins_per_decade
        self.point = point
        self.friction = friction  # MeanFriction effect: the start acceleration of a step

    def structure(self):
        return (
            type(self).__name__,
            self.point,
            None if self.friction is None else self.friction.linear,
        )

    def allocate(self):
        n = len(self.edges) - 1
        acc = np.zeros(self.HEADER + n + n + 1)
        acc[0], acc[1], acc[2] = math.log10(self.edges[0]), self.bpd, n
        # after the bins, the table of the n + 1 edges 10**(lmin + j/bpd) that every bin
        # decision uses (a power per crossed edge cost as much as the rest of the deposit)
        table = 10.0 ** (acc[0] + np.arange(n + 1) / self.bpd)
        acc[self.HEADER + n :] = table
        acc[6], acc[7] = table[0], table[n]
        return acc

    def make_hooks(self, slot):
        H = self.HEADER
        if self.point:

            @nb.njit
            def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
                acc = accs[slot]
                _deposit_point(acc, H, int(acc[2]), acc[0], acc[1], acc[6], v1, h, 3, 4)
                acc[5] += h
                return False

        else:
            mean_friction = self.friction.make_mean_friction()

            @nb.njit
            def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
                acc = accs[slot]
                acc[5] += h
                lo, hi = min(v0, v1), max(v0, v1)
                # most steps stay in the bin of the last one (cached in acc[8:11]): one test
                if lo >= acc[8] and hi < acc[9]:
                    acc[H + int(acc[10])] += h
                    return False
                if hi < acc[6]:
                    acc[3] += h
                    return False
                if lo >= acc[7]:
                    acc[4] += h
                    return False
                # the start acceleration only for steps that leave the cached bin
                F, _, _ = mean_friction(v0, p)
                a0 = (p[P_K] * x0 - F - f0) / p[P_I]
                n = int(acc[2])
                _deposit_walk(acc, H, H + n, n, v0, v1, a0, h, True, 3, 4, 8)
                return False

        return on_step, no_stick

    @staticmethod
    def times(acc):
        """(time per bin, time below, time above, moving time), seconds."""
        n = int(acc[2])
        H = VelocityHistogram.HEADER
        return acc[H : H + n], acc[3], acc[4], acc[5]


# ---------------------------------------------------------------------------------------------
# slips
# ---------------------------------------------------------------------------------------------


class FrictionCurve(Observer):
    """Time-weighted mean of the measured friction k x - I dv/dt in logarithmic velocity bins.

    Measured from the simulated signal as an experimentalist would: per step, the spring torque
    at the mid-step extension minus inertia times the step's mean acceleration, binned by the
    mid-step velocity. Its mean is F(v) + <F_f | v>.
    """

    name = "friction_curve"
    HEADER = 4  # lmin, bpd, nbins, -

    def __init__(self, edges: np.ndarray, bins_per_decade: int):
        self.edges = edges
        self.bpd = bins_per_decade

    def allocate(self):
        n = len(self.edges) - 1
        acc = np.zeros(self.HEADER + 2 * n)
        acc[0], acc[1], acc[2] = math.log10(self.edges[0]), self.bpd, n
        return acc

    def make_hooks(self, slot):
        H = self.HEADER

        @nb.njit
        def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
            acc = accs[slot]
            vm = 0.5 * (v0 + v1)
            if vm <= 0.0:
                return False
            n = int(acc[2])
            j = _bin_index(vm, acc[0], acc[1])
            if j < 0 or j >= n:
                return False
            force = p[P_K] * 0.5 * (x0 + x1) - p[P_I] * (v1 - v0) / h
            acc[H + j] += force * h
            acc[H + n + j] += h
            return False

        return on_step, no_stick


# ---------------------------------------------------------------------------------------------
# F_f on a uniform angle grid (for its spectrum)
# ---------------------------------------------------------------------------------------------

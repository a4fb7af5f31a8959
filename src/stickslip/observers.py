"""Observers: what the scene asks to measure, compiled into the kernel only when asked for.

An observer owns a float64 accumulator array (its configuration in a header, then its sums or
records) and provides two compiled hooks, made by ``make_hooks(slot)``:

``on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng) -> bool``
    called after each moving step [t, t + h] (velocity v0 -> v1, extension x0 -> x1, force
    f0 -> f1, angle th0 -> th0 + dth);
``on_stick(accs, t, dur, x, f, th, p, orng) -> bool``
    called for each stick interval [t, t + dur] (x grows at V, theta and f are frozen).

``accs`` is the tuple of all accumulators and ``slot`` this observer's index in it. A hook returns
True when its record buffer is full: the kernel then returns so that Python can :meth:`flush` it.
``orng`` is a random stream of its own for measurement noise and bridge sampling, so observing
never changes the simulated trajectory.

Histograms (velocity, friction curve) are accumulated in place: memory does not grow with the run.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .effects import P_A, P_D, P_I, P_K, P_V
from .errors import SceneError
from .results import SENSOR_COLUMNS
from .scene import MAX_SIGNAL_SAMPLES

# ---------------------------------------------------------------------------------------------
# helpers shared by the compiled hooks
# ---------------------------------------------------------------------------------------------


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
def _deposit_walk(acc, base, E, nbins, v0, v1, a0, h, quadratic, below_slot, above_slot,
                  cache_slot):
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
        tb = t_hi if b == hi else (
            _time_to_reach(b - v0, A, Bs) if sgn > 0 else _time_to_reach(v0 - b, A, Bs))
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


@nb.njit
def _no_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
    return False


@nb.njit
def _no_stick(accs, t, dur, x, f, th, p, orng):
    return False


def _inline(hook):
    """The hook recompiled to be inlined where it is called (numba IR inlining): a hook left
    as a separate function costs ~100 ns per step and hook in the kernel's loop."""
    py = getattr(hook, "py_func", None)
    return nb.njit(inline="always")(py) if py is not None else hook


def chain_hooks(hooks: list[tuple]) -> tuple:
    """Combine a list of (on_step, on_stick) pairs into one pair, called in order."""
    step, stick = _no_step, _no_stick
    for s2, k2 in hooks:
        step, stick = _chain2(step, _inline(s2)), _chain2_stick(stick, _inline(k2))
    return step, stick


def _chain2(a, b):
    @nb.njit(inline="always")
    def step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
        ra = a(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng)
        rb = b(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng)
        return ra or rb

    return step


def _chain2_stick(a, b):
    @nb.njit(inline="always")
    def stick(accs, t, dur, x, f, th, p, orng):
        ra = a(accs, t, dur, x, f, th, p, orng)
        rb = b(accs, t, dur, x, f, th, p, orng)
        return ra or rb

    return stick


class Observer:
    """Base class: an accumulator, compiled hooks and a finaliser.

    Subclasses define :meth:`allocate` (a fresh accumulator), :meth:`make_hooks` (compiled
    hooks for a slot, structure only: configuration is read from the accumulator header),
    :meth:`start` (prepare the accumulator for the state at the start of measurement),
    :meth:`flush` (take the records out) and :meth:`combine` (merge the accumulators of all
    trajectories into a result).
    """

    name = "observer"

    def structure(self) -> tuple:
        """What the compiled hooks depend on (for the kernel cache)."""
        return (type(self).__name__,)

    def allocate(self) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def make_hooks(self, slot: int):  # pragma: no cover - interface
        raise NotImplementedError

    def start(self, acc: np.ndarray, state: np.ndarray) -> None:
        """Prepare ``acc`` for measurement starting at ``state`` (t, v, x, f, theta, ...)."""

    def flush(self, acc: np.ndarray):
        """Records taken out of a full buffer (None for observers without records)."""
        return None


# ---------------------------------------------------------------------------------------------
# velocity PDF
# ---------------------------------------------------------------------------------------------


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
        return (type(self).__name__, self.point, None if self.friction is None else self.friction.linear)

    def allocate(self):
        n = len(self.edges) - 1
        acc = np.zeros(self.HEADER + n + n + 1)
        acc[0], acc[1], acc[2] = math.log10(self.edges[0]), self.bpd, n
        # after the bins, the table of the n + 1 edges 10**(lmin + j/bpd) that every bin
        # decision uses (a power per crossed edge cost as much as the rest of the deposit)
        table = 10.0 ** (acc[0] + np.arange(n + 1) / self.bpd)
        acc[self.HEADER + n:] = table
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

        return on_step, _no_stick

    @staticmethod
    def times(acc):
        """(time per bin, time below, time above, moving time), seconds."""
        n = int(acc[2])
        H = VelocityHistogram.HEADER
        return acc[H:H + n], acc[3], acc[4], acc[5]


# ---------------------------------------------------------------------------------------------
# slips
# ---------------------------------------------------------------------------------------------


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
        rec = acc[self.HEADER: self.HEADER + 4 * n].reshape(n, 4).copy()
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

        return on_step, _no_stick


# ---------------------------------------------------------------------------------------------
# friction against velocity (the paper's Fig. 4a)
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

        return on_step, _no_stick


# ---------------------------------------------------------------------------------------------
# F_f on a uniform angle grid (for its spectrum)
# ---------------------------------------------------------------------------------------------


class ForceSampler(Observer):
    """F_f sampled on a uniform angle grid of spacing ``dtheta`` (rad), ``points`` samples.

    Within a step the force is known at both ends; the values at grid angles inside are drawn
    from the exact Ornstein-Uhlenbeck (a > 0) or Brownian (a = 0) bridge, with the observer's own
    random stream. Sampling along theta, not time, is what the Lorentzian D/(a^2 + q^2) describes.
    """

    name = "spectrum"
    HEADER = 4  # dtheta, next_theta, count, capacity

    def __init__(self, dtheta: float, points: int, confined: bool):
        self.dtheta = dtheta
        self.points = points
        self.confined = confined

    def structure(self):
        return (type(self).__name__, self.confined)

    def allocate(self):
        acc = np.zeros(self.HEADER + self.points)
        acc[0], acc[3] = self.dtheta, self.points
        return acc

    def start(self, acc, state):
        acc[1] = state[4]
        acc[2] = 0.0

    def make_hooks(self, slot):
        H = self.HEADER
        if self.confined:

            @nb.njit(inline="always")
            def var_rho(tau, p):
                a = p[P_A]
                return p[P_D] * (-math.expm1(-2.0 * a * tau)) / (2.0 * a), math.exp(-a * tau)

        else:

            @nb.njit(inline="always")
            def var_rho(tau, p):
                return p[P_D] * tau, 1.0

        @nb.njit
        def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
            acc = accs[slot]
            end = th0 + dth
            th_prev, f_prev = th0, f0
            while acc[2] < acc[3] and acc[1] <= end:
                tau1 = acc[1] - th_prev
                tau2 = end - acc[1]
                s1, r1 = var_rho(tau1, p)
                s2, r2 = var_rho(tau2, p)
                if s1 <= 0.0:
                    val = f_prev
                elif s2 <= 0.0:
                    val = f1
                else:  # Gaussian posterior of f(grid) given f_prev and f1
                    prec = 1.0 / s1 + r2 * r2 / s2
                    mean = (r1 * f_prev / s1 + r2 * f1 / s2) / prec
                    val = mean + orng.standard_normal() / math.sqrt(prec)
                acc[H + int(acc[2])] = val
                acc[2] += 1.0
                th_prev, f_prev = acc[1], val
                acc[1] += acc[0]
            return False

        return on_step, _no_stick


# ---------------------------------------------------------------------------------------------
# the sensor
# ---------------------------------------------------------------------------------------------

#: Detector state (a float64 array): rate, window, high and low thresholds, min duration,
#: samples pushed, phase, the open run's start, size, peak and end, the last event (4 values),
#: the ring's next slot (samples pushed mod window + 1, kept so that no sample divides)
DET_N = 16
#: Columns of the sensor's recorded signal (t, measured theta, measured spring torque): one per
#: name of :data:`stickslip.results.SENSOR_COLUMNS`, the list the writer and the summary use.
TRACE_COLUMNS = len(SENSOR_COLUMNS)
_IDLE, _ARMED, _TRIGGERED, _CENSORED = 0.0, 1.0, 2.0, 3.0


def detector_state(rate: float, window: int, threshold: float, low_threshold: float,
                   min_duration: float) -> np.ndarray:
    """A fresh detector state for :func:`detect_slips` (see :data:`DET_N`)."""
    st = np.zeros(DET_N)
    st[0], st[1], st[2], st[3], st[4] = rate, window, threshold, low_threshold, min_duration
    return st


@nb.njit(inline="always")
def _detector_push(st, ring, t, theta):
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
        if phase == _IDLE:
            st[6], st[7], st[8], st[9] = _ARMED, tm - 0.5 / rate, 0.0, v
        st[8] += v / rate
        st[9] = max(st[9], v)
        st[10] = tm + 0.5 / rate
        if v >= st[2]:
            st[6] = _TRIGGERED
        return False
    if phase != _IDLE:
        st[6] = _IDLE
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
        if _detector_push(st, ring, t[i], theta[i]):
            out[n, 0], out[n, 1], out[n, 2], out[n, 3] = st[11], st[12], st[13], st[14]
            n += 1
        i += 1
    return i, n


def _uniform_rate(t: np.ndarray) -> float:
    dt = np.diff(t)
    step = float(np.median(dt))
    if not step > 0 or np.max(np.abs(dt - step)) > 1e-6 * step + 1e-9 * np.max(np.abs(t)):
        raise SceneError("t must be uniformly spaced and increasing (one sample per "
                         "1/rate s)", "t")
    return 1.0 / step


def detect_slips(t, theta, window: int = 100, threshold: float = 0.01,
                 low_threshold: float | None = None, min_duration: float = 0.05,
                 rate: float | None = None) -> np.ndarray:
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
        raise SceneError(f"t and theta must be 1-D of equal length (got {t.shape}, "
                         f"{theta.shape})", "theta")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(theta))):
        raise SceneError("t and theta must be finite (no NaN or infinity)", "theta")
    if int(window) != window or window < 1:
        raise SceneError(f"window = {window!r}: must be an integer >= 1", "window")
    if not 0 < low <= threshold:
        raise SceneError(f"low_threshold = {low!r}: must be > 0 and <= threshold = "
                         f"{threshold!r} (rad/s)", "low_threshold")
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


def sensor_resolution(rate: float, angle_noise: float, window: int, threshold: float,
                      low_threshold: float, min_duration: float) -> dict:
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
    return {"time": span, "size": threshold * span, "velocity": low_threshold,
            "velocity_noise": math.sqrt(2.0) * angle_noise / span, "min_duration": min_duration,
            "threshold": threshold, "low_threshold": low_threshold}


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
    # header: rate, noise, t0, next sample index, trace capacity, trace count, detected count,
    # detected capacity, dropped, offsets of the ring, records and trace, skip quiet sticks
    # (1/0), -, -, -; then the detector state (DET_N), the ring (window + 1), records, trace
    HEADER = 16

    #: Largest chance per sample that the angle noise alone starts a detected slip
    #: (:meth:`false_slip_probability`) for which the middle of a stick is not sampled: 1e-3
    #: false slips in 1e12 samples (30 years at 1 kHz).
    QUIET_STICK_P = 1e-15

    def __init__(self, rate, angle_noise, threshold, window, record, low_threshold=None,
                 min_duration=0.0, capacity: int = 8192):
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
        return sensor_resolution(self.rate, self.noise, self.window, self.thr, self.low,
                                 self.min_duration)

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
        acc[H:H + DET_N] = detector_state(self.rate, self.window, self.thr, self.low,
                                          self.min_duration)
        return acc

    def start(self, acc, state):
        H = self.HEADER
        acc[2], acc[3] = state[0], 0.0
        acc[5] = acc[6] = acc[8] = 0.0
        acc[H:H + DET_N] = detector_state(self.rate, self.window, self.thr, self.low,
                                          self.min_duration)

    def flush(self, acc):
        ring, det, trace = self._layout()
        n = int(acc[6])
        rec = acc[det: det + 4 * n].reshape(n, 4).copy()
        acc[6] = 0
        return rec

    def trace(self, acc):
        """The recorded signal: columns t (s), measured theta (rad), measured torque k x (N m)."""
        ring, det, trace = self._layout()
        n = int(acc[5])
        return acc[trace: trace + TRACE_COLUMNS * n].reshape(n, TRACE_COLUMNS).copy()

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
            st = acc[H:H + DET_N]
            ringv = acc[ring:ring + w + 1]
            nt, tcap = int(acc[5]), int(acc[4])
            full = False
            skip = acc[12] > 0.0 and h == 0.0
            seen = 0
            while ts < t_end:
                if skip and seen > w and nt >= tcap and st[6] == _IDLE:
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
                    theta = ((2 * s3 - 3 * s2 + 1) * th0 + (s3 - 2 * s2 + s) * h * v0
                             + (-2 * s3 + 3 * s2) * th1 + (s3 - s2) * h * v1)
                measured = theta + noise * orng.standard_normal()
                if _detector_push(st, ringv, ts, measured):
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
            return samples(accs[slot], t + h, t, h, th0, v0, th0 + dth, v1, x0, p[P_V], p[P_K],
                           orng)

        @nb.njit
        def on_stick(accs, t, dur, x, f, th, p, orng):
            return samples(accs[slot], t + dur, t, 0.0, th, 0.0, th, 0.0, x, p[P_V], p[P_K],
                           orng)

        return on_step, on_stick


__all__ = [
    "Observer", "VelocityHistogram", "SlipRecorder", "FrictionCurve", "ForceSampler",
    "SensorObserver", "chain_hooks", "detect_slips", "log_edges", "sensor_resolution",
    "sensor_velocity", "P_V",
]

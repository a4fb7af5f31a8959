"""Fit the model to a measured signal: F0, gamma, v0, a and D from a sampled plate angle (and
spring torque), by a minimum-distance fit of summary statistics of simulated sensor signals.

Why not fit the pieces one by one: the measured friction curve is F(v) + <F_f | v>, not F(v)
(the plate slips where the random friction is low), and the fluctuation spectrum is that of F_f
less its conditional mean, smoothed by the derivatives; both are biased estimators of the
parameters.  Here the same statistics are computed, by the same code, on the signal and on
signals the sensor model writes from simulations, and the parameters are those whose simulated
statistics match the measured ones (indirect inference, with common random numbers: a fixed
``SeedSequence`` for every parameter set).

The statistics (:func:`statistics`), per unit of signal so that any length compares:

- slips (the sensor's detector, :func:`stickslip.detection.detect_slips`): their rate, the
  quantiles of ln duration and ln size;
- the spring torque at each slip's start (the release torque, F0 + F_f there) and end, its
  quantiles (only with a measured torque: from theta alone k x, and so F0, is known only up to
  the initial extension, and F0 is then held at the scene's value);
- the stuck fraction and the quantiles of ln v over the samples inside slips;
- the friction curve torque - I dv/dt averaged in bins of v;
- the friction less its mean at the same velocity, along theta: its ln variance and its
  correlation at four lags (what a and D set).

The fit is Gauss-Newton on ln(parameters) with forward-difference Jacobians, weighted by the
statistics' standard errors; the uncertainties are the sandwich (J'WJ)^-1 J'W S W J (J'WJ)^-1
with S the statistics' covariance for the signal's length, from batch means over the simulated
chunks at the estimate, times (1 + signal length / simulated length) for the simulation's own
noise, with the variance the finite-difference Jacobian's simulation noise adds to the step
J'W z in its middle (:data:`ERROR_METHODS`; the coverage that chose it: docs/measured_data.md).
Each parameter is flagged ``determined`` or not, with the reason (:func:`_determined`).
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .errors import SignalError
from .model import mean_friction

__all__ = ["FIT_PARAMETERS", "FitDesign", "ChunkRecord", "chunk_record", "statistics",
           "fit_signal", "synthetic_signal", "signal_chunks", "MIN_FIT_SLIPS"]

#: The parameters the fit estimates, in this order.
FIT_PARAMETERS = ("F0", "gamma", "v0", "a", "D")
#: Units of the fitted parameters.
UNITS = {"F0": "N m", "gamma": "N m s/rad", "v0": "rad/s", "a": "1/rad", "D": "N^2 m^2/rad"}
#: Forward-difference steps in ln(parameter): large enough that a step moves the statistics
#: by more than the simulation's noise (at 0.1 the noise was 0.7-1.9 of J'WJ's diagonal for a
#: and gamma at 8000 simulated s), small against the curvature; F0 only shifts the torque
#: (the common random numbers then give the same trajectory), so its step can be small.
LOG_STEPS = {"F0": 0.02, "gamma": 0.25, "v0": 0.25, "a": 0.25, "D": 0.25}
#: Fewest detected slips for a fit: below this the slip quantiles' standard errors (~1/sqrt(n))
#: no longer make the Gauss-Newton steps meaningful.
MIN_FIT_SLIPS = 50
#: Quantile levels of the slip and velocity statistics.
LEVELS = (0.1, 0.25, 0.5, 0.75, 0.9)
TORQUE_LEVELS = (0.1, 0.5, 0.9)
#: Lags of the friction residual's correlation, in units of the pilot correlation angle 1/a.
LAG_FRACTIONS = (0.25, 0.5, 1.0, 2.0)
#: Velocity bins of the friction curve statistic (edges at these quantiles of the data's
#: in-slip velocity) and the finer bins whose means are removed for the residual.
FRICTION_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
RESIDUAL_BINS = 24
#: ln v histogram of the in-slip velocities (quantiles interpolate it).
LNV_BINS = np.linspace(math.log(1e-4), math.log(1e2), 1201)
#: Gauss-Newton iterations of the pilot stage (a quarter of the simulated time each).
PILOT_ITERATIONS = 4
#: Longest chunk a simulated trajectory records (the sensor's buffer holds 2e6 samples).
MAX_CHUNK_SECONDS = 2000.0


@dataclass(frozen=True)
class FitDesign:
    """What fixes the statistics, chosen once from the signal and then kept for every
    simulation (so that data and model are measured alike).

    Attributes
    ----------
    I, k, V : float
        Inertia kg m^2, stiffness N m/rad, drive rad/s.
    rate : float
        Sampling rate, Hz.
    window, threshold, low_threshold, min_duration
        The slip detector's settings (samples, rad/s, rad/s, s).
    torque : bool
        Whether the torque is measured (else k (V t - theta) with the offset set so that the
        chunk's median release torque is ``F0_fixed``).
    F0_fixed : float
        F0 (N m) held when the torque is not measured.
    friction_edges : ndarray
        Velocity edges (rad/s) of the friction curve statistic.
    residual_edges : ndarray
        Finer velocity edges (rad/s) whose bin means are removed from the friction.
    dtheta : float
        Angle grid step (rad) of the residual's correlation.
    lags : tuple of int
        Lags of the correlation statistic, in grid steps.
    max_lag : int
        Longest lag accumulated (grid steps), for the figure.
    """

    I: float
    k: float
    V: float
    rate: float
    window: int
    threshold: float
    low_threshold: float
    min_duration: float
    torque: bool
    F0_fixed: float
    friction_edges: np.ndarray = field(repr=False)
    residual_edges: np.ndarray = field(repr=False)
    dtheta: float = 0.0
    lags: tuple = ()
    max_lag: int = 64


@dataclass
class ChunkRecord:
    """Additive raw quantities of one chunk of signal (pooled by concatenation or sums)."""

    seconds: float
    samples: int
    durations: np.ndarray
    sizes: np.ndarray
    release: np.ndarray
    restick: np.ndarray
    moving_samples: int
    lnv_counts: np.ndarray
    friction_sums: np.ndarray
    friction_counts: np.ndarray
    r_sums: np.ndarray  # sum of r_i r_{i+m}, m = 0..max_lag
    r_counts: np.ndarray
    fine_sums: np.ndarray  # friction sums and counts in the residual's velocity bins
    fine_counts: np.ndarray


def signal_chunks(signal, seconds: float):
    """(t, theta, torque) slices of a :class:`~stickslip.measured.MeasuredSignal` of about
    ``seconds`` each (a last piece shorter than half of it joins the one before)."""
    n = len(signal.t)
    m = max(int(round(seconds * signal.rate)), 1)
    bounds = list(range(0, n, m)) + [n]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] < m // 2:
        del bounds[-2]
    for i0, i1 in zip(bounds[:-1], bounds[1:]):
        yield (signal.t[i0:i1], signal.theta[i0:i1],
               None if signal.torque is None else signal.torque[i0:i1])


def _kinematics(t, theta, rate, w):
    """Central velocity (theta_{i+w} - theta_{i-w}) rate / 2w and acceleration
    (theta_{i+w} - 2 theta_i + theta_{i-w}) (rate / w)^2 at samples w .. n-w-1."""
    d_plus = theta[2 * w:] - theta[w:-w]
    d_minus = theta[w:-w] - theta[:-2 * w]
    v = (d_plus + d_minus) * (rate / (2 * w))
    acc = (d_plus - d_minus) * (rate / w) ** 2
    return v, acc


def chunk_record(t, theta, torque, design: FitDesign) -> ChunkRecord:
    """The raw quantities of one chunk of signal (see the module docstring)."""
    from .measured import _inside
    from .detection import detect_slips

    d = design
    w = d.window
    theta = np.asarray(theta, float)
    slips = detect_slips(t, theta, window=w, threshold=d.threshold,
                         low_threshold=d.low_threshold, min_duration=d.min_duration, rate=d.rate)
    start = np.clip(np.searchsorted(t, slips[:, 0]), 0, len(t) - 1)
    end = np.clip(np.searchsorted(t, slips[:, 0] + slips[:, 1]), 0, len(t) - 1)
    if d.torque:
        spring = np.asarray(torque, float)
    else:
        spring = d.k * (d.V * (t - t[0]) - (theta - theta[0]))
        if len(start):
            spring = spring + (d.F0_fixed - np.median(spring[start]))
    v, acc = _kinematics(t, theta, d.rate, w)
    tc = t[w:-w]
    inside = _inside(tc, slips)
    vm = v[inside]
    lnv_counts = np.histogram(np.log(np.maximum(vm, 1e-300)), bins=LNV_BINS)[0]
    friction = spring[w:-w] - d.I * acc
    nf = len(d.friction_edges) - 1
    fb = np.searchsorted(d.friction_edges, vm, side="right") - 1
    ok = (fb >= 0) & (fb < nf)
    fm = friction[inside]
    friction_sums = np.bincount(fb[ok], weights=fm[ok], minlength=nf)
    friction_counts = np.bincount(fb[ok], minlength=nf).astype(float)
    # the friction less its mean at the same velocity, on a uniform grid along theta
    nr = len(d.residual_edges) - 1
    rb = np.searchsorted(d.residual_edges, vm, side="right") - 1
    rok = (rb >= 0) & (rb < nr) & (vm > 0)
    r_sums = np.zeros(d.max_lag + 1)
    r_counts = np.zeros(d.max_lag + 1)
    cnt = np.bincount(rb[rok], minlength=nr).astype(float)
    fsum = np.bincount(rb[rok], weights=fm[rok], minlength=nr)
    if rok.sum() > 2 * d.max_lag:
        mean = fsum / np.maximum(cnt, 1)
        r = fm[rok] - mean[rb[rok]]
        th = np.maximum.accumulate(theta[w:-w][inside][rok])
        grid = np.arange(th[0], th[-1], d.dtheta)
        if len(grid) > 2 * d.max_lag:
            rg = np.interp(grid, th, r)
            for m in range(d.max_lag + 1):
                r_sums[m] = rg[:len(rg) - m] @ rg[m:]
                r_counts[m] = len(rg) - m
    return ChunkRecord(
        seconds=float(len(t) / d.rate), samples=len(t), durations=slips[:, 1].copy(),
        sizes=slips[:, 2].copy(), release=spring[start].copy(), restick=spring[end].copy(),
        moving_samples=int(inside.sum()), lnv_counts=lnv_counts,
        friction_sums=friction_sums, friction_counts=friction_counts, r_sums=r_sums,
        r_counts=r_counts, fine_sums=fsum, fine_counts=cnt)


def _pool(records: list[ChunkRecord]) -> ChunkRecord:
    cat = lambda name: np.concatenate([getattr(r, name) for r in records])  # noqa: E731
    add = lambda name: np.sum([getattr(r, name) for r in records], axis=0)  # noqa: E731
    return ChunkRecord(
        seconds=sum(r.seconds for r in records), samples=sum(r.samples for r in records),
        durations=cat("durations"), sizes=cat("sizes"), release=cat("release"),
        restick=cat("restick"), moving_samples=sum(r.moving_samples for r in records),
        lnv_counts=add("lnv_counts"), friction_sums=add("friction_sums"),
        friction_counts=add("friction_counts"), r_sums=add("r_sums"), r_counts=add("r_counts"),
        fine_sums=add("fine_sums"), fine_counts=add("fine_counts"))


def _hist_quantiles(counts, levels):
    """Quantiles of ln v from its histogram on :data:`LNV_BINS` (linear within a bin)."""
    c = np.concatenate([[0.0], np.cumsum(counts, dtype=float)])
    if c[-1] <= 0:
        return np.full(len(levels), np.nan)
    return np.interp(np.asarray(levels) * c[-1], c, LNV_BINS)


def statistic_names(design: FitDesign) -> list[str]:
    """Names of the entries of :func:`statistics`, in order."""
    names = ["ln slip rate"]
    names += [f"ln duration q{q:g}" for q in LEVELS]
    names += [f"ln size q{q:g}" for q in LEVELS]
    if design.torque:
        names += [f"release torque q{q:g}" for q in TORQUE_LEVELS]
        names += [f"re-stick torque q{q:g}" for q in TORQUE_LEVELS]
    names += ["stuck fraction"] + [f"ln v q{q:g}" for q in LEVELS]
    e = design.friction_edges
    names += [f"friction v in [{e[i]:.3g}, {e[i + 1]:.3g})" for i in range(len(e) - 1)]
    names += ["ln residual variance"]
    names += [f"residual correlation at {m * design.dtheta:.3g} rad" for m in design.lags]
    return names


def statistics(records: list[ChunkRecord], design: FitDesign) -> np.ndarray:
    """The summary statistics of chunks of signal (names: :func:`statistic_names`)."""
    p = _pool(records)
    s = [math.log(max(len(p.durations), 0.5) / p.seconds)]
    with np.errstate(divide="ignore"):
        s += list(np.quantile(np.log(p.durations), LEVELS)) if len(p.durations) else \
            [np.nan] * len(LEVELS)
        s += list(np.quantile(np.log(np.maximum(p.sizes, 1e-300)), LEVELS)) if len(p.sizes) \
            else [np.nan] * len(LEVELS)
    if design.torque:
        for x in (p.release, p.restick):
            s += list(np.quantile(x, TORQUE_LEVELS)) if len(x) else [np.nan] * 3
    s.append(1.0 - p.moving_samples / max(p.samples - 2 * design.window * len(records), 1))
    s += list(_hist_quantiles(p.lnv_counts, LEVELS))
    with np.errstate(invalid="ignore", divide="ignore"):
        s += list(p.friction_sums / p.friction_counts)
        c0 = p.r_sums[0] / p.r_counts[0]
        s.append(math.log(c0) if c0 > 0 else np.nan)
        s += [p.r_sums[m] / p.r_counts[m] / c0 for m in design.lags]
    return np.asarray(s, float)


#: Fewest slips in a batch of chunks whose statistics give the covariance (batch means: a
#: quantile is not smooth enough for the delete-one jackknife, which underestimated the scatter
#: of the low duration and size quantiles by a factor ~2 on 16 repeated 1000 s signals).
BATCH_MIN_SLIPS = 25
#: Fewest batches the simulation at the estimate is given, so that its covariance has more
#: degrees of freedom than there are parameters several times over.
MIN_BATCHES = 16


def batches(records: list[ChunkRecord]) -> list[list[ChunkRecord]]:
    """Consecutive chunks grouped so that each group has at least :data:`BATCH_MIN_SLIPS`
    slips (the last short group joins the one before)."""
    out, cur, n = [], [], 0
    for r in records:
        cur.append(r)
        n += len(r.durations)
        if n >= BATCH_MIN_SLIPS:
            out.append(cur)
            cur, n = [], 0
    if cur:
        if out:
            out[-1].extend(cur)
        else:
            out.append(cur)
    return out


def _batch_bounds(records: list[ChunkRecord]) -> list[tuple[int, int]]:
    bounds, i = [], 0
    for b in batches(records):
        bounds.append((i, i + len(b)))
        i += len(b)
    return bounds


def _difference_deviations(jac: list, design: FitDesign) -> np.ndarray:
    """Batch deviations of the paired differences statistics(jac[j]) - statistics(jac[0]),
    j = 1 .. len(jac) - 1, over batches of the base evaluation's chunks: shape
    (len(jac) - 1, batches, statistics); their covariance over batches / batches is that of
    the pooled difference."""
    bounds = _batch_bounds(jac[0])
    per = np.array([[statistics(recs[i0:i1], design) for i0, i1 in bounds] for recs in jac])
    diff = np.nan_to_num(per[1:] - per[0][None])  # a statistic a batch lacks: no deviation
    return diff - diff.mean(axis=1, keepdims=True)


def batch_covariance(records: list[ChunkRecord], design: FitDesign) -> np.ndarray:
    """Covariance of :func:`statistics` of all ``records`` pooled, by batch means: the
    covariance of the statistics of :func:`batches` divided by their number (a statistic a
    batch cannot form is left out of its entries)."""
    per = np.array([statistics(b, design) for b in batches(records)])
    if len(per) < 2:
        return np.full((per.shape[1], per.shape[1]), np.nan)
    ok = np.isfinite(per)
    mean = np.where(ok, per, 0.0).sum(0) / np.maximum(ok.sum(0), 1)
    dev = np.where(ok, per - mean, 0.0)  # a statistic a batch lacks: no deviation
    return dev.T @ dev / ((len(per) - 1) * len(per))


# ---------------------------------------------------------------------------------------------
# the design, the pilot estimates
# ---------------------------------------------------------------------------------------------

def make_design(signal, I, k, V, sensor: dict, F0_fixed: float,
                scene_values: dict | None = None) -> tuple[FitDesign, dict]:
    """The :class:`FitDesign` of a signal and pilot estimates of the parameters from it.

    The velocity bins come from the in-slip velocities of the signal's first chunk, the angle
    grid from its advance per moving sample; the pilot a is where the residual's correlation
    falls to 1/e on a first pass, D = 2 a times its variance, F0 the median release torque,
    v0 the velocity of the friction curve's minimum and gamma a least-squares fit of Eq. (2)
    (a pilot the first chunk cannot form is taken from ``scene_values``).
    """
    from scipy.optimize import curve_fit

    from .measured import angle_noise
    from .detection import detect_slips

    rate = signal.rate
    w = int(sensor["window"])
    low = sensor.get("velocity_threshold_low")
    thr = float(sensor["velocity_threshold"])
    low = thr / 2 if low is None else float(low)
    t, th, tq = next(signal_chunks(signal, min(MAX_CHUNK_SECONDS, signal.duration)))
    slips = detect_slips(t, th, window=w, threshold=thr, low_threshold=low,
                         min_duration=sensor["min_duration"], rate=rate)
    from .measured import _inside

    v, _ = _kinematics(t, th, rate, w)
    vm = v[_inside(t[w:-w], slips)]
    vm = vm[vm > 0]
    if len(slips) < 5 or len(vm) < 100 * RESIDUAL_BINS:
        raise SignalError(f"{signal.source}: {len(slips)} slips in its first "
                          f"{t[-1] - t[0]:.4g} s; the fit needs a signal that slips (at least "
                          f"{MIN_FIT_SLIPS} slips in all)")
    f_edges = np.quantile(vm, FRICTION_QUANTILES)
    r_edges = np.quantile(vm, np.linspace(0.01, 0.99, RESIDUAL_BINS + 1))
    advance = float(th[-1] - th[0]) / len(vm)  # angle per moving sample
    dtheta = max(advance * w / 4, 1e-6)  # a quarter of the derivative's smoothing
    base = FitDesign(I=I, k=k, V=V, rate=rate, window=w, threshold=thr, low_threshold=low,
                     min_duration=float(sensor["min_duration"]), torque=signal.torque is not None,
                     F0_fixed=F0_fixed, friction_edges=f_edges, residual_edges=r_edges,
                     dtheta=dtheta, lags=(), max_lag=256)
    rec = chunk_record(t, th, tq, base)
    corr = rec.r_sums / np.maximum(rec.r_counts, 1) / (rec.r_sums[0] / rec.r_counts[0])
    below = np.flatnonzero(corr < math.exp(-1.0))
    m_e = int(below[0]) if below.size else base.max_lag
    a0 = 1.0 / (m_e * dtheta)
    var0 = rec.r_sums[0] / rec.r_counts[0]
    lags = tuple(sorted({max(1, int(round(fr * m_e))) for fr in LAG_FRACTIONS}))
    design = FitDesign(**{**base.__dict__, "lags": lags, "max_lag": max(64, 3 * m_e)})
    F0 = float(np.median(rec.release)) if base.torque else F0_fixed
    seen = rec.friction_counts > 0
    fc = (rec.friction_sums / np.maximum(rec.friction_counts, 1))[seen]
    centres = np.sqrt(f_edges[:-1] * f_edges[1:])[seen]
    v0 = float(centres[int(np.argmin(fc))])
    try:
        (c, g, v0f), _ = curve_fit(mean_friction, centres, fc, p0=(F0, 0.1, v0),
                                   bounds=([-np.inf, 1e-6, 1e-6], [np.inf, np.inf, 10.0]))
        gamma = float(g)
    except (RuntimeError, ValueError):
        gamma = float(np.ptp(fc) / max(np.ptp(centres), 1e-12))
    pilot = {"F0": F0, "gamma": max(gamma, 1e-3), "v0": v0, "a": a0,
             "D": float(2 * a0 * var0), "angle_noise": angle_noise(th)}
    for name in FIT_PARAMETERS:  # a pilot the first chunk cannot form: the scene's value
        if not (np.isfinite(pilot[name]) and pilot[name] > 0):
            pilot[name] = float(scene_values[name])
    return design, pilot


# ---------------------------------------------------------------------------------------------
# simulated signals
# ---------------------------------------------------------------------------------------------

def _sensor_scene(scene, values: dict, sensor: dict, seconds: float, chunks: int, seed: int,
                  burn_in: float | None = None):
    """The scene simulating ``chunks`` trajectories of ``seconds`` each (after ``burn_in`` s,
    default the scene's) at the parameters ``values``, every one recorded by the sensor with
    the measured signal's settings."""
    from .scene import load_scene

    data = scene.to_dict()
    effects = list(data.get("effects", []))
    if "sensor" not in effects:
        effects.append("sensor")
    data["effects"] = effects
    data["observe"] = []
    over = {**{k: float(v) for k, v in values.items()}, "duration": seconds * chunks,
            "trajectories": int(chunks), "seed": int(seed), "sensor.record": float(seconds)}
    if burn_in is not None:
        over["burn_in"] = float(burn_in)
    over.update({f"sensor.{k}": v for k, v in sensor.items() if v is not None})
    return load_scene(data, over)


def simulate_records(scene, V: float, values: dict, sensor: dict, seconds: float, chunks: int,
                     seed: int, design: FitDesign | None, threads: int = 1, keep=None,
                     burn_in: float | None = None):
    """Simulate ``chunks`` sensor signals of ``seconds`` each (trajectories of one
    ``SeedSequence(seed)``: the same random numbers for any ``values``) and return their
    :class:`ChunkRecord` (``design`` given) or, with ``keep``, pass each (t, theta, torque)
    trace to ``keep(index, trace)`` in index order."""
    from .monte_carlo.kernels import make_kernel
    from .monte_carlo.observers import SensorObserver
    from .monte_carlo.simulation import Problem, compile_kernel, run_trajectory

    sc = _sensor_scene(scene, values, sensor, seconds, chunks, seed, burn_in)
    problem = Problem.from_scene(sc, V, 0)
    sn = sc.sensor
    observers = [SensorObserver(sn["rate"], sn["angle_noise"], sn["velocity_threshold"],
                                sn["window"], sn["record"], sn["velocity_threshold_low"],
                                sn["min_duration"])]
    kernel = make_kernel(sc, observers)
    compile_kernel(problem, observers, kernel)
    seeds = np.random.SeedSequence(int(seed)).spawn(int(chunks))

    def one(i):
        traj = run_trajectory(problem, observers, seeds[i], kernel=kernel)
        trace = observers[0].trace(traj.accs[0])
        if keep is not None:
            return trace
        return chunk_record(trace[:, 0], trace[:, 1], trace[:, 2], design)

    out = []
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        # in batches of ``threads`` chunks, so that at most that many traces are held at once
        for b0 in range(0, chunks, max(1, threads)):
            batch = range(b0, min(chunks, b0 + max(1, threads)))
            for i, res in zip(batch, pool.map(one, batch)):
                if keep is not None:
                    keep(i, res)
                else:
                    out.append(res)
    return None if keep is not None else out


def synthetic_signal(scene, V: float, seconds: float, seed: int, chunk: float = MAX_CHUNK_SECONDS,
                     sensor: dict | None = None, threads: int = 1, path=None):
    """A measured signal the sensor model writes: independent stationary pieces of ``chunk``
    seconds joined end to end (t continued, theta shifted to continue), as a
    :class:`~stickslip.measured.MeasuredSignal` with columns t, theta, torque.

    Each piece is a trajectory burnt in as ``stickslip run`` burns one in; the joins are where
    the detector's state restarts, which the fit's chunking also does.  With ``path`` (a new
    ``.npy`` file) the samples are written there piece by piece, (n, 3) columns t, theta,
    torque, and the signal returned is read back memory-mapped: a 1e5 s signal at 1 kHz is
    2.4 GB, held on disk rather than in memory.
    """
    from .measured import MeasuredSignal, read_signal

    n = max(1, int(math.ceil(seconds / chunk)))
    piece = seconds / n
    values = {k: scene.parameters[k] for k in FIT_PARAMETERS}
    sensor = {} if sensor is None else sensor
    rate = float(scene.sensor["rate"] if "rate" not in sensor else sensor["rate"])
    m = int(round(piece * rate))  # samples per piece (the sensor samples at t0 + i / rate)
    state = {"th_off": 0.0}
    out = None
    if path is not None:
        out = np.lib.format.open_memmap(path, mode="w+", dtype=float, shape=(n * m, 3))
    else:
        out = np.empty((n * m, 3))

    def keep(i, tr):
        tr = tr[:m]
        if len(tr) != m:
            raise RuntimeError(f"piece {i}: {len(tr)} samples, expected {m}")
        rows = out[i * m:(i + 1) * m]
        rows[:, 0] = (i * m + np.arange(m)) / rate
        rows[:, 1] = tr[:, 1] - tr[0, 1] + state["th_off"]
        rows[:, 2] = tr[:, 2]
        state["th_off"] = rows[-1, 1] + V / rate

    simulate_records(scene, V, values, sensor, piece, n, seed, None, threads, keep=keep)
    source = f"synthetic ({scene.name}, V = {V:g}, seed {seed})"
    if path is not None:
        out.flush()
        del out
        return read_signal(path)
    return MeasuredSignal.from_arrays(out[:, 0], out[:, 1], out[:, 2], source=source)


# ---------------------------------------------------------------------------------------------
# the fit
# ---------------------------------------------------------------------------------------------

def default_sim_ratio(duration: float) -> float:
    """Simulated seconds per second of signal: 4e4 simulated s per evaluation, between 1/4 and
    8 times the signal (the simulation's noise adds 1/ratio to the estimates' variance, so a
    long signal's estimates are up to sqrt(5) less precise than they could be: the price of a
    fit in minutes)."""
    return float(np.clip(4e4 / duration, 0.25, 8.0))


#: The standard-error formulas the fit computes (``fit.json`` "errors"), by name.
ERROR_METHODS = {
    "sandwich": "(J'WJ)^-1 J'W S W J (J'WJ)^-1, S the batch-means covariance of the simulated "
                "statistics at the estimate scaled to the signal's length, times "
                "(1 + signal s / simulated s) for the simulation's own noise",
    "sandwich+jacobian": "the sandwich with the finite-difference Jacobian's simulation noise "
                         "added to its middle: J'W S W J + E[dJ'W z z'W dJ], the expectation "
                         "over the residual z (covariance W S W) of the paired differences' "
                         "batch-means covariance",
    "sandwich+jacobian_observed": "as sandwich+jacobian with the observed last residual z in "
                                  "place of its expectation",
    "sandwich+jacobian_debiased": "as sandwich+jacobian with the noise's expected share "
                                  "removed from J'WJ (kept as it is when that would leave it "
                                  "not positive definite)",
}
#: The formula whose errors ``fit.json`` states (chosen by the coverage, docs/measured_data.md).
ERROR_METHOD = "sandwich+jacobian"
#: A parameter whose stated relative error exceeds this is reported as not determined.
UNDETERMINED_RELATIVE_ERROR = 0.5


def _error_variants(Jw, cov_sw, dw, c, z) -> dict:
    """Covariances of the ln(parameters) by each of :data:`ERROR_METHODS`, and the weighted
    Jacobian's singular values and weakest direction.

    ``Jw`` (statistics, parameters) is the weighted Jacobian, ``cov_sw`` the weighted
    covariance of the residual z = W (data - model), ``dw`` (parameters, batches,
    statistics) the weighted batch deviations of the finite differences / step, ``c`` their
    batch-means factor (the covariance of a pooled difference is c sum over batches).
    """
    A = Jw.T @ Jw
    Ainv = np.linalg.pinv(A)
    M = Jw.T @ cov_sw @ Jw
    noise_A = c * np.einsum("ibk,jbk->ij", dw, dw)
    n_exp = c * np.einsum("ibk,kl,jbl->ij", dw, cov_sw, dw)
    y = np.einsum("ibk,k->ib", dw, z)
    n_obs = c * (y @ y.T)
    Ac = A - noise_A
    Acinv = np.linalg.inv(Ac) if np.all(np.linalg.eigvalsh(Ac) > 0) else Ainv
    cov = {"sandwich": Ainv @ M @ Ainv,
           "sandwich+jacobian": Ainv @ (M + n_exp) @ Ainv,
           "sandwich+jacobian_observed": Ainv @ (M + n_obs) @ Ainv,
           "sandwich+jacobian_debiased": Acinv @ (M + n_exp) @ Acinv}
    _, sv, vt = np.linalg.svd(Jw, full_matrices=False)
    return {"covariances": cov, "singular_values": sv.tolist(), "weakest": vt[-1].tolist()}


def _determined(fitted, su, noise_share, Jw) -> dict:
    """Per fitted parameter: ``determined`` (bool) and, when not, ``why`` — a stated relative
    error above :data:`UNDETERMINED_RELATIVE_ERROR`, a response of the statistics within the
    simulation's noise (finite differences' noise share of J'WJ >= 1), or a large share of the
    weighted Jacobian's weakest singular direction when that direction is known to worse than
    the same 50 % (1 / singular value in ln units)."""
    _, sv, vt = np.linalg.svd(Jw, full_matrices=False)
    weak = 1.0 / sv[-1] if sv[-1] > 0 else math.inf
    out = {}
    for j, p in enumerate(fitted):
        why = []
        if su[j] > UNDETERMINED_RELATIVE_ERROR:
            why.append(f"stated relative error {su[j]:.1%} > "
                       f"{UNDETERMINED_RELATIVE_ERROR:.0%}")
        if noise_share[j] >= 1.0:
            why.append(f"the statistics' response to {p} is within the simulation's noise "
                       f"(noise share of J'WJ {noise_share[j]:.2f})")
        if weak > UNDETERMINED_RELATIVE_ERROR and abs(vt[-1, j]) > 0.5:
            why.append(f"{p} is {abs(vt[-1, j]):.0%} of the weighted Jacobian's weakest "
                       f"direction, known only to {weak:.2f} in ln units")
        out[p] = {"determined": not why} | ({"why": "; ".join(why)} if why else {})
    return out


def fit_signal(signal, scene, *, I: float, k: float, V: float, sensor: dict,
               seed: int = 2006, sim_ratio: float | None = None, threads: int | None = None,
               max_iterations: int = 3, pilot_iterations: int | None = None,
               progress: bool = False) -> dict:
    """Fit F0, gamma, v0, a and D to a measured signal (see the module docstring).

    Parameters
    ----------
    signal : MeasuredSignal
        The sampled plate angle (and spring torque: without it F0 is held at the scene's).
    scene : Scene
        Gives the model's effects and the value of F0 when it is held; the other parameters'
        values in it are not used.
    I, k, V : float
        Inertia kg m^2, stiffness N m/rad, drive rad/s.
    sensor : dict
        The slip detector's settings (``window``, ``velocity_threshold``,
        ``velocity_threshold_low``, ``min_duration``).
    seed : int
        Seed of the simulations' ``SeedSequence`` (common random numbers).
    sim_ratio : float, optional
        Simulated seconds per second of signal (default :func:`default_sim_ratio`).
    threads : int, optional
        Worker threads for the simulations (default: all cores); the result does not depend on it.
    max_iterations : int
        Gauss-Newton iterations on the full simulated time, each 1 + (fitted parameters)
        simulations (up to 3 more when a step must be shortened); they follow up to
        ``pilot_iterations`` (default :data:`PILOT_ITERATIONS`) on a quarter of it.
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    dict
        The content of ``fit.json``; the key ``"_figure"`` holds what the figure needs (the
        data's and the fitted model's pooled records), removed before writing.
    """
    from .measured import check_drive

    cpu0, wall0 = time.process_time(), time.perf_counter()
    check_drive(signal, V)
    threads = threads or os.cpu_count() or 1
    F0_fixed = float(scene.parameters["F0"])
    design, pilot = make_design(signal, I, k, V, sensor, F0_fixed,
                                {p: scene.parameters[p] for p in FIT_PARAMETERS})
    chunk = min(MAX_CHUNK_SECONDS, signal.duration / 8)
    data_records = [chunk_record(t, th, tq, design) for t, th, tq in signal_chunks(signal, chunk)]
    n_slips = sum(len(r.durations) for r in data_records)
    if n_slips < MIN_FIT_SLIPS:
        raise SignalError(f"{signal.source}: {n_slips} slips detected; the fit needs at least "
                          f"{MIN_FIT_SLIPS} (a longer signal, or a drive with more slips)")
    s_data = statistics(data_records, design)
    names = statistic_names(design)
    cov_data = batch_covariance(data_records, design)
    fitted = [p for p in FIT_PARAMETERS if design.torque or p != "F0"]
    ratio = default_sim_ratio(signal.duration) if sim_ratio is None else float(sim_ratio)
    # at least MIN_BATCHES batches of BATCH_MIN_SLIPS slips, for the covariance
    per_chunk = n_slips * chunk / signal.duration
    sim_chunks = max(8, int(round(ratio * signal.duration / chunk)),
                     int(math.ceil(MIN_BATCHES * BATCH_MIN_SLIPS / max(per_chunk, 1e-9))))
    sim_seconds = sim_chunks * chunk
    sensor_sim = {"rate": signal.rate, "angle_noise": pilot["angle_noise"],
                  "window": design.window, "velocity_threshold": design.threshold,
                  "velocity_threshold_low": design.low_threshold,
                  "min_duration": design.min_duration}
    # the simulated chunks start at a release: burn in over about five slip cycles
    burn_in = float(min(chunk / 2, max(0.02 * chunk, 5 * signal.duration / n_slips)))
    u = np.array([math.log(pilot[p]) for p in fitted])
    lo, hi = u - math.log(20.0), u + math.log(20.0)  # a box about the pilot, for safety
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=(max_iterations + PILOT_ITERATIONS) * (len(fitted) + 1) + 3,
                   unit="simulation",
                   leave=False, dynamic_ncols=True, file=None, disable=None,
                   desc=f"fit ({sim_seconds:.3g} simulated s each)")
    evaluations = []

    def simulate_at(uu, chunks):
        values = {p: (math.exp(uu[fitted.index(p)]) if p in fitted else F0_fixed)
                  for p in FIT_PARAMETERS}
        recs = simulate_records(scene, V, values, sensor_sim, chunk, chunks, seed, design,
                                threads, burn_in=burn_in)
        evaluations.append(values)
        if bar is not None:
            bar.update(1)
        return recs, statistics(recs, design)

    # weights: the data's own standard errors (batch means over its chunks)
    sd = np.sqrt(np.maximum(np.diag(cov_data), 0))
    good = np.isfinite(s_data) & (sd > 0)
    wgt = np.where(good, 1.0 / np.where(good, sd, 1.0), 0.0)

    def objective(s):
        z = np.where(good, (s_data - s) * wgt, 0.0)
        # a statistic the simulation cannot form (no slips, say) counts as far off
        z = np.where(np.isfinite(z), z, 1e3)
        return float(np.sum(z ** 2)), z

    def weighted(J):
        Jw = np.where(good[:, None], J * wgt[:, None], 0.0)
        return np.where(np.isfinite(Jw), Jw, 0.0)

    history = []

    def jacobian(u, recs, s_now, chunks):
        """Forward differences, with the chunk records of each (for their noise)."""
        J = np.zeros((len(s_data), len(fitted)))
        jac = [recs]
        for j, p in enumerate(fitted):
            uj = u.copy()
            uj[j] += LOG_STEPS[p]
            recs_j, s_j = simulate_at(uj, chunks)
            J[:, j] = (s_j - s_now) / LOG_STEPS[p]
            jac.append(recs_j)
        return J, jac

    def gauss_newton(u, chunks, iterations, stage):
        recs, s_now = simulate_at(u, chunks)
        obj, z = objective(s_now)
        history.append({"stage": stage, "parameters": dict(zip(fitted, np.exp(u).tolist())),
                        "objective": obj})
        J, converged, jac = None, False, None
        for _ in range(iterations):
            J, jac = jacobian(u, recs, s_now, chunks)
            Jw = weighted(J)
            A = Jw.T @ Jw
            step = np.linalg.solve(A + 1e-6 * np.diag(np.diag(A)) + 1e-12 * np.eye(len(fitted)),
                                   Jw.T @ z)
            step = step * min(1.0, 0.7 / max(np.max(np.abs(step)), 1e-300))  # at most x2
            accepted = False
            for _ in range(3):
                u_new = np.clip(u + step, lo, hi)
                recs_new, s_new = simulate_at(u_new, chunks)
                obj_new, z_new = objective(s_new)
                if obj_new <= obj:
                    accepted = True
                    break
                step = step / 2
            if not accepted:
                converged = True  # no step lowers the distance: at its minimum within the noise
                break
            u, recs, s_now, obj, z = u_new, recs_new, s_new, obj_new, z_new
            history.append({"stage": stage, "parameters": dict(zip(fitted, np.exp(u).tolist())),
                            "objective": obj})
            # a step within 0.2 of the data's standard errors: further steps are noise
            if np.all(np.abs(step) <= 0.2 / np.sqrt(np.maximum(np.diag(A), 1e-300))):
                converged = True
                break
        return u, recs, s_now, J, converged, jac

    # a cheap pilot stage on a quarter of the simulated time, then the full one from there,
    # weighted by the pilot simulation's standard errors (batch means over more chunks than
    # the signal has is the steadier estimate)
    pilot_chunks = max(8, sim_chunks // 4)
    pilot_iterations = PILOT_ITERATIONS if pilot_iterations is None else int(pilot_iterations)
    if pilot_chunks < sim_chunks and pilot_iterations > 0:
        u, recs_p = gauss_newton(u, pilot_chunks, pilot_iterations, "pilot")[:2]
        sd_p = np.sqrt(np.maximum(np.diag(batch_covariance(recs_p, design)), 0)
                       * (pilot_chunks * chunk / signal.duration))
        ok = good & (sd_p > 0)
        wgt[:] = np.where(ok, 1.0 / np.where(ok, sd_p, 1.0), 0.0)
    u, recs, s_now, J, converged, jac = gauss_newton(u, sim_chunks, max_iterations, "full")
    if J is None:  # no iteration asked for: the Jacobian at the start, for the errors
        J, jac = jacobian(u, recs, s_now, sim_chunks)
    if bar is not None:
        bar.close()

    # uncertainties: the sandwich with the statistics' covariance for the signal's length
    cov_sim = batch_covariance(recs, design) * (sim_seconds / signal.duration)
    cov_s = cov_sim * (1.0 + signal.duration / sim_seconds)
    Jw = weighted(J)
    A = Jw.T @ Jw
    Ainv = np.linalg.pinv(A)
    Ww = np.where(good, wgt, 0.0)
    cov_sw = np.nan_to_num(cov_s * np.outer(Ww, Ww))
    # the Jacobian's own simulation noise, by batch means of the paired differences over the
    # chunks (covariance of the pooled weighted differences / step, per statistic pair)
    dev = _difference_deviations(jac, design)  # (columns, batches, statistics)
    c = 1.0 / (dev.shape[1] * max(dev.shape[1] - 1, 1))
    steps = np.array([LOG_STEPS[p] for p in fitted])
    dw = np.nan_to_num(dev * Ww[None, None, :]) / steps[:, None, None]
    noise_A = c * np.einsum("ibk,jbk->ij", dw, dw)
    z_last = objective(s_now)[1]
    errors = _error_variants(Jw, cov_sw, dw, c, z_last)
    cov_u = errors["covariances"][ERROR_METHOD]
    su = np.sqrt(np.maximum(np.diag(cov_u), 0))
    # the estimate: one Gauss-Newton step from the last point, taken whatever the simulated
    # distance there says (the step-halving test compares two noisy simulations, and stopping
    # where it refuses leaves the estimate short of the linearised minimum)
    final_step = np.clip(Ainv @ (Jw.T @ z_last), -0.7, 0.7)
    u_last = u
    u = np.clip(u + final_step, lo, hi)
    recs, s_now = simulate_at(u, sim_chunks)  # the fitted model's statistics and figure
    history.append({"stage": "final step", "parameters": dict(zip(fitted, np.exp(u).tolist())),
                    "objective": objective(s_now)[0]})
    theta_hat = np.exp(u)
    noise_share = np.diag(noise_A) / np.where(np.diag(A) > 0, np.diag(A), 1.0)
    determined = _determined(fitted, su, noise_share, Jw)
    params = {}
    for p in FIT_PARAMETERS:
        if p in fitted:
            j = fitted.index(p)
            params[p] = {"value": float(theta_hat[j]), "stderr": float(theta_hat[j] * su[j]),
                         "unit": UNITS[p], "pilot": float(pilot[p]), "fixed": False,
                         **determined[p]}
        else:
            params[p] = {"value": F0_fixed, "stderr": None, "unit": UNITS[p], "fixed": True,
                         "determined": False,
                         "why": "no torque column: from theta alone the spring extension, and "
                                "so F0, is known only up to the initial extension; held at the "
                                "scene's value"}
    su_safe = np.where(su > 0, su, 1.0)
    corr = cov_u / np.outer(su_safe, su_safe)
    sd_total = np.sqrt(np.maximum(np.diag(cov_s), 0))
    zfin = np.where(good & (sd_total > 0), (s_data - s_now) / np.where(sd_total > 0, sd_total, 1),
                    np.nan)
    chi2 = float(np.nansum(zfin**2))
    dof = int(np.sum(np.isfinite(zfin))) - len(fitted)
    out = {
        "parameters": params,
        "method": ("minimum distance (indirect inference): Gauss-Newton on ln(parameters) "
                   "matching summary statistics of the signal (slip rate and duration/size "
                   "quantiles, release and re-stick torque quantiles, stuck fraction, ln v "
                   "quantiles, binned friction curve, the friction residual's variance and "
                   "correlation along theta) to those of sensor-model simulations with common "
                   "random numbers (a fixed SeedSequence), weighted by batch-means "
                   "standard errors; stderr: " + ERROR_METHODS[ERROR_METHOD]),
        "goodness_of_fit": {
            "chi2_diagonal": chi2, "statistics_used": int(np.sum(np.isfinite(zfin))),
            "dof": dof, "max_abs_z": float(np.nanmax(np.abs(zfin))),
            "note": "chi2_diagonal sums the squared z of each statistic alone; the statistics "
                    "are correlated, so it is a guide (about dof when the model fits), not a "
                    "chi-square test",
            "statistics": [{"name": n, "data": float(a), "model": float(b), "z": float(c)}
                           for n, a, b, c in zip(names, s_data, s_now, zfin)],
        },
        "correlation": {"parameters": fitted, "matrix": corr.tolist()},
        "errors": {"method": ERROR_METHOD, "description": ERROR_METHODS[ERROR_METHOD],
                   "ln_stderr": {m: dict(zip(fitted, np.sqrt(np.maximum(np.diag(cv), 0))
                                             .tolist()))
                                 for m, cv in errors["covariances"].items()},
                   "jacobian_singular_values": errors["singular_values"],
                   "weakest_direction": dict(zip(fitted, errors["weakest"])),
                   "note": "ln_stderr: the standard error of ln(parameter) by each formula "
                           "(stderr in 'parameters' is the one of 'method' times the value); "
                           "singular values of the weighted Jacobian d z / d ln(parameter)"},
        "jacobian_noise": {
            "fraction_of_information": noise_share.tolist(),
            "note": "share of each diagonal of J'WJ that is the finite differences' simulation "
                    "noise (large shares make the errors optimistic)"},
        "converged": bool(converged),
        "final_step": dict(zip(fitted, (u - u_last).tolist())),
        "iterations": history,
        "simulation": {"seconds_per_evaluation": sim_seconds, "chunk_seconds": chunk,
                       "burn_in": burn_in,
                       "chunks": sim_chunks, "seed": int(seed), "evaluations": len(evaluations),
                       "sensor": sensor_sim},
        "signal": {"source": signal.source, "duration": signal.duration, "rate": signal.rate,
                   "samples": len(signal.t), "slips": n_slips,
                   "torque_measured": design.torque, "angle_noise": pilot["angle_noise"],
                   "chunks": len(data_records)},
        "apparatus": {"I": I, "k": k, "V": V},
        "cpu_time": time.process_time() - cpu0,
        "wall_time": time.perf_counter() - wall0,
        "_figure": {"data": _pool(data_records), "model": _pool(recs), "design": design},
    }
    return out


# ---------------------------------------------------------------------------------------------
# the figure
# ---------------------------------------------------------------------------------------------

def residual_spectrum(rec: ChunkRecord, dtheta: float) -> tuple[np.ndarray, np.ndarray]:
    """(q 1/rad, two-sided density N^2 m^2 rad) of the friction residual along theta: the
    Blackman-Tukey estimate from its correlation up to the accumulated lag (Bartlett window)."""
    c = rec.r_sums / np.maximum(rec.r_counts, 1)
    m = np.arange(len(c))
    cw = c * (1 - m / len(c))
    q = np.linspace(0.0, np.pi / dtheta / 4, 200)[1:]
    S = dtheta * (cw[0] + 2 * np.cos(np.outer(q, m[1:] * dtheta)) @ cw[1:])
    return q, S


def plot_fit(figure: dict, path) -> None:
    """Data against the fitted model, side by side: P(v), P(T), P(S), the friction curve and
    the friction residual's spectrum along theta."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data, model, design = figure["data"], figure["model"], figure["design"]
    fig, axes = plt.subplots(1, 5, figsize=(22, 4.2))
    for rec, style, label in ((data, "k.", "signal"), (model, "C1-", "fitted model")):
        # P(v) per unit v, as a fraction of all time, over 10 merged ln v bins
        c = rec.lnv_counts.reshape(-1, 10).sum(1)
        e = np.exp(LNV_BINS[::10])
        dens = c / (rec.samples * np.diff(e))
        keep = dens > 0
        axes[0].loglog(np.sqrt(e[:-1] * e[1:])[keep], dens[keep], style, label=label)
        for ax, vals in ((axes[1], rec.durations), (axes[2], rec.sizes)):
            vals = vals[vals > 0]
            if len(vals) < 2:
                continue
            edges = np.geomspace(vals.min(), vals.max(), 25)
            h, _ = np.histogram(vals, edges, density=True)
            ok = h > 0
            ax.loglog(np.sqrt(edges[:-1] * edges[1:])[ok], h[ok], style, label=label)
        cen = np.sqrt(design.residual_edges[:-1] * design.residual_edges[1:])
        ok = rec.fine_counts > 20
        axes[3].semilogx(cen[ok], rec.fine_sums[ok] / rec.fine_counts[ok], style, label=label)
        q, S = residual_spectrum(rec, design.dtheta)
        ok = S > 0
        axes[4].loglog(q[ok], S[ok], style, label=label)
    titles = [("v (rad/s)", "P(v) (s/rad, of all time)", "velocity in slips"),
              ("T (s)", "P(T) (1/s)", "slip duration"), ("S (rad)", "P(S) (1/rad)", "slip size"),
              ("v (rad/s)", "torque - I dv/dt (N m)", "friction curve"),
              ("q (1/rad)", "S(q) (N^2 m^2 rad, two-sided)",
               "friction less its mean at v, along theta")]
    for ax, (xl, yl, t) in zip(axes, titles):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(t, fontsize=10)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

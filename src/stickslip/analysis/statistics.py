"""The summary statistics the fit matches: what fixes them (:class:`FitDesign`), the raw
additive quantities of one chunk of signal (:class:`ChunkRecord`, :func:`chunk_record`), the
statistics of pooled chunks (:func:`statistics`) and their covariance by batch means
(:func:`batch_covariance`).  The same code measures the signal and the simulated signals.

The statistics, per unit of signal so that any length compares:

- slips (the sensor's detector, :func:`stickslip.detection.detect_slips`): their rate, the
  quantiles of ln duration and ln size;
- the spring torque at each slip's start (the release torque, F0 + F_f there) and end, its
  quantiles (only with a measured torque: from theta alone k x, and so F0, is known only up to
  the initial extension, and F0 is then held at the scene's value);
- the stuck fraction and the quantiles of ln v over the samples inside slips;
- the friction curve torque - I dv/dt averaged in bins of v;
- the friction less its mean at the same velocity, along theta: its ln variance and its
  correlation at four lags (what a and D set).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .kinematics import central_kinematics, inside_slips

__all__ = [
    "FitDesign",
    "ChunkRecord",
    "chunk_record",
    "pool",
    "statistic_names",
    "statistics",
    "batches",
    "batch_covariance",
    "difference_deviations",
]

#: Quantile levels of the slip and velocity statistics.
LEVELS = (0.1, 0.25, 0.5, 0.75, 0.9)
#: Quantile levels of the release and re-stick torques.
TORQUE_LEVELS = (0.1, 0.5, 0.9)
#: ln v histogram of the in-slip velocities (quantiles interpolate it).
LNV_BINS = np.linspace(math.log(1e-4), math.log(1e2), 1201)
#: Fewest slips in a batch of chunks whose statistics give the covariance (batch means: a
#: quantile is not smooth enough for the delete-one jackknife; docs/measured_data.md).
BATCH_MIN_SLIPS = 25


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
    """Additive raw quantities of one chunk of signal (pooled by concatenation or sums):
    its length (s, samples), the slips' durations (s) and sizes (rad), the spring torque at
    their starts and ends (N m), the moving samples and their ln v histogram, the friction
    sums and counts in the design's velocity bins (N m), and the friction residual's lagged
    products (N^2 m^2)."""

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


def chunk_record(t, theta, torque, design: FitDesign) -> ChunkRecord:
    """The raw quantities of one chunk of signal (see the module docstring)."""
    from ..detection import detect_slips

    d = design
    w = d.window
    theta = np.asarray(theta, float)
    slips = detect_slips(
        t,
        theta,
        window=w,
        threshold=d.threshold,
        low_threshold=d.low_threshold,
        min_duration=d.min_duration,
        rate=d.rate,
    )
    start = np.clip(np.searchsorted(t, slips[:, 0]), 0, len(t) - 1)
    end = np.clip(np.searchsorted(t, slips[:, 0] + slips[:, 1]), 0, len(t) - 1)
    if d.torque:
        spring = np.asarray(torque, float)
    else:
        spring = d.k * (d.V * (t - t[0]) - (theta - theta[0]))
        if len(start):
            spring = spring + (d.F0_fixed - np.median(spring[start]))
    v, acc = central_kinematics(theta, d.rate, w)
    tc = t[w:-w]
    inside = inside_slips(tc, slips)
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
                r_sums[m] = rg[: len(rg) - m] @ rg[m:]
                r_counts[m] = len(rg) - m
    return ChunkRecord(
        seconds=float(len(t) / d.rate),
        samples=len(t),
        durations=slips[:, 1].copy(),
        sizes=slips[:, 2].copy(),
        release=spring[start].copy(),
        restick=spring[end].copy(),
        moving_samples=int(inside.sum()),
        lnv_counts=lnv_counts,
        friction_sums=friction_sums,
        friction_counts=friction_counts,
        r_sums=r_sums,
        r_counts=r_counts,
        fine_sums=fsum,
        fine_counts=cnt,
    )


def pool(records: list[ChunkRecord]) -> ChunkRecord:
    """One record of all ``records``, as if their chunks were one signal."""
    cat = lambda name: np.concatenate([getattr(r, name) for r in records])  # noqa: E731
    add = lambda name: np.sum([getattr(r, name) for r in records], axis=0)  # noqa: E731
    return ChunkRecord(
        seconds=sum(r.seconds for r in records),
        samples=sum(r.samples for r in records),
        durations=cat("durations"),
        sizes=cat("sizes"),
        release=cat("release"),
        restick=cat("restick"),
        moving_samples=sum(r.moving_samples for r in records),
        lnv_counts=add("lnv_counts"),
        friction_sums=add("friction_sums"),
        friction_counts=add("friction_counts"),
        r_sums=add("r_sums"),
        r_counts=add("r_counts"),
        fine_sums=add("fine_sums"),
        fine_counts=add("fine_counts"),
    )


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
    p = pool(records)
    s = [math.log(max(len(p.durations), 0.5) / p.seconds)]
    with np.errstate(divide="ignore"):
        s += (
            list(np.quantile(np.log(p.durations), LEVELS))
            if len(p.durations)
            else [np.nan] * len(LEVELS)
        )
        s += (
            list(np.quantile(np.log(np.maximum(p.sizes, 1e-300)), LEVELS))
            if len(p.sizes)
            else [np.nan] * len(LEVELS)
        )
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


def difference_deviations(jac: list, design: FitDesign) -> np.ndarray:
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

"""The runs of either kernel (ours and the plain fixed-step loop), kept per trajectory for the
scatter, and their paired comparison: the metrics, the errors and the fitted orders; also
the runs :mod:`validation.benchmarks.peers` and :mod:`validation.studies.step_limits` reuse."""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from stickslip.monte_carlo.fixed_step import make_fixed_step_kernel
from stickslip.monte_carlo.observers import VelocityHistogram, log_edges
from stickslip.monte_carlo.simulation import (
    Problem,
    Trajectory,
    combine,
    compile_kernel,
    run_trajectory,
)
from stickslip.scene import load_scene
from validation import REPORT_DIR

PRESET = "couette-2006"
EFFECTS = "inertia,friction,brownian,confinement,stick"
OBSERVE = "velocity_pdf,slips"
THREADS = 2
DT_FACTORS = (4.0, 2.0, 1.0, 0.5, 0.25)
#: slips smaller than this (rad) are below the experiment's angle resolution (1e-4 rad)
S_RESOLVED = 1e-4
TARGET = 0.01  # the 1 % accuracy target
REPORT = REPORT_DIR / "bench_monte_carlo.json"


def scene_for(V, duration, **run):
    over = {"V": V, "duration": duration, "effects": EFFECTS, "observe": OBSERVE}
    over.update(run)
    return load_scene(PRESET, over)


def _run_fixed(kernel, problem, observers, seed) -> Trajectory:
    """``simulate.run_trajectory`` with the baseline kernel: same seeds, burn-in and flushing."""
    return run_trajectory(problem, observers, seed, kernel=kernel)


def compile_fixed(problem, observers) -> float:
    return compile_kernel(problem, observers, make_fixed_step_kernel(problem.scene, observers))


def run(kind, V, dt, duration, trajectories, seed=2006):
    """Run ``trajectories`` trajectories with ``kind`` in ("ours", "plain"); returns a dict of
    the combined result and per-trajectory metrics."""
    scene = scene_for(V, duration, dt=dt, trajectories=trajectories, seed=seed)
    problem = Problem.from_scene(scene, V, 0)
    observers = problem.observers()
    if kind == "ours":
        compile_kernel(problem, observers)
        one_ = lambda s: run_trajectory(problem, observers, s)  # noqa: E731
    else:
        compile_fixed(problem, observers)
        kernel = make_fixed_step_kernel(scene, observers)
        one_ = lambda s: _run_fixed(kernel, problem, observers, s)  # noqa: E731

    def one(s):  # thread CPU time: insensitive to other processes on the machine
        c0 = time.thread_time()
        tr = one_(s)
        return tr, time.thread_time() - c0

    seeds = np.random.SeedSequence(seed, spawn_key=(0,)).spawn(trajectories)
    start = time.perf_counter()
    with ThreadPoolExecutor(max_workers=THREADS) as pool:
        out = list(pool.map(one, seeds))
    wall = time.perf_counter() - start
    trajs = [tr for tr, _ in out]
    res = combine(problem, observers, trajs, wall)
    res.counters["thread_cpu"] = sum(c for _, c in out)
    raw = [
        np.concatenate(tr.records["slips"]) if tr.records["slips"] else np.zeros((0, 4))
        for tr in trajs
    ]
    return {
        "kind": kind,
        "dt": dt,
        "result": res,
        "per_traj": per_trajectory(problem, trajs),
        "total": metrics_of(res),
        "raw": raw,
        "problem": problem,
    }


def _slip_metrics(records):
    T, S = records[:, 1], records[:, 2]
    big = S >= S_RESOLVED
    return {
        "slips": float(len(T)),
        "median_T": float(np.median(T)) if len(T) else math.nan,
        "resolved_slips": float(big.sum()),
        "median_T_resolved": float(np.median(T[big])) if big.any() else math.nan,
        "median_S_resolved": float(np.median(S[big])) if big.any() else math.nan,
    }


def metrics_of(res):
    """Scalar observables of a combined DriveResult, per 1e5 s for counts."""
    recs = res.slips["records"]
    m = _slip_metrics(recs)
    scale = 1e5 / res.simulated_time
    m["slips"] *= scale
    m["resolved_slips"] *= scale
    m["stuck_fraction"] = res.stuck_fraction
    m["mean_velocity"] = res.mean_velocity
    m["density"] = res.velocity_pdf["density"]
    return m


def per_trajectory(problem, trajs):
    """Per-trajectory densities and scalars (for the trajectory-to-trajectory scatter)."""
    run_ = problem.scene.run
    e = log_edges(run_["v_min"], run_["v_max"], run_["bins_per_decade"])
    w = np.diff(e)
    out = {
        "density": [],
        "stuck_fraction": [],
        "median_T": [],
        "median_T_resolved": [],
        "slips": [],
        "resolved_slips": [],
        "median_S_resolved": [],
    }
    for tr in trajs:
        T = tr.state[0] - tr.state0[0]
        bins = VelocityHistogram.times(tr.accs[0])[0]
        out["density"].append(bins / (w * T))
        out["stuck_fraction"].append((tr.state[5] - tr.state0[5]) / T)
        recs = tr.records["slips"]
        recs = np.concatenate(recs) if recs else np.zeros((0, 4))
        sm = _slip_metrics(recs)
        for key in ("median_T", "median_T_resolved", "median_S_resolved"):
            out[key].append(sm[key])
        out["slips"].append(sm["slips"] * 1e5 / T)
        out["resolved_slips"].append(sm["resolved_slips"] * 1e5 / T)
    return {k: np.array(v) for k, v in out.items()}, w


SCALARS = ("stuck_fraction", "median_T", "median_T_resolved", "slips", "resolved_slips")


def compare(a, ref):
    """Errors of run ``a`` against run ``ref`` (same seeds -> paired), with statistical errors.

    Returns relative differences and their standard errors (from the scatter of the paired
    per-trajectory differences), and the L1 distance of the moving P(v) with its noise floor
    (the L1 that pure sampling noise of that size would give).
    """
    (pa, w), (pr, _) = a["per_traj"], ref["per_traj"]
    n = len(pa["stuck_fraction"])
    out = {}
    for key in SCALARS:
        q, q0 = a["total"][key], ref["total"][key]
        d = pa[key] - pr[key]
        se = float(np.std(d, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
        out[key] = {"value": q, "ref": q0, "rel": (q - q0) / q0, "rel_se": se / abs(q0)}
    dd = a["total"]["density"] - ref["total"]["density"]
    l1 = float(np.sum(np.abs(dd) * w))
    sig = np.std(pa["density"] - pr["density"], axis=0, ddof=1) / math.sqrt(n)
    floor = float(np.sum(sig * w) * math.sqrt(2 / math.pi))
    # bias part of the L1: per bin, sqrt(max(d^2 - sigma^2, 0))
    l1_bias = float(np.sum(np.sqrt(np.maximum(dd * dd - sig * sig, 0.0)) * w))
    out["L1"] = {"value": l1, "noise_floor": floor, "bias_estimate": l1_bias}
    # statistical error of the reference P(v) itself (L1 of its own sampling noise)
    sig_r = np.std(pr["density"], axis=0, ddof=1) / math.sqrt(n)
    out["L1_ref_noise"] = float(np.sum(sig_r * w) * math.sqrt(2 / math.pi))
    return out


def fit_order(h, q, se):
    """Weighted fit q = q* + C h^p; returns (p, p_se, q*) or Nones when not determined."""
    from scipy.optimize import curve_fit

    h, q, se = map(np.asarray, (h, q, se))
    ok = np.isfinite(q) & np.isfinite(se)
    h, q, se = h[ok], q[ok], np.maximum(se[ok], 1e-12 * np.max(np.abs(q)))
    if len(h) < 4:
        return None, None, None
    try:
        c0 = (q[0] - q[-1]) / (h[0] - h[-1])
        popt, pcov = curve_fit(
            lambda x, q0, c, p: q0 + c * x**p,
            h / h.max(),
            q,
            p0=(q[-1], c0 * h.max(), 1.0),
            sigma=se,
            absolute_sigma=True,
            bounds=([-np.inf, -np.inf, 0.2], [np.inf, np.inf, 6.0]),
            maxfev=20000,
        )
        return float(popt[2]), float(math.sqrt(pcov[2, 2])), float(popt[0])
    except Exception:  # noqa: BLE001 - a fit failing is a figure, not an error
        return None, None, None


def fit_l1_order(h, l1, h_ref):
    """Slope of L1(h) ~ C (h^p - h_ref^p) on the coarser levels."""
    import warnings

    from scipy.optimize import OptimizeWarning, curve_fit

    warnings.simplefilter("ignore", OptimizeWarning)
    h, l1 = np.asarray(h), np.asarray(l1)
    try:
        popt, pcov = curve_fit(
            lambda x, c, p: c * (x**p - (h_ref / h.max()) ** p),
            h / h.max(),
            l1,
            p0=(l1[0], 1.0),
            bounds=([0, 0.2], [np.inf, 6.0]),
        )
        pse = float(math.sqrt(pcov[1, 1])) if np.isfinite(pcov[1, 1]) else None
        return float(popt[1]), pse
    except Exception:  # noqa: BLE001
        return None, None


#: ns per moving step of the kernel before the step work of issue 22 (velocity_pdf+slips, none),

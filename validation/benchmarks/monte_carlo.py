"""Benchmark of the inertial Monte-Carlo kernel on couette-2006: speed, dt convergence, baseline.

Run:  python -m validation.benchmarks.monte_carlo [--quick]

Prints figures, never asserts on time. Writes validation/report/bench_monte_carlo.json.

1. Speed: CPU ns per moving step and CPU cost per stick event of the kernel at V = 1e-3, 1e-2,
   1e-1 (observe = velocity_pdf + slips, no sensor), via ``simulate(scene, threads=2)``; compile
   time (excluded from the timings) reported separately; the 1e5-simulated-second target at
   V = 1e-3 timed end to end (best of a few repeats: the machine may be shared).
2. dt convergence at V = 1e-3: dt = automatic_dt x {4, 2, 1, 1/2, 1/4}, same seeds (paired),
   against the finest: L1 distance of the moving part of P(v) (sum |d density| x width), the stuck
   fraction, the median slip duration (slips at threshold 0, and "resolved" slips of size
   >= S_RESOLVED), with statistical errors from the trajectory-to-trajectory scatter, and the
   observed order from a weighted fit Q(dt) = Q* + C dt^p.
3. The plain fixed-step baseline (:mod:`stickslip.monte_carlo.fixed_step`, semi-implicit Euler through the
   stick phases) on the same problem and observers, its accuracy against the same reference, and
   the wall-time ratio ours/plain at comparable accuracy.
4. A compact table, and the numbers as JSON.

``--breakdown`` runs only the cost breakdown of section 1 (ns per moving step at V = 1e-3,
1e-2, 0.1, the kernel beside the plain loop and beside its figures before issue 22's step work,
:data:`BEFORE_NS`); ``--breakdown --against CHECKOUT`` also measures the kernel of another
checkout of the package (e.g. ``git archive`` of an earlier commit), in fresh processes
alternating with this tree's, each cell the minimum over the rounds. ``--matched V [V ...]`` runs only the matched-accuracy study instead (:func:`matched_study`:
work-precision curves of the kernel and the plain loop at V = 1e-3, 1e-2, 0.1 against the
kernel at auto dt/16), merged into the JSON's ``matched_accuracy`` section, with the figure
``report/work_precision_mc_vs_plain.png``; ``--redraw`` recomputes its ratios and the figure.

Timing convention: ``wall`` is the elapsed time of the parallel run (what a user waits for);
``thread wall`` the sum over trajectories of their thread wall times (burn-in included, as in
``DriveResult.counters['cpu_time']`` and ``DriveResult.ns_per_step``); ``cpu`` is CPU time
(``time.thread_time`` per trajectory thread, or ``time.process_time`` around ``simulate``),
which other processes on a shared machine do not inflate. The load average is printed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from stickslip.monte_carlo import effects
from stickslip.monte_carlo.effects import automatic_dt
from stickslip.jsondata import to_json_data
from stickslip.monte_carlo.fixed_step import make_fixed_step_kernel
from stickslip.monte_carlo.kernels import dummy_accumulators, make_kernel
from stickslip.monte_carlo.observers import VelocityHistogram, log_edges
from stickslip.scene import load_scene
from stickslip.monte_carlo.simulation import Problem, Trajectory, combine, compile_kernel, run_trajectory, simulate
from validation import REPORT_DIR, ROOT
from validation.benchmarks.benchlib import load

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



# ---------------------------------------------------------------------------------------------
# running trajectories of either kernel, keeping them apart for the scatter
# ---------------------------------------------------------------------------------------------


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
    raw = [np.concatenate(tr.records["slips"]) if tr.records["slips"] else np.zeros((0, 4))
           for tr in trajs]
    return {"kind": kind, "dt": dt, "result": res, "per_traj": per_trajectory(problem, trajs),
            "total": metrics_of(res), "raw": raw, "problem": problem}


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
    out = {"density": [], "stuck_fraction": [], "median_T": [], "median_T_resolved": [],
           "slips": [], "resolved_slips": [], "median_S_resolved": []}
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
        popt, pcov = curve_fit(lambda x, q0, c, p: q0 + c * x**p, h / h.max(), q,
                               p0=(q[-1], c0 * h.max(), 1.0), sigma=se, absolute_sigma=True,
                               bounds=([-np.inf, -np.inf, 0.2], [np.inf, np.inf, 6.0]),
                               maxfev=20000)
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
        popt, pcov = curve_fit(lambda x, c, p: c * (x**p - (h_ref / h.max()) ** p), h / h.max(),
                               l1, p0=(l1[0], 1.0), bounds=([0, 0.2], [np.inf, 6.0]))
        pse = float(math.sqrt(pcov[1, 1])) if np.isfinite(pcov[1, 1]) else None
        return float(popt[1]), pse
    except Exception:  # noqa: BLE001
        return None, None


#: ns per moving step of the kernel before the step work of issue 22 (velocity_pdf+slips, none),
#: measured as :func:`breakdown` does: printed beside today's figures
BEFORE_NS = {1e-3: {"velocity_pdf,slips": 204.0, "none": 149.0},
             1e-2: {"velocity_pdf,slips": 196.0, "none": 142.0},
             1e-1: {"velocity_pdf,slips": 176.0, "none": 130.0}}
#: the target of issue 22: ns CPU per moving step with the velocity histogram on
TARGET_NS = 100.0


BREAKDOWN_OBSERVE = ("velocity_pdf,slips", "velocity_pdf", "slips", None)


def breakdown_rows(quick, repeats):
    """Thread-CPU ns per step of each kernel with and without each observer (one thread), the
    minimum over ``repeats`` runs of the same seed; no printing."""
    out = []
    for V in (1e-3, 1e-2, 1e-1):
        T = {1e-3: 1e5, 1e-2: 2e4, 1e-1: 1e4}[V] / (5 if quick else 1)
        for observe in BREAKDOWN_OBSERVE:
            over = {} if observe is None else {"observe": observe}
            scene = scene_for(V, T, **over) if observe else scene_for(V, T, observe="slips")
            problem = Problem.from_scene(scene, V, 0)
            obs = problem.observers() if observe else []
            row = {"V": V, "observe": observe or "none"}
            for kind, factory in (("ours", make_kernel), ("plain", make_fixed_step_kernel)):
                kernel = factory(scene, obs)
                best = None
                for _ in range(repeats):  # same seed each time: the minimum CPU
                    rng = np.random.default_rng(1)
                    state = problem.initial_state(rng)
                    accs = tuple(o.allocate() for o in obs) or dummy_accumulators()
                    kernel(state, state[0], problem.p, rng, rng, accs, np.zeros(4, np.int64), 1)
                    stats = np.zeros(4, np.int64)
                    c0 = time.thread_time()
                    while kernel(state, T, problem.p, rng, rng, accs, stats, 1 << 40) != 0:
                        for o, a in zip(obs, accs):
                            o.flush(a)
                    cpu = time.thread_time() - c0
                    best = cpu if best is None else min(best, cpu)
                n = stats[0] + (stats[1] if kind == "plain" else 0)
                row[kind] = {"ns_per_step": 1e9 * best / n, "steps": int(n),
                             "moving_steps": int(stats[0]), "events": int(stats[1])}
            out.append(row)
    return out


def _rows_from(tree, quick):
    """:func:`breakdown_rows` (one repeat) in a fresh process on the package of another
    checkout ``tree`` (its ``src``), or of this one (None), measured by this script."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(Path(tree).resolve() / "src")
    args = [sys.executable, "-m", "validation.benchmarks.monte_carlo", "--breakdown-rows"]
    done = subprocess.run(args + (["--quick"] if quick else []), env=env, check=True,
                          capture_output=True, text=True, cwd=ROOT)
    return json.loads(done.stdout.strip().splitlines()[-1])


def breakdown(quick, against=None):
    """The cost breakdown, printed: min of 3 (1 quick) per cell. With ``against`` (a checkout
    of the package, e.g. the commit before a change), that checkout's kernel is measured by the
    same code in alternating fresh processes, this tree's and its, and printed beside."""
    repeats = 1 if quick else 3
    print("  cost breakdown, one thread, thread cpu (ns per moving step | plain: per step incl. "
          f"stuck steps), min of {repeats}; {load()}:")
    if against is None:
        out = breakdown_rows(quick, repeats)
        base = None
    else:
        runs = {"this": [], "against": []}
        for _ in range(repeats):
            runs["this"].append(_rows_from(None, quick))
            runs["against"].append(_rows_from(against, quick))
        out, base = ([min(rs, key=lambda r: r[kind]["ns_per_step"]) for rs in zip(*runs[key])]
                     for key, kind in (("this", "ours"), ("against", "ours")))
        for row, rs in zip(out, zip(*runs["this"])):  # the plain loop: min over this tree's runs
            row["plain"] = min((r["plain"] for r in rs), key=lambda c: c["ns_per_step"])
        print(f"    (alternating fresh processes, this tree and {against}; {load()})")
    for i, row in enumerate(out):
        V = row["V"]
        before = BEFORE_NS.get(V, {}).get(row["observe"])
        row["ours_before_ns_per_step"] = before
        row["ours_over_plain"] = row["ours"]["ns_per_step"] / row["plain"]["ns_per_step"]
        if base is not None:
            row["against"] = str(against)
            row["ours_against_ns_per_step"] = base[i]["ours"]["ns_per_step"]
        print(f"    V={V:g} observe={row['observe']:<19} ours {row['ours']['ns_per_step']:6.0f}"
              + ("" if base is None else f" (against {base[i]['ours']['ns_per_step']:.0f})")
              + ("" if before is None else f" (before issue 22 {before:.0f})")
              + f"   plain {row['plain']['ns_per_step']:6.0f}"
              f" ({row['plain']['moving_steps']} moving of {row['plain']['steps']})"
              + ("" if "velocity_pdf" not in row["observe"] else
                 f"   target {TARGET_NS:.0f}: "
                 f"{'met' if row['ours']['ns_per_step'] <= TARGET_NS else 'not met'}"))
    return out


# ---------------------------------------------------------------------------------------------
# matched accuracy: work-precision curves of ours and the plain loop at V = 1e-3, 1e-2, 0.1
# ---------------------------------------------------------------------------------------------

#: slip quantiles compared (the 2 % criterion of issue 22), under the scene's slip definition
SLIP_QUANTILES = (0.25, 0.5, 0.75, 0.9)
#: the P(v) error is taken over the central 99 % of the reference's moving time
PDF_RANGE = (0.005, 0.995)
#: per V: simulated s per level (full size; quick = 1/20), reference dt divisor, our and plain
#: dt factors. Chosen so each V stays under ~3 min CPU at full size.
#: dt / auto: coarse levels too, whose errors stand above the noise floors, so that each
#: method's error-cost curve is measured where it is not hidden in noise.
MATCHED = {1e-3: (2e6, 16, (16.0, 8.0, 4.0, 2.0, 1.0, 0.5), (4.0, 2.0, 1.0, 0.25)),
           1e-2: (4e5, 16, (16.0, 8.0, 4.0, 2.0, 1.0, 0.5), (4.0, 2.0, 1.0, 0.25)),
           1e-1: (1e5, 16, (16.0, 8.0, 4.0, 2.0, 1.0, 0.5), (4.0, 2.0, 1.0, 0.25))}
#: the matched study runs MATCHED's simulated time times this: the plain loop's errors at
#: auto/4 (0.002-0.004 in L1, 0.04-0.7 % in the stuck fraction) then stand above the noise
MATCHED_SCALE = 6.0
#: the reference's C_NOISE and C_NOISE_RELEASE, relative to the default (the release floor
#: with their square): the kernel's noise-limited steps do not shrink with dt, so a reference
#: at dt/16 alone would share the levels' noise-limit error
MATCHED_REF_C_NOISE = 0.25
#: trajectories per level: also the groups of the quantiles' bootstrap
MATCHED_TRAJECTORIES = 16


def reference_constants():
    """The constants of the matched study's reference (see :data:`MATCHED_REF_C_NOISE`)."""
    return {"C_NOISE": MATCHED_REF_C_NOISE, "C_NOISE_RELEASE": MATCHED_REF_C_NOISE,
            "C_RELEASE_FLOOR": MATCHED_REF_C_NOISE ** 2}


def moving_pdf(out):
    """Per-trajectory and pooled densities of P(v | moving) (1/(rad/s)) and the bin widths."""
    (pt, w) = out["per_traj"]
    d = np.asarray(pt["density"])  # time per bin / (width x trajectory time)
    cond = d / np.sum(d * w, axis=1, keepdims=True)
    pooled = np.mean(d, axis=0)
    return cond, pooled / np.sum(pooled * w), w


def pdf_range_mask(ref_pdf, w, lo=PDF_RANGE[0], hi=PDF_RANGE[1]):
    """Bins overlapping the central [lo, hi] of the reference's moving-time distribution."""
    mass = ref_pdf * w
    c_hi = np.cumsum(mass)
    c_lo = c_hi - mass
    return (c_hi > lo) & (c_lo < hi)


def worst_bin(a, ref):
    """The largest |P(v) / P_ref(v) - 1| bin by bin over the bins from 1e-6 rad/s up to the one
    above which 1 % of the reference's moving time lies (``MonteCarloReference.bulk``, the
    bins of checks_work_precision's ``pdf_worst_bin``), P(v) unconditional, trajectories as
    independent runs. Returns the raw worst bin (its velocity and z with both runs' standard
    errors) and the worst bias part sqrt(max(d^2 - sigma^2, 0)) with its bin's sigma."""
    from stickslip.fokker_planck.compare import MonteCarloReference

    (pa, _), (pr, _) = a["per_traj"], ref["per_traj"]
    da, dr = np.asarray(pa["density"]), np.asarray(pr["density"])
    run_ = ref["problem"].scene.run
    edges = log_edges(run_["v_min"], run_["v_max"], run_["bins_per_decade"])
    mref = MonteCarloReference(V=ref["problem"].V, dt=ref["dt"], duration=0.0,
                               stuck_fractions=np.asarray(pr["stuck_fraction"]),
                               densities=dr, edges=edges)
    mask = mref.bulk()
    ma, mr = da.mean(0)[mask], dr.mean(0)[mask]
    sig = np.hypot(da.std(0, ddof=1)[mask] / math.sqrt(len(da)), mref.velocity_pdf_sem[mask]) / mr
    rel = ma / mr - 1.0
    mid = np.sqrt(edges[1:] * edges[:-1])[mask]
    i = int(np.argmax(np.abs(rel)))
    bias = np.sqrt(np.maximum(rel * rel - sig * sig, 0.0))
    j = int(np.argmax(bias))
    return {"worst_bin": float(abs(rel[i])), "worst_bin_signed": float(rel[i]),
            "worst_bin_v": float(mid[i]), "worst_bin_z": float(rel[i] / sig[i]),
            "worst_bin_bias": float(bias[j]), "worst_bin_bias_v": float(mid[j]),
            "worst_bin_se": float(sig[j])}


def matched_errors(a, ref):
    """Errors of run ``a`` against ``ref`` (independent seeds): L1 of P(v | moving) over the
    99 % range (its noise floor and bias estimate, from the per-trajectory scatter of both),
    the worst P(v) bin from 1e-6 rad/s (:func:`worst_bin`), ln-ratios of the slip duration and
    size quantiles (bootstrap standard errors over trajectories), the relative stuck-fraction error, and ``worst`` = the largest of the
    L1 bias and the |quantile ln-ratios|."""
    from validation.studies.slip_convergence import quantile_difference, resolved_groups

    ca, pa, w = moving_pdf(a)
    cr, pr, _ = moving_pdf(ref)
    mask = pdf_range_mask(pr, w)
    d = (pa - pr)[mask]
    sig = np.sqrt(np.var(ca, axis=0, ddof=1) / len(ca) + np.var(cr, axis=0, ddof=1) / len(cr))[mask]
    wm = w[mask]
    l1 = float(np.sum(np.abs(d) * wm))
    floor = float(np.sum(sig * wm) * math.sqrt(2 / math.pi))
    bias = float(np.sum(np.sqrt(np.maximum(d * d - sig * sig, 0.0)) * wm))
    prob = ref["problem"]
    ga = resolved_groups(a["raw"], prob.slip_merge_time, prob.slip_min_size)
    gr = resolved_groups(ref["raw"], prob.slip_merge_time, prob.slip_min_size)
    dq, se = quantile_difference(ga, gr, SLIP_QUANTILES)
    names = [f"T{q:g}" for q in SLIP_QUANTILES] + [f"S{q:g}" for q in SLIP_QUANTILES]
    sa, sr = a["total"]["stuck_fraction"], ref["total"]["stuck_fraction"]
    # standard error of the relative stuck-fraction difference, independent runs
    ssa, ssr = (np.std(x["per_traj"][0]["stuck_fraction"], ddof=1)
                / math.sqrt(len(x["per_traj"][0]["stuck_fraction"])) for x in (a, ref))
    stuck_se = math.hypot(ssa, ssr) / sr
    # the part of each quantile difference above its noise, as for the L1 (the largest of 8
    # noisy differences is mostly noise)
    qbias = np.sqrt(np.maximum(dq * dq - se * se, 0.0))
    return {"L1_99": l1, "L1_99_noise": floor, "L1_99_bias": bias,
            "quantile_log_ratio": dict(zip(names, dq.tolist())),
            "quantile_se": dict(zip(names, se.tolist())),
            "max_quantile": float(np.max(np.abs(dq))),
            "max_quantile_se": float(se[int(np.argmax(np.abs(dq)))]),
            "max_quantile_bias": float(np.max(qbias)),
            "stuck_rel": (sa - sr) / sr, "stuck_rel_se": stuck_se,
            "stuck_bias": math.sqrt(max(((sa - sr) / sr) ** 2 - stuck_se ** 2, 0.0)),
            "slips": int(sum(map(len, ga))), "ref_slips": int(sum(map(len, gr))),
            **worst_bin(a, ref),
            "worst": max(bias, float(np.max(qbias)))}


def cost_at(points, error):
    """CPU per 1e5 s at which a curve of (error, cpu) points reaches ``error``.

    The cheapest measured point at least as accurate, refined by log-log interpolation
    towards the next cheaper point when that one is less accurate than ``error``; beyond the
    measured range, the first-order law cpu ~ 1/error from the nearest point (flagged: the
    plain loop is first order in dt). Returns (cpu, extrapolated) or (None, None).
    """
    pts = sorted((c, e) for e, c in points if e is not None and e > 0 and c > 0)
    if not pts or error is None or error <= 0:
        return None, None
    ok = [(c, e) for c, e in pts if e <= error]
    if not ok:  # more accurate than every point: extrapolate from the most accurate one
        c, e = min(pts, key=lambda ce: ce[1])
        return c * e / error, True
    c1, e1 = ok[0]  # cheapest point that reaches error
    cheaper = [(c, e) for c, e in pts if c < c1 and e > error]
    if not cheaper:
        if c1 == pts[0][0]:  # the cheapest point already reaches it: first order beyond
            return c1 * e1 / error, True
        return c1, False
    c0, e0 = cheaper[-1]
    s = math.log(c1 / c0) / math.log(e1 / e0) if e1 != e0 else 0.0
    return c0 * (error / e0) ** s, False


def add_speedups(study):
    """The plain loop's CPU at each of our levels' error, over ours: on the worst error
    (``speedup_at_matched_accuracy``) and on the P(v) L1 bias alone (``speedup_L1_only``;
    the slip quantiles' errors are often at their noise) and on the worst P(v) bin's bias
    (``speedup_worst_bin``)."""
    lv = study["levels"]
    for key, err in (("speedup_at_matched_accuracy", "worst"), ("speedup_L1_only", "L1_99_bias"),
                     ("speedup_worst_bin", "worst_bin_bias")):
        plain = [(r[err], r["cpu_per_1e5s"]) for r in lv if r["kind"] == "plain"]
        out = []
        for r in lv:
            if r["kind"] != "ours":
                continue
            c, extra = cost_at(plain, r[err])
            out.append({"factor": r["factor"], "error": r[err],
                        "ours_cpu_per_1e5s": r["cpu_per_1e5s"], "plain_cpu_per_1e5s": c,
                        "plain_over_ours": None if c is None else c / r["cpu_per_1e5s"],
                        "extrapolated": extra})
        study[key] = out


#: the error measures of the matched comparison: (error, its noise, how many noises make it
#: measured). The L1 bias counts once it reaches the L1 noise floor (the expected L1 of pure
#: noise); the stuck-fraction and quantile biases at 2 standard errors.
ERROR_MEASURES = {"L1 P(v)": ("L1_99_bias", "L1_99_noise", 1.0),
                  "worst bin P(v)": ("worst_bin_bias", "worst_bin_se", 2.0),
                  "stuck fraction": ("stuck_bias", "stuck_rel_se", 2.0),
                  "slip quantiles": ("max_quantile_bias", "max_quantile_se", 2.0)}


def add_plain_level_speedups(study):
    """Per error measure and per plain level (dt/auto 1 and 1/4): the plain loop's measured
    error there, and the CPU ratio plain/ours at that error, ours read off its measured levels
    by :func:`cost_at` (log-log interpolation; ``extrapolated`` beyond them). An error below
    its noise (``resolved`` False) is only an upper bound: the ratio is then not evidence."""
    lv = study["levels"]
    out = {}
    for measure, (err, noise, n_sig) in ERROR_MEASURES.items():
        ours = [(r[err], r["cpu_per_1e5s"]) for r in lv if r["kind"] == "ours"]
        rows = []
        for r in lv:
            if r["kind"] != "plain" or r["factor"] not in (1.0, 0.25):
                continue
            c, extra = cost_at(ours, r[err])
            rows.append({"plain_factor": r["factor"], "error": r[err], "noise": r[noise],
                         "resolved": bool(r[err] >= n_sig * r[noise] and r[err] > 0),
                         "plain_cpu": r["cpu_per_1e5s"], "ours_cpu": c,
                         "plain_over_ours": None if c is None else r["cpu_per_1e5s"] / c,
                         "extrapolated": extra})
        out[measure] = rows
    study["at_plain_levels"] = out


def with_constants(mult, fn, *args, **kw):
    """Call ``fn`` with the effects' constants named in ``mult`` multiplied by its values,
    restoring them after.  Only constants that a run copies into its parameter vector
    (``C_INSTABILITY``, ``C_THETA``, ``C_NOISE``, ``C_NOISE_RELEASE``, ``C_DRIVE``,
    ``C_RELEASE_FLOOR``) take effect: the compiled kernels read no
    other module constant at run time."""
    saved = {name: getattr(effects, name) for name in mult}
    try:
        for name, m in mult.items():
            setattr(effects, name, saved[name] * m)
        return fn(*args, **kw)
    finally:
        for name, value in saved.items():
            setattr(effects, name, value)


def matched_study(V, quick):
    """Work-precision curves of ours and the plain loop at one V (see :data:`MATCHED`)."""
    T, div, ours_f, plain_f = MATCHED[V]
    T = T * MATCHED_SCALE / (20 if quick else 1)
    N = MATCHED_TRAJECTORIES
    auto = automatic_dt(scene_for(V, 1e3), V)
    print(f"\n[matched accuracy] V={V:g}: auto dt {auto:.4g} s, {T:g} simulated s per level, {N} "
          f"trajectories, reference = ours at auto/{div} with C_NOISE and C_NOISE_RELEASE x "
          f"{MATCHED_REF_C_NOISE:g}; {load()}", flush=True)
    for kind in ("ours", "plain"):
        run(kind, V, auto, 10.0, 2)  # compile outside the timings
    ref = with_constants(reference_constants(), run, "ours", V, auto / div, T, N, seed=7000)
    ref_cpu = ref["result"].counters["thread_cpu"] * 1e5 / T
    print(f"  reference: cpu {ref_cpu:.2f} s per 1e5 s", flush=True)
    levels = []
    for j, (kind, f) in enumerate([("ours", f) for f in ours_f] + [("plain", f) for f in plain_f]):
        out = run(kind, V, auto * f, T, N, seed=7001 + j)
        r = out["result"]
        e = matched_errors(out, ref)
        row = {"kind": kind, "factor": f, "dt": auto * f,
               "cpu_per_1e5s": r.counters["thread_cpu"] * 1e5 / T,
               "moving_steps": int(r.counters["moving_steps"]),
               "ns_per_step": 1e9 * r.counters["thread_cpu"] / max(
                   r.counters["moving_steps"] + (r.counters["sticks"] if kind == "plain" else 0), 1),
               **e}
        levels.append(row)
        print(f"  {kind:<5} dt=auto x {f:<7g} cpu/1e5 s {row['cpu_per_1e5s']:7.2f}  L1_99 "
              f"{e['L1_99']:.4f} (noise {e['L1_99_noise']:.4f}, bias~ {e['L1_99_bias']:.4f})  "
              f"max|dq| {100 * e['max_quantile']:.2f}+-{100 * e['max_quantile_se']:.2f} %  stuck "
              f"{100 * e['stuck_rel']:+.3f}+-{100 * e['stuck_rel_se']:.3f} %  worst bin "
              f"{100 * e['worst_bin_signed']:+.2f} % at {e['worst_bin_v']:.2g} (z "
              f"{e['worst_bin_z']:+.1f}; bias~ {100 * e['worst_bin_bias']:.2f} %)  worst "
              f"{100 * e['worst']:.2f} %", flush=True)
    st = {"levels": levels}
    add_speedups(st)
    add_plain_level_speedups(st)
    for measure, rows in st["at_plain_levels"].items():
        for a in rows:
            c = a["ours_cpu"]
            print(f"  [{measure}] at the plain loop's error at dt/auto {a['plain_factor']:g} "
                  f"({a['error']:.3g}, noise {a['noise']:.2g}"
                  f"{'' if a['resolved'] else ', not resolved: an upper bound'}): plain "
                  f"{a['plain_cpu']:.2f} s, ours " + ("n/a" if c is None else
                  f"{c:.2f} s per 1e5 s -> plain/ours {a['plain_over_ours']:.2f}"
                  f"{' (extrapolated)' if a['extrapolated'] else ''}"), flush=True)
    for key, label in (("speedup_at_matched_accuracy", "worst"), ("speedup_L1_only", "L1"),
                       ("speedup_worst_bin", "worst bin")):
        for sp in st[key]:
            c = sp["plain_cpu_per_1e5s"]
            print(f"  matched ({label}) at ours auto x {sp['factor']:g} (error "
                  f"{100 * sp['error']:.2f} %): plain " + (
                      "n/a" if c is None else f"{c:.2f} s per 1e5 s -> plain/ours = "
                      f"{sp['plain_over_ours']:.2f}{' (extrapolated)' if sp['extrapolated'] else ''}"),
                  flush=True)
    return {"V": V, "auto_dt": auto, "simulated_s_per_level": T, "trajectories": N,
            "reference": {"dt": auto / div, "cpu_per_1e5s": ref_cpu, "seed": 7000,
                          **{k: getattr(effects, k) * m for k, m in reference_constants().items()}},
            "levels": levels, "speedup_at_matched_accuracy": st["speedup_at_matched_accuracy"],
            "speedup_L1_only": st["speedup_L1_only"], "speedup_worst_bin": st["speedup_worst_bin"],
            "at_plain_levels": st["at_plain_levels"],
            "error_definition": "worst of: L1 of P(v | moving) over the central 99 % of the "
            "reference's moving time (bias part, sqrt(max(d^2 - sigma^2, 0)) per bin), and the "
            "|ln ratio| of the slip duration and size quantiles "
            + ", ".join(f"{q:g}" for q in SLIP_QUANTILES) + " (default slip definition); "
            "beside it, the worst P(v) bin from 1e-6 rad/s (worst_bin*, relative, unconditional "
            "P(v)) and each measure at the plain loop's levels (at_plain_levels)",
            "load": load()}


def matched_figure(studies, path):
    """CPU per 1e5 simulated s against the error, the kernel and the plain loop, one column per
    V: the P(v) L1 above its noise (the noise floor dotted), and the largest slip-quantile
    |ln ratio| with its standard error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(studies)
    fig, axes = plt.subplots(3, n, figsize=(4.2 * n, 9.6), squeeze=False)
    for col, st in enumerate(studies):
        for kind, style in (("ours", "o-"), ("plain", "s--")):
            rows = [r for r in st["levels"] if r["kind"] == kind]
            label = "stickslip kernel" if kind == "ours" else "plain fixed-step loop"
            cpu = [r["cpu_per_1e5s"] for r in rows]
            ax = axes[0, col]
            ax.loglog([max(r["L1_99_bias"], 1e-4) for r in rows], cpu, style, label=label)
            ax = axes[1, col]
            ax.errorbar([100 * r["max_quantile"] for r in rows], cpu,
                        xerr=[100 * r["max_quantile_se"] for r in rows], fmt=style, label=label,
                        capsize=2)
            ax.set_yscale("log")
            if all("stuck_rel_se" in r for r in rows):  # the stuck fraction's relative error
                ax = axes[2, col]
                ax.errorbar([100 * abs(r["stuck_rel"]) for r in rows], cpu,
                            xerr=[100 * r["stuck_rel_se"] for r in rows], fmt=style,
                            label=label, capsize=2)
                ax.set_xscale("symlog", linthresh=0.01)
                ax.set_yscale("log")
            for r in rows:
                for ax_, x in ((axes[0, col], max(r["L1_99_bias"], 1e-4)),
                               (axes[1, col], 100 * r["max_quantile"])):
                    ax_.annotate(f"{r['factor']:g}", (x, r["cpu_per_1e5s"]), fontsize=7,
                                 textcoords="offset points", xytext=(3, 3))
        # the plain loop's errors at auto and auto/4: the ratios plain/ours are read there
        for r in st["levels"]:
            if r["kind"] != "plain" or r["factor"] not in (1.0, 0.25):
                continue
            ls = "-." if r["factor"] == 1.0 else (0, (1, 3))
            lab = f"plain at auto x {r['factor']:g}"
            axes[0, col].axvline(max(r["L1_99_bias"], 1e-4), ls=ls, c="C1", lw=0.8, label=lab)
            axes[1, col].axvline(100 * r["max_quantile"], ls=ls, c="C1", lw=0.8, label=lab)
            if "stuck_rel" in r:
                axes[2, col].axvline(100 * abs(r["stuck_rel"]), ls=ls, c="C1", lw=0.8, label=lab)
        noise = float(np.median([r["L1_99_noise"] for r in st["levels"]]))
        axes[0, col].axvline(noise, ls=":", c="grey", label="L1 noise floor")
        axes[0, col].set_title(f"couette-2006, V = {st['V']:g} rad/s")
        axes[0, col].set_xlabel("L1 of P(v | moving), 99 % range, above noise")
        axes[1, col].set_xlabel("max |ln q / q_ref| of slip quantiles (%), +- se")
        axes[2, col].set_xlabel("|stuck fraction error| (%), +- se")
        for r_ in (0, 1, 2):
            axes[r_, col].set_ylabel("CPU s per 1e5 simulated s")
            axes[r_, col].legend(fontsize=7)
    ref = studies[0].get("reference", {}) if studies else {}
    fig.suptitle("dt / auto dt next to each point; reference: the kernel at auto dt / 16"
                 + (f" with C_NOISE = {ref['C_NOISE']:g}" if "C_NOISE" in ref else ""),
                 fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def matched_path(V):
    """The study of one V, written by the process that ran it (two ``--matched`` processes at
    different V never write the same file)."""
    return REPORT.parent / f"matched_V{V:g}.json"


def write_atomic(path, data):
    """``data`` as indented JSON at ``path``, replaced in one step (a reader never sees half;
    :func:`stickslip.cli.output.write_atomic`)."""
    from stickslip.cli.output import write_atomic as replace_whole

    text = json.dumps(to_json_data(data), indent=1)
    replace_whole(path, lambda tmp: tmp.write_text(text))


@contextlib.contextmanager
def report_lock():
    """Exclusive lock around a read-modify-write of the shared JSON report."""
    import fcntl

    REPORT.parent.mkdir(parents=True, exist_ok=True)
    with open(REPORT.with_name(REPORT.name + ".lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def main_matched(Vs, quick) -> int:
    """Run :func:`matched_study` for each V, each into its own file (:func:`matched_path`);
    then, under :func:`report_lock`, merge every V's file (and older sections of the JSON for
    a V without one) into the JSON's ``matched_accuracy`` and draw the figure. No V: only
    recompute the ratios and redraw."""
    for V in Vs:
        st = matched_study(V, quick)
        st["quick"] = quick
        write_atomic(matched_path(V), st)
    with report_lock():
        return _merge_matched()


def _merge_matched() -> int:
    report = json.loads(REPORT.read_text()) if REPORT.exists() else {}
    section = {float(k): v for k, v in report.get("matched_accuracy", {}).items()}
    for path in REPORT.parent.glob("matched_V*.json"):
        st = json.loads(path.read_text())
        section[float(st["V"])] = st
    for st in section.values():
        for r in st["levels"]:  # rows from before the noise-subtracted quantile error
            if "max_quantile_bias" not in r:
                d = np.array(list(r["quantile_log_ratio"].values()))
                e = np.array(list(r["quantile_se"].values()))
                r["max_quantile_bias"] = float(np.max(np.sqrt(np.maximum(d * d - e * e, 0))))
                r["worst"] = max(r["L1_99_bias"], r["max_quantile_bias"])
        add_speedups(st)
        st.pop("error_cost_laws", None)
        if all("stuck_bias" in r for r in st["levels"]):
            add_plain_level_speedups(st)
    report["matched_accuracy"] = {f"{k:g}": v for k, v in sorted(section.items())}
    write_atomic(REPORT, report)
    fig = REPORT.parent / "work_precision_mc_vs_plain.png"
    matched_figure([section[k] for k in sorted(section)], fig)
    print(f"\n  wrote {REPORT} and {fig}")
    return 0


# ---------------------------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (< ~2 min)")
    ap.add_argument("--matched", type=float, nargs="+", metavar="V",
                    help="only the matched-accuracy work-precision study at these V "
                    f"(of {', '.join(f'{v:g}' for v in MATCHED)}), merged into the JSON")
    ap.add_argument("--breakdown", action="store_true",
                    help="only the cost breakdown (ns per step, ours and the plain loop side by "
                    "side, with and without observers), merged into the JSON")
    ap.add_argument("--against", metavar="CHECKOUT",
                    help="with --breakdown: also measure the kernel of another checkout of the "
                    "package (its src/), alternating fresh processes with this one")
    ap.add_argument("--breakdown-rows", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--redraw", action="store_true",
                    help="recompute the matched-accuracy ratios from the JSON and redraw")
    args = ap.parse_args(argv)
    quick = args.quick
    if args.redraw:
        return main_matched([], quick)
    if args.breakdown_rows:  # one repeat, as JSON on the last line (for --against)
        print(json.dumps(to_json_data(breakdown_rows(quick, 1))))
        return 0
    if args.against and not args.breakdown:
        ap.error("--against goes with --breakdown")
    if args.breakdown:
        bd = breakdown(quick, args.against)
        with report_lock():
            report = json.loads(REPORT.read_text()) if REPORT.exists() else {}
            report["breakdown"] = bd
            write_atomic(REPORT, report)
        print(f"  wrote {REPORT}")
        return 0
    if args.matched:
        bad = [v for v in args.matched if v not in MATCHED]
        if bad:
            ap.error(f"--matched {bad[0]:g}: V must be one of {', '.join(f'{v:g}' for v in MATCHED)}")
        return main_matched(args.matched, quick)
    t_all = time.perf_counter()
    # simulated seconds and trajectories of the convergence runs (per dt level)
    conv_T, conv_N = (2e5, 8) if quick else (2e6, 16)
    plain_factors = (1.0, 0.25) if quick else (1.0, 0.25, 1 / 16)
    plain_T = 2e5 if quick else 1e6
    repeats = 2 if quick else 3
    report: dict = {"quick": quick, "preset": PRESET, "effects": EFFECTS, "observe": OBSERVE,
                    "threads": THREADS, "load_start": load()}
    print(f"bench_monte_carlo ({'quick' if quick else 'full'}): {PRESET}, effects {EFFECTS}, "
          f"observe {OBSERVE}, {THREADS} threads; {load()}")

    # -- 1. speed --------------------------------------------------------------------------
    print("\n[1] speed (simulate(scene, threads=2), 1e5 simulated s, default dt and trajectories)")
    speed = []
    for V in (1e-3, 1e-2, 1e-1):
        scene = scene_for(V, 1e5)
        problem = Problem.from_scene(scene, V, 0)
        compile_s = compile_kernel(problem, problem.observers())  # first call compiles
        best, best_pcpu = None, None
        for _ in range(repeats):
            c0 = time.process_time()
            r = simulate(scene, threads=THREADS).runs[0]
            pcpu = time.process_time() - c0
            if best is None or r.wall_time < best.wall_time:
                best = r
            best_pcpu = pcpu if best_pcpu is None else min(best_pcpu, pcpu)
        c = best.counters
        row = {
            "V": V, "dt": best.dt, "compile_s": compile_s, "wall_s": best.wall_time,
            "cpu_s": c["cpu_time"], "moving_steps": c["moving_steps"], "sticks": c["sticks"],
            "located_stops": c["located_stops"], "rest_steps": c["rest_steps"],
            "process_cpu_s": best_pcpu,
            "ns_per_step": best.ns_per_step, "ns_per_step_process_cpu": 1e9 * best_pcpu / c["moving_steps"],
            "us_per_stick_all_in": 1e6 * best_pcpu / max(c["sticks"], 1),
            "steps_per_stick": c["moving_steps"] / max(c["sticks"], 1),
            "stuck_fraction": best.stuck_fraction, "mean_velocity_over_V": best.mean_velocity / V,
        }
        speed.append(row)
        print(f"  V={V:g}: wall {row['wall_s']:.3f} s, thread wall {row['cpu_s']:.3f} s, process "
              f"cpu {best_pcpu:.3f} s, {c['moving_steps']} steps, {c['sticks']} sticks "
              f"({row['steps_per_stick']:.1f} steps/stick), {row['ns_per_step']:.0f} ns/step "
              f"(DriveResult.ns_per_step), {row['ns_per_step_process_cpu']:.0f} ns/step (process "
              f"cpu), {row['us_per_stick_all_in']:.1f} "
              f"us cpu per stick (all in), compile {compile_s:.2f} s (excluded), <v>/V = "
              f"{row['mean_velocity_over_V']:.4f}")
    report["speed"] = speed
    pr0 = Problem.from_scene(scene_for(1e-3, 1e5), 1e-3, 0)
    plain_compile = compile_fixed(pr0, pr0.observers())  # before anything else compiles it
    print(f"  compile time (excluded from all timings): ours {speed[0]['compile_s']:.2f} s, "
          f"plain fixed-step {plain_compile:.2f} s")
    report["breakdown"] = breakdown(quick)
    target = speed[0]
    report["target"] = {"V": 1e-3, "simulated_s": 1e5, "threads": THREADS,
                        "wall_s": target["wall_s"], "cpu_s": target["cpu_s"]}
    print(f"  target (V=1e-3, 1e5 s, 2 cores, default dt): {target['wall_s']:.3f} s wall "
          f"(best of {repeats}; compile {target['compile_s']:.2f} s extra)")

    # -- 2. dt convergence -----------------------------------------------------------------
    V = 1e-3
    auto = automatic_dt(scene_for(V, 1e5), V)
    print(f"\n[2] dt convergence at V={V:g}: auto dt = {auto:.4g} s; {conv_T:g} simulated s, "
          f"{conv_N} trajectories per level, same seeds")
    runs = {}
    for m in DT_FACTORS:
        runs[m] = run("ours", V, auto * m, conv_T, conv_N)
        r = runs[m]["result"]
        print(f"  dt = auto x {m:<5g} wall {r.wall_time:6.2f} s  cpu {r.counters['thread_cpu']:6.2f} s"
              f"  steps {r.counters['moving_steps']:>10d}  sticks {r.counters['sticks']:>7d}", flush=True)
    ref = runs[DT_FACTORS[-1]]
    conv = []
    for m in DT_FACTORS:
        cmp_ = compare(runs[m], ref) if m != DT_FACTORS[-1] else None
        r = runs[m]["result"]
        conv.append({"factor": m, "dt": auto * m, "wall_s": r.wall_time,
                     "cpu_s": r.counters["thread_cpu"], "counters": dict(r.counters),
                     "metrics": {k: runs[m]["total"][k] for k in SCALARS + ("mean_velocity",)},
                     "vs_finest": cmp_})
    # statistical errors of the finest itself, from its trajectory scatter
    (pf, w) = ref["per_traj"]
    n = conv_N
    ref_se = {k: float(np.std(pf[k], ddof=1) / math.sqrt(n)) for k in SCALARS}
    ref_l1_noise = float(np.sum(np.std(pf["density"], axis=0, ddof=1) / math.sqrt(n) * w)
                         * math.sqrt(2 / math.pi))
    orders = {}
    hs = [auto * m for m in DT_FACTORS]
    for key in SCALARS:
        q = [runs[m]["total"][key] for m in DT_FACTORS]
        se = [float(np.std(runs[m]["per_traj"][0][key], ddof=1) / math.sqrt(n)) for m in DT_FACTORS]
        signif = max(abs(c["vs_finest"][key]["rel"]) / max(c["vs_finest"][key]["rel_se"], 1e-300)
                     for c in conv[:-1])
        if signif < 2.0:  # no level differs from the finest by more than 2 sigma
            orders[key] = {"p": None, "p_se": None, "extrapolated": None,
                           "note": "differences within 2 sigma of the noise"}
            continue
        p, pse, q0 = fit_order(hs, q, se)
        orders[key] = {"p": p, "p_se": pse, "extrapolated": q0,
                       "extrapolated_rel_to_finest": None if q0 is None else q0 / q[-1] - 1}
    sel = [i for i, c in enumerate(conv[:-1])
           if c["vs_finest"]["L1"]["value"] > 2 * c["vs_finest"]["L1"]["noise_floor"]]
    if len(sel) >= 2:
        p, pse = fit_l1_order([hs[i] for i in sel],
                              [conv[i]["vs_finest"]["L1"]["bias_estimate"] for i in sel], hs[-1])
    else:
        p, pse = None, None
    orders["L1_pdf"] = {"p": p, "p_se": pse, "levels_used": [DT_FACTORS[i] for i in sel],
                        "note": "fit of the bias part of L1 ~ C (dt^p - dt_finest^p)"}
    report["convergence"] = {"V": V, "auto_dt": auto, "simulated_s_per_level": conv_T,
                             "trajectories": conv_N, "levels": conv, "finest_stat_error": ref_se,
                             "finest_L1_noise": ref_l1_noise, "observed_order": orders}
    print(f"  vs finest (dt = auto x {DT_FACTORS[-1]:g}); +- = 1 sigma from the paired "
          "trajectory-to-trajectory scatter")
    hdr = (f"  {'factor':>6} {'L1 P(v)':>8} {'noise':>7} {'bias~':>7} {'d stuck':>15} "
           f"{'d median T':>17} {'d med T(S>1e-4)':>17} {'d slips/1e5s':>15}")
    print(hdr)
    for c in conv[:-1]:
        v = c["vs_finest"]
        f = lambda k: f"{100 * v[k]['rel']:+6.2f}+-{100 * v[k]['rel_se']:.2f}%"  # noqa: E731
        print(f"  {c['factor']:>6g} {v['L1']['value']:8.4f} {v['L1']['noise_floor']:7.4f} "
              f"{v['L1']['bias_estimate']:7.4f} {f('stuck_fraction'):>15} {f('median_T'):>17} "
              f"{f('median_T_resolved'):>17} {f('slips'):>15}")
    fm = ref["total"]
    print(f"  finest: stuck {fm['stuck_fraction']:.5f}+-{ref_se['stuck_fraction']:.5f}, median T "
          f"{fm['median_T']:.4g}+-{ref_se['median_T']:.2g} s, median T(S>=1e-4) "
          f"{fm['median_T_resolved']:.4g}+-{ref_se['median_T_resolved']:.2g} s, slips/1e5 s "
          f"{fm['slips']:.0f} (resolved {fm['resolved_slips']:.0f}), L1 noise of P(v) "
          f"{ref_l1_noise:.4f}, <v>/V {fm['mean_velocity'] / V:.5f}")
    print("  observed order (fit Q = Q* + C dt^p, weighted by the scatter): " + ", ".join(
        (f"{k} p={o['p']:.2f}" + (f"+-{o['p_se']:.2f}" if o["p_se"] is not None else ""))
        if o["p"] is not None else f"{k} p=n/a"
        for k, o in orders.items()))
    for k in ("slips", "median_T", "median_T_resolved"):
        o = orders[k]
        if o.get("extrapolated_rel_to_finest") is not None:
            print(f"    {k}: dt -> 0 extrapolation differs from the finest by "
                  f"{100 * o['extrapolated_rel_to_finest']:+.1f} %")
    if not quick:  # is the finest level itself converged? one more level, same seeds
        deep = run("ours", V, auto / 16, conv_T / 2, conv_N)
        # the paired comparison needs the same simulated time: the finest level at that length
        fin2 = run("ours", V, auto * DT_FACTORS[-1], conv_T / 2, conv_N)
        cd = compare(fin2, deep)
        report["convergence"]["finest_vs_auto_over_16"] = cd
        f = lambda k: f"{100 * cd[k]['rel']:+6.2f}+-{100 * cd[k]['rel_se']:.2f}%"  # noqa: E731
        print(f"  check, auto x {DT_FACTORS[-1]:g} vs auto x 1/16 ({conv_T / 2:g} s): L1 "
              f"{cd['L1']['value']:.4f} (noise {cd['L1']['noise_floor']:.4f}), stuck "
              f"{f('stuck_fraction')}, median T {f('median_T')}, median T(S>1e-4) "
              f"{f('median_T_resolved')}, slips {f('slips')}, resolved slips "
              f"{f('resolved_slips')}", flush=True)

    # -- 3. plain fixed-step baseline ------------------------------------------------------
    print(f"\n[3] plain fixed-step semi-implicit Euler (stickslip.monte_carlo.fixed_step), same problem, "
          f"{plain_T:g} simulated s, {conv_N} trajectories, reference = ours at auto x "
          f"{DT_FACTORS[-1]:g}")
    scene = scene_for(V, 1e5)
    plain = []
    for m in plain_factors:
        pr = run("plain", V, auto * m, plain_T, conv_N)
        cmp_ = compare(pr, ref)
        r = pr["result"]
        plain.append({"factor": m, "dt": auto * m, "wall_s": r.wall_time,
                      "cpu_s": r.counters["thread_cpu"], "cpu_per_1e5s": r.counters["thread_cpu"] * 1e5 / r.simulated_time,
                      "counters": {"moving_steps": r.counters["moving_steps"],
                                   "stuck_steps": r.counters["sticks"],
                                   "stops": r.counters["located_stops"]},
                      "ns_per_step": 1e9 * r.counters["thread_cpu"] / (r.counters["moving_steps"] + r.counters["sticks"]),
                      "metrics": {k: pr["total"][k] for k in SCALARS + ("mean_velocity",)},
                      "vs_ref": cmp_})
        v = cmp_
        f = lambda k: f"{100 * v[k]['rel']:+6.2f}+-{100 * v[k]['rel_se']:.2f}%"  # noqa: E731
        print(f"  plain dt = auto x {m:<6g} cpu/1e5 s {plain[-1]['cpu_per_1e5s']:6.2f} s "
              f"({plain[-1]['ns_per_step']:.0f} ns/step incl. stuck steps)  L1 {v['L1']['value']:.4f}"
              f" (noise {v['L1']['noise_floor']:.4f})  stuck {f('stuck_fraction')}  median T "
              f"{f('median_T')}  med T(S>1e-4) {f('median_T_resolved')}  slips {f('slips')}",
              flush=True)
    # ours at the same reference, the same way (paired against the same finest run)
    ours_at = {}
    for c in conv[:-1]:
        ours_at[c["factor"]] = c
    # accuracy figure of merit: the worst of L1 bias, |stuck|, |median T (resolved)| (relative)

    def worst(v):
        return max(v["L1"]["bias_estimate"], abs(v["stuck_fraction"]["rel"]),
                   abs(v["median_T_resolved"]["rel"]))

    ours_err = worst(ours_at[1.0]["vs_finest"])
    ok = [p_ for p_ in plain if worst(p_["vs_ref"]) <= max(ours_err, TARGET)]
    choice = ok[0] if ok else plain[-1]
    ours_cpu = ours_at[1.0]["cpu_s"] * 1e5 / conv_T
    ratio_cpu = ours_cpu / choice["cpu_per_1e5s"]
    # time the chosen baseline on the 1e5-s target exactly as ours (4 trajectories, 2 threads)
    best_plain = None
    for _ in range(repeats):
        tr = run("plain", V, choice["dt"], 1e5, scene.run["trajectories"], seed=scene.run["seed"])
        if best_plain is None or tr["result"].wall_time < best_plain:
            best_plain = tr["result"].wall_time
    ratio_wall = target["wall_s"] / best_plain
    report["baseline"] = {"compile_s": plain_compile, "simulated_s": plain_T, "levels": plain,
                          "ours_worst_error_at_auto": ours_err, "chosen_factor": choice["factor"],
                          "chosen_worst_error": worst(choice["vs_ref"]),
                          "chosen_meets": bool(ok),
                          "ours_cpu_per_1e5s_at_auto": ours_cpu,
                          "ratio_cpu_ours_over_plain": ratio_cpu,
                          "plain_target_wall_s": best_plain,
                          "ratio_wall_ours_over_plain": ratio_wall}
    print(f"  ours at auto dt: worst error {100 * ours_err:.2f} % (max of L1 bias, |d stuck|, "
          f"|d median T(S>1e-4)|); plain at auto x {choice['factor']:g}: "
          f"{100 * worst(choice['vs_ref']):.2f} %{'' if ok else ' (none of the plain levels reaches it)'}")
    print(f"  wall, 1e5 s target: ours {target['wall_s']:.3f} s, plain {best_plain:.3f} s -> "
          f"ours/plain = {ratio_wall:.3f}; cpu per 1e5 s from the sweep: ours {ours_cpu:.2f} s, "
          f"plain {choice['cpu_per_1e5s']:.2f} s -> {ratio_cpu:.3f}; plain compile "
          f"{plain_compile:.2f} s")

    # -- cost model: cpu = a * moving steps + b * sticks (from the dt sweep) -------------
    A = np.array([[c["counters"]["moving_steps"], c["counters"]["sticks"]] for c in conv], float)
    y = np.array([c["cpu_s"] for c in conv])
    (a_ns, b_us), *_ = np.linalg.lstsq(A, y, rcond=None)
    report["cost_model"] = {"ns_per_moving_step": a_ns * 1e9, "us_per_stick_event": b_us * 1e6,
                            "note": "least squares cpu = a steps + b sticks over the dt sweep"}
    print(f"\n  cost model over the dt sweep: {a_ns * 1e9:.0f} ns per moving step + "
          f"{b_us * 1e6:.1f} us per stick event (stop location + release + hooks)")

    # -- 4. table and JSON -----------------------------------------------------------------
    print("\n[4] summary")
    print(f"  {'what':<44} {'value':>14}")
    rows = [
        ("compile time, our kernel (s)", f"{speed[0]['compile_s']:.2f}"),
        ("compile time, plain kernel (s)", f"{plain_compile:.2f}"),
    ]
    for s in speed:
        rows.append((f"ns/moving step, V={s['V']:g}", f"{s['ns_per_step']:.0f}"))
        rows.append((f"us cpu/stick (all in), V={s['V']:g}", f"{s['us_per_stick_all_in']:.1f}"))
    rows += [
        ("marginal ns/step | us/stick (fit)", f"{a_ns * 1e9:.0f} | {b_us * 1e6:.1f}"),
        ("target wall, V=1e-3, 1e5 s, 2 cores (s)", f"{target['wall_s']:.3f}"),
        ("L1 P(v) at auto vs finest (noise)",
         f"{ours_at[1.0]['vs_finest']['L1']['value']:.4f} ({ours_at[1.0]['vs_finest']['L1']['noise_floor']:.4f})"),
        ("d stuck fraction at auto (%)",
         f"{100 * ours_at[1.0]['vs_finest']['stuck_fraction']['rel']:+.3f}"),
        ("d median T(S>1e-4) at auto (%)",
         f"{100 * ours_at[1.0]['vs_finest']['median_T_resolved']['rel']:+.2f}"),
        ("d median T (all slips) at auto (%)",
         f"{100 * ours_at[1.0]['vs_finest']['median_T']['rel']:+.2f}"),
        ("observed order L1 | stuck | med T(S>1e-4)",
         " | ".join("n/a" if orders[k]["p"] is None else f"{orders[k]['p']:.2f}"
                    for k in ("L1_pdf", "stuck_fraction", "median_T_resolved"))),
        ("plain dt chosen (auto x)", f"{choice['factor']:g}"),
        ("wall ratio ours/plain (1e5 s target)", f"{ratio_wall:.3f}"),
        ("cpu ratio ours/plain (sweep)", f"{ratio_cpu:.3f}"),
    ]
    for a, b in rows:
        print(f"  {a:<44} {b:>14}")
    report["load_end"] = load()
    report["total_wall_s"] = time.perf_counter() - t_all
    with report_lock():  # the matched study's section is kept, not overwritten
        if REPORT.exists():
            old = json.loads(REPORT.read_text())
            if "matched_accuracy" in old:
                report["matched_accuracy"] = old["matched_accuracy"]
        write_atomic(REPORT, report)
    print(f"\n  wrote {REPORT} ({report['total_wall_s']:.0f} s total; {load()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

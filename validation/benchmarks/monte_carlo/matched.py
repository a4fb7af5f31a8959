"""The matched-accuracy study: work-precision curves of the kernel and the plain loop at
V = 1e-3, 1e-2, 0.1 against the kernel at auto dt / 16, and the speed-ups read off them."""

from __future__ import annotations

import math

import numpy as np

from stickslip.monte_carlo import effects
from stickslip.monte_carlo.effects import automatic_dt
from stickslip.monte_carlo.observers import log_edges
from validation.benchmarks.benchlib import load
from validation.benchmarks.monte_carlo.runs import run, scene_for

#: slip quantiles compared (the 2 % criterion of issue 22), under the scene's slip definition
SLIP_QUANTILES = (0.25, 0.5, 0.75, 0.9)
#: the P(v) error is taken over the central 99 % of the reference's moving time
PDF_RANGE = (0.005, 0.995)
#: per V: simulated s per level (full size; quick = 1/20), reference dt divisor, our and plain
#: dt factors. Chosen so each V stays under ~3 min CPU at full size.
#: dt / auto: coarse levels too, whose errors stand above the noise floors, so that each
#: method's error-cost curve is measured where it is not hidden in noise.
MATCHED = {
    1e-3: (2e6, 16, (16.0, 8.0, 4.0, 2.0, 1.0, 0.5), (4.0, 2.0, 1.0, 0.25)),
    1e-2: (4e5, 16, (16.0, 8.0, 4.0, 2.0, 1.0, 0.5), (4.0, 2.0, 1.0, 0.25)),
    1e-1: (1e5, 16, (16.0, 8.0, 4.0, 2.0, 1.0, 0.5), (4.0, 2.0, 1.0, 0.25)),
}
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
    return {
        "C_NOISE": MATCHED_REF_C_NOISE,
        "C_NOISE_RELEASE": MATCHED_REF_C_NOISE,
        "C_RELEASE_FLOOR": MATCHED_REF_C_NOISE**2,
    }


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
    mref = MonteCarloReference(
        V=ref["problem"].V,
        dt=ref["dt"],
        duration=0.0,
        stuck_fractions=np.asarray(pr["stuck_fraction"]),
        densities=dr,
        edges=edges,
    )
    mask = mref.bulk()
    ma, mr = da.mean(0)[mask], dr.mean(0)[mask]
    sig = np.hypot(da.std(0, ddof=1)[mask] / math.sqrt(len(da)), mref.velocity_pdf_sem[mask]) / mr
    rel = ma / mr - 1.0
    mid = np.sqrt(edges[1:] * edges[:-1])[mask]
    i = int(np.argmax(np.abs(rel)))
    bias = np.sqrt(np.maximum(rel * rel - sig * sig, 0.0))
    j = int(np.argmax(bias))
    return {
        "worst_bin": float(abs(rel[i])),
        "worst_bin_signed": float(rel[i]),
        "worst_bin_v": float(mid[i]),
        "worst_bin_z": float(rel[i] / sig[i]),
        "worst_bin_bias": float(bias[j]),
        "worst_bin_bias_v": float(mid[j]),
        "worst_bin_se": float(sig[j]),
    }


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
    ssa, ssr = (
        np.std(x["per_traj"][0]["stuck_fraction"], ddof=1)
        / math.sqrt(len(x["per_traj"][0]["stuck_fraction"]))
        for x in (a, ref)
    )
    stuck_se = math.hypot(ssa, ssr) / sr
    # the part of each quantile difference above its noise, as for the L1 (the largest of 8
    # noisy differences is mostly noise)
    qbias = np.sqrt(np.maximum(dq * dq - se * se, 0.0))
    return {
        "L1_99": l1,
        "L1_99_noise": floor,
        "L1_99_bias": bias,
        "quantile_log_ratio": dict(zip(names, dq.tolist())),
        "quantile_se": dict(zip(names, se.tolist())),
        "max_quantile": float(np.max(np.abs(dq))),
        "max_quantile_se": float(se[int(np.argmax(np.abs(dq)))]),
        "max_quantile_bias": float(np.max(qbias)),
        "stuck_rel": (sa - sr) / sr,
        "stuck_rel_se": stuck_se,
        "stuck_bias": math.sqrt(max(((sa - sr) / sr) ** 2 - stuck_se**2, 0.0)),
        "slips": int(sum(map(len, ga))),
        "ref_slips": int(sum(map(len, gr))),
        **worst_bin(a, ref),
        "worst": max(bias, float(np.max(qbias))),
    }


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
    for key, err in (
        ("speedup_at_matched_accuracy", "worst"),
        ("speedup_L1_only", "L1_99_bias"),
        ("speedup_worst_bin", "worst_bin_bias"),
    ):
        plain = [(r[err], r["cpu_per_1e5s"]) for r in lv if r["kind"] == "plain"]
        out = []
        for r in lv:
            if r["kind"] != "ours":
                continue
            c, extra = cost_at(plain, r[err])
            out.append(
                {
                    "factor": r["factor"],
                    "error": r[err],
                    "ours_cpu_per_1e5s": r["cpu_per_1e5s"],
                    "plain_cpu_per_1e5s": c,
                    "plain_over_ours": None if c is None else c / r["cpu_per_1e5s"],
                    "extrapolated": extra,
                }
            )
        study[key] = out


#: the error measures of the matched comparison: (error, its noise, how many noises make it
#: measured). The L1 bias counts once it reaches the L1 noise floor (the expected L1 of pure
#: noise); the stuck-fraction and quantile biases at 2 standard errors.
ERROR_MEASURES = {
    "L1 P(v)": ("L1_99_bias", "L1_99_noise", 1.0),
    "worst bin P(v)": ("worst_bin_bias", "worst_bin_se", 2.0),
    "stuck fraction": ("stuck_bias", "stuck_rel_se", 2.0),
    "slip quantiles": ("max_quantile_bias", "max_quantile_se", 2.0),
}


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
            rows.append(
                {
                    "plain_factor": r["factor"],
                    "error": r[err],
                    "noise": r[noise],
                    "resolved": bool(r[err] >= n_sig * r[noise] and r[err] > 0),
                    "plain_cpu": r["cpu_per_1e5s"],
                    "ours_cpu": c,
                    "plain_over_ours": None if c is None else r["cpu_per_1e5s"] / c,
                    "extrapolated": extra,
                }
            )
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


def _matched_level(kind, f, j, V, auto, T, N, ref) -> dict:
    """One level of the matched study: its cost and errors against ``ref``, printed."""
    out = run(kind, V, auto * f, T, N, seed=7001 + j)
    r = out["result"]
    e = matched_errors(out, ref)
    row = {
        "kind": kind,
        "factor": f,
        "dt": auto * f,
        "cpu_per_1e5s": r.counters["thread_cpu"] * 1e5 / T,
        "moving_steps": int(r.counters["moving_steps"]),
        "ns_per_step": 1e9
        * r.counters["thread_cpu"]
        / max(r.counters["moving_steps"] + (r.counters["sticks"] if kind == "plain" else 0), 1),
        **e,
    }
    print(
        f"  {kind:<5} dt=auto x {f:<7g} cpu/1e5 s {row['cpu_per_1e5s']:7.2f}  L1_99 "
        f"{e['L1_99']:.4f} (noise {e['L1_99_noise']:.4f}, bias~ {e['L1_99_bias']:.4f})  "
        f"max|dq| {100 * e['max_quantile']:.2f}+-{100 * e['max_quantile_se']:.2f} %  stuck "
        f"{100 * e['stuck_rel']:+.3f}+-{100 * e['stuck_rel_se']:.3f} %  worst bin "
        f"{100 * e['worst_bin_signed']:+.2f} % at {e['worst_bin_v']:.2g} (z "
        f"{e['worst_bin_z']:+.1f}; bias~ {100 * e['worst_bin_bias']:.2f} %)  worst "
        f"{100 * e['worst']:.2f} %",
        flush=True,
    )
    return row


def _print_matched(st) -> None:
    """The speed-ups at the plain loop's levels and at matched accuracy, one line each."""
    for measure, rows in st["at_plain_levels"].items():
        for a in rows:
            c = a["ours_cpu"]
            print(
                f"  [{measure}] at the plain loop's error at dt/auto {a['plain_factor']:g} "
                f"({a['error']:.3g}, noise {a['noise']:.2g}"
                f"{'' if a['resolved'] else ', not resolved: an upper bound'}): plain "
                f"{a['plain_cpu']:.2f} s, ours "
                + (
                    "n/a"
                    if c is None
                    else f"{c:.2f} s per 1e5 s -> plain/ours {a['plain_over_ours']:.2f}"
                    f"{' (extrapolated)' if a['extrapolated'] else ''}"
                ),
                flush=True,
            )
    for key, label in (
        ("speedup_at_matched_accuracy", "worst"),
        ("speedup_L1_only", "L1"),
        ("speedup_worst_bin", "worst bin"),
    ):
        for sp in st[key]:
            c = sp["plain_cpu_per_1e5s"]
            print(
                f"  matched ({label}) at ours auto x {sp['factor']:g} (error "
                f"{100 * sp['error']:.2f} %): plain "
                + (
                    "n/a"
                    if c is None
                    else f"{c:.2f} s per 1e5 s -> plain/ours = "
                    f"{sp['plain_over_ours']:.2f}{' (extrapolated)' if sp['extrapolated'] else ''}"
                ),
                flush=True,
            )


def matched_study(V, quick):
    """Work-precision curves of ours and the plain loop at one V (see :data:`MATCHED`)."""
    T, div, ours_f, plain_f = MATCHED[V]
    T = T * MATCHED_SCALE / (20 if quick else 1)
    N = MATCHED_TRAJECTORIES
    auto = automatic_dt(scene_for(V, 1e3), V)
    print(
        f"\n[matched accuracy] V={V:g}: auto dt {auto:.4g} s, {T:g} simulated s per level, {N} "
        f"trajectories, reference = ours at auto/{div} with C_NOISE and C_NOISE_RELEASE x "
        f"{MATCHED_REF_C_NOISE:g}; {load()}",
        flush=True,
    )
    for kind in ("ours", "plain"):
        run(kind, V, auto, 10.0, 2)  # compile outside the timings
    ref = with_constants(reference_constants(), run, "ours", V, auto / div, T, N, seed=7000)
    ref_cpu = ref["result"].counters["thread_cpu"] * 1e5 / T
    print(f"  reference: cpu {ref_cpu:.2f} s per 1e5 s", flush=True)
    levels = []
    for j, (kind, f) in enumerate([("ours", f) for f in ours_f] + [("plain", f) for f in plain_f]):
        levels.append(_matched_level(kind, f, j, V, auto, T, N, ref))
    st = {"levels": levels}
    add_speedups(st)
    add_plain_level_speedups(st)
    _print_matched(st)
    return {
        "V": V,
        "auto_dt": auto,
        "simulated_s_per_level": T,
        "trajectories": N,
        "reference": {
            "dt": auto / div,
            "cpu_per_1e5s": ref_cpu,
            "seed": 7000,
            **{k: getattr(effects, k) * m for k, m in reference_constants().items()},
        },
        "levels": levels,
        "speedup_at_matched_accuracy": st["speedup_at_matched_accuracy"],
        "speedup_L1_only": st["speedup_L1_only"],
        "speedup_worst_bin": st["speedup_worst_bin"],
        "at_plain_levels": st["at_plain_levels"],
        "error_definition": "worst of: L1 of P(v | moving) over the central 99 % of the "
        "reference's moving time (bias part, sqrt(max(d^2 - sigma^2, 0)) per bin), and the "
        "|ln ratio| of the slip duration and size quantiles "
        + ", ".join(f"{q:g}" for q in SLIP_QUANTILES)
        + " (default slip definition); "
        "beside it, the worst P(v) bin from 1e-6 rad/s (worst_bin*, relative, unconditional "
        "P(v)) and each measure at the plain loop's levels (at_plain_levels)",
        "load": load(),
    }

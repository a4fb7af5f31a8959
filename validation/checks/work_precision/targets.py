"""Which method reaches a target accuracy first: the measured costs, the Monte Carlo's cost
models (bias and sampling per dt factor; bin by bin for the worst-bin measures) and the
target tables by wall and by CPU time."""

from __future__ import annotations

import math

import numpy as np

from validation.checks.work_precision.settings import BIN_QUANTITIES, RESOLVED_SHARE, TARGETS


def cost_to_reach(points, target):
    """Least wall time among measured (error, wall) points with error <= target, else None."""
    ok = [w for e, w in points if e is not None and math.isfinite(e) and e <= target]
    return min(ok) if ok else None


def resolves(ref_error, target) -> bool:
    """Whether a reference whose own error is ``ref_error`` (None: exact) can judge ``target``:
    its error at most RESOLVED_SHARE of it (a NaN or infinite error resolves nothing)."""
    return ref_error is None or (math.isfinite(ref_error) and ref_error <= RESOLVED_SHARE * target)


def first_to_target(resolved: bool, mc_cost, fp_cost, mc_extrapolated=False):
    """Which method reaches a target first, from the costs (s) of the two (None: not reached):
    "monte_carlo" (with " (extrapolated)" where its cost is), "fokker_planck", None where
    neither reaches it, "not resolved" where the reference cannot judge it; a tie goes to the
    Fokker-Planck."""
    if not resolved:
        return "not resolved"
    if mc_cost is None and fp_cost is None:
        return None
    if fp_cost is None or (mc_cost is not None and mc_cost < fp_cost):
        return "monte_carlo" + (" (extrapolated)" if mc_extrapolated else "")
    return "fokker_planck"


def targets_table(scene_name, quantity, mc_pts, fp_pts, mc_fit=None, ref_error=None):
    """For each target accuracy: which method reaches it first (measured points), and at what
    wall time; an MC cost extrapolated by the fitted sampling law wall ~ error^(1/slope) is
    given separately (when the bias floor is below the target). With ``ref_error`` (the
    reference's own error), a target it does not resolve (see :func:`resolves`) has
    ``first`` "not resolved"."""
    rows = []
    for t in TARGETS:
        mc, fp = cost_to_reach(mc_pts, t), cost_to_reach(fp_pts, t)
        ext = None
        if mc_fit is not None and t > mc_fit.get("floor", 0.0):
            a, s = mc_fit["a"], mc_fit["slope"]  # error = a * wall^s
            if s < 0:
                ext = (t / a) ** (1.0 / s)
        first = first_to_target(resolves(ref_error, t), mc, fp)
        rows.append(
            {
                "scene": scene_name,
                "quantity": quantity,
                "target": t,
                "mc_wall": mc,
                "fp_wall": fp,
                "mc_wall_extrapolated": ext,
                "first": first,
                **({} if ref_error is None else {"reference_error": ref_error}),
            }
        )
    return rows


def mc_cost_model(levels, quantity) -> dict:
    """Per dt factor, the fit error^2 = bias^2 + c^2 / T over its simulated times T (least
    squares, both terms >= 0) and the CPU per simulated second; returns {factor: fit}."""
    out = {}
    for f in sorted({lv["factor"] for lv in levels}):
        sel = [lv for lv in levels if lv["factor"] == f and math.isfinite(lv["errors"][quantity])]
        if len(sel) < 2:
            continue
        x = np.array([1.0 / lv["T"] for lv in sel])
        y = np.array([lv["errors"][quantity] ** 2 for lv in sel])
        (c2, b2), *_ = np.linalg.lstsq(np.vstack([x, np.ones_like(x)]).T, y, rcond=None)
        if b2 < 0:  # no measurable bias: sampling alone
            b2, c2 = 0.0, float(np.sum(x * y) / np.sum(x * x))
        if c2 < 0:  # no measurable sampling trend: the bias alone
            c2, b2 = 0.0, float(np.mean(y))
        out[f] = {
            "bias": math.sqrt(b2),
            "c": math.sqrt(c2),
            "cpu_per_s": float(np.mean([lv["cpu"] / lv["T"] for lv in sel])),
            "wall_per_s": float(np.mean([lv["wall"] / lv["T"] for lv in sel])),
            "T_range": [min(lv["T"] for lv in sel), max(lv["T"] for lv in sel)],
        }
    return out


def mc_bin_model(levels, ref_density, masks, draws=4000, seed=2006) -> dict:
    """Per dt factor, the worst-bin errors predicted bin by bin: each bin's bias (the
    simulated-time-weighted mean of the runs' relative errors, less its own sampling
    variance) and sampling spread s_b (a run of T seconds scatters by s_b / sqrt(T)); the RMS
    over ``draws`` normal draws of max_b |bias_b + s_b Z_b / sqrt(T)| on a grid of T gives
    each measure's error against T. Returns {quantity: {factor: fit}} like mc_cost_model."""
    rng = np.random.default_rng(seed)
    T_grid = np.logspace(3, 11, 161)
    out = {q: {} for q in BIN_QUANTITIES}
    for f in sorted({lv["factor"] for lv in levels}):
        sel = [lv for lv in levels if lv["factor"] == f]
        T = np.array([lv["T"] for lv in sel for _ in lv["densities"]])
        used = masks["bulk"] | masks["tail"]  # other bins stay 0: never judged
        rel = np.zeros((len(T), used.size))
        rel[:, used] = [
            np.asarray(d)[used] / ref_density[used] - 1.0 for lv in sel for d in lv["densities"]
        ]
        if len(T) < 3:
            continue
        bias = np.sum(rel * T[:, None], axis=0) / T.sum()
        s2 = np.sum((rel - bias) ** 2 * T[:, None], axis=0) / (len(T) - 1)
        var_bias = s2 / T.sum()  # the sampling variance of the weighted mean
        bias = np.sign(bias) * np.sqrt(np.maximum(bias**2 - var_bias, 0.0))
        sb = np.sqrt(s2)
        cpu = float(np.mean([lv["cpu"] / lv["T"] for lv in sel]))
        wall = float(np.mean([lv["wall"] / lv["T"] for lv in sel]))
        for q, mask in (("pdf_worst_bin", masks["bulk"]), ("pdf_far_tail", masks["tail"])):
            if not mask.any():
                continue
            z = rng.standard_normal((draws, int(mask.sum())))
            pred = [
                float(
                    np.sqrt(
                        np.mean(
                            np.max(np.abs(bias[mask] + sb[mask] * z / math.sqrt(t)), axis=1) ** 2
                        )
                    )
                )
                for t in T_grid
            ]
            out[q][f] = {
                "bias": float(np.abs(bias[mask]).max()),
                "bias_at": float(
                    np.asarray(levels[0]["run"]["edges"])[:-1][mask][
                        int(np.abs(bias[mask]).argmax())
                    ]
                ),
                "spread": float(sb[mask].max()),
                "cpu_per_s": cpu,
                "wall_per_s": wall,
                "T_range": [float(T.min()), float(T.max())],
                "T_grid": T_grid.tolist(),
                "pred": pred,
            }
    return out


def mc_model_cost(model, target):
    """The least modelled CPU time to ``target`` over the dt factors: (cpu, wall, factor,
    simulated s, extrapolated?) or None where every factor's bias is above the target."""
    best = None
    for f, m in model.items():
        if "pred" in m:  # the bin-by-bin model: the shortest T predicted within the target
            ok = [t for t, e in zip(m["T_grid"], m["pred"]) if e <= target]
            if not ok:
                continue
            T = ok[0]
        elif target <= m["bias"]:
            continue
        else:
            T = m["c"] ** 2 / (target**2 - m["bias"] ** 2)
        T = max(T, m["T_range"][0])  # no cheaper than the shortest run measured
        cand = (m["cpu_per_s"] * T, m["wall_per_s"] * T, f, T, T > m["T_range"][1] * 1.0001)
        if best is None or cand[0] < best[0]:
            best = cand
    return best


def resolved_targets_table(scene_name, quantity, ref_error, mc_levels, mc_model, fp_points):
    """Per target: is it resolved by the reference (its own error at most RESOLVED_SHARE of
    the target), the Monte Carlo's least CPU time to it (measured levels, and the fitted
    model, flagged where extrapolated), the Fokker-Planck's (measured solves), which is first
    by CPU time and by what factor."""
    rows = []
    for t in TARGETS:
        resolved = resolves(ref_error, t)
        meas = [lv for lv in mc_levels if lv["errors"][quantity] <= t]
        mc_meas = min(meas, key=lambda lv: lv["cpu"]) if meas else None
        mod = mc_model_cost(mc_model, t) if mc_model else None
        fps = [p for p in fp_points if p["error"] <= t]
        fp = min(fps, key=lambda p: p["cpu"]) if fps else None
        mc_cpu = mod[0] if mod else (mc_meas["cpu"] if mc_meas else None)
        first = first_to_target(resolved, mc_cpu, fp["cpu"] if fp else None, bool(mod and mod[4]))
        margin = (mc_cpu / fp["cpu"]) if (mc_cpu and fp) else None
        rows.append(
            {
                "scene": scene_name,
                "quantity": quantity,
                "target": t,
                "reference_error": ref_error,
                "resolved": resolved,
                "mc_cpu_measured": mc_meas["cpu"] if mc_meas else None,
                "mc_measured_at": (
                    {"dt_factor": mc_meas["factor"], "simulated_s": mc_meas["T"]}
                    if mc_meas
                    else None
                ),
                "mc_cpu": mc_cpu,
                "mc_wall": mod[1] if mod else (mc_meas["wall"] if mc_meas else None),
                "mc_dt_factor": mod[2] if mod else (mc_meas["factor"] if mc_meas else None),
                "mc_simulated_s": mod[3] if mod else (mc_meas["T"] if mc_meas else None),
                "mc_extrapolated": bool(mod and mod[4]),
                "fp_cpu": fp["cpu"] if fp else None,
                "fp_wall": fp["wall"] if fp else None,
                "fp_grid": fp["label"] if fp else None,
                "first": first,
                "mc_over_fp_cpu": margin,
            }
        )
    return rows

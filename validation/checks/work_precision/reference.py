"""The references of couette-2006 at V = 0.01: the long fine-dt Monte-Carlo run (L1,
stuck fraction, median slip duration), the independent fine-dt runs that choose the
bins, and the Hermite form extrapolated to zero cell size (the worst-bin measures)."""

from __future__ import annotations

import math
import time

import numpy as np

from validation.checks.work_precision.measures import observed_order, worst_rel
from validation.checks.work_precision.settings import _CACHE, COUETTE, COUETTE_OVER, P_CLIP, THREADS
from validation.checks.work_precision.sweeps import mc_run


def couette_reference(size) -> dict:
    """A long fine-dt Monte Carlo run of couette-2006 at V = 0.01 (cached per process)."""
    key = ("couette_ref", size.quick)
    if key not in _CACHE:
        T, f, traj = size.pick((4e5, 0.5, 8), (4e6, 0.25, 16))
        r = mc_run(COUETTE, T, f, seed=20060, trajectories=traj)
        r["what"] = (
            f"Monte Carlo, dt = auto x {f:g} = {r['dt']:.3g} s, {T:g} simulated s, "
            f"{traj} trajectories (seed 20060)"
        )
        _CACHE[key] = r
    return _CACHE[key]


# --- the worst bin: P(v) bin by bin over the range holding 99 % of the moving time (issue 21)
#
# Bins: the Monte Carlo's velocity_pdf bins (10 a decade, 1e-6 to 100 rad/s), the same for
# every run and solve; the 99 % range and the far tail are chosen once, by the independent
# Monte-Carlo reference (MonteCarloReference.bulk), and kept for every run judged.


def couette_mc_reference(size):
    """Independent fine-dt Monte-Carlo runs of couette-2006 at V = 0.01 (cached per process):
    they choose the bins and check the Fokker-Planck reference, judging nothing else."""
    from stickslip.fokker_planck import monte_carlo_reference

    key = ("couette_mc_ref", size.quick)
    if key not in _CACHE:
        runs, T, div = size.pick((8, 5e4, 8), (16, 1e5, 16))
        c0, w0 = time.process_time(), time.perf_counter()
        ref = monte_carlo_reference(
            COUETTE,
            COUETTE_OVER["V"],
            runs=runs,
            duration=T,
            effects=COUETTE_OVER["effects"],
            seed=70000,
            dt_divisor=div,
            threads=THREADS,
        )
        _CACHE[key] = {
            "ref": ref,
            "cpu": time.process_time() - c0,
            "wall": time.perf_counter() - w0,
            "divisor": div,
        }
    return _CACHE[key]


def fp_reference(levels, truncation, masks) -> dict:
    """The Hermite form extrapolated to the zero cell size from its three finest levels.

    ``levels``: the Hermite sweep (``grid["refine"]`` increasing); ``truncation``: a solve at
    more modes beside the level of equal refine. The observed order p comes from the worst-bin
    changes between the three finest levels; the reference is the Richardson extrapolation of
    the two finest with that p, bin by bin. Its own error, per measure, is the largest relative
    change from the extrapolation of the two next-finest levels (the error of a coarser
    estimate: an upper estimate) plus the change with the mode count."""
    lv = sorted(levels, key=lambda x: x["grid"]["refine"])[-3:]
    r = [x["grid"]["refine"] for x in lv]
    P = [np.asarray(x["run"]["density"], float) for x in lv]
    S = [float(x["run"]["stuck"]) for x in lv]
    d_coarse = worst_rel(P[0], P[1], masks["bulk"])
    d_fine = worst_rel(P[1], P[2], masks["bulk"])
    p = observed_order(r, d_coarse, d_fine)
    p_used = min(max(p, P_CLIP[0]), P_CLIP[1]) if math.isfinite(p) else 1.0
    g_fine, g_coarse = (r[2] / r[1]) ** p_used - 1.0, (r[1] / r[0]) ** p_used - 1.0
    ext = P[2] + (P[2] - P[1]) / g_fine
    ext_coarse = P[1] + (P[1] - P[0]) / g_coarse
    stuck = S[2] + (S[2] - S[1]) / g_fine
    stuck_coarse = S[1] + (S[1] - S[0]) / g_coarse
    same = next(x for x in levels if x["grid"]["refine"] == truncation["grid"]["refine"])
    sel = masks["bulk"] | masks["tail"]
    dN, e_ext = np.zeros_like(ext), np.zeros_like(ext)
    dN[sel] = np.abs(
        np.asarray(truncation["run"]["density"])[sel] / np.asarray(same["run"]["density"])[sel]
        - 1.0
    )
    e_ext[sel] = np.abs(ext_coarse[sel] / ext[sel] - 1.0)
    err = {
        "pdf_worst_bin": float((e_ext + dN)[masks["bulk"]].max()),
        "pdf_far_tail": float((e_ext + dN)[masks["tail"]].max())
        if masks["tail"].any()
        else math.nan,
        "stuck_fraction": abs(stuck_coarse - stuck)
        + abs(truncation["run"]["stuck"] - same["run"]["stuck"]),
    }
    return {
        "density": ext,
        "stuck": stuck,
        "edges": lv[0]["run"]["edges"],
        "order": p,
        "order_used": p_used,
        "refine": r,
        "changes": [d_coarse, d_fine],
        "error": err,
        "modes": [same["run"]["grid"].get("modes"), truncation["run"]["grid"].get("modes")],
        "truncation_change": {
            "pdf_worst_bin": float(dN[masks["bulk"]].max()),
            "pdf_far_tail": float(dN[masks["tail"]].max()) if masks["tail"].any() else math.nan,
        },
        "extrapolation_change": {"pdf_worst_bin": float(e_ext[masks["bulk"]].max())},
    }

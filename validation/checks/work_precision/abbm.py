"""Check ``work_precision_abbm``: the Monte Carlo and the 1-D Fokker-Planck solver against the
exact Gamma law of the ABBM limit."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from validation.checks.work_precision.figures import figure
from validation.checks.work_precision.measures import gamma_reference, slope
from validation.checks.work_precision.records import order_row
from validation.checks.work_precision.settings import _CACHE, ABBM, SAMPLING_BAND, SECTION
from validation.checks.work_precision.sweeps import dt_sweep, fp_sweep, mc_row, mc_run, sample_sweep
from validation.checks.work_precision.targets import targets_table
from validation.suite import CheckResult, check


def abbm_study(size) -> dict:
    """MC and FP work-precision for abbm against the exact Gamma law (cached per process)."""
    key = ("abbm", size.quick)
    if key in _CACHE:
        return _CACHE[key]
    from stickslip.scene import load_scene

    sc = load_scene(ABBM)
    p = sc.values(sc.drives[0])
    tcorr = p["gamma"] / p["k"]  # velocity correlation time of the CIR process (s)
    probe = mc_run(ABBM, 10.0, 16.0, seed=3)
    ref = gamma_reference(probe["edges"])
    # dt sweep at a fixed, large simulated time: P(v) is sampled at step ends from the exact
    # CIR transition, so it has no dt bias; the median slip duration is resolution-limited
    factors = size.pick((16.0, 4.0, 1.0), (64.0, 16.0, 4.0, 1.0, 0.25))
    T_dt = size.pick(4000.0, 16000.0)
    dt_rows, dt_lvls = dt_sweep(ABBM, ref, None, T_dt, factors, 1 / tcorr)
    med = [lv["run"]["median_T"] for lv in dt_lvls]
    dts = [lv["dt"] for lv in dt_lvls]
    for lv in dt_lvls:
        dt_rows.append(
            mc_row(
                ABBM,
                "median_T",
                "dt",
                lv["run"],
                None,
                None,
                1 / tcorr,
                value=lv["run"]["median_T"],
                note="no converged reference: median ~ dt",
            )
        )
    # sampling sweep at dt = 16 x auto (unbiased for P(v), see the dt sweep)
    durations = size.pick(
        (500.0, 2000.0, 8000.0, 32000.0), (500.0, 2000.0, 8000.0, 32000.0, 128000.0)
    )
    R = size.pick(4, 6)
    s_rows, s_lvls = sample_sweep(ABBM, ref, None, durations, R, 16.0, 1 / tcorr)
    # FP grid refinement
    nvs = size.pick((25, 50, 100, 200, 400), (25, 50, 100, 200, 400, 800, 1600))
    fp_rows, fp_lvls = fp_sweep(ABBM, [{"nv": n} for n in nvs], ref)
    out = {
        "ref": ref,
        "dt_rows": dt_rows,
        "dt_levels": dt_lvls,
        "s_rows": s_rows,
        "s_levels": s_lvls,
        "fp_rows": fp_rows,
        "fp_levels": fp_lvls,
        "median_T": med,
        "dts": dts,
        "tcorr": tcorr,
        "T_dt": T_dt,
        "durations": durations,
        "R": R,
        "nvs": nvs,
    }
    _CACHE[key] = out
    return out


@check
def work_precision_abbm(size):
    """The abbm scene's records: the Monte Carlo's orders, the Fokker-Planck's, and the
    targets with their figure (rows into :data:`SECTION`)."""
    t0 = time.perf_counter()
    st = abbm_study(size)
    SECTION["references"][ABBM] = (
        f"exact Gamma law, c = {st['ref']['c']:.4g}, v* = {st['ref']['v_star']:.4g} rad/s, on the "
        "MC's logarithmic bins (atoms below 1e-6 and above 100 rad/s included); stuck fraction 0; "
        "median slip duration: no converged reference (it scales with dt)"
    )
    SECTION["monte_carlo"] += st["dt_rows"] + st["s_rows"]
    SECTION["fokker_planck"] += st["fp_rows"]
    results = abbm_mc_records(st) + [abbm_fp_record(st)]
    fig = abbm_targets_figure(size, st)
    SECTION["figures"].append(fig)
    results[0].figures.append(fig)
    for r in results:
        r.wall_time = (time.perf_counter() - t0) / len(results)
    return results, {"work_precision": SECTION}


def _sampling_record(st) -> tuple:
    """P(v)'s L1 against simulated time: the sampling order record, the levels' T and errors."""
    # sampling error: slope of the RMS error (vs the exact law) against simulated time
    T = [lv["T"] for lv in st["s_levels"]]
    e = [lv["errors"]["pdf_L1"] for lv in st["s_levels"]]
    s, se = slope(T, e)
    o = order_row(ABBM, "monte_carlo", "pdf_L1", "samples", s, se, SAMPLING_BAND, True)
    rec = CheckResult(
        "work_precision_abbm_mc_sampling_order",
        o["passed"],
        s,
        -0.5,
        list(SAMPLING_BAND),
        f"slope of log(RMS L1 error of P(v) vs the exact Gamma law) against log(simulated time), "
        f"{st['R']} seeds per level, T = {T} s, dt = 16 x auto",
        "the sampling error of a time average of an ergodic process falls as N^-1/2; the band "
        "allows for the scatter of an RMS over a few seeds",
        details={"errors": e, "slope_se": se},
    )
    return rec, T, e


def _dt_bias_record(st, T, e) -> CheckResult:
    """P(v)'s L1 against dt: no bias beyond 3x the sampling noise at that simulated time."""
    # dt: P(v) shows no bias -- every level within 3 sigma of the sampling noise at that length
    noise = np.interp(math.log(st["T_dt"]), np.log(T), np.log(e))
    noise = math.exp(noise)
    e_dt = [lv["errors"]["pdf_L1"] for lv in st["dt_levels"]]
    s_dt, _ = slope(st["dts"], e_dt)
    ok = max(e_dt) <= 3 * noise
    order_row(
        ABBM,
        "monte_carlo",
        "pdf_L1",
        "dt",
        s_dt,
        None,
        None,
        False,
        "no dt bias: the CIR transition is sampled exactly; the L1 is the sampling noise",
    )
    return CheckResult(
        "work_precision_abbm_mc_dt_bias",
        ok,
        max(e_dt),
        3 * noise,
        "<= 3 x sampling noise",
        f"L1 error of P(v) vs the exact law at dt = auto x {list(st['dt_levels'][i]['factor'] for i in range(len(e_dt)))}"
        f", {st['T_dt']:g} simulated s each",
        "the overdamped abbm kernel samples the exact CIR transition (scaled non-central chi^2), "
        "so P(v) has no time-step bias: the error at any dt is the sampling noise of that "
        f"simulated time ({noise:.3g}, from the sampling sweep)",
        details={"errors": e_dt, "dts": st["dts"], "slope": s_dt},
    )


def _median_record(st) -> CheckResult:
    """The median slip duration against dt: resolution-limited, slope ~ 1."""
    s_med, se_med = slope(st["dts"], st["median_T"])
    om = order_row(
        ABBM,
        "monte_carlo",
        "median_T",
        "dt",
        s_med,
        se_med,
        (0.7, 1.3),
        True,
        "median slip duration ~ dt^p: not convergent (resolution-limited)",
    )
    return CheckResult(
        "work_precision_abbm_mc_median_T_resolution",
        om["passed"],
        s_med,
        1.0,
        [0.7, 1.3],
        "slope of log(median slip duration) against log(dt) (threshold 1e-4 v*)",
        "slips of the overdamped CIR velocity are excursions above a threshold far below what any "
        "practical step resolves (P(T) ~ T^-(2-c) down to the threshold's time scale ~3e-5 s): "
        "the median is set by the sampling step, ~ dt^1; there is no converged reference, so its "
        "error is not part of the work-precision diagram",
        details={"median_T": st["median_T"]},
    )


def abbm_mc_records(st) -> list:
    """The Monte Carlo's three abbm records: the sampling order of P(v)'s L1, P(v)'s absent dt
    bias and the median slip duration's resolution limit."""
    results = []
    rec, T, e = _sampling_record(st)
    results.append(rec)
    results.append(_dt_bias_record(st, T, e))
    results.append(_median_record(st))
    return results


def abbm_fp_record(st) -> CheckResult:
    """The 1-D Fokker-Planck solver's order against the number of cells."""
    nvs = [lv["run"]["stats"].get("unknowns", n) for lv, n in zip(st["fp_levels"], st["nvs"])]
    efp = [lv["errors"]["pdf_L1"] for lv in st["fp_levels"]]
    sf, sfe = slope(nvs, efp)
    of = order_row(
        ABBM,
        "fokker_planck",
        "pdf_L1",
        "grid",
        sf,
        sfe,
        (-3.0, -1.0),
        True,
        "slope of the L1 error against the number of cells nv",
    )
    return CheckResult(
        "work_precision_abbm_fp_order",
        of["passed"],
        sf,
        -2.0,
        [-3.0, -1.0],
        f"slope of log(L1 error of P(v), FP vs exact Gamma law) against log(nv), nv = {nvs}",
        "Scharfetter-Gummel fluxes on a geometric grid are second order in the log-cell size; "
        "the band allows first order from the power-law first cell",
        details={"errors": efp, "wall": [lv["run"]["wall"] for lv in st["fp_levels"]]},
    )


def abbm_targets_figure(size, st) -> str:
    """The abbm targets (into :data:`SECTION`) and the figure of error against wall time; returns
    the figure's path."""
    mc_pts = [(lv["errors"]["pdf_L1"], lv["wall"]) for lv in st["s_levels"]]
    fp_pts = [(lv["errors"]["pdf_L1"], lv["run"]["wall"]) for lv in st["fp_levels"]]
    dt_pts = [(lv["errors"]["pdf_L1"], lv["run"]["wall"]) for lv in st["dt_levels"]]
    sw, _ = slope([w for _, w in mc_pts], [e for e, _ in mc_pts])
    a = math.exp(np.mean([math.log(e_) - sw * math.log(w_) for e_, w_ in mc_pts]))
    SECTION["targets"] += targets_table(
        ABBM, "pdf_L1", mc_pts, fp_pts, {"a": a, "slope": sw, "floor": 0.0}
    )
    return figure(
        Path(size.out) / "work_precision_abbm.png",
        "work-precision, abbm (V = 0.01, c = 0.144): error against wall time (log-log)",
        [
            (
                "P(v): L1 error vs exact Gamma law",
                {
                    "MC (samples sweep, dt = 16 auto)": mc_pts,
                    "MC dt sweep (%g s)" % st["T_dt"]: dt_pts,
                    "FP (nv sweep)": fp_pts,
                },
            ),
            (
                "median slip duration (value, s) vs wall: no convergence in dt",
                {
                    "MC dt sweep": [
                        (m, lv["run"]["wall"]) for m, lv in zip(st["median_T"], st["dt_levels"])
                    ]
                },
            ),
        ],
    )

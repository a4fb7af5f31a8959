"""Check ``work_precision_couette``: the full model, couette-2006 at V = 0.01, both methods
and both full-model Fokker-Planck forms, with the worst-bin measures of P(v) (issue 21)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from validation.checks.work_precision.figures import figure
from validation.checks.work_precision.measures import bin_errors, bin_masks, slope
from validation.checks.work_precision.records import order_record, order_row
from validation.checks.work_precision.reference import (
    couette_mc_reference,
    couette_reference,
    fp_reference,
)
from validation.checks.work_precision.settings import (
    _CACHE,
    AGREEMENT_ALPHA,
    BIN_QUANTITIES,
    COUETTE,
    DT_BAND,
    EXTRA_MODES,
    FP_FORMS,
    FP_LABELS,
    HERMITE_REFINE,
    P_CLIP,
    RESOLVED_SHARE,
    SAMPLING_BAND,
    SECTION,
    TRUNCATION_REFINE,
    V_MIN_BINS,
    XU_REFINE,
)
from validation.checks.work_precision.sweeps import (
    dt_sweep,
    fp_solve,
    fp_sweep,
    mc_matrix,
    mc_row,
    sample_sweep,
)
from validation.checks.work_precision.targets import (
    mc_bin_model,
    mc_cost_model,
    resolved_targets_table,
    targets_table,
)
from validation.suite import CheckResult, check


def couette_study(size) -> dict:
    key = ("couette", size.quick)
    if key in _CACHE:
        return _CACHE[key]
    ref = couette_reference(size)
    ref_med = ref["median_T"]
    # the mean stick-slip period: simulated time per slip of the reference
    period = ref["simulated_s"] / max(ref["slips"], 1)
    factors = size.pick((4.0, 2.0, 1.0), (8.0, 4.0, 2.0, 1.0, 0.5))
    T_dt = size.pick(1e5, 1e6)
    dt_rows, dt_lvls = dt_sweep(COUETTE, ref, ref_med, T_dt, factors, 1 / period)
    durations = size.pick((5e3, 2e4, 8e4), (5e3, 2e4, 8e4, 3.2e5))
    R = size.pick(4, 8)
    s_rows, s_lvls = sample_sweep(COUETTE, ref, ref_med, durations, R, 1.0, 1 / period)
    # each full-model form by name (its own automatic grid, whatever that is) refined by the
    # scene key fp.refine (every cell count times r, the graded u cells' growth to its root):
    # up to it (quick), past it to 8x its unknowns
    refine = {"xu": size.pick(*XU_REFINE), "hermite": size.pick(*HERMITE_REFINE)}
    grids = {form: [{"coords": form, "refine": r} for r in refine[form]] for form in FP_FORMS}
    fp_rows, fp_forms = [], {}
    for form in FP_FORMS:
        rows, fp_forms[form] = fp_sweep(COUETTE, grids[form], ref, form=form)
        fp_rows += rows
    # the worst-bin measures: bins chosen by independent fine-dt runs, judged against the
    # Hermite form extrapolated to zero cell size (its error estimated, see fp_reference)
    from stickslip.fokker_planck.forms.hermite import DEFAULT_HERMITE

    mcref = couette_mc_reference(size)
    masks = bin_masks(mcref["ref"])
    modes = DEFAULT_HERMITE[2] + EXTRA_MODES
    trunc_grid = {"coords": "hermite", "refine": TRUNCATION_REFINE, "modes": modes}
    trunc = {"grid": trunc_grid, "run": fp_solve(COUETTE, trunc_grid, ref["edges"])}
    fpref = fp_reference(fp_forms["hermite"], trunc, masks)
    fpref["agreement"] = mcref["ref"].statistical_agreement(
        fpref["density"], fpref["stuck"], alpha=AGREEMENT_ALPHA
    )
    matrix, factors, m_durations, m_R = mc_matrix(size, fpref, masks)
    fp_bins = []
    for form, levels in fp_forms.items():
        for lv in levels:
            e = bin_errors(lv["run"]["density"], fpref["density"], masks)
            fp_bins.append(
                {
                    "form": form,
                    "refine": lv["grid"]["refine"],
                    "errors": e,
                    "cpu": lv["run"]["cpu"],
                    "wall": lv["run"]["wall"],
                    "run": lv["run"],
                    "label": f"{form} refine {lv['grid']['refine']:g}",
                    "pdf_L1_row": lv["rows"]["pdf_L1"],
                }
            )
    out = {
        "ref": ref,
        "period": period,
        "dt_rows": dt_rows,
        "dt_levels": dt_lvls,
        "s_rows": s_rows,
        "s_levels": s_lvls,
        "fp_rows": fp_rows,
        "fp_forms": fp_forms,
        "T_dt": T_dt,
        "durations": durations,
        "R": R,
        "grids": grids,
        "mcref": mcref,
        "masks": masks,
        "fpref": fpref,
        "truncation": trunc,
        "matrix": matrix,
        "m_factors": factors,
        "m_durations": m_durations,
        "m_R": m_R,
        "fp_bins": fp_bins,
    }
    _CACHE[key] = out
    return out


@check
def work_precision_couette(size):
    """The couette-2006 records: the Monte Carlo's sampling and dt orders, the Fokker-Planck
    forms' grid orders, the worst-bin measures (:func:`couette_bins`), the targets (rows into
    :data:`SECTION`) and the figure of error against wall time."""
    t0 = time.perf_counter()
    st = couette_study(size)
    ref = st["ref"]
    SECTION["references"][COUETTE] = (
        ref["what"] + f": stuck fraction {ref['stuck']:.5f}, median slip duration (S >= 1e-4 rad) "
        f"{ref['median_T']:.4g} s; it judges the L1, the stuck fraction and the median slip "
        f"duration, a target below {1 / RESOLVED_SHARE:g} x its own sampling error (from the "
        "seeds' scatter scaled to its length) not resolved."
    )
    SECTION["monte_carlo"] += st["dt_rows"] + st["s_rows"]
    SECTION["fokker_planck"] += st["fp_rows"]
    results = couette_sampling_records(size, st)
    dt_records, ref_noise = couette_dt_records(size, st)
    results += dt_records + couette_fp_records(st)
    panels = couette_targets(st, ref_noise)
    results += couette_bins(size, st)
    fig = figure(
        Path(size.out) / "work_precision_couette-2006.png",
        "work-precision, couette-2006, V = 0.01 (reference: long fine-dt MC): error "
        "against wall time (log-log)",
        panels,
    )
    SECTION["figures"].append(fig)
    results[0].figures.append(fig)
    for r in results:
        r.wall_time = (time.perf_counter() - t0) / len(results)
    return results, {"work_precision": SECTION}


def couette_sampling_records(size, st) -> list:
    """The Monte Carlo's sampling orders: the slope of the seeds' scatter of each quantity
    against the simulated time."""
    results = []
    T = [lv["T"] for lv in st["s_levels"]]
    # sampling: slope of the seed-to-seed scatter against the simulated time
    for q, name in (("pdf_L1", "pdf"), ("stuck_fraction", "stuck"), ("median_T", "median_T")):
        sc_ = [lv["scatter"][q] for lv in st["s_levels"]]
        s, se = slope(T, sc_)
        # P(v)'s L1 averages over the bins and is asserted in both modes; a scalar's scatter
        # from a few seeds is itself uncertain by ~1/sqrt(2(R-1)) (35 % for R = 4): asserted in
        # the full mode only (R = 8, 4 levels)
        assert_it = q == "pdf_L1" or not size.quick
        o = order_row(
            COUETTE,
            "monte_carlo",
            q,
            "samples",
            s,
            se,
            SAMPLING_BAND,
            assert_it,
            "slope of the seed-to-seed scatter (the sampling error) vs simulated time"
            + ("" if assert_it else " (reported, not asserted in quick mode)"),
        )
        results.append(
            order_record(
                o,
                f"work_precision_couette_mc_sampling_order_{name}",
                s,
                -0.5,
                list(SAMPLING_BAND),
                f"slope of log(sampling error of {q}) against log(simulated time), {st['R']} seeds "
                f"per level, T = {T} s, dt = auto",
                "time averages over an ergodic process: error ~ N^-1/2; the scatter of a standard "
                "deviation from a few seeds and the L1's small-count bins widen the band",
                details={
                    "scatter": sc_,
                    "error_vs_ref": [lv["errors"][q] for lv in st["s_levels"]],
                    "slope_se": se,
                },
            )
        )
    return results


def couette_dt_records(size, st) -> tuple[list, dict]:
    """The Monte Carlo's dt orders of each quantity, and the long reference run's own sampling
    error per quantity (from the seeds' scatter scaled to its length); the dt levels' rows get
    their bias estimate and noise."""
    results = []
    ref = st["ref"]
    T = [lv["T"] for lv in st["s_levels"]]
    # dt bias: the error against the reference beyond the sampling noise of the level and of
    # the reference; fit the order on the levels where it is significant (> 2 sigma)
    dts = [lv["dt"] for lv in st["dt_levels"]]
    ref_noise = {}  # the long run's own sampling error, per quantity (from the seeds' scatter)
    for q in ("pdf_L1", "stuck_fraction", "median_T"):
        sc_ = [lv["scatter"][q] for lv in st["s_levels"]]
        s_s, _ = slope(T, sc_)
        a = math.exp(np.mean([math.log(v) - s_s * math.log(t) for v, t in zip(sc_, T)]))
        sig = lambda t: a * t**s_s  # noqa: E731
        noise = math.hypot(sig(st["T_dt"]), sig(ref["simulated_s"]))
        ref_noise[q] = sig(ref["simulated_s"])
        err = [lv["errors"][q] for lv in st["dt_levels"]]
        bias = [math.sqrt(max(e * e - noise * noise, 0.0)) for e in err]
        sel = [i for i, e in enumerate(err) if e > 2 * noise]
        if len(sel) >= 2:
            p, pse = slope([dts[i] for i in sel], [bias[i] for i in sel])
        else:
            p, pse = None, None
        asserted = p is not None and not size.quick
        o = order_row(
            COUETTE,
            "monte_carlo",
            q,
            "dt",
            p,
            pse,
            DT_BAND,
            asserted,
            f"levels above 2 sigma noise ({noise:.3g}): {[st['dt_levels'][i]['factor'] for i in sel]}",
        )
        for lv, b in zip(st["dt_levels"], bias):
            lv["rows"][q].update(bias_estimate=b, noise=noise)
        results.append(
            order_record(
                o,
                f"work_precision_couette_mc_dt_order_{'pdf' if q == 'pdf_L1' else q}",
                p,
                1.0,
                list(DT_BAND),
                f"observed order of the dt bias of {q} (error vs the reference minus the noise "
                f"{noise:.3g}, in quadrature), dt = auto x {[lv['factor'] for lv in st['dt_levels']]}, "
                f"{st['T_dt']:g} s each"
                + (
                    ""
                    if asserted
                    else " (reported, not asserted: "
                    + ("quick mode" if p is not None else "fewer than 2 levels above the noise")
                    + ")"
                ),
                "ROS2 is second order for the mechanics and the random force is split "
                "symmetrically (Strang), but the noise enters through the angle (sqrt(D v) dW, "
                "weak order 1 where that coupling dominates) and the stick/release events are "
                "located exactly: the band [0.5, 2.5] spans weak order 1 to the second order",
                details={"errors": err, "bias": bias, "dts": dts, "noise": noise},
            )
        )
    return results, ref_noise


def couette_fp_records(st) -> list:
    """Each full-model Fokker-Planck form's order against ``fp.refine``, judged by the long
    Monte-Carlo run."""
    results = []
    # FP: order against the grid, vs the MC reference, for each form
    for form, levels in st["fp_forms"].items():
        nv = [g["refine"] for g in st["grids"][form]]
        suffix = "" if form == "xu" else f"_{form}"
        for q in ("pdf_L1", "stuck_fraction"):
            e = [lv["errors"][q] for lv in levels]
            s, se = slope(nv, e)
            o = order_row(
                COUETTE,
                f"fokker_planck{suffix}",
                q,
                "grid",
                s,
                se,
                (-3.0, -0.3),
                True,
                f"{FP_LABELS[form]}: slope of the error vs the MC reference "
                "against the refinement factor fp.refine ("
                + (
                    "every cell count times it"
                    if form == "xu"
                    else "the v cells times it, the graded u cells' growths to its root"
                )
                + ")",
            )
            results.append(
                CheckResult(
                    f"work_precision_couette_fp_order_{'pdf' if q == 'pdf_L1' else 'stuck'}{suffix}",
                    o["passed"],
                    s,
                    -1.0,
                    [-3.0, -0.3],
                    f"{FP_LABELS[form]} (grid coords = {form}): slope of log(FP error of {q} vs the "
                    f"long MC run) against log(fp.refine), refine = {nv}",
                    "upwind transport (first order) with a limited second-order correction: the "
                    "error must fall with the grid at an order between ~0.3 and 3; it is measured "
                    "against a Monte Carlo whose own error (sampling) is far below the FP's",
                    details={
                        "errors": e,
                        "wall": [lv["run"]["wall"] for lv in levels],
                        "memory_MB": [lv["run"]["memory"] for lv in levels],
                        "stuck": [lv["run"]["stuck"] for lv in levels],
                        "unknowns": [lv["run"]["stats"].get("unknowns") for lv in levels],
                    },
                )
            )
    return results


def couette_targets(st, ref_noise) -> list:
    """The targets by wall time (both forms and each alone) and by CPU time (with the long run's
    resolution) into :data:`SECTION`; returns the figure's panels."""
    # combined figure and targets
    panels = []
    for q, title in (
        ("pdf_L1", "P(v) (moving): L1 error"),
        ("stuck_fraction", "stuck fraction: abs. error"),
        ("median_T", "median slip duration (S >= 1e-4 rad): rel. error"),
    ):
        mc_pts = [(lv["errors"][q], lv["wall"]) for lv in st["s_levels"]]
        dt_pts = [(lv["errors"][q], lv["run"]["wall"]) for lv in st["dt_levels"]]
        fp_by_form = (
            {
                form: [(lv["errors"][q], lv["run"]["wall"]) for lv in levels]
                for form, levels in st["fp_forms"].items()
            }
            if q != "median_T"
            else {}
        )
        series = {
            "MC (samples sweep, dt = auto)": mc_pts,
            f"MC dt sweep ({st['T_dt']:g} s)": dt_pts,
        }
        for form, pts in fp_by_form.items():
            series[f"FP {FP_LABELS[form]} (grid sweep)"] = pts
        panels.append((title, series))
        allmc = mc_pts + dt_pts
        sw, _ = slope([w for _, w in mc_pts], [lv["scatter"][q] for lv in st["s_levels"]])
        a = math.exp(
            np.mean(
                [math.log(lv["scatter"][q]) - sw * math.log(lv["wall"]) for lv in st["s_levels"]]
            )
        )
        floor = min(e for e, _ in allmc)
        # the Fokker-Planck's cost to a target: its cheaper form's (and each form's rows)
        fp_pts = [p for pts in fp_by_form.values() for p in pts]
        SECTION["targets"] += targets_table(
            COUETTE, q, allmc, fp_pts, {"a": a, "slope": sw, "floor": floor}, ref_error=ref_noise[q]
        )
        for form, pts in fp_by_form.items():
            SECTION["targets_by_form"] += [
                dict(row, fp_form=form)
                for row in targets_table(
                    COUETTE,
                    q,
                    allmc,
                    pts,
                    {"a": a, "slope": sw, "floor": floor},
                    ref_error=ref_noise[q],
                )
            ]
        # the same by CPU time, with the reference's resolution (the long run's sampling error)
        lv_old = [dict(lv, factor=1.0) for lv in st["s_levels"]] + [
            {
                "factor": lv["factor"],
                "T": lv["run"]["simulated_s"],
                "cpu": lv["run"]["cpu"],
                "wall": lv["run"]["wall"],
                "errors": lv["errors"],
            }
            for lv in st["dt_levels"]
        ]
        fp_old = [
            {
                "error": lv["errors"][q],
                "cpu": lv["run"]["cpu"],
                "wall": lv["run"]["wall"],
                "label": f"{form} refine {lv['grid']['refine']:g}",
            }
            for form, levels in st["fp_forms"].items()
            for lv in levels
            if q != "median_T"
        ]
        SECTION["targets_resolved"] += resolved_targets_table(
            COUETTE, q, ref_noise[q], lv_old, mc_cost_model(lv_old, q), fp_old
        )
    return panels


def couette_bins(size, st) -> list:
    """The worst-bin measures of couette-2006: the reference's description and its two checks,
    the rows, the targets by CPU time and their figure."""
    bins_reference_text(st)
    results = bins_reference_records(st)
    bins_rows(st)
    fig = bins_targets_figure(size, st)
    SECTION["figures"].append(fig)
    results[0].figures.append(fig)
    return results


def bins_reference_text(st) -> None:
    """What the worst-bin measures are judged against, into :data:`SECTION`'s references."""
    fpref, mcref, masks = st["fpref"], st["mcref"], st["masks"]
    mc = mcref["ref"]
    edges = np.asarray(mc.edges)
    bulk_v = edges[:-1][masks["bulk"]]
    tail_v = edges[:-1][masks["tail"]]
    ag = fpref["agreement"]
    SECTION["references"][f"{COUETTE} (P(v) bins)"] = (
        f"Hermite form extrapolated to zero cell size from fp.refine = {fpref['refine']} (observed "
        f"order {fpref['order']:.3g} of the worst-bin changes {fpref['changes'][0]:.3g}, "
        f"{fpref['changes'][1]:.3g}), its own error estimated at "
        f"{fpref['error']['pdf_worst_bin']:.2g} (worst bin), {fpref['error']['pdf_far_tail']:.2g} "
        f"(far tail; with modes {fpref['modes'][0]} -> {fpref['modes'][1]} at refine {TRUNCATION_REFINE:g}) and "
        f"{fpref['error']['stuck_fraction']:.2g} (stuck fraction {fpref['stuck']:.5f}); checked "
        f"against {mc.runs} independent runs of {mc.duration:g} s at dt = auto / "
        f"{mcref['divisor']:g}: max |z| {ag['max_z']:.3g} against {ag['critical']:.3g} over "
        f"{ag['bins']} bins, stuck z {ag['stuck_z']:.2g}, largest difference "
        f"{ag['max_rel']:.2g}. Bins: 10 a decade, the 99 % range {bulk_v[0]:.3g} to "
        f"{edges[:-1][masks['bulk']][-1] * 10**0.1:.3g} rad/s ({len(bulk_v)} bins), the far "
        f"tail {len(tail_v)} bins above. The Monte-Carlo runs share nothing with it; the "
        "Hermite levels do (their errors are the extrapolation's estimates of their own)."
    )


def bins_reference_records(st) -> list:
    """The extrapolated Hermite reference's checks: its agreement with the independent runs and
    the observed order of its levels."""
    fpref, mcref = st["fpref"], st["mcref"]
    mc = mcref["ref"]
    ag = fpref["agreement"]
    results = [
        CheckResult(
            "work_precision_couette_fp_reference_agreement",
            bool(ag["passed"]),
            ag["max_z"],
            0.0,
            ag["critical"],
            f"the worst-bin measures' reference (Hermite form extrapolated from fp.refine = "
            f"{fpref['refine']}) against {mc.runs} independent Monte-Carlo runs of {mc.duration:g} "
            f"simulated s at dt = auto / {mcref['divisor']:g}: largest |z| over the {ag['bins']} "
            f"bins of the 99 % range from {V_MIN_BINS:g} rad/s, and the stuck fraction's z "
            f"({ag['stuck_z']:.3g}, bound {ag['stuck_critical']:.3g})",
            f"statistical_agreement: Student-t bounds with {mc.runs - 1} degrees of freedom, "
            f"Bonferroni over the bins, false alarm {AGREEMENT_ALPHA:g} for the bins and as much "
            "for the stuck fraction: an exact reference fails with probability <= 2e-3 "
            "(the runs' own dt bias, measured below their noise at this step, counts against it)",
            details={
                "chi2_per_bin": ag["chi2_per_bin"],
                "max_rel": ag["max_rel"],
                "mc_cpu": mcref["cpu"],
                "mc_wall": mcref["wall"],
            },
        )
    ]
    p = fpref["order"]
    ok = math.isfinite(p) and P_CLIP[0] <= p <= P_CLIP[1]
    order_row(
        COUETTE,
        "fokker_planck_hermite",
        "pdf_worst_bin",
        "grid (reference)",
        p,
        None,
        P_CLIP,
        True,
        f"observed order of the worst-bin changes between fp.refine = "
        f"{fpref['refine']}: the basis of the reference's error estimate",
    )
    results.append(
        CheckResult(
            "work_precision_couette_fp_reference_order",
            ok,
            p,
            1.0,
            list(P_CLIP),
            f"observed order of the Hermite form's worst-bin changes over the 99 % range, "
            f"fp.refine = {fpref['refine']} (changes {fpref['changes']})",
            "the Richardson extrapolation and its error estimate hold in the asymptotic range: "
            "first-order upwind transport with a limited second-order correction gives 1 to 2; "
            "the band allows the limiter's mixture",
            details={
                "reference_error": fpref["error"],
                "truncation_change": fpref["truncation_change"],
                "modes": fpref["modes"],
            },
        )
    )
    return results


def bins_rows(st) -> None:
    """The worst-bin rows of every Monte-Carlo level and Fokker-Planck solve (the truncation
    check's among them) into :data:`SECTION`."""
    fpref, masks = st["fpref"], st["masks"]
    for lv in st["matrix"]:
        for q in BIN_QUANTITIES:
            SECTION["monte_carlo"].append(
                mc_row(
                    COUETTE,
                    q,
                    "dt x samples",
                    {**lv["run"], "wall": lv["wall"], "cpu": lv["cpu"]},
                    lv["errors"][q],
                    None,
                    1 / st["period"],
                    replicates=lv["R"],
                    note="RMS over the seeds of the worst bin against the FP reference",
                )
            )
    for b in st["fp_bins"]:  # each solve's worst-bin rows: its L1 row with the bin errors
        for q in BIN_QUANTITIES:
            SECTION["fokker_planck"].append(dict(b["pdf_L1_row"], quantity=q, error=b["errors"][q]))
    trunc = st["truncation"]["run"]
    for q in BIN_QUANTITIES:
        SECTION["fokker_planck"].append(
            {
                "scene": COUETTE,
                "quantity": q,
                "form": "hermite",
                "error": bin_errors(trunc["density"], fpref["density"], masks)[q],
                "wall_time": trunc["wall"],
                "cpu_time": trunc["cpu"],
                "memory": trunc["memory"],
                "peak_rss": trunc["peak_rss"],
                "grid": trunc["grid"],
                "unknowns": trunc["stats"].get("active_unknowns", trunc["stats"].get("unknowns")),
                "method": trunc["stats"].get("method"),
                "note": "truncation check (more modes)",
            }
        )


def bins_targets_figure(size, st) -> str:
    """The worst-bin targets by CPU time and wall time and the Monte Carlo's cost models into
    :data:`SECTION`; returns the path of their figure (CPU time)."""
    fpref, masks = st["fpref"], st["masks"]
    panels = []
    models = mc_bin_model(st["matrix"], fpref["density"], masks)
    for q, title in BIN_QUANTITIES.items():
        model = models[q]
        fp_pts = [
            {"error": b["errors"][q], "cpu": b["cpu"], "wall": b["wall"], "label": b["label"]}
            for b in st["fp_bins"]
        ]
        SECTION["targets_resolved"] += resolved_targets_table(
            COUETTE, q, fpref["error"][q], st["matrix"], model, fp_pts
        )
        SECTION["targets"] += targets_table(
            COUETTE,
            q,
            [(lv["errors"][q], lv["wall"]) for lv in st["matrix"]],
            [(b["errors"][q], b["wall"]) for b in st["fp_bins"]],
            ref_error=fpref["error"][q],
        )
        SECTION["mc_cost_models"] = SECTION.get("mc_cost_models", []) + [
            {
                "scene": COUETTE,
                "quantity": q,
                "dt_factor": f,
                **{k: v for k, v in m.items() if k not in ("T_grid", "pred")},
            }
            for f, m in model.items()
        ]
        series = {}
        for f in st["m_factors"]:
            series[f"MC dt = auto x {f:g} ({st['m_R']} seeds, RMS)"] = [
                (lv["errors"][q], lv["cpu"]) for lv in st["matrix"] if lv["factor"] == f
            ]
        for form in FP_FORMS:
            series[f"FP {FP_LABELS[form]} (fp.refine sweep)"] = [
                (b["errors"][q], b["cpu"]) for b in st["fp_bins"] if b["form"] == form
            ]
        panels.append((title, series, fpref["error"][q], model))
    return figure(
        Path(size.out) / "work_precision_couette-2006_bins.png",
        "couette-2006, V = 0.01: P(v) bin by bin against the extrapolated Hermite "
        "form (dotted: the Monte Carlo's bin-by-bin model, x100 beyond its runs)",
        panels,
        clock="cpu",
    )

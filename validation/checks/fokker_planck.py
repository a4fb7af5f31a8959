"""Check 3: the Monte Carlo against the Fokker-Planck solver for the full model.

For couette-2006 at V = 1e-4 ... 1e-1 and k = 0.12, 0.36, 0.9: the stuck fraction and P(v)
(moving part) of the stationary Fokker-Planck solution against the Monte Carlo's. Tolerances:
the target (stuck fraction: 0.01; STUCK_TOL_HERMITE where the Hermite form answers) or the
Fokker-Planck grid allowance (P(v): PDF_GRID_TOL_HERMITE for the Hermite form, the automatic
full-model form, PDF_GRID_TOL where the (v, x, u) finite volumes answer, PDF_GRID_TOL_2D for
the 2-D form: their measured errors at the automatic grid, over the range holding 99 % of the
moving time; the far
tail beyond is reported, not judged) plus the Monte Carlo's statistical error (run-to-run
scatter of independent runs, at dt/16 so that its own time-step bias stays out). The
Fokker-Planck grid is the solver's automatic one (``fp`` scene keys at 0).
"""

from __future__ import annotations

import time

import numpy as np

import stickslip as ss
from stickslip.fokker_planck.compare import MC_DT_DIVISOR, MC_DT_DIVISOR_STRICT
from validation.suite import CheckResult, check
from validation.tolerances import PDF_GRID_TOL, PDF_GRID_TOL_2D, PDF_GRID_TOL_HERMITE

FULL = "inertia,friction,brownian,confinement,stick"
UNCONFINED = "inertia,friction,brownian,stick"  # a = 0: the 2-D (v, u) form
ALPHA = 1e-3  # false-alarm rate of each comparison
STUCK_TOL = 0.01  # the target agreement of the stuck fraction (absolute), beyond MC noise
#: the same for a Hermite answer: issue 21's default-grid target 0.001 (measured -4e-4 at
#: V = 0.01 and +1.7e-4 at k = 0.9 against 16 dt/64 runs) plus the dt/16 references' own bias
STUCK_TOL_HERMITE = 0.002
#: the P(v) grid allowance of each form that can answer (stats["form_answered"])
PDF_TOL_BY_FORM = {"hermite": PDF_GRID_TOL_HERMITE, "xu": PDF_GRID_TOL, "vu": PDF_GRID_TOL_2D}


@check
def check_fokker_vs_monte_carlo(size):
    """The full model (3-D form)."""
    cases = [
        ("couette-2006", 1e-3),
        ("couette-2006", 1e-2),
        ("couette-2006", 1e-1),
        ("couette-2006-k0.12", 1e-2),
        ("couette-2006-k0.9", 1e-2),
    ]
    if not size.quick:
        cases.insert(0, ("couette-2006", 1e-4))
    return _compare(size, cases, FULL, "")


@check
def check_fokker_vs_monte_carlo_unconfined(size):
    """The model with a = 0 (2-D (v, u) form)."""
    cases = [
        ("couette-2006", 1e-3),
        ("couette-2006", 1e-2),
        ("couette-2006", 1e-1),
        ("couette-2006-k0.12", 1e-2),
        ("couette-2006-k0.9", 1e-2),
    ]
    return _compare(size, cases, UNCONFINED, "a0_")


@check
def check_fokker_2d_within_statistical_error(size):
    """The 2-D form refined until nothing but the Monte Carlo's own noise is left: P(v) on every
    bin of the 99 % range and the stuck fraction within the Student-t bound of 16 independent
    dt/64 runs (MonteCarloReference.statistical_agreement), no grid allowance."""
    # full: the slow test's sizes (fp.refine 4; 16 runs of SLOW_CASES' duration / 8, 2.5e4 /
    # 5e3 s); quick: one case at a tenth of that and refine 2 (measured: max z 1.8 of 6.2, 26 s)
    cases = (
        [("couette-2006", 1e-2, 2.5e4)]
        if size.quick
        else [("couette-2006", 1e-2, 2.5e4), ("couette-2006", 1e-1, 5e3)]
    )
    refine = size.pick(2.0, 4.0)
    runs = 16
    out = []
    for name, V, duration in cases:
        duration = size.pick(duration / 10.0, duration)
        t0 = time.perf_counter()
        mc = ss.monte_carlo_reference(
            name,
            V,
            runs=runs,
            duration=duration,
            effects=UNCONFINED,
            dt_divisor=MC_DT_DIVISOR_STRICT,
        )
        sol = ss.solve_stationary(
            ss.load_scene(name, {"effects": UNCONFINED, "V": V, "fp.refine": refine}), V
        )
        res = mc.statistical_agreement(sol.velocity_pdf(mc.edges), sol.stuck_fraction, ALPHA)
        out.append(
            CheckResult(
                f"fokker_a0_strict_V{V:g}",
                res["passed"],
                {
                    "max_z": round(res["max_z"], 2),
                    "stuck_z": round(res["stuck_z"], 2),
                    "chi2_per_bin": round(res["chi2_per_bin"], 2),
                    "max_rel": round(res["max_rel"], 4),
                },
                0.0,
                {"bins": round(res["critical"], 2), "stuck": round(res["stuck_critical"], 2)},
                f"P(v) on {res['bins']} bins (1e-6 rad/s to the 99 % point) and the stuck fraction, "
                f"2-D Fokker-Planck at fp.refine = {refine:g} ({sol.stats['unknowns']} unknowns) "
                f"against {runs} Monte-Carlo runs of {duration:g} s at dt/{MC_DT_DIVISOR_STRICT}, in "
                f"standard errors",
                f"the Student-t ({runs - 1} dof) quantile, Bonferroni over the bins, false alarm "
                f"{ALPHA:g} per test: the Monte Carlo's statistical error and nothing else",
                wall_time=time.perf_counter() - t0,
            )
        )
    return out


def _stuck_check(mc, sol, tag, runs, duration, t0, out):
    """The stuck-fraction record of one case; returns its form and the case's wall time (s)."""
    form = sol.stats["form_answered"]
    stuck_target = STUCK_TOL_HERMITE if form == "hermite" else STUCK_TOL
    se = mc.stuck_fraction_sem
    zq = mc.t_bound(ALPHA)
    tol = stuck_target + zq * se
    diff = sol.stuck_fraction - mc.stuck_fraction
    wall = time.perf_counter() - t0
    out.append(
        CheckResult(
            f"fokker_stuck_fraction_{tag}",
            bool(abs(diff) <= tol),
            float(sol.stuck_fraction),
            mc.stuck_fraction,
            float(tol),
            f"stuck fraction, Fokker-Planck ({form} form, "
            f"{sol.stats.get('unknowns')} unknowns, {sol.stats.get('wall_time', 0):.1f} s) against "
            f"the Monte Carlo ({runs} runs of {duration:g} s at dt/{MC_DT_DIVISOR:g})",
            f"the target {stuck_target:g} plus the Student-t ({runs - 1} dof, alpha {ALPHA:g}) multiple of the "
            f"Monte Carlo's standard error {se:.2g}",
            wall_time=wall / 2,
        )
    )
    return form, wall


def _pdf_check(mc, sol, tag, runs, form, wall, out):
    """The P(v) record of one case: the bulk against the grid allowance plus MC error."""
    edges = mc.edges
    fp = sol.velocity_pdf(edges)
    # 1e-6 rad/s to the velocity holding 99 % of the moving time, with the grid allowance
    # measured for the form that answered; the far tail beyond is reported
    ok, grid_tol, where = (
        mc.bulk(0.99),
        PDF_TOL_BY_FORM[form],
        "from 1e-6 rad/s to the velocity holding 99 % of the moving time",
    )
    nb = int(ok.sum())
    if nb == 0:  # no resolved bin: the check cannot pass
        out.append(
            CheckResult(
                f"fokker_velocity_pdf_{tag}",
                False,
                None,
                0.0,
                None,
                "P(v) moving part, Fokker-Planck against Monte Carlo",
                "no bin resolved by the Monte Carlo: run it longer",
                wall_time=wall / 2,
            )
        )
        return
    m, s = mc.velocity_pdf[ok], mc.velocity_pdf_sem[ok]
    zq_bin = mc.t_bound(ALPHA, nb)
    # excess over the grid allowance, in units of the bin's allowance + MC error
    allow = grid_tol * m + zq_bin * s
    ratio = np.abs(fp[ok] - m) / allow
    rel = np.abs(fp[ok] / m - 1.0)
    tail = mc.resolved(0.3) & ~ok & (edges[:-1] >= 1e-6)
    tail_rel = float(np.abs(fp[tail] / mc.velocity_pdf[tail] - 1.0).max()) if tail.any() else None
    out.append(
        CheckResult(
            f"fokker_velocity_pdf_{tag}",
            bool(ratio.max() <= 1.0),
            float(ratio.max()),
            0.0,
            1.0,
            f"P(v) moving part, Fokker-Planck against Monte Carlo on the {nb} log bins {where}: "
            f"largest |difference| over its allowance (largest relative difference "
            f"{rel.max():.2f}"
            + (
                f"; the far tail beyond the range, resolved to 30 %: {tail_rel:.2f})"
                if tail_rel is not None
                else ")"
            ),
            f"the Fokker-Planck grid allowance {grid_tol:g} (the {form} form's measured error "
            f"at the automatic grid) plus the Student-t ({runs - 1} dof, Bonferroni over {nb} bins, "
            f"family-wise false alarm {ALPHA:g}) multiple of the Monte Carlo's standard error",
            wall_time=wall / 2,
            details={
                "edges": edges,
                "fp": fp,
                "mc_mean": mc.velocity_pdf,
                "mc_se": mc.velocity_pdf_sem,
                "bulk": ok,
                "far_tail_max_rel": tail_rel,
            },
        )
    )


def _compare_case(size, runs, name, V, effects, prefix, out):
    """The MC reference and FP solve of one (scene, V) case; its records appended to ``out``."""
    t0 = time.perf_counter()
    # long enough for a few hundred slips of size >= 1e-4 rad per run
    duration = size.pick(2000.0, 10000.0) * max(1.0, (1e-2 / V) ** 0.5)
    # at dt/16: the automatic step's own small-v bias (~10 %) is not the FP's error
    mc = ss.monte_carlo_reference(
        name,
        V,
        runs=runs,
        duration=duration,
        effects=effects,
        trajectories=1,
        dt_divisor=MC_DT_DIVISOR,
    )
    scene = ss.load_scene(name, {"effects": effects, "V": V})
    tag = prefix + f"{name.replace('couette-2006', 'couette').replace('-k', '_k')}_V{V:g}"
    try:
        sol = ss.solve_stationary(scene, V)
    except ss.ResolutionError as exc:
        out.append(
            CheckResult(
                f"fokker_{tag}",
                False,
                None,
                None,
                None,
                "Fokker-Planck stationary solve",
                f"ResolutionError: {exc}",
            )
        )
        return
    form, wall = _stuck_check(mc, sol, tag, runs, duration, t0, out)
    _pdf_check(mc, sol, tag, runs, form, wall, out)


def _compare(size, cases, effects, prefix):
    runs = size.pick(8, 16)
    out = []
    for name, V in cases:
        _compare_case(size, runs, name, V, effects, prefix, out)
    return out

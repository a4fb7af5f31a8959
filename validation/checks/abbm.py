"""ABBM (domain-wall) limit: Monte Carlo and 1-D Fokker-Planck against the CIR / Gamma law.

docs/model.md §8: with I -> 0, v0 -> 0, a -> 0 the velocity is a CIR process,
gamma dv = k (V - v) dt - sqrt(D v) dW, with stationary law Gamma(c, v*), c = 2 gamma k V / D,
v* = D / (2 k gamma); slips (excursions of v above a small threshold) have
P(T) ~ T^-(2-c), P(S) ~ S^-(3-c)/2 at small scales (notebook 03).

Independent runs are made as a sweep of identical V entries (each entry its own seed stream).
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.special import gammainc

import stickslip as ss
from validation.suite import CheckResult, check

K0, GAMMA, D, F0 = 0.36, 0.20, 0.01, 0.55
I_PAPER = 0.03


def c_of(k, V):
    return 2 * GAMMA * k * V / D


def vstar_of(k):
    return D / (2 * k * GAMMA)


def gamma_cdf(v, c, vs):
    return gammainc(c, np.asarray(v, float) / vs)


def abbm_runs(
    V, k, nrun, duration, threshold=1e-5, bins=5, observe="velocity_pdf,slips", seed=1990, dt=None
):
    """``nrun`` independent one-trajectory runs of the abbm preset (a sweep of equal V)."""
    ov = {
        "V": ",".join([repr(float(V))] * nrun),
        "k": k,
        "trajectories": 1,
        "duration": float(duration),
        "bins_per_decade": bins,
        "slip_threshold": float(threshold),
        "observe": observe,
        "seed": seed,
    }
    if dt is not None:
        ov["dt"] = float(dt)
    scene = ss.load_scene("abbm", ov)
    return ss.simulate(scene, threads=2).runs


def bin_masses(run):
    """[mass below v_min incl. stuck, mass per bin..., mass above v_max] of one run."""
    vp = run.velocity_pdf
    e = vp["edges"]
    return np.r_[
        vp["mass_below"] + run.stuck_fraction, vp["density"] * np.diff(e), vp["mass_above"]
    ]


def gamma_masses(edges, c, vs):
    F = gamma_cdf(edges, c, vs)
    return np.r_[F[0], np.diff(F), 1 - F[-1]]


# -------------------------------------------------------------------------------------------
# 1. P(v): Monte Carlo against the Gamma law
# -------------------------------------------------------------------------------------------

#: relative error of the exponent c in the negative control's wrong law Gamma((1 + 5 %) c, v*)
WRONG_C = 0.05
#: false-alarm rate of the projection test (two-sided)
ALPHA_PROJ = 1e-3


def replica_law_test(m, th, min_mass, zlim, alpha_proj=ALPHA_PROJ, direction=None):
    """Test that R independent replicas' bin masses have the expectation ``th`` (a given law).

    ``m`` (R, B): per-replica mass per bin; ``th`` (B,): the law's masses; bins with
    ``th > min_mass`` (and non-zero scatter) are tested.  Two statistics, each over the R
    independent replicas, so the correlation between the bins of a replica (a trajectory that
    dwells at some v fills neighbouring bins together) never enters their null laws:

    - per bin, Student's ``t = (mean - th) / (s / sqrt(R))`` ~ t_{R-1}; reject if
      ``max |t| >= zlim``. Bonferroni over the B' tested bins bounds its false-alarm rate by
      ``B' P(|t_{R-1}| >= zlim)`` whatever the correlation;
    - the projection ``y_r = w . (m_r - th)`` of each replica on a direction ``w`` fixed by the
      law alone (default: the change of the masses with the Gamma exponent, in the chi-square
      metric 1/th), whose replicas are independent scalars: ``t = mean(y) / (s_y / sqrt(R))``
      ~ t_{R-1}, reject at two-sided level ``alpha_proj``.  This collects a small deviation
      spread over many bins, which the mean of z^2 over bins was meant to see (but whose null
      law depends on the unknown bin correlations).

    The t laws hold for Gaussian replicas: each replica's masses are time averages over many
    relaxation times (min_mass keeps bins visited for >= 2 of them per run), so the central
    limit applies.  Returns a dict with the statistics, thresholds, the false-alarm bound
    ``alpha`` (the sum of the two) and ``rejected``.
    """
    from scipy import stats

    m = np.asarray(m, float)
    R = m.shape[0]
    mean, sem = m.mean(0), m.std(0, ddof=1) / math.sqrt(R)
    use = (th > min_mass) & (sem > 0)
    t_bins = (mean - th)[use] / sem[use]
    max_t = float(np.abs(t_bins).max())
    alpha_bins = float(use.sum() * 2 * stats.t.sf(zlim, R - 1))
    w = np.zeros_like(th) if direction is None else np.asarray(direction, float)
    w = np.where(use, w / np.where(th > 0, th, 1.0), 0.0)
    y = (m - th) @ w
    t_proj = float(y.mean() / (y.std(ddof=1) / math.sqrt(R))) if np.any(w) else 0.0
    t_proj_lim = float(stats.t.isf(alpha_proj / 2, R - 1))
    return {
        "replicas": R,
        "bins": int(use.sum()),
        "max_t": max_t,
        "t_lim": zlim,
        "t_proj": t_proj,
        "t_proj_lim": t_proj_lim,
        "alpha_bins": alpha_bins,
        "alpha_proj": alpha_proj,
        "alpha": alpha_bins + alpha_proj,
        "rejected": bool(max_t >= zlim or abs(t_proj) >= t_proj_lim),
        "t": t_bins.round(3).tolist(),
        # the criterion this test replaces, for the record (its null law is unknown)
        "mean_t2": float(np.mean(t_bins**2)),
    }


def gamma_exponent_direction(edges, c, vs, rel=1e-6):
    """d(masses)/dc of Gamma(c, v*) on the bins of :func:`bin_masses` (central difference)."""
    return (gamma_masses(edges, c * (1 + rel), vs) - gamma_masses(edges, c * (1 - rel), vs)) / (
        2 * rel * c
    )


@check
def check_abbm_pdf_mc(size):
    Vs = size.pick((0.003, 0.01, 0.03), (0.003, 0.01, 0.03))
    ks = (0.36, 1.0)
    nrun = size.pick(12, 16)
    out = []
    for k in ks:
        for V in Vs:
            t0 = time.perf_counter()
            c, vs = c_of(k, V), vstar_of(k)
            # relaxation times gamma/k per run
            dur = size.pick(2000.0, 6000.0) * GAMMA / k
            runs = abbm_runs(V, k, nrun, dur, observe="velocity_pdf")
            edges = runs[0].velocity_pdf["edges"]
            m = np.array([bin_masses(r) for r in runs])
            # bins whose expected time per run is >= 2 relaxation times gamma/k: below that most
            # runs never visit the bin, the per-run fraction is far from Gaussian and the t-test
            # does not apply (the sem underestimates); and never below 1e-4 of the time
            mth = max(1e-4, 2.0 * (GAMMA / k) / dur)
            # max |t| over ~30 bins: Bonferroni bound 30 P(|t_11| >= 6) = 0.28 % (quick),
            # 30 P(|t_15| >= 5) = 0.47 % (full); the projection adds 0.1 %
            zlim = size.pick(6.0, 5.0)
            direction = gamma_exponent_direction(edges, c, vs)
            res = replica_law_test(m, gamma_masses(edges, c, vs), mth, zlim, direction=direction)
            # negative control: the same replicas against a 5 % wrong exponent must be rejected
            cw = c * (1 + WRONG_C)
            wrong = replica_law_test(
                m,
                gamma_masses(edges, cw, vs),
                mth,
                zlim,
                direction=gamma_exponent_direction(edges, cw, vs),
            )
            mv = np.array([r.mean_velocity for r in runs])
            passed = not res["rejected"] and wrong["rejected"]
            out.append(
                CheckResult(
                    f"abbm_pdf_mc_V{V:g}_k{k:g}",
                    passed,
                    [round(res["max_t"], 3), round(abs(res["t_proj"]), 3)],
                    [0.0, 0.0],
                    [zlim, round(res["t_proj_lim"], 3)],
                    f"time fraction per log bin (5/decade, lowest bin [0, 1e-6) incl. stuck time) of the "
                    f"abbm MC vs Gamma(c={c:.3f}, v*={vs:.4f}), {nrun} independent runs of {dur:g} s "
                    f"({dur * k / GAMMA:g} relaxation times) each: measured [max|t| over {res['bins']} bins "
                    f"holding > {mth:.1e} of the time, |t| of the projection on dP/dc]; negative control "
                    f"Gamma({cw:.4f}, v*) (exponent {100 * WRONG_C:g} % off): max|t| {wrong['max_t']:.2f}, "
                    f"|t_proj| {abs(wrong['t_proj']):.2f}, {'rejected' if wrong['rejected'] else 'NOT rejected'}",
                    f"both statistics are over the {nrun} independent runs, so the correlation between bins "
                    f"does not enter their t_{nrun - 1} null laws: false-alarm rate <= {res['alpha']:.2%} "
                    f"(Bonferroni over {res['bins']} bins {res['alpha_bins']:.2%} + projection "
                    f"{res['alpha_proj']:.1%}); passes if the Gamma law is accepted and the wrong "
                    f"exponent rejected",
                    wall_time=time.perf_counter() - t0,
                    details={
                        "c": c,
                        "vstar": vs,
                        "runs": nrun,
                        "duration_per_run": dur,
                        "sample_size": {
                            "runs": nrun,
                            "duration_per_run_s": dur,
                            "relaxation_times_per_run": dur * k / GAMMA,
                        },
                        "false_alarm_rate": res["alpha"],
                        "test": res,
                        "negative_control": {"c": cw, **wrong},
                        "mean_velocity": float(mv.mean()),
                        "mean_velocity_sem": float(mv.std(ddof=1) / math.sqrt(nrun)),
                        "stuck_fraction_max": float(max(r.stuck_fraction for r in runs)),
                    },
                )
            )
    return out


# -------------------------------------------------------------------------------------------
# 2. P(v): the 1-D Fokker-Planck solver against the Gamma law
# -------------------------------------------------------------------------------------------


def _abbm_fp_case(solve_stationary, edges, V: float, k: float) -> CheckResult:
    """One (V, k) case: the 1-D FP density at nv = 100, 200, 400 against the Gamma law."""
    t0 = time.perf_counter()
    name = f"abbm_pdf_fp_V{V:g}_k{k:g}"
    c, vs = c_of(k, V), vstar_of(k)
    th = np.diff(gamma_cdf(edges, c, vs)) / np.diff(edges)
    try:
        scene = ss.load_scene("abbm", {"V": V, "k": k})
        errs, sols = {}, {}
        for nv in (100, 200, 400):
            sol = solve_stationary(scene, grid={"nv": nv})
            dens = np.asarray(sol.velocity_pdf(edges))
            use = th * np.diff(edges) > 1e-4  # bins holding > 1e-4 of the mass (resolved)
            errs[nv] = float(np.max(np.abs(dens[use] / th[use] - 1)))
            sols[nv] = (float(sol.stuck_fraction), float(sol.mean_velocity))
    except Exception as exc:
        return CheckResult(
            name,
            False,
            None,
            0.0,
            None,
            "1-D Fokker-Planck vs Gamma law",
            f"solver raised {type(exc).__name__}: {exc}",
            wall_time=time.perf_counter() - t0,
        )
    order = math.log2(errs[200] / errs[400]) if errs[400] > 0 and errs[200] > 0 else float("nan")
    # tolerance: the observed O(h^2) error at nv=400, extrapolated from the coarser grids,
    # i.e. the nv=200 error / 4 (second order), with a factor 2 for the pre-asymptotic range
    tol = max(2 * errs[200] / 4.0, 1e-6)
    passed = errs[400] <= tol and abs(sols[400][0]) < 1e-3
    return CheckResult(
        name,
        passed,
        errs[400],
        0.0,
        tol,
        f"max relative error of the bin-averaged FP density (nv=400, log bins 5/decade holding "
        f"> 1e-4 of the mass) against Gamma(c={c:.3f}, v*={vs:.4f}); errors at nv=100/200/400 "
        f"{errs[100]:.2e}/{errs[200]:.2e}/{errs[400]:.2e}, observed order {order:.2f}",
        "second-order scheme: the nv=400 error should be ~1/4 of the nv=200 error; tolerance "
        "= 2x that extrapolation (pre-asymptotic margin); stuck fraction must be 0 (no stick phase)",
        wall_time=time.perf_counter() - t0,
        details={
            "errors": errs,
            "observed_order": order,
            "stuck_fraction": sols[400][0],
            "mean_velocity": sols[400][1],
            "V": V,
        },
    )


@check
def check_abbm_pdf_fp(size):
    out = []
    cases = (
        [(0.003, 0.36), (0.01, 0.36), (0.03, 1.0)]
        if size.quick
        else [(V, k) for k in (0.36, 1.0) for V in (0.003, 0.01, 0.03)]
    )
    try:
        from stickslip.fokker_planck import solve_stationary
    except Exception as exc:  # the solver is being reworked
        return [
            CheckResult(
                "abbm_pdf_fp",
                False,
                None,
                None,
                None,
                "1-D Fokker-Planck vs Gamma law",
                f"import failed: {type(exc).__name__}: {exc}",
            )
        ]
    from stickslip.monte_carlo.observers import log_edges

    edges = log_edges(1e-6, 100.0, 5)
    for V, k in cases:
        out.append(_abbm_fp_case(solve_stationary, edges, V, k))
    return out


# -------------------------------------------------------------------------------------------
# 3. Small-scale exponents of P(T) and P(S), and their linear decrease with the drive
# -------------------------------------------------------------------------------------------

T_WIN, S_WIN = (
    (2e-3, 0.2),
    (1e-6, 1e-2),
)  # s, rad at k = 0.36 (notebook 03): between dt/threshold and the cut-offs


def _slope(x, win, nb=20, min_count=20):
    e = np.geomspace(win[0], win[1], nb + 1)
    h, _ = np.histogram(x, bins=e)
    cc = np.sqrt(e[1:] * e[:-1])
    pdf = h / (len(x) * np.diff(e))
    ok = h >= min_count
    if ok.sum() < 4:
        return float("nan")
    return float(np.polyfit(np.log(cc[ok]), np.log(pdf[ok]), 1, w=np.sqrt(h[ok]))[0])


def _exponents(runs):
    """Pooled exponents of P(T), P(S) and their jackknife errors over independent runs."""
    recs = [r.slips["records"] for r in runs]
    allr = np.concatenate(recs)
    aT, aS = -_slope(allr[:, 1], T_WIN), -_slope(allr[:, 2], S_WIN)
    n = len(recs)
    jT, jS = [], []
    for i in range(n):
        rr = np.concatenate([recs[j] for j in range(n) if j != i])
        jT.append(-_slope(rr[:, 1], T_WIN))
        jS.append(-_slope(rr[:, 2], S_WIN))
    jT, jS = np.array(jT), np.array(jS)
    eT = math.sqrt((n - 1) / n * np.sum((jT - jT.mean()) ** 2))
    eS = math.sqrt((n - 1) / n * np.sum((jS - jS.mean()) ** 2))
    return aT, eT, aS, eS, len(allr)


@check
def check_abbm_exponents(size):
    k = K0
    cs = size.pick((0.05, 0.2, 0.5), (0.05, 0.15, 0.3, 0.5))
    nrun = size.pick(6, 12)
    dur = size.pick(400.0, 1000.0)
    out, rows = [], []
    # systematic of a straight-line fit over the window: the cut-off exp(-T/T_c), T_c ~ gamma/k,
    # tilts the log-slope by ~<T>_window/T_c = (0.2-0.002)/ln(100)/0.56 ~ 0.08 for T; for S
    # (window 1e-6..1e-2 against S_c ~ D/k^2 ~ 0.08) ~0.02 / 0.08 ... ~ 0.03; bands 0.1 and 0.05
    sysT, sysS = 0.1, 0.05
    for c in cs:
        t0 = time.perf_counter()
        V = c * D / (2 * GAMMA * k)
        # dt = (gamma/k)/4000 (4x finer than automatic): the lower window end 2e-3 s is then 14
        # steps; at the automatic step (3.6 steps) the time quantisation bends P(T) there
        runs = abbm_runs(V, k, nrun, dur, observe="slips", seed=7, dt=GAMMA / k / 4000)
        aT, eT, aS, eS, nslip = _exponents(runs)
        rows.append((c, aT, eT, aS, eS))
        wall = (time.perf_counter() - t0) / 2
        tolT, tolS = sysT + 3 * eT, sysS + 3 * eS
        out.append(
            CheckResult(
                f"abbm_exponent_T_V{V:.3g}",
                abs(aT - (2 - c)) <= tolT,
                aT,
                2 - c,
                tolT,
                f"exponent of P(T) (weighted log-log fit, T in {T_WIN} s, {nslip} slips above 1e-5 rad/s, "
                f"{nrun} runs) vs ABBM 2 - c, c = {c:.3f}",
                f"cut-off systematic of a straight fit over the window <= {sysT} plus 3 jackknife errors "
                f"over runs ({eT:.3f})",
                wall_time=wall,
                details={"c": c, "V": V, "jackknife_error": eT},
            )
        )
        out.append(
            CheckResult(
                f"abbm_exponent_S_V{V:.3g}",
                abs(aS - (3 - c) / 2) <= tolS,
                aS,
                (3 - c) / 2,
                tolS,
                f"exponent of P(S) (fit over S in {S_WIN} rad) vs ABBM (3 - c)/2, c = {c:.3f}",
                f"cut-off systematic <= {sysS} plus 3 jackknife errors over runs ({eS:.3f})",
                wall_time=wall,
                details={"c": c, "V": V, "jackknife_error": eS},
            )
        )
    rows = np.array(rows)
    t0 = time.perf_counter()
    res = []
    for col, ecol, ref, label in ((1, 2, -1.0, "T"), (3, 4, -0.5, "S")):
        w = 1 / rows[:, ecol] ** 2
        A = np.c_[np.ones(len(rows)), rows[:, 0]]
        cov = np.linalg.inv(A.T @ (A * w[:, None]))
        b = cov @ (A.T @ (w * rows[:, col]))
        res.append((label, float(b[1]), float(math.sqrt(cov[1, 1])), ref))
    dc = rows[:, 0].max() - rows[:, 0].min()
    meas = [round(r[1], 4) for r in res]
    errs = [r[2] for r in res]
    # the systematic tilt can differ between drives by at most ~half its size: 0.5*sys/Δc
    tol = [0.5 * sysT / dc + 3 * errs[0], 0.5 * sysS / dc + 3 * errs[1]]
    passed = all(abs(r[1] - r[3]) <= t for r, t in zip(res, tol))
    out.append(
        CheckResult(
            "abbm_exponent_linear_in_drive",
            passed,
            meas,
            [-1.0, -0.5],
            [round(t, 4) for t in tol],
            f"slopes d(alpha_T)/dc and d(tau_S)/dc of the fitted exponents against c over c = {list(cs)}",
            "a c-dependent part of the window systematic of at most half the exponent band over the c range "
            "(0.5*sys/Δc), plus 3 standard errors of the weighted linear fit (jackknife exponent errors)",
            wall_time=time.perf_counter() - t0,
            details={"rows_c_aT_eT_aS_eS": rows.round(4).tolist(), "slope_errors": errs},
        )
    )
    return out


# -------------------------------------------------------------------------------------------
# 4. Cut-off scaling with k at fixed c
# -------------------------------------------------------------------------------------------


@check
def check_abbm_cutoff_scaling_k(size):
    """CIR in units t' = t k/gamma, v' = v/v*: dv' = (c - v') dt' - sqrt(2 v') dW', so with c fixed,
    the threshold scaled with v* and dt = 1e-3 gamma/k (automatic), T k/gamma and
    S k/(gamma v*) = 2 S k^2/D have k-independent distributions (exactly, not only at large scales)."""
    t0 = time.perf_counter()
    c = 0.2
    ks = size.pick((0.12, 0.36, 1.0), (0.12, 0.36, 1.0))
    nrun = size.pick(6, 12)
    qs = (0.5, 0.9)
    per = {}
    for j, k in enumerate(ks):
        V = c * D / (2 * GAMMA * k)
        thr = 1e-5 * vstar_of(k) / vstar_of(K0)
        dur = size.pick(300.0, 800.0) * GAMMA / k
        runs = abbm_runs(V, k, nrun, dur, threshold=thr, observe="slips", seed=11 + j)
        # independent seeds per k: with common random numbers the scaled runs coincide to
        # round-off, which would make the z-test meaningless
        vals = []
        for r in runs:
            rec = r.slips["records"]
            Tn, Sn = rec[:, 1] * k / GAMMA, rec[:, 2] * k / (GAMMA * vstar_of(k))
            vals.append([np.quantile(Tn, q) for q in qs] + [np.quantile(Sn, q) for q in qs])
        vals = np.array(vals)
        per[k] = (vals.mean(0), vals.std(0, ddof=1) / math.sqrt(nrun))
    labels = [f"T k/gamma q{q}" for q in qs] + [f"S k/(gamma v*) q{q}" for q in qs]
    zs = []
    for i in range(len(labels)):
        for a in range(len(ks)):
            for b in range(a + 1, len(ks)):
                ma, sa = per[ks[a]][0][i], per[ks[a]][1][i]
                mb, sb = per[ks[b]][0][i], per[ks[b]][1][i]
                zs.append((ma - mb) / math.hypot(sa, sb))
    zmax = float(np.max(np.abs(zs)))
    # 12 pairwise comparisons (correlated), each ~ t_{n-1}: |z| < 4 has ~1 % false alarms
    zlim = 4.0
    return [
        CheckResult(
            "abbm_cutoff_scaling_k",
            zmax < zlim,
            round(zmax, 3),
            0.0,
            zlim,
            f"quantiles 0.5/0.9 of T k/gamma and S k/(gamma v*) at c = {c} for k = {list(ks)} "
            f"(V = c D/(2 gamma k), threshold 1e-5 v*/v*(0.36), dt = 1e-3 gamma/k): max |z| of the "
            f"pairwise differences, errors from the scatter of {nrun} runs per k",
            "the scaled CIR (and its discretisation) is k-independent, so differences are pure sampling "
            "noise; 12 correlated t-deviates, |z| < 4 gives ~1 % false alarms",
            wall_time=time.perf_counter() - t0,
            details={
                "labels": labels,
                "per_k": {
                    str(k): [m.round(6).tolist(), s.round(6).tolist()] for k, (m, s) in per.items()
                },
                "z": np.round(zs, 3).tolist(),
            },
        )
    ]


# -------------------------------------------------------------------------------------------
# 5. The full inertial model approaches ABBM as I, v0, a -> 0
# -------------------------------------------------------------------------------------------


@check
def check_abbm_limit_approach(size):
    """Effects inertia, friction (v0 = 0: linear), brownian (a = 0), stick; I decreasing.

    V = 0.03 (c = 0.432): the inertial model differs from CIR only below v_c ~ D I / gamma^3
    (the velocity at which the noise collected during the inertial time I/gamma matches gamma v),
    so the Gamma mass that can be displaced is ~F(v_c) ~ v_c^c; at the paper's c = 0.14 this mass
    decreases only as I^0.14, at c = 0.43 visibly.  dt = min(auto, 0.2 I/gamma): the Euler-like
    noise of a step (f frozen over it) resolves v down to ~D dt/gamma^2 = 0.2 v_c.
    """
    t0 = time.perf_counter()
    k, V = K0, 0.03
    c, vs = c_of(k, V), vstar_of(k)
    factors = size.pick((1e-1, 1e-2, 1e-3), (1e-1, 1e-2, 1e-3, 1e-4))
    ntraj = 4
    dur = size.pick(400.0, 1200.0)
    rows = []
    for fac in factors:
        I = fac * I_PAPER
        dt = min(0.01 * max(math.sqrt(I / k), GAMMA / k), 0.2 * I / GAMMA)
        scene = ss.load_scene(
            "couette-2006",
            {
                "effects": "inertia,friction,brownian,stick",
                "observe": "velocity_pdf",
                "I": I,
                "v0": 0.0,
                "V": ",".join([repr(V)] * ntraj),
                "trajectories": 1,
                "duration": dur,
                "dt": dt,
                "bins_per_decade": 5,
                "seed": 5,
            },
        )
        runs = ss.simulate(scene, threads=2).runs
        edges = runs[0].velocity_pdf["edges"]
        m = np.array([bin_masses(r) for r in runs])
        th = gamma_masses(edges, c, vs)
        L1 = float(np.abs(m.mean(0) - th).sum())
        sem = m.std(0, ddof=1) / math.sqrt(ntraj)
        floor = float(np.sqrt(2 / np.pi) * sem.sum())  # expected L1 of pure noise
        # jackknife error of L1 over runs
        jk = [np.abs(np.delete(m, i, 0).mean(0) - th).sum() for i in range(ntraj)]
        eL1 = float(math.sqrt((ntraj - 1) / ntraj * np.sum((np.array(jk) - np.mean(jk)) ** 2)))
        vc = D * I / GAMMA**3
        rows.append(
            dict(
                I=I,
                dt=dt,
                L1=L1,
                L1_err=eL1,
                noise_floor=floor,
                stuck=float(np.mean([r.stuck_fraction for r in runs])),
                mean_v=float(np.mean([r.mean_velocity for r in runs])),
                v_c=vc,
                gamma_mass_below_vc=float(gamma_cdf(vc, c, vs)),
            )
        )
    L1s = [r["L1"] for r in rows]
    mono = all(L1s[i + 1] < L1s[i] for i in range(len(L1s) - 1))
    last = rows[-1]
    # smallest I: the displaced mass is at most ~2 F(v_c) (moved from v < v_c to the stuck atom /
    # elsewhere, counted twice in L1), plus 3 noise floors of the finite sampling
    tol = 2 * last["gamma_mass_below_vc"] + 3 * last["noise_floor"]
    passed = mono and last["L1"] < tol
    return [
        CheckResult(
            "abbm_limit_approach",
            passed,
            [round(x, 4) for x in L1s],
            "decreasing; last < tol",
            round(tol, 4),
            f"L1 distance of P(v) (stuck atom + time per log bin, lowest bin [0, 1e-6)) of the inertial model "
            f"(linear friction, a = 0, V = {V}, c = {c:.3f}) to Gamma(c, v*) for I = {[f'{f:g}' for f in factors]} x 0.03",
            "monotonic decrease required; smallest I: L1 < 2 F_Gamma(v_c = D I/gamma^3) (the mass the inertial "
            "stop can displace) + 3 x the expected L1 of sampling noise (from the run scatter)",
            wall_time=time.perf_counter() - t0,
            details={"rows": rows},
        )
    ]

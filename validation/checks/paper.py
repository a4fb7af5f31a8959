"""The paper's qualitative claims, made quantitative, and its Figs. 1-4 reproduced from the model.

All runs: couette-2006 (k = 0.36, I = 1.5 I0 = 0.03, a = 15), effects without the sensor,
V = 1e-4 ... 1e-1; each V as NRUN independent runs (a sweep of equal V entries, one trajectory
each) so that every curve has a run-to-run error.

The claims are findings (suite.finding: reproduced or not, with the evidence); the figures are a
check (every curve finite and non-empty).
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
from scipy.optimize import curve_fit

import stickslip as ss
from stickslip.model import mean_friction, sigma_f
from validation.checks.duration_peak import S_MIN, log_kde_mode
from validation.suite import CheckResult, check, finding

EFFECTS = "inertia,friction,brownian,confinement,stick"
OBSERVE = "velocity_pdf,slips,friction_curve,spectrum"
TRUE = dict(F0=0.55, gamma=0.20, v0=0.03)
D, A = 0.01, 15.0
SIGMA_F = sigma_f(D, A)  # N m, std of the random friction
VS = (1e-4, 1e-3, 1e-2, 1e-1)
_CACHE: dict = {}


def _runs(size):
    if size.quick in _CACHE:
        return _CACHE[size.quick]
    nrun = size.pick(4, 6)
    # V = 1e-4: sticks last ~F0-scale force drops / (k V); stuck time is free (closed form), so
    # long durations cost only the moving steps
    dur = {
        1e-4: size.pick(60000.0, 400000.0),
        1e-3: size.pick(12000.0, 80000.0),
        1e-2: size.pick(3000.0, 20000.0),
        1e-1: size.pick(800.0, 5000.0),
    }
    out = {}
    for i, V in enumerate(VS):
        scene = ss.load_scene(
            "couette-2006",
            {
                "effects": EFFECTS,
                "observe": OBSERVE,
                "V": ",".join([repr(V)] * nrun),
                "trajectories": 1,
                "duration": dur[V] * nrun,
                "seed": 2006 + 17 * i,
            },
        )
        out[V] = ss.simulate(scene, threads=2).runs
    _CACHE[size.quick] = (out, dur, nrun)
    return _CACHE[size.quick]


def _pooled_pdf(runs):
    e = runs[0].velocity_pdf["edges"]
    d = np.array([r.velocity_pdf["density"] for r in runs])
    return e, d.mean(0), d.std(0, ddof=1) / math.sqrt(len(runs))


def _pooled_friction(runs):
    fc = [r.friction_curve for r in runs]
    e = fc[0]["edges"]
    m = np.array([f["mean_friction"] for f in fc])
    w = np.array([f["time"] for f in fc])
    tot = w.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(np.where(w > 0, m * w, 0.0), 0) / np.where(tot > 0, tot, np.nan)
        ok = (w > 0).sum(0)
        with warnings.catch_warnings():  # bins with < 2 visiting runs: their sem is masked next
            warnings.simplefilter("ignore", RuntimeWarning)
            sd = np.nanstd(np.where(w > 0, m, np.nan), 0, ddof=1)
        sem = np.where(ok >= 3, sd / np.sqrt(ok), np.nan)
    return e, mean, sem, tot


def _records(runs):
    return np.concatenate([r.slips["records"] for r in runs])


# -------------------------------------------------------------------------------------------


@check
def check_paper_claims(size):
    """The paper's four claims tested on the model's runs, a finding each."""
    t0 = time.perf_counter()
    runs, dur, nrun = _runs(size)
    sim_wall = time.perf_counter() - t0
    out = [claim_pv_span(runs, dur, nrun, sim_wall), claim_peaks_fixed(size, runs, sim_wall)]
    friction, curve = claim_friction_shape(runs)
    out += [friction, claim_friction_fit(*curve)]
    return out


def claim_pv_span(runs, dur, nrun, sim_wall):
    """1. P(v) at low V spans more than two decades of v."""
    t1 = time.perf_counter()
    V = 1e-3
    e, d, s = _pooled_pdf(runs[V])
    c = np.sqrt(e[1:] * e[:-1])
    # resolved: relative run-to-run error < 30 % (a density known to better than a third)
    res = (d > 0) & (s < 0.3 * d)
    idx = np.flatnonzero(res)
    # the longest contiguous run of resolved bins
    best, cur = (0, -1), None
    for j in idx:
        cur = (cur[0], j) if cur is not None and j == cur[1] + 1 else (j, j)
        if cur[1] - cur[0] > best[1] - best[0]:
            best = cur
    span = float(np.log10(e[best[1] + 1] / e[best[0]])) if best[1] >= best[0] else 0.0
    above = res & (
        c >= 1e-3
    )  # a 1 kHz sensor with 1e-4 rad noise and a 100-sample window resolves ~1e-3 rad/s
    span_sensor = (
        float(
            np.log10(e[np.flatnonzero(above).max() + 1] / max(e[np.flatnonzero(above).min()], 1e-3))
        )
        if above.any()
        else 0.0
    )
    return finding(
        "pv_spans_two_decades",
        span > 2.0,
        round(span, 3),
        2.0,
        "> 2 decades",
        f"decades of v covered by the longest contiguous range of resolved log bins (relative run-to-run "
        f"error < 30 %, {nrun} runs of {dur[V]:g} s) of P(v), couette-2006, V = {V}; range "
        f"[{e[best[0]]:.2e}, {e[best[1] + 1]:.2e}] rad/s; above the sensor resolution 1e-3 rad/s: "
        f"{span_sensor:.2f} decades",
        "claim of the paper (the measured P(v) spans more than two decades); resolved = error < 30 %, "
        "so a bin counted in the span is a measured value, not noise",
        "at low drive the velocity distribution spans more than two decades of v",
        wall_time=time.perf_counter() - t1 + sim_wall / 4,
        details={
            "resolved_range": [float(e[best[0]]), float(e[best[1] + 1])],
            "span_above_1e-3": span_sensor,
        },
    )


def claim_peaks_fixed(size, runs, sim_wall):
    """2. The peaks of P(T) and P(S) do not move with the drive at low V."""
    t1 = time.perf_counter()
    rng = np.random.default_rng(9)
    nboot = size.pick(100, 300)
    peaks = {}
    for V in (1e-4, 1e-3):
        rec = _records(runs[V])
        rec = rec[rec[:, 2] > S_MIN]
        pk = {}
        for col, lab in ((1, "T"), (2, "S")):
            x = rec[:, col]
            m = log_kde_mode(x)
            b = [log_kde_mode(rng.choice(x, len(x))) for _ in range(nboot)]
            pk[lab] = (m, float(np.std(np.log(b), ddof=1)), int(len(x)))
        peaks[V] = pk
    zs = {}
    for lab in ("T", "S"):
        (m1, e1, _), (m2, e2, _) = peaks[1e-4][lab], peaks[1e-3][lab]
        zs[lab] = math.log(m1 / m2) / math.hypot(e1, e2)
    zmax = max(abs(z) for z in zs.values())
    return finding(
        "peaks_fixed_at_low_drive",
        zmax < 3.0,
        [round(zs["T"], 3), round(zs["S"], 3)],
        0.0,
        3.0,
        f"z of ln(peak at V=1e-4 / peak at V=1e-3) for P(T) and P(S) (log-KDE modes over slips S > {S_MIN} rad): "
        f"T_p = {peaks[1e-4]['T'][0]:.4g} / {peaks[1e-3]['T'][0]:.4g} s, "
        f"S_p = {peaks[1e-4]['S'][0]:.4g} / {peaks[1e-3]['S'][0]:.4g} rad",
        "agreement within 3 combined bootstrap errors (over slips) of the log-peak positions",
        "the peaks of P(T) and P(S) do not move with the drive at low V",
        wall_time=time.perf_counter() - t1 + sim_wall / 4,
        details={str(V): {k: list(v) for k, v in pk.items()} for V, pk in peaks.items()},
    )


def claim_friction_shape(runs):
    """3. The mean friction weakens, has its minimum near v0, then strengthens: pooled over all
    V (time-weighted). Returns the finding and the pooled curve (v, F, its error)."""
    t1 = time.perf_counter()
    curves = {V: _pooled_friction(runs[V]) for V in VS}
    e = curves[VS[0]][0]
    c = np.sqrt(e[1:] * e[:-1])
    num = sum(np.nan_to_num(cu[1]) * cu[3] for cu in curves.values())
    den = sum(cu[3] for cu in curves.values())
    var = sum(np.nan_to_num(cu[2]) ** 2 * cu[3] ** 2 for cu in curves.values())
    with np.errstate(invalid="ignore", divide="ignore"):
        Fm = num / den
        Fe = np.sqrt(var) / den
    # bins with at least 0.1 s of moving time in every run set that contributes, and a finite error
    ok = np.isfinite(Fm) & np.isfinite(Fe) & (Fe > 0) & (den > 1.0)
    cv, Fv, Ev = c[ok], Fm[ok], Fe[ok]
    jmin = int(np.argmin(Fv))
    vmin = float(cv[jmin])
    lo = cv < vmin / 3
    hi = cv > vmin * 3
    rise_lo = (
        float(np.max((Fv[lo] - Fv[jmin]) / np.hypot(Ev[lo], Ev[jmin])))
        if lo.any()
        else float("nan")
    )
    rise_hi = (
        float(np.max((Fv[hi] - Fv[jmin]) / np.hypot(Ev[hi], Ev[jmin])))
        if hi.any()
        else float("nan")
    )
    near = abs(math.log(vmin / TRUE["v0"])) <= math.log(3.0)
    passed = bool(near and rise_lo > 3 and rise_hi > 3)
    return finding(
        "friction_weakening_then_strengthening",
        passed,
        [round(vmin, 5), round(rise_lo, 2), round(rise_hi, 2)],
        [TRUE["v0"], "> 3", "> 3"],
        ["factor 3", 3.0, 3.0],
        "mean of k x - I dv/dt in log velocity bins, pooled (time-weighted) over V = 1e-4..1e-1: [velocity of "
        "the minimum, max z of the rise below v_min/3, max z of the rise above 3 v_min]",
        "minimum within a factor 3 of v0 (the curve is F̄(v) + <F_f | v>, whose bias can move the shallow "
        "minimum, depth gamma v0 (2 ln 2 - 1) = 2.3 mN m); rises significant at 3 sigma of the run scatter",
        "the measured mean friction weakens with v, has its minimum near v0, then strengthens",
        wall_time=time.perf_counter() - t1,
        details={"v": cv.tolist(), "F": Fv.tolist(), "err": Ev.tolist()},
    ), (cv, Fv, Ev)


def claim_friction_fit(cv, Fv, Ev):
    """4. Eq. 2 fitted to the pooled measured curve recovers (F0, gamma, v0)."""
    t1 = time.perf_counter()

    fit_ok = (cv > 1e-4) & (cv < 1.0)
    try:
        p, cov = curve_fit(
            mean_friction,
            cv[fit_ok],
            Fv[fit_ok],
            p0=[0.5, 0.1, 0.01],
            sigma=Ev[fit_ok],
            absolute_sigma=True,
            bounds=([0, 0, 1e-5], [2, 2, 1]),
            maxfev=20000,
        )
        perr = np.sqrt(np.diag(cov))
        resid = mean_friction(cv[fit_ok], *p) - Fv[fit_ok]
        chi2 = float(np.sum((resid / Ev[fit_ok]) ** 2) / max(fit_ok.sum() - 3, 1))
    except Exception as exc:  # noqa: BLE001
        p, perr, chi2 = [float("nan")] * 3, [float("nan")] * 3, float("nan")
        fit_err = str(exc)
    else:
        fit_err = ""
    dv = float(cv[fit_ok].max() - cv[fit_ok].min())
    # tolerances from the bias <F_f | v>: |bias| <~ 2 sigma_f, so F0 within 2 sigma_f; a bias varying by
    # up to 2 sigma_f across the fitted range changes the slope gamma by <~ 2 sigma_f / Δv; v0 sets a dip of
    # only 2.3 mN m (< sigma_f), so its recovery is claimed only within a factor 2
    tolF0, tolg = 2 * SIGMA_F, 2 * SIGMA_F / dv
    okF0 = abs(p[0] - TRUE["F0"]) <= tolF0 + 3 * perr[0]
    okg = abs(p[1] - TRUE["gamma"]) <= tolg + 3 * perr[1]
    okv0 = bool(
        np.isfinite(p[2]) and abs(math.log(p[2] / TRUE["v0"])) <= math.log(2) + 3 * perr[2] / p[2]
    )
    return finding(
        "friction_fit_recovers_parameters",
        bool(okF0 and okg and okv0),
        [round(float(x), 5) for x in p],
        [TRUE["F0"], TRUE["gamma"], TRUE["v0"]],
        [round(tolF0, 4), round(tolg, 4), "factor 2"],
        f"Eq. 2 fitted (weighted by the run scatter, v in (1e-4, 1) rad/s) to the pooled measured friction "
        f"curve: recovered [F0, gamma, v0] (fit errors {np.round(perr, 5).tolist()}, reduced chi2 {chi2:.2f}); "
        f"passes per parameter: F0 {okF0}, gamma {okg}, v0 {okv0}",
        f"the measured curve is F̄(v) + <F_f | v>, biased by up to ~2 sigma_f = {2 * SIGMA_F:.3f} N m: F0 within "
        f"2 sigma_f, gamma within 2 sigma_f / Δv (Δv = {dv:.3f} rad/s), v0 within a factor 2 (its dip, 2.3 mN m, "
        f"is below sigma_f), each plus 3 fit errors {fit_err}",
        "Eq. 2 fitted to the measured mean friction curve gives the friction law's parameters "
        "(F0, gamma, v0)",
        wall_time=time.perf_counter() - t1,
        details={
            "fit": list(map(float, p)),
            "fit_errors": list(map(float, perr)),
            "reduced_chi2": chi2,
            "recovered": {"F0": bool(okF0), "gamma": bool(okg), "v0": bool(okv0)},
        },
    )


@check
def check_paper_figures(size):
    """Figs. 1-4 drawn from the model's runs: a check that every curve is finite and
    non-empty."""
    t0 = time.perf_counter()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs, dur, nrun = _runs(size)
    size.out.mkdir(parents=True, exist_ok=True)
    counts = {}
    cols = plt.cm.viridis(np.linspace(0, 0.85, len(VS)))
    figs, finite = [], True
    for draw in (figure_velocity_pdf, figure_slip_pdfs, figure_friction_spectrum):
        paths, ok = draw(size, runs, cols, counts)
        figs += paths
        finite &= ok
    nonempty = all(v > 0 for v in counts.values())
    return [
        CheckResult(
            "paper_figures",
            bool(finite and nonempty),
            counts,
            "all finite, non-empty",
            None,
            f"Figs. 1-4 (P(v), P(S), P(T) shifted per V, mean friction, one-sided force spectrum) for V = "
            f"{list(VS)}, k = 0.36, I = 0.03; {nrun} runs per V of {[dur[V] for V in VS]} s",
            "a figure check: every curve must be finite and non-empty (its content is checked elsewhere)",
            wall_time=time.perf_counter() - t0,
            figures=[str(f) for f in figs],
            details={
                "stuck_fraction": {
                    str(V): float(np.mean([r.stuck_fraction for r in runs[V]])) for V in VS
                },
                "mean_velocity": {
                    str(V): float(np.mean([r.mean_velocity for r in runs[V]])) for V in VS
                },
                "slips": {str(V): int(sum(r.slips["count"] for r in runs[V])) for V in VS},
            },
        )
    ]


def figure_velocity_pdf(size, runs, cols, counts):
    """Fig. 1: P(v) per V, shifted; returns ([its path], every curve finite and non-empty),
    the bins drawn into ``counts``."""
    import matplotlib.pyplot as plt

    figs, finite = [], True
    fig, ax = plt.subplots(figsize=(5, 4))
    for j, (V, col) in enumerate(zip(VS, cols)):
        e, d, s = _pooled_pdf(runs[V])
        c = np.sqrt(e[1:] * e[:-1])
        ok = d > 0
        finite &= bool(ok.any() and np.all(np.isfinite(d)))
        counts[f"P(v) V={V:g}"] = int(ok.sum())
        ax.loglog(c[ok], d[ok] * 10.0**j, "o-", ms=3, color=col, label=f"V = {V:g} (x$10^{j}$)")
    ax.set_xlabel("v (rad/s)")
    ax.set_ylabel("P(v), shifted")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 1: velocity PDF (time-weighted, moving part)", fontsize=9)
    figs.append(size.out / "paper_fig1_velocity_pdf.png")
    fig.tight_layout()
    fig.savefig(figs[-1], dpi=110)
    plt.close(fig)
    return figs, finite


def figure_slip_pdfs(size, runs, cols, counts):
    """Figs. 2 and 3: P(S) and P(T) per V, shifted; returns (their paths, every curve finite
    and non-empty), the slips counted into ``counts``."""
    import matplotlib.pyplot as plt

    figs, finite = [], True
    for col_i, lab, unit, fname in (
        (2, "S", "rad", "paper_fig2_size_pdf.png"),
        (1, "T", "s", "paper_fig3_duration_pdf.png"),
    ):
        fig, ax = plt.subplots(figsize=(5, 4))
        for j, (V, col) in enumerate(zip(VS, cols)):
            x = _records(runs[V])[:, col_i]
            x = x[x > 0]
            e = np.geomspace(x.min(), x.max() * 1.0001, 41) if len(x) > 1 else np.array([1, 2])
            h, _ = np.histogram(x, bins=e)
            pdf = h / (max(len(x), 1) * np.diff(e))
            c = np.sqrt(e[1:] * e[:-1])
            ok = h > 0
            finite &= bool(ok.any() and np.all(np.isfinite(pdf)))
            counts[f"P({lab}) V={V:g}"] = int(len(x))
            ax.loglog(
                c[ok],
                pdf[ok] * 10.0 ** (2 * j),
                ".-",
                color=col,
                label=f"V = {V:g} (x$10^{{{2 * j}}}$)",
            )
        ax.set_xlabel(f"{lab} ({unit})")
        ax.set_ylabel(f"P({lab}), shifted")
        ax.legend(fontsize=7)
        ax.set_title(
            f"Fig. {2 if lab == 'S' else 3}: slip {'size' if lab == 'S' else 'duration'} PDF",
            fontsize=9,
        )
        figs.append(size.out / fname)
        fig.tight_layout()
        fig.savefig(figs[-1], dpi=110)
        plt.close(fig)
    return figs, finite


def figure_friction_spectrum(size, runs, cols, counts):
    """Fig. 4: the mean friction curve beside Eq. 2 and the one-sided force spectrum beside
    Eq. 4; returns ([its path], every curve finite and non-empty), the points into ``counts``."""
    import matplotlib.pyplot as plt

    figs, finite = [], True
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    vv = np.geomspace(1e-5, 1, 300)
    for V, col in zip(VS, cols):
        e, m, s, w = _pooled_friction(runs[V])
        c = np.sqrt(e[1:] * e[:-1])
        ok = np.isfinite(m) & (w > 0.1)
        finite &= bool(ok.any())
        counts[f"friction V={V:g}"] = int(ok.sum())
        ax[0].semilogx(c[ok], m[ok], "o", ms=3, color=col, label=f"V = {V:g}")
    ax[0].semilogx(vv, mean_friction(vv, **TRUE), "k-", lw=1, label="F̄(v), Eq. 2")
    ax[0].set_xlabel("v (rad/s)")
    ax[0].set_ylabel("<k x - I dv/dt | v> (N m)")
    ax[0].legend(fontsize=7)
    ax[0].set_title("Fig. 4a: mean friction", fontsize=9)
    for V, col in zip(VS, cols):
        spec = [r.force_spectrum() for r in runs[V]]
        spec = [sp for sp in spec if len(sp[0])]
        if not spec:
            finite = False
            continue
        n = min(len(sp[0]) for sp in spec)
        q = spec[0][0][:n]
        S = np.mean([sp[1][:n] for sp in spec], 0)
        okq = q > 0
        finite &= bool(np.all(np.isfinite(S)) and okq.any())
        counts[f"spectrum V={V:g}"] = int(okq.sum())
        ax[1].loglog(q[okq], 2 * S[okq], "-", color=col, lw=0.8, label=f"V = {V:g}")
    qq = np.geomspace(0.1, 1e4, 200)
    ax[1].loglog(qq, 2 * D / (A**2 + qq**2), "k--", label="one-sided 2D/(a²+q²) (Eq. 4)")
    ax[1].set_xlabel("q (1/rad)")
    ax[1].set_ylabel("one-sided S(q) of F_f along θ (N² m² rad)")
    ax[1].legend(fontsize=7)
    ax[1].set_title("Fig. 4b: force spectrum (one-sided, along θ)", fontsize=9)
    figs.append(size.out / "paper_fig4_friction_spectrum.png")
    fig.tight_layout()
    fig.savefig(figs[-1], dpi=110)
    plt.close(fig)
    return figs, finite

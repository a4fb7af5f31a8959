"""The peak T_p of the slip-duration distribution of the full (noisy) model: T_p ~ sqrt(I/k)?

The paper attributes the peak of P(T) to inertia with velocity weakening, T_p ~ sqrt(I/k).
Notebook 04: the deterministic slip obeys exactly T = sqrt(I/k) Phi(gamma/sqrt(I k), V/v0); at the
paper's parameters (beta = gamma/sqrt(Ik) ~ 1-3) the local exponents are not +-1/2 but ~0.55 (I)
and ~-0.45 (k).  Here: the noisy model's T_p over I and k at low drive, its exponents against
+-1/2 with a band set by the deterministic exponents (solve_ivp), T_p against the deterministic
slip duration, and (needing no peak finding) the k exponents of the duration quantiles at
V = 0.01.

Peak: mode of a Gaussian KDE of log T over slips of size S > S_MIN = 1e-4 rad (the experiment's
angle resolution: smaller slips are invisible to the sensor, and the model's micro-slips of
S ~ 1e-8 rad would otherwise dominate the count), bootstrap error over slips.

These are findings (suite.finding): they test the paper's claim on the model, and the model
need not bear it out.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.stats import gaussian_kde

import stickslip as ss
from stickslip import model
from validation.suite import check, finding

PAR = dict(F0=0.55, gamma=0.20, v0=0.03)
I_P, K_P, V_LOW = 0.03, 0.36, 1e-3
S_MIN = 1e-4  # rad
EFFECTS = "inertia,friction,brownian,confinement,stick"


def deterministic_slip(I, k, V):
    """Duration T (s) and size S (rad) of the noise-free slip from release at the preset's
    friction (:func:`stickslip.model.deterministic_slip`, to ~1e-10)."""
    slip = model.deterministic_slip(I, k, V, rtol=1e-12, atol=1e-15, **PAR)
    return slip.duration, slip.size


def log_kde_mode(x, grid_n=400):
    lx = np.log(x)
    kde = gaussian_kde(lx)
    g = np.linspace(lx.min(), lx.max(), grid_n)
    return float(np.exp(g[np.argmax(kde(g))]))


def peak_with_error(T, nboot, rng):
    mode = log_kde_mode(T)
    boots = [log_kde_mode(rng.choice(T, len(T), replace=True)) for _ in range(nboot)]
    return mode, float(np.std(np.log(boots), ddof=1))  # error of ln T_p


def noisy_slips(I, k, duration, seed):
    scene = ss.load_scene(
        "couette-2006",
        {
            "effects": EFFECTS,
            "observe": "slips",
            "I": I,
            "k": k,
            "V": V_LOW,
            "duration": duration,
            "trajectories": 2,
            "seed": seed,
        },
    )
    run = ss.simulate(scene, threads=2).runs[0]
    rec = run.slips["records"]
    return rec[rec[:, 2] > S_MIN]


def _fit_exponent(x, lnT, err):
    w = 1 / np.asarray(err) ** 2
    A = np.c_[np.ones(len(x)), np.log(x)]
    cov = np.linalg.inv(A.T @ (A * w[:, None]))
    b = cov @ (A.T @ (w * np.asarray(lnT)))
    return float(b[1]), float(math.sqrt(cov[1, 1]))


_CACHE: dict = {}

CLAIM_SCALING = {
    "I": "the peak T_p of the slip-duration distribution scales as sqrt(I/k): exponent +1/2 in I",
    "k": "the peak T_p of the slip-duration distribution scales as sqrt(I/k): exponent -1/2 in k",
}


def _measure(size):
    key = size.quick
    if key in _CACHE:
        return _CACHE[key]
    rng = np.random.default_rng(4)
    dur = size.pick(40000.0, 200000.0)
    nboot = size.pick(100, 300)
    points = {}
    Is = [f * I_P for f in (0.5, 1.0, 2.0, 4.0)]
    ks = [0.12, 0.36, 0.9]
    todo = [(I, K_P) for I in Is] + [(I_P, k) for k in ks if k != K_P]
    for j, (I, k) in enumerate(todo):
        rec = noisy_slips(I, k, dur, seed=100 + j)
        T = rec[:, 1]
        if len(T) < 20:
            points[(I, k)] = dict(n=len(T), Tp=float("nan"), err=float("nan"))
            continue
        Tp, e = peak_with_error(T, nboot, rng)
        Td, Sd = deterministic_slip(I, k, V_LOW)
        points[(I, k)] = dict(
            n=int(len(T)), Tp=Tp, err=e, T_det=Td, S_det=Sd, median_T=float(np.median(T))
        )
    _CACHE[key] = (Is, ks, points, dur)
    return _CACHE[key]


def _scaling(size, which):
    t0 = time.perf_counter()
    Is, ks, points, dur = _measure(size)
    if which == "I":
        xs, pts, ref = Is, [points[(I, K_P)] for I in Is], 0.5
    else:
        xs, pts, ref = ks, [points[(I_P, k)] for k in ks], -0.5
    Tp = np.array([p["Tp"] for p in pts])
    err = np.array([p["err"] for p in pts])
    Td = np.array(
        [
            deterministic_slip(x, K_P, V_LOW)[0]
            if which == "I"
            else deterministic_slip(I_P, x, V_LOW)[0]
            for x in xs
        ]
    )
    det_exp = float(np.polyfit(np.log(xs), np.log(Td), 1)[0])
    if not np.all(np.isfinite(Tp)) or not np.all(err > 0):
        return finding(
            f"t_p_scaling_{which}",
            False,
            None,
            ref,
            None,
            "T_p exponent",
            f"too few slips above {S_MIN} rad at some point: {[p['n'] for p in pts]}",
            CLAIM_SCALING[which],
        )
    expo, eexp = _fit_exponent(xs, np.log(Tp), err)
    tol = abs(det_exp - ref) + 3 * eexp
    return finding(
        f"t_p_scaling_{which}",
        abs(expo - ref) <= tol,
        round(expo, 4),
        ref,
        round(tol, 4),
        f"exponent of the noisy model's P(T) peak T_p (couette-2006 effects without sensor, V = {V_LOW}, "
        f"{dur:g} s per point, slips S > {S_MIN} rad) against {which} = {[round(x, 4) for x in xs]}; "
        f"T_p = {Tp.round(4).tolist()} s; deterministic exponent {det_exp:.4f}",
        f"band = |deterministic exponent - {ref}| (T = sqrt(I/k) Phi(beta, eps): beta = gamma/sqrt(Ik) "
        f"varies along the family, so even the noise-free slip deviates from {ref} by that much) + 3 "
        f"standard errors of the weighted fit (bootstrap errors of ln T_p, {eexp:.3f})",
        CLAIM_SCALING[which],
        wall_time=time.perf_counter() - t0,
        details={
            "x": xs,
            "T_p": Tp.tolist(),
            "ln_T_p_err": err.tolist(),
            "T_det": Td.tolist(),
            "deterministic_exponent": det_exp,
            "slips": [p["n"] for p in pts],
            "median_T": [p["median_T"] for p in pts],
        },
    )


@check
def check_t_p_scaling(size):
    return [_scaling(size, "I"), _scaling(size, "k")]


@check
def check_t_p_vs_deterministic(size):
    t0 = time.perf_counter()
    Is, ks, points, dur = _measure(size)
    rows, ok = [], True
    # tolerance: order-unity agreement only. During a slip the random friction changes by
    # ~sqrt(D S_det) ~ 0.01 N m, comparable to the weakening force gamma v0 = 0.006 N m that shapes
    # the deterministic slip, so the noise-free T is a scale, not a prediction: factor 2 (ln 2)
    lim = math.log(2.0)
    for (I, k), p in sorted(points.items()):
        if not math.isfinite(p["Tp"]):
            ok = False
            continue
        r = math.log(p["Tp"] / p["T_det"])
        tol = lim + 3 * p["err"]
        ok &= abs(r) <= tol
        rows.append(
            dict(
                I=I,
                k=k,
                T_p=p["Tp"],
                T_det=p["T_det"],
                ratio=p["Tp"] / p["T_det"],
                ln_ratio=r,
                tol=tol,
                n=p["n"],
            )
        )
    ratios = [round(r["ratio"], 3) for r in rows]
    worst = max(rows, key=lambda r: abs(r["ln_ratio"]) - r["tol"]) if rows else None
    return [
        finding(
            "t_p_vs_deterministic",
            bool(ok and rows),
            ratios,
            1.0,
            round(worst["tol"], 3) if worst else None,
            f"T_p / T_det for (I, k) = {[(round(r['I'], 3), r['k']) for r in rows]} at V = {V_LOW}; T_det from "
            f"solve_ivp from release (v = 0, k x = F0) to v = 0; pass if |ln ratio| <= tol for all",
            "tol = ln 2 + 3 bootstrap errors of ln T_p: the random friction's change over a slip "
            "(sqrt(D S_det) ~ 0.01 N m) is comparable to the weakening force gamma v0 = 0.006 N m, so only "
            "order-unity agreement with the noise-free slip can be claimed",
            "the peak of P(T) is the duration of the inertial slip with velocity weakening (the "
            "deterministic slip from release to arrest)",
            wall_time=time.perf_counter() - t0,
            details={"rows": rows},
        )
    ]


# -------------------------------------------------------------------------------------------
# independent evidence: slip-duration quantiles against k at V = 0.01
# -------------------------------------------------------------------------------------------

V_MID = 0.01
QUANTILES = (0.25, 0.5, 0.75)


@check
def check_duration_quantiles_k(size):
    """Quantiles of T (slips S > S_MIN) over k = 0.12, 0.36, 0.9 at V = 0.01: their exponents in k
    against -1/2, a second test of T ~ sqrt(I/k) that needs no peak finding (no KDE bandwidth).
    Errors from the scatter of independent runs (a sweep of equal V entries)."""
    t0 = time.perf_counter()
    ks = (0.12, 0.36, 0.9)
    nrun = size.pick(4, 8)
    dur = size.pick(3000.0, 10000.0)  # s per run
    per_k = {}
    for j, k in enumerate(ks):
        scene = ss.load_scene(
            "couette-2006",
            {
                "effects": EFFECTS,
                "observe": "slips",
                "k": k,
                "V": ",".join([repr(V_MID)] * nrun),
                "trajectories": 1,
                "duration": dur * nrun,
                "seed": 300 + j,
            },
        )
        qs, counts = [], []
        for r in ss.simulate(scene, threads=2).runs:
            rec = r.slips["records"]
            T = rec[rec[:, 2] > S_MIN, 1]
            counts.append(int(len(T)))
            qs.append(np.quantile(T, QUANTILES))
        qs = np.log(np.array(qs))
        per_k[k] = (qs.mean(0), qs.std(0, ddof=1) / math.sqrt(nrun), counts)
    Td = np.array([deterministic_slip(I_P, k, V_MID)[0] for k in ks])
    det_exp = float(np.polyfit(np.log(ks), np.log(Td), 1)[0])
    expo, errs = [], []
    for i in range(len(QUANTILES)):
        e, s = _fit_exponent(ks, [per_k[k][0][i] for k in ks], [per_k[k][1][i] for k in ks])
        expo.append(e)
        errs.append(s)
    band = [abs(det_exp + 0.5) + 3 * s for s in errs]
    ok = all(abs(e + 0.5) <= b for e, b in zip(expo, band))
    return [
        finding(
            "duration_quantiles_k",
            ok,
            [round(e, 4) for e in expo],
            -0.5,
            [round(b, 4) for b in band],
            f"exponents in k of the slip-duration quantiles {list(QUANTILES)} (slips S > {S_MIN} rad, "
            f"couette-2006 effects without sensor, I = {I_P}, V = {V_MID}) over k = {list(ks)}; quantiles "
            f"(s) {[np.exp(per_k[k][0]).round(4).tolist() for k in ks]}; {nrun} runs of {dur:g} s per k; "
            f"deterministic slip exponent {det_exp:.4f}",
            "band per quantile = |deterministic exponent + 1/2| (the noise-free slip's own departure at "
            "beta = gamma/sqrt(I k) ~ 1-3) + 3 standard errors of the weighted fit (run scatter of ln q)",
            "slip durations scale as sqrt(I/k) (the paper's T_p ~ sqrt(I/k)): the quantiles of T fall "
            "as k^-1/2",
            wall_time=time.perf_counter() - t0,
            details={
                "k": list(ks),
                "quantiles": list(QUANTILES),
                "ln_quantiles": {str(k): v[0].tolist() for k, v in per_k.items()},
                "ln_quantile_errors": {str(k): v[1].tolist() for k, v in per_k.items()},
                "slips_per_run": {str(k): v[2] for k, v in per_k.items()},
                "exponent_errors": errs,
                "deterministic_exponent": det_exp,
                "T_det": Td.tolist(),
            },
        )
    ]

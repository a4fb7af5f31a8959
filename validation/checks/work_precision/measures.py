"""The error measures: L1 of P(v), the worst bin and the far tail, the sampling scatter of
independent runs, log-log slopes and the observed order of three refinements; the exact
Gamma law of the abbm scene."""

from __future__ import annotations

import math

import numpy as np

from validation.checks.work_precision.settings import ABBM, MOVING_SHARE, V_MIN_BINS


def pdf_l1(a: dict, ref: dict) -> float:
    """L1 distance of two velocity distributions on the same bins, atoms below/above included."""
    w = np.diff(a["edges"])
    return float(
        np.sum(np.abs(a["density"] - ref["density"]) * w)
        + abs(a["below"] - ref["below"])
        + abs(a["above"] - ref["above"])
    )


def gamma_reference(edges, V=None) -> dict:
    """The exact stationary law of the abbm scene on ``edges``: Gamma(c, v*)."""
    from scipy import stats
    from stickslip.scene import load_scene

    sc = load_scene(ABBM)
    p = sc.values(V or sc.drives[0])
    c = 2 * p["gamma"] * p["k"] * p["V"] / p["D"]
    vstar = p["D"] / (2 * p["k"] * p["gamma"])
    g = stats.gamma(c, scale=vstar)
    e = np.asarray(edges, float)
    return {
        "edges": e,
        "density": np.diff(g.cdf(e)) / np.diff(e),
        "below": float(g.cdf(e[0])),
        "above": float(g.sf(e[-1])),
        "stuck": 0.0,
        "c": c,
        "v_star": vstar,
    }


def slope(x, y):
    """Least-squares slope of log y against log x, and its standard error."""
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 2:
        return None, None
    A = np.vstack([x, np.ones_like(x)]).T
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    if len(x) > 2:
        s2 = float(np.sum((y - A @ coef) ** 2) / (len(x) - 2))
        se = math.sqrt(s2 / np.sum((x - x.mean()) ** 2))
    else:
        se = None
    return float(coef[0]), se


def errors_of(run: dict, ref: dict, ref_median=None) -> dict:
    out = {"pdf_L1": pdf_l1(run, ref), "stuck_fraction": abs(run["stuck"] - ref["stuck"])}
    if ref_median is not None and math.isfinite(ref_median):
        out["median_T"] = abs(run["median_T"] / ref_median - 1.0)
    return out


def sampling_scatter(runs: list[dict]) -> dict:
    """The sampling error of one run, from the scatter of independent runs of the same size."""
    R = len(runs)
    dens = np.array([r["density"] for r in runs])
    mean = {
        "edges": runs[0]["edges"],
        "density": dens.mean(axis=0),
        "below": np.mean([r["below"] for r in runs]),
        "above": np.mean([r["above"] for r in runs]),
    }
    corr = math.sqrt(R / (R - 1))
    out = {
        "pdf_L1": corr * float(np.mean([pdf_l1(r, mean) for r in runs])),
        "stuck_fraction": float(np.std([r["stuck"] for r in runs], ddof=1)),
    }
    med = np.array([r["median_T"] for r in runs])
    out["median_T"] = float(np.std(med, ddof=1) / np.mean(med))
    return out


def bin_masks(mc_ref) -> dict:
    """The bins of the two P(v) measures: ``bulk`` (from V_MIN_BINS up to the bin above which
    1 - MOVING_SHARE of the moving time lies, resolved by the reference to 30 %) and ``tail``
    (the resolved-to-30 % bins beyond it)."""
    bulk = mc_ref.bulk(MOVING_SHARE, V_MIN_BINS)
    last = int(np.flatnonzero(bulk)[-1])
    tail = mc_ref.resolved(0.3) & (np.arange(bulk.size) > last)
    return {"bulk": bulk, "tail": tail}


def bin_errors(density, ref_density, masks) -> dict:
    """Worst relative error |density / reference - 1| over the ``bulk`` and the ``tail`` bins."""
    return {
        "pdf_worst_bin": worst_rel(density, ref_density, masks["bulk"]),
        "pdf_far_tail": worst_rel(density, ref_density, masks["tail"]),
    }


def worst_rel(a, b, mask) -> float:
    """Largest |a / b - 1| over the bins of ``mask`` (NaN for no bin)."""
    a, b = np.asarray(a, float)[mask], np.asarray(b, float)[mask]
    return float(np.abs(a / b - 1.0).max()) if a.size else math.nan


def observed_order(r, d_coarse, d_fine) -> float:
    """The order p of changes d_coarse = C (r0^-p - r1^-p), d_fine = C (r1^-p - r2^-p) between
    three refinements r0 < r1 < r2 (any ratios; NaN where no p > 0 fits)."""
    from scipy.optimize import brentq

    if not (d_coarse > 0 and d_fine > 0):
        return math.nan

    def g(p):
        a, b, c = (x**-p for x in r)
        return math.log((a - b) / (b - c)) - math.log(d_coarse / d_fine)

    lo, hi = 1e-3, 20.0
    return brentq(g, lo, hi) if g(lo) * g(hi) < 0 else math.nan

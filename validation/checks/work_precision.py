"""Work-precision: what accuracy costs in time (issue 5), for the Monte Carlo and the Fokker-Planck.

Checks ``work_precision_abbm`` and ``work_precision_couette`` (the ``peer_*`` checks of
:mod:`validation.benchmarks.peers` build on them). Section ``work_precision`` of ``results.json``::

    {"monte_carlo":   [{"scene", "quantity", "sweep", "error", "sampling_error", "wall_time",
                        "cpu_time", "dt", "samples", "simulated_s", ...}],
     "fokker_planck": [{"scene", "quantity", "error", "wall_time", "cpu_time", "memory",
                        "unknowns", "grid", ...}],
     "orders":  [{"scene", "method", "quantity", "sweep", "slope", "band", ...}],
     "targets": [{"scene", "quantity", "target", "mc_wall", "fp_wall", "first"}],
     "targets_by_form": [the same for each full-model FP form alone, with "fp_form"],
     "targets_resolved": [{"scene", "quantity", "target", "reference_error", "resolved",
                           "mc_cpu", "mc_dt_factor", "mc_simulated_s", "mc_extrapolated",
                           "mc_cpu_measured", "fp_cpu", "fp_grid", "mc_over_fp_cpu",
                           "first"}],
     "mc_cost_models": [{"scene", "quantity", "dt_factor", "bias", "c", "cpu_per_s", ...}],
     "references": {scene: what the errors are measured against}}

Quantities: ``pdf_L1`` = sum over the logarithmic velocity bins of |density - reference| x width,
plus the two atoms below v_min and above v_max (the stuck atom is the separate quantity
``stuck_fraction``, absolute error); ``median_T`` = relative error of the median slip duration
(couette: slips of size >= 1e-4 rad, the experiment's angle resolution, as in
validation/benchmarks/monte_carlo.py). Couette only (issue 21's measures): ``pdf_worst_bin`` = the largest
|P(v) / reference - 1| over the bins from 1e-6 rad/s to the one above which 1 % of the moving
time lies, ``pdf_far_tail`` = the same over the bins beyond, both on the Monte Carlo's bins (10
a decade), the bins chosen once by independent fine-dt runs (``MonteCarloReference.bulk``).

Monte Carlo errors are split in two sweeps: ``dt`` (large fixed simulated time, the time-step
bias) and ``samples`` (fixed dt, simulated time x 4 per level, several independent seeds per
level: the sampling error, whose scatter over the seeds gives ``sampling_error``). ``samples`` is
the simulated time in units of the velocity correlation time (gamma/k for abbm, the mean
stick-slip period for couette): the number of roughly independent samples.

Timing: ``wall_time`` is elapsed (perf_counter) around the solve, compile time excluded (each
kernel is compiled by a warm-up run first); ``cpu_time`` is ``time.process_time`` of the process
around the same call (2 threads for the Monte Carlo: cpu may exceed wall). The machine is
shared, so CPU time is the figure that other processes do not inflate. Fokker-Planck solves run
in a fresh subprocess each, so that ``memory`` (peak resident set minus the resident set after
the imports, MB) belongs to that solve alone.

References: abbm, the exact Gamma law (stuck fraction exactly 0; the median slip duration has no
converged reference -- at the automatic threshold it is set by the step, ~ dt^1, shown as such);
couette-2006 at V = 0.01: for ``pdf_L1``, ``stuck_fraction`` and ``median_T`` a long fine-dt
Monte Carlo run; for the two worst-bin measures the Hermite form extrapolated to zero cell size
from its three finest ``fp.refine`` levels (``fp_reference``: its own error estimated, checked
against independent fine-dt runs). A target below 1 / RESOLVED_SHARE times the reference's own
error is "not resolved" (docs/validation.md).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from validation.suite import CheckResult, check, measurement


THREADS = 2
COUETTE = "couette-2006"
COUETTE_OVER = {"effects": "inertia,friction,brownian,confinement,stick",
                "observe": "velocity_pdf,slips", "V": 0.01}
ABBM = "abbm"
#: slips smaller than this (rad) are below the experiment's angle resolution
S_RESOLVED = 1e-4
#: observed-order bands (see the reasons in the checks)
SAMPLING_BAND = (-0.65, -0.35)
DT_BAND = (0.5, 2.5)
TARGETS = (0.3, 0.1, 0.03, 0.02, 0.01, 0.003, 0.001)
#: the full model's Fokker-Planck forms swept (by their grid["coords"] name, so each sweep
#: refines that form's own automatic grid) and their labels
FP_FORMS = ("xu", "hermite")
FP_LABELS = {"xu": "(v, x, u) finite volumes", "hermite": "Hermite in f"}
#: the worst-bin measures: bins from this velocity (rad/s) up to this share of the moving time
V_MIN_BINS = 1e-6
MOVING_SHARE = 0.99
#: a target is judged only where the reference's own error is at most this share of it, so an
#: error measured at the target is the judged run's to within a third
RESOLVED_SHARE = 1.0 / 3.0
#: the observed order of the Fokker-Planck reference's levels is used within this band (first
#: order upwind to the second-order corrected transport); outside it the check fails
P_CLIP = (0.5, 3.0)
#: the Monte-Carlo matrix's time-step factors (dt = automatic x factor): from the automatic
#: step, whose small-v bias is ~10 %, down to where the bias is below the sampling noise
MC_FACTORS_QUICK = (1.0, 0.5, 0.25, 0.125)
MC_FACTORS_FULL = (1.0, 0.5, 0.25, 0.125, 0.0625)
#: its simulated times (s) per run (quick, full) and independent seeds per level
MC_DURATIONS = ((2.5e4, 1e5, 4e5), (2.5e4, 1e5, 4e5, 1.6e6))
MC_SEEDS = (2, 3)
#: the Hermite levels (fp.refine) of the quick and the full sweeps; the three finest make the
#: reference of the worst-bin measures, the extra modes at refine 1 its truncation check
HERMITE_REFINE = ((0.33, 0.5, 0.71, 1.0, 1.41), (0.33, 0.5, 0.71, 1.0, 1.41, 2.0))
XU_REFINE = ((0.33, 0.5, 0.71, 1.0), (0.33, 0.5, 0.71, 1.0, 1.41, 2.0))
#: the reference's truncation check: this many more Hermite modes, at this fp.refine
EXTRA_MODES = 2
TRUNCATION_REFINE = 1.0
#: false-alarm rate of the Fokker-Planck reference's test against the independent runs
AGREEMENT_ALPHA = 1e-3

SECTION: dict = {"monte_carlo": [], "fokker_planck": [], "orders": [], "targets": [],
                 "targets_by_form": [], "targets_resolved": [], "references": {},
                 "figures": []}


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def scene(name, duration, dt_factor=1.0, seed=1, **over):
    from stickslip.monte_carlo.effects import automatic_dt
    from stickslip.scene import load_scene

    base = dict(COUETTE_OVER) if name == COUETTE else {}
    base.update(over)
    s = load_scene(name, dict(base, duration=10.0))
    auto = automatic_dt(s, s.drives[0])
    return load_scene(name, dict(base, duration=float(duration), dt=auto * dt_factor,
                                 seed=int(seed))), auto


_WARM: set = set()


def mc_run(name, duration, dt_factor=1.0, seed=1, trajectories=None, **over) -> dict:
    """One Monte-Carlo run (threads=2), timed; returns the observables and the costs (a run
    whose ``observe`` override leaves out the slips has no slip statistics: NaN)."""
    import stickslip as ss

    if trajectories is not None:
        over["trajectories"] = int(trajectories)
    sc, auto = scene(name, duration, dt_factor, seed, **over)
    warm = (name, over.get("observe"))
    if warm not in _WARM:  # compile outside the timings
        ss.simulate(scene(name, 1.0, dt_factor, seed, **over)[0], threads=THREADS)
        _WARM.add(warm)
    w0, c0 = time.perf_counter(), time.process_time()
    r = ss.simulate(sc, threads=THREADS).runs[0]
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    rec = r.slips["records"] if r.slips is not None else np.zeros((0, 3))
    T, S = rec[:, 1], rec[:, 2]
    big = S >= S_RESOLVED
    pdf = r.velocity_pdf
    return {
        "edges": np.asarray(pdf["edges"]), "density": np.asarray(pdf["density"]),
        "below": float(pdf["mass_below"]), "above": float(pdf["mass_above"]),
        "stuck": float(r.stuck_fraction), "median_T_all": float(np.median(T)) if len(T) else math.nan,
        "median_T": float(np.median(T[big] if name == COUETTE else T)) if len(T) else math.nan,
        "slips": int(len(T)), "wall": wall, "cpu": cpu, "dt": r.dt, "auto_dt": auto,
        "dt_factor": dt_factor, "simulated_s": float(r.simulated_time), "seed": seed,
        "steps": int(r.counters["moving_steps"]),
    }


def pdf_l1(a: dict, ref: dict) -> float:
    """L1 distance of two velocity distributions on the same bins, atoms below/above included."""
    w = np.diff(a["edges"])
    return float(np.sum(np.abs(a["density"] - ref["density"]) * w)
                 + abs(a["below"] - ref["below"]) + abs(a["above"] - ref["above"]))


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
    return {"edges": e, "density": np.diff(g.cdf(e)) / np.diff(e), "below": float(g.cdf(e[0])),
            "above": float(g.sf(e[-1])), "stuck": 0.0, "c": c, "v_star": vstar}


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
    mean = {"edges": runs[0]["edges"], "density": dens.mean(axis=0),
            "below": np.mean([r["below"] for r in runs]),
            "above": np.mean([r["above"] for r in runs])}
    corr = math.sqrt(R / (R - 1))
    out = {"pdf_L1": corr * float(np.mean([pdf_l1(r, mean) for r in runs])),
           "stuck_fraction": float(np.std([r["stuck"] for r in runs], ddof=1))}
    med = np.array([r["median_T"] for r in runs])
    out["median_T"] = float(np.std(med, ddof=1) / np.mean(med))
    return out


def mc_row(scene_name, quantity, sweep, run, error, sampling=None, samples_per_s=1.0, **extra):
    row = {"scene": scene_name, "quantity": quantity, "sweep": sweep, "error": error,
           "sampling_error": sampling, "wall_time": run["wall"], "cpu_time": run["cpu"],
           "dt": run["dt"], "dt_factor": run["dt_factor"], "simulated_s": run["simulated_s"],
           "samples": run["simulated_s"] * samples_per_s, "slips": run["slips"],
           "steps": run["steps"]}
    row.update(extra)
    return row


def sample_sweep(name, ref, ref_median, durations, replicates, dt_factor, samples_per_s):
    """Sampling sweep: per duration, ``replicates`` independent seeds; rows per quantity."""
    rows, levels = [], []
    for T in durations:
        runs = [mc_run(name, T, dt_factor, seed=1000 + 17 * j) for j in range(replicates)]
        errs = [errors_of(r, ref, ref_median) for r in runs]
        scat = sampling_scatter(runs)
        lvl = {"T": T, "wall": float(np.mean([r["wall"] for r in runs])),
               "cpu": float(np.mean([r["cpu"] for r in runs])), "errors": {}, "scatter": scat}
        for q in errs[0]:
            e = float(np.sqrt(np.mean([x[q] ** 2 for x in errs])))  # RMS over the seeds
            lvl["errors"][q] = e
            rows.append(mc_row(name, q, "samples", {**runs[0], "wall": lvl["wall"],
                                                    "cpu": lvl["cpu"]}, e, scat.get(q),
                               samples_per_s, replicates=replicates))
        levels.append(lvl)
    return rows, levels


def dt_sweep(name, ref, ref_median, duration, factors, samples_per_s):
    """One run per dt factor: the rows (one per quantity) and the levels, each level holding
    its own rows by quantity (``rows``)."""
    rows, levels = [], []
    for f in factors:
        r = mc_run(name, duration, f, seed=7)
        e = errors_of(r, ref, ref_median)
        lvl = {"factor": f, "dt": r["dt"], "run": r, "errors": e,
               "rows": {q: mc_row(name, q, "dt", r, v, None, samples_per_s) for q, v in e.items()}}
        levels.append(lvl)
        rows += lvl["rows"].values()
    return rows, levels


# ---------------------------------------------------------------------------------------------
# Fokker-Planck solves in subprocesses (peak memory per solve)
# ---------------------------------------------------------------------------------------------

FP_CHILD = r"""
import json, resource, sys, time, warnings
import numpy as np
from stickslip.scene import load_scene
from stickslip.fokker_planck import solve_stationary
args = json.loads(sys.argv[1])
sc = load_scene(args["scene"], args["over"])
edges = np.asarray(args["edges"], float)
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
w0, c0 = time.perf_counter(), time.process_time()
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    sol = solve_stationary(sc, grid=args["grid"])
wall, cpu = time.perf_counter() - w0, time.process_time() - c0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
dens = np.asarray(sol.velocity_pdf(edges), float)
stuck = float(sol.stuck_fraction)
try:
    cdf = sol.velocity_cdf_moving(np.array([edges[0], edges[-1]]))
    below, above = float(cdf[0]), float(1.0 - stuck - cdf[1])
except AttributeError:  # API without the moving CDF: the atoms from the mass balance
    below = float("nan"); above = float("nan")
st = {k: v for k, v in sol.stats.items() if isinstance(v, (int, float, str))}
print(json.dumps({"density": dens.tolist(), "stuck": stuck, "below": below, "above": above,
                  "wall": wall, "cpu": cpu, "memory": peak - base, "peak_rss": peak,
                  "stats": st, "grid": {k: int(v) for k, v in sol.stats.get("grid", {}).items()},
                  "mean_velocity_rel": float(sol.mean_velocity / sol.V - 1.0),
                  "warnings": [str(w.message)[:200] for w in caught]}))
"""


def fp_solve(name, grid, edges, over=None, timeout=1800) -> dict:
    over = dict(COUETTE_OVER if name == COUETTE else {}, **(over or {}))
    over.setdefault("duration", 10.0)
    arg = json.dumps({"scene": name, "over": over, "grid": grid, "edges": list(map(float, edges))})
    out = subprocess.run([sys.executable, "-c", FP_CHILD, arg], capture_output=True, text=True,
                         timeout=timeout)
    if out.returncode != 0:
        raise RuntimeError(f"FP solve {name} {grid} failed: "
                           f"{(out.stderr.strip().splitlines() or ['?'])[-1]}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["density"] = np.asarray(r["density"])
    r["edges"] = np.asarray(edges, float)
    if not math.isfinite(r["below"]):
        r["below"], r["above"] = 0.0, 0.0
    return r


def fp_sweep(name, grids, ref, ref_median=None, form=None):
    """One solve per grid: the rows (one per quantity) and the levels, each level holding its
    own rows by quantity (``rows``)."""
    rows, levels = [], []
    for g in grids:
        r = fp_solve(name, g, ref["edges"])
        e = errors_of(r, ref, None)
        lvl = {"grid": g, "run": r, "errors": e, "rows": {}}
        levels.append(lvl)
        for q, v in e.items():
            lvl["rows"][q] = {"scene": name, "quantity": q, "error": v, "wall_time": r["wall"],
                         **({"form": form} if form else {}),
                         "cpu_time": r["cpu"], "memory": r["memory"], "peak_rss": r["peak_rss"],
                         "unknowns": r["stats"].get("active_unknowns", r["stats"].get("unknowns")),
                         "grid": r["grid"] or g,
                         "stuck_fraction": r["stuck"], "mean_velocity_rel": r["mean_velocity_rel"],
                         "method": r["stats"].get("method"), "warnings": r["warnings"][:2]}
            rows.append(lvl["rows"][q])
    return rows, levels


# ---------------------------------------------------------------------------------------------
# targets and the combined figure
# ---------------------------------------------------------------------------------------------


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
        rows.append({"scene": scene_name, "quantity": quantity, "target": t, "mc_wall": mc,
                     "fp_wall": fp, "mc_wall_extrapolated": ext, "first": first,
                     **({} if ref_error is None else {"reference_error": ref_error})})
    return rows


#: the time axis of each kind of work-precision figure: its label and one panel's size (in)
CLOCKS = {"wall": ("wall time (s, 2 cores, shared)", (5.2, 4.2)),
          "cpu": ("CPU s per run / solve (compile excluded)", (6.0, 4.6))}


def figure(path, title, panels, clock="wall"):
    """One log-log PNG of error against time (``clock``: a key of CLOCKS), a panel per entry
    of ``panels``: (title, {label: [(error, seconds), ...]}) or (title, series, the
    reference's own error, Monte-Carlo model {factor: fit}), the last two to shade the targets
    the reference does not resolve and draw the model's predicted curves (dotted).

    Series by label: "MC dt sweep ..." the dt sweep, the other "MC ..." a colour each (in the order
    of the model's factors), "FP ...Hermite..." and the other Fokker-Planck forms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xlabel, (width, height) = CLOCKS[clock]
    fig, axes = plt.subplots(1, len(panels), figsize=(width * len(panels), height),
                             squeeze=False)
    for ax, panel in zip(axes[0], panels):
        sub, series, ref_err, model = (*panel, None, None)[:4]
        for i, (f, m) in enumerate(sorted((model or {}).items(), reverse=True)):
            T = np.asarray(m["T_grid"])
            keep = (T >= m["T_range"][0]) & (T <= 100 * m["T_range"][1])
            ax.loglog(T[keep] * m["cpu_per_s"], np.asarray(m["pred"])[keep], ":",
                      color=plt.cm.viridis(i / 4.5), lw=1)
        mc_i = 0
        for label, pts in series.items():
            pts = [(e, t) for e, t in pts if e and t and math.isfinite(e) and e > 0]
            if not pts:
                continue
            e, t = zip(*sorted(pts, key=lambda x: x[1]))
            if label.startswith("MC dt sweep"):
                fmt, color = "s--", "C2"
            elif label.startswith("MC"):
                fmt, color = "o-", plt.cm.viridis(mc_i / 4.5)
                mc_i += 1
            elif "Hermite" in label:
                fmt, color = "^-", "C3"
            else:
                fmt, color = "v--", "C1"
            ax.loglog(t, e, fmt, color=color, label=label, ms=5)
        for target in TARGETS:
            ax.axhline(target, color="0.85", lw=0.6, zorder=0)
        if ref_err and math.isfinite(ref_err):
            ax.axhspan(ax.get_ylim()[0], ref_err / RESOLVED_SHARE, color="0.9", zorder=-1,
                       label=f"not resolved (< {ref_err / RESOLVED_SHARE:.2g}: "
                             f"{1 / RESOLVED_SHARE:g} x the reference's error)")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("error")
        ax.set_title(sub, fontsize=10)
        ax.legend(fontsize=6.5)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def order_record(row: dict, name, measured, reference, tolerance, what, reason, **kw):
    """The suite record of an order row: a check where the row is asserted, else a
    measurement (reported beside its band, never counted as a passed check)."""
    if row["asserted"]:
        return CheckResult(name, row["passed"], measured, reference, tolerance, what, reason, **kw)
    s, band = row["slope"], row["band"]
    inside = s is not None and band is not None and band[0] <= s <= band[1]
    return measurement(name, inside, measured, reference, tolerance, what, reason, **kw)


def order_row(scene_name, method, quantity, sweep, s, se, band, assert_it, note=""):
    row = {"scene": scene_name, "method": method, "quantity": quantity, "sweep": sweep,
           "slope": s, "slope_se": se, "band": list(band) if band else None,
           "asserted": bool(assert_it), "note": note}
    row["passed"] = (not assert_it) or (s is not None and band[0] <= s <= band[1])
    SECTION["orders"].append(row)
    return row


# ---------------------------------------------------------------------------------------------
# abbm
# ---------------------------------------------------------------------------------------------

_CACHE: dict = {}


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
        dt_rows.append(mc_row(ABBM, "median_T", "dt", lv["run"], None, None, 1 / tcorr,
                              value=lv["run"]["median_T"],
                              note="no converged reference: median ~ dt"))
    # sampling sweep at dt = 16 x auto (unbiased for P(v), see the dt sweep)
    durations = size.pick((500.0, 2000.0, 8000.0, 32000.0), (500.0, 2000.0, 8000.0, 32000.0, 128000.0))
    R = size.pick(4, 6)
    s_rows, s_lvls = sample_sweep(ABBM, ref, None, durations, R, 16.0, 1 / tcorr)
    # FP grid refinement
    nvs = size.pick((25, 50, 100, 200, 400), (25, 50, 100, 200, 400, 800, 1600))
    fp_rows, fp_lvls = fp_sweep(ABBM, [{"nv": n} for n in nvs], ref)
    out = {"ref": ref, "dt_rows": dt_rows, "dt_levels": dt_lvls, "s_rows": s_rows,
           "s_levels": s_lvls, "fp_rows": fp_rows, "fp_levels": fp_lvls, "median_T": med,
           "dts": dts, "tcorr": tcorr, "T_dt": T_dt, "durations": durations, "R": R, "nvs": nvs}
    _CACHE[key] = out
    return out


@check
def work_precision_abbm(size):
    t0 = time.perf_counter()
    st = abbm_study(size)
    SECTION["references"][ABBM] = (
        f"exact Gamma law, c = {st['ref']['c']:.4g}, v* = {st['ref']['v_star']:.4g} rad/s, on the "
        "MC's logarithmic bins (atoms below 1e-6 and above 100 rad/s included); stuck fraction 0; "
        "median slip duration: no converged reference (it scales with dt)")
    SECTION["monte_carlo"] += st["dt_rows"] + st["s_rows"]
    SECTION["fokker_planck"] += st["fp_rows"]
    results = []
    # sampling error: slope of the RMS error (vs the exact law) against simulated time
    T = [lv["T"] for lv in st["s_levels"]]
    e = [lv["errors"]["pdf_L1"] for lv in st["s_levels"]]
    s, se = slope(T, e)
    o = order_row(ABBM, "monte_carlo", "pdf_L1", "samples", s, se, SAMPLING_BAND, True)
    results.append(CheckResult(
        "work_precision_abbm_mc_sampling_order", o["passed"], s, -0.5, list(SAMPLING_BAND),
        f"slope of log(RMS L1 error of P(v) vs the exact Gamma law) against log(simulated time), "
        f"{st['R']} seeds per level, T = {T} s, dt = 16 x auto",
        "the sampling error of a time average of an ergodic process falls as N^-1/2; the band "
        "allows for the scatter of an RMS over a few seeds", details={"errors": e, "slope_se": se}))
    # dt: P(v) shows no bias -- every level within 3 sigma of the sampling noise at that length
    noise = np.interp(math.log(st["T_dt"]), np.log(T), np.log(e))
    noise = math.exp(noise)
    e_dt = [lv["errors"]["pdf_L1"] for lv in st["dt_levels"]]
    s_dt, _ = slope(st["dts"], e_dt)
    ok = max(e_dt) <= 3 * noise
    order_row(ABBM, "monte_carlo", "pdf_L1", "dt", s_dt, None, None, False,
              "no dt bias: the CIR transition is sampled exactly; the L1 is the sampling noise")
    results.append(CheckResult(
        "work_precision_abbm_mc_dt_bias", ok, max(e_dt), 3 * noise, "<= 3 x sampling noise",
        f"L1 error of P(v) vs the exact law at dt = auto x {list(st['dt_levels'][i]['factor'] for i in range(len(e_dt)))}"
        f", {st['T_dt']:g} simulated s each",
        "the overdamped abbm kernel samples the exact CIR transition (scaled non-central chi^2), "
        "so P(v) has no time-step bias: the error at any dt is the sampling noise of that "
        f"simulated time ({noise:.3g}, from the sampling sweep)",
        details={"errors": e_dt, "dts": st["dts"], "slope": s_dt}))
    s_med, se_med = slope(st["dts"], st["median_T"])
    om = order_row(ABBM, "monte_carlo", "median_T", "dt", s_med, se_med, (0.7, 1.3), True,
                   "median slip duration ~ dt^p: not convergent (resolution-limited)")
    results.append(CheckResult(
        "work_precision_abbm_mc_median_T_resolution", om["passed"], s_med, 1.0, [0.7, 1.3],
        "slope of log(median slip duration) against log(dt) (threshold 1e-4 v*)",
        "slips of the overdamped CIR velocity are excursions above a threshold far below what any "
        "practical step resolves (P(T) ~ T^-(2-c) down to the threshold's time scale ~3e-5 s): "
        "the median is set by the sampling step, ~ dt^1; there is no converged reference, so its "
        "error is not part of the work-precision diagram", details={"median_T": st["median_T"]}))
    # FP order
    nvs = [lv["run"]["stats"].get("unknowns", n) for lv, n in zip(st["fp_levels"], st["nvs"])]
    efp = [lv["errors"]["pdf_L1"] for lv in st["fp_levels"]]
    sf, sfe = slope(nvs, efp)
    of = order_row(ABBM, "fokker_planck", "pdf_L1", "grid", sf, sfe, (-3.0, -1.0), True,
                   "slope of the L1 error against the number of cells nv")
    results.append(CheckResult(
        "work_precision_abbm_fp_order", of["passed"], sf, -2.0, [-3.0, -1.0],
        f"slope of log(L1 error of P(v), FP vs exact Gamma law) against log(nv), nv = {nvs}",
        "Scharfetter-Gummel fluxes on a geometric grid are second order in the log-cell size; "
        "the band allows first order from the power-law first cell",
        details={"errors": efp, "wall": [lv["run"]["wall"] for lv in st["fp_levels"]]}))
    # combined figure and targets
    mc_pts = [(lv["errors"]["pdf_L1"], lv["wall"]) for lv in st["s_levels"]]
    fp_pts = [(lv["errors"]["pdf_L1"], lv["run"]["wall"]) for lv in st["fp_levels"]]
    dt_pts = [(lv["errors"]["pdf_L1"], lv["run"]["wall"]) for lv in st["dt_levels"]]
    sw, _ = slope([w for _, w in mc_pts], [e for e, _ in mc_pts])
    a = math.exp(np.mean([math.log(e_) - sw * math.log(w_) for e_, w_ in mc_pts]))
    SECTION["targets"] += targets_table(ABBM, "pdf_L1", mc_pts, fp_pts,
                                        {"a": a, "slope": sw, "floor": 0.0})
    fig = figure(Path(size.out) / "work_precision_abbm.png", "work-precision, abbm (V = 0.01, "
                 "c = 0.144): error against wall time (log-log)", [
        ("P(v): L1 error vs exact Gamma law", {"MC (samples sweep, dt = 16 auto)": mc_pts,
                                               "MC dt sweep (%g s)" % st["T_dt"]: dt_pts,
                                               "FP (nv sweep)": fp_pts}),
        ("median slip duration (value, s) vs wall: no convergence in dt",
         {"MC dt sweep": [(m, lv["run"]["wall"]) for m, lv in zip(st["median_T"], st["dt_levels"])]}),
    ])
    SECTION["figures"].append(fig)
    results[0].figures.append(fig)
    for r in results:
        r.wall_time = (time.perf_counter() - t0) / len(results)
    return results, {"work_precision": SECTION}


# ---------------------------------------------------------------------------------------------
# couette-2006 at V = 0.01
# ---------------------------------------------------------------------------------------------


def couette_reference(size) -> dict:
    """A long fine-dt Monte Carlo run of couette-2006 at V = 0.01 (cached per process)."""
    key = ("couette_ref", size.quick)
    if key not in _CACHE:
        T, f, traj = size.pick((4e5, 0.5, 8), (4e6, 0.25, 16))
        r = mc_run(COUETTE, T, f, seed=20060, trajectories=traj)
        r["what"] = (f"Monte Carlo, dt = auto x {f:g} = {r['dt']:.3g} s, {T:g} simulated s, "
                     f"{traj} trajectories (seed 20060)")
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
        ref = monte_carlo_reference(COUETTE, COUETTE_OVER["V"], runs=runs, duration=T,
                                    effects=COUETTE_OVER["effects"], seed=70000,
                                    dt_divisor=div, threads=THREADS)
        _CACHE[key] = {"ref": ref, "cpu": time.process_time() - c0,
                       "wall": time.perf_counter() - w0, "divisor": div}
    return _CACHE[key]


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
    return {"pdf_worst_bin": worst_rel(density, ref_density, masks["bulk"]),
            "pdf_far_tail": worst_rel(density, ref_density, masks["tail"])}


def worst_rel(a, b, mask) -> float:
    """Largest |a / b - 1| over the bins of ``mask`` (NaN for no bin)."""
    a, b = np.asarray(a, float)[mask], np.asarray(b, float)[mask]
    return float(np.abs(a / b - 1.0).max()) if a.size else math.nan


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
    dN[sel] = np.abs(np.asarray(truncation["run"]["density"])[sel]
                     / np.asarray(same["run"]["density"])[sel] - 1.0)
    e_ext[sel] = np.abs(ext_coarse[sel] / ext[sel] - 1.0)
    err = {"pdf_worst_bin": float((e_ext + dN)[masks["bulk"]].max()),
           "pdf_far_tail": float((e_ext + dN)[masks["tail"]].max()) if masks["tail"].any()
           else math.nan,
           "stuck_fraction": abs(stuck_coarse - stuck)
           + abs(truncation["run"]["stuck"] - same["run"]["stuck"])}
    return {"density": ext, "stuck": stuck, "edges": lv[0]["run"]["edges"], "order": p,
            "order_used": p_used, "refine": r, "changes": [d_coarse, d_fine], "error": err,
            "modes": [same["run"]["grid"].get("modes"), truncation["run"]["grid"].get("modes")],
            "truncation_change": {"pdf_worst_bin": float(dN[masks["bulk"]].max()),
                                  "pdf_far_tail": float(dN[masks["tail"]].max())
                                  if masks["tail"].any() else math.nan},
            "extrapolation_change": {"pdf_worst_bin": float(e_ext[masks["bulk"]].max())}}


def observed_order(r, d_coarse, d_fine) -> float:
    """The order p of changes d_coarse = C (r0^-p - r1^-p), d_fine = C (r1^-p - r2^-p) between
    three refinements r0 < r1 < r2 (any ratios; NaN where no p > 0 fits)."""
    from scipy.optimize import brentq

    if not (d_coarse > 0 and d_fine > 0):
        return math.nan

    def g(p):
        a, b, c = (x ** -p for x in r)
        return math.log((a - b) / (b - c)) - math.log(d_coarse / d_fine)

    lo, hi = 1e-3, 20.0
    return brentq(g, lo, hi) if g(lo) * g(hi) < 0 else math.nan


def mc_matrix(size, fpref, masks):
    """Monte-Carlo runs of couette-2006 at each (dt factor, simulated time), several seeds
    each (P(v) only observed), judged against the Fokker-Planck reference."""
    factors = size.pick(MC_FACTORS_QUICK, MC_FACTORS_FULL)
    durations = size.pick(*MC_DURATIONS)
    R = size.pick(*MC_SEEDS)
    levels = []
    for i, f in enumerate(factors):
        for j, T in enumerate(durations):
            runs = [mc_run(COUETTE, T, f, seed=50000 + 1000 * i + 100 * j + k,
                           observe="velocity_pdf") for k in range(R)]
            errs = [bin_errors(r["density"], fpref["density"], masks) for r in runs]
            lvl = {"factor": f, "T": T, "dt": runs[0]["dt"], "R": R,
                   "densities": [r["density"] for r in runs],
                   "cpu": float(np.mean([r["cpu"] for r in runs])),
                   "wall": float(np.mean([r["wall"] for r in runs])),
                   "errors": {q: float(np.sqrt(np.mean([e[q] ** 2 for e in errs])))
                              for q in errs[0]},
                   "stuck": [r["stuck"] for r in runs], "run": runs[0]}
            levels.append(lvl)
    return levels, factors, durations, R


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
        out[f] = {"bias": math.sqrt(b2), "c": math.sqrt(c2),
                  "cpu_per_s": float(np.mean([lv["cpu"] / lv["T"] for lv in sel])),
                  "wall_per_s": float(np.mean([lv["wall"] / lv["T"] for lv in sel])),
                  "T_range": [min(lv["T"] for lv in sel), max(lv["T"] for lv in sel)]}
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
        rel[:, used] = [np.asarray(d)[used] / ref_density[used] - 1.0
                        for lv in sel for d in lv["densities"]]
        if len(T) < 3:
            continue
        bias = np.sum(rel * T[:, None], axis=0) / T.sum()
        s2 = np.sum((rel - bias) ** 2 * T[:, None], axis=0) / (len(T) - 1)
        var_bias = s2 / T.sum()  # the sampling variance of the weighted mean
        bias = np.sign(bias) * np.sqrt(np.maximum(bias ** 2 - var_bias, 0.0))
        sb = np.sqrt(s2)
        cpu = float(np.mean([lv["cpu"] / lv["T"] for lv in sel]))
        wall = float(np.mean([lv["wall"] / lv["T"] for lv in sel]))
        for q, mask in (("pdf_worst_bin", masks["bulk"]), ("pdf_far_tail", masks["tail"])):
            if not mask.any():
                continue
            z = rng.standard_normal((draws, int(mask.sum())))
            pred = [float(np.sqrt(np.mean(np.max(np.abs(bias[mask] + sb[mask] * z / math.sqrt(t)),
                                                 axis=1) ** 2))) for t in T_grid]
            out[q][f] = {"bias": float(np.abs(bias[mask]).max()),
                         "bias_at": float(np.asarray(levels[0]["run"]["edges"])[:-1][mask][
                             int(np.abs(bias[mask]).argmax())]),
                         "spread": float(sb[mask].max()), "cpu_per_s": cpu, "wall_per_s": wall,
                         "T_range": [float(T.min()), float(T.max())],
                         "T_grid": T_grid.tolist(), "pred": pred}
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
            T = m["c"] ** 2 / (target ** 2 - m["bias"] ** 2)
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
        first = first_to_target(resolved, mc_cpu, fp["cpu"] if fp else None,
                                bool(mod and mod[4]))
        margin = (mc_cpu / fp["cpu"]) if (mc_cpu and fp) else None
        rows.append({"scene": scene_name, "quantity": quantity, "target": t,
                     "reference_error": ref_error, "resolved": resolved,
                     "mc_cpu_measured": mc_meas["cpu"] if mc_meas else None,
                     "mc_measured_at": ({"dt_factor": mc_meas["factor"], "simulated_s": mc_meas["T"]}
                                        if mc_meas else None),
                     "mc_cpu": mc_cpu, "mc_wall": mod[1] if mod else
                     (mc_meas["wall"] if mc_meas else None),
                     "mc_dt_factor": mod[2] if mod else (mc_meas["factor"] if mc_meas else None),
                     "mc_simulated_s": mod[3] if mod else (mc_meas["T"] if mc_meas else None),
                     "mc_extrapolated": bool(mod and mod[4]),
                     "fp_cpu": fp["cpu"] if fp else None, "fp_wall": fp["wall"] if fp else None,
                     "fp_grid": fp["label"] if fp else None,
                     "first": first, "mc_over_fp_cpu": margin})
    return rows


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
    fpref["agreement"] = mcref["ref"].statistical_agreement(fpref["density"], fpref["stuck"],
                                                           alpha=AGREEMENT_ALPHA)
    matrix, factors, m_durations, m_R = mc_matrix(size, fpref, masks)
    fp_bins = []
    for form, levels in fp_forms.items():
        for lv in levels:
            e = bin_errors(lv["run"]["density"], fpref["density"], masks)
            fp_bins.append({"form": form, "refine": lv["grid"]["refine"], "errors": e,
                            "cpu": lv["run"]["cpu"], "wall": lv["run"]["wall"], "run": lv["run"],
                            "label": f"{form} refine {lv['grid']['refine']:g}",
                            "pdf_L1_row": lv["rows"]["pdf_L1"]})
    out = {"ref": ref, "period": period, "dt_rows": dt_rows, "dt_levels": dt_lvls,
           "s_rows": s_rows, "s_levels": s_lvls, "fp_rows": fp_rows, "fp_forms": fp_forms,
           "T_dt": T_dt, "durations": durations, "R": R, "grids": grids,
           "mcref": mcref, "masks": masks, "fpref": fpref, "truncation": trunc,
           "matrix": matrix, "m_factors": factors, "m_durations": m_durations, "m_R": m_R,
           "fp_bins": fp_bins}
    _CACHE[key] = out
    return out


@check
def work_precision_couette(size):
    t0 = time.perf_counter()
    st = couette_study(size)
    ref = st["ref"]
    SECTION["references"][COUETTE] = (
        ref["what"] + f": stuck fraction {ref['stuck']:.5f}, median slip duration (S >= 1e-4 rad) "
        f"{ref['median_T']:.4g} s; it judges the L1, the stuck fraction and the median slip "
        f"duration, a target below {1 / RESOLVED_SHARE:g} x its own sampling error (from the "
        "seeds' scatter scaled to its length) not resolved.")
    SECTION["monte_carlo"] += st["dt_rows"] + st["s_rows"]
    SECTION["fokker_planck"] += st["fp_rows"]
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
        o = order_row(COUETTE, "monte_carlo", q, "samples", s, se, SAMPLING_BAND, assert_it,
                      "slope of the seed-to-seed scatter (the sampling error) vs simulated time"
                      + ("" if assert_it else " (reported, not asserted in quick mode)"))
        results.append(order_record(
            o, f"work_precision_couette_mc_sampling_order_{name}", s, -0.5,
            list(SAMPLING_BAND),
            f"slope of log(sampling error of {q}) against log(simulated time), {st['R']} seeds "
            f"per level, T = {T} s, dt = auto",
            "time averages over an ergodic process: error ~ N^-1/2; the scatter of a standard "
            "deviation from a few seeds and the L1's small-count bins widen the band",
            details={"scatter": sc_, "error_vs_ref": [lv["errors"][q] for lv in st["s_levels"]],
                     "slope_se": se}))
    # dt bias: the error against the reference beyond the sampling noise of the level and of
    # the reference; fit the order on the levels where it is significant (> 2 sigma)
    dts = [lv["dt"] for lv in st["dt_levels"]]
    ref_noise = {}  # the long run's own sampling error, per quantity (from the seeds' scatter)
    for q in ("pdf_L1", "stuck_fraction", "median_T"):
        sc_ = [lv["scatter"][q] for lv in st["s_levels"]]
        s_s, _ = slope(T, sc_)
        a = math.exp(np.mean([math.log(v) - s_s * math.log(t) for v, t in zip(sc_, T)]))
        sig = lambda t: a * t ** s_s  # noqa: E731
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
        o = order_row(COUETTE, "monte_carlo", q, "dt", p, pse, DT_BAND, asserted,
                      f"levels above 2 sigma noise ({noise:.3g}): {[st['dt_levels'][i]['factor'] for i in sel]}")
        for lv, b in zip(st["dt_levels"], bias):
            lv["rows"][q].update(bias_estimate=b, noise=noise)
        results.append(order_record(
            o, f"work_precision_couette_mc_dt_order_{'pdf' if q == 'pdf_L1' else q}", p,
            1.0, list(DT_BAND),
            f"observed order of the dt bias of {q} (error vs the reference minus the noise "
            f"{noise:.3g}, in quadrature), dt = auto x {[lv['factor'] for lv in st['dt_levels']]}, "
            f"{st['T_dt']:g} s each" + ("" if asserted else " (reported, not asserted: "
                                        + ("quick mode" if p is not None else
                                           "fewer than 2 levels above the noise") + ")"),
            "ROS2 is second order for the mechanics and the random force is split "
            "symmetrically (Strang), but the noise enters through the angle (sqrt(D v) dW, "
            "weak order 1 where that coupling dominates) and the stick/release events are "
            "located exactly: the band [0.5, 2.5] spans weak order 1 to the second order",
            details={"errors": err, "bias": bias, "dts": dts, "noise": noise}))
    # FP: order against the grid, vs the MC reference, for each form
    for form, levels in st["fp_forms"].items():
        nv = [g["refine"] for g in st["grids"][form]]
        suffix = "" if form == "xu" else f"_{form}"
        for q in ("pdf_L1", "stuck_fraction"):
            e = [lv["errors"][q] for lv in levels]
            s, se = slope(nv, e)
            o = order_row(COUETTE, f"fokker_planck{suffix}", q, "grid", s, se, (-3.0, -0.3),
                          True, f"{FP_LABELS[form]}: slope of the error vs the MC reference "
                          "against the refinement factor fp.refine ("
                          + ("every cell count times it" if form == "xu" else
                             "the v cells times it, the graded u cells' growths to its root")
                          + ")")
            results.append(CheckResult(
                f"work_precision_couette_fp_order_{'pdf' if q == 'pdf_L1' else 'stuck'}{suffix}",
                o["passed"], s, -1.0, [-3.0, -0.3],
                f"{FP_LABELS[form]} (grid coords = {form}): slope of log(FP error of {q} vs the "
                f"long MC run) against log(fp.refine), refine = {nv}",
                "upwind transport (first order) with a limited second-order correction: the "
                "error must fall with the grid at an order between ~0.3 and 3; it is measured "
                "against a Monte Carlo whose own error (sampling) is far below the FP's",
                details={"errors": e, "wall": [lv["run"]["wall"] for lv in levels],
                         "memory_MB": [lv["run"]["memory"] for lv in levels],
                         "stuck": [lv["run"]["stuck"] for lv in levels],
                         "unknowns": [lv["run"]["stats"].get("unknowns") for lv in levels]}))
    # combined figure and targets
    panels = []
    for q, title in (("pdf_L1", "P(v) (moving): L1 error"), ("stuck_fraction", "stuck fraction: abs. error"),
                     ("median_T", "median slip duration (S >= 1e-4 rad): rel. error")):
        mc_pts = [(lv["errors"][q], lv["wall"]) for lv in st["s_levels"]]
        dt_pts = [(lv["errors"][q], lv["run"]["wall"]) for lv in st["dt_levels"]]
        fp_by_form = {form: [(lv["errors"][q], lv["run"]["wall"]) for lv in levels]
                      for form, levels in st["fp_forms"].items()} if q != "median_T" else {}
        series = {"MC (samples sweep, dt = auto)": mc_pts, f"MC dt sweep ({st['T_dt']:g} s)": dt_pts}
        for form, pts in fp_by_form.items():
            series[f"FP {FP_LABELS[form]} (grid sweep)"] = pts
        panels.append((title, series))
        allmc = mc_pts + dt_pts
        sw, _ = slope([w for _, w in mc_pts], [lv["scatter"][q] for lv in st["s_levels"]])
        a = math.exp(np.mean([math.log(lv["scatter"][q]) - sw * math.log(lv["wall"])
                              for lv in st["s_levels"]]))
        floor = min(e for e, _ in allmc)
        # the Fokker-Planck's cost to a target: its cheaper form's (and each form's rows)
        fp_pts = [p for pts in fp_by_form.values() for p in pts]
        SECTION["targets"] += targets_table(COUETTE, q, allmc, fp_pts,
                                            {"a": a, "slope": sw, "floor": floor},
                                            ref_error=ref_noise[q])
        for form, pts in fp_by_form.items():
            SECTION["targets_by_form"] += [dict(row, fp_form=form) for row in targets_table(
                COUETTE, q, allmc, pts, {"a": a, "slope": sw, "floor": floor},
                ref_error=ref_noise[q])]
        # the same by CPU time, with the reference's resolution (the long run's sampling error)
        lv_old = ([dict(lv, factor=1.0) for lv in st["s_levels"]]
                  + [{"factor": lv["factor"], "T": lv["run"]["simulated_s"],
                      "cpu": lv["run"]["cpu"], "wall": lv["run"]["wall"],
                      "errors": lv["errors"]} for lv in st["dt_levels"]])
        fp_old = [{"error": lv["errors"][q], "cpu": lv["run"]["cpu"], "wall": lv["run"]["wall"],
                   "label": f"{form} refine {lv['grid']['refine']:g}"}
                  for form, levels in st["fp_forms"].items() for lv in levels
                  if q != "median_T"]
        SECTION["targets_resolved"] += resolved_targets_table(
            COUETTE, q, ref_noise[q], lv_old, mc_cost_model(lv_old, q), fp_old)
    results += couette_bins(size, st)
    fig = figure(Path(size.out) / "work_precision_couette-2006.png",
                 "work-precision, couette-2006, V = 0.01 (reference: long fine-dt MC): error "
                 "against wall time (log-log)", panels)
    SECTION["figures"].append(fig)
    results[0].figures.append(fig)
    for r in results:
        r.wall_time = (time.perf_counter() - t0) / len(results)
    return results, {"work_precision": SECTION}



BIN_QUANTITIES = {"pdf_worst_bin": "P(v): worst bin over the 99 % range (rel.)",
                  "pdf_far_tail": "P(v): worst bin of the far tail (rel.)"}


def couette_bins(size, st) -> list:
    """The worst-bin measures of couette-2006: checks of their reference, the rows, the
    targets by CPU time and their figure."""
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
        f"{edges[:-1][masks['bulk']][-1] * 10 ** 0.1:.3g} rad/s ({len(bulk_v)} bins), the far "
        f"tail {len(tail_v)} bins above. The Monte-Carlo runs share nothing with it; the "
        "Hermite levels do (their errors are the extrapolation's estimates of their own).")
    results = [CheckResult(
        "work_precision_couette_fp_reference_agreement", bool(ag["passed"]),
        ag["max_z"], 0.0, ag["critical"],
        f"the worst-bin measures' reference (Hermite form extrapolated from fp.refine = "
        f"{fpref['refine']}) against {mc.runs} independent Monte-Carlo runs of {mc.duration:g} "
        f"simulated s at dt = auto / {mcref['divisor']:g}: largest |z| over the {ag['bins']} "
        f"bins of the 99 % range from {V_MIN_BINS:g} rad/s, and the stuck fraction's z "
        f"({ag['stuck_z']:.3g}, bound {ag['stuck_critical']:.3g})",
        f"statistical_agreement: Student-t bounds with {mc.runs - 1} degrees of freedom, "
        f"Bonferroni over the bins, false alarm {AGREEMENT_ALPHA:g} for the bins and as much "
        "for the stuck fraction: an exact reference fails with probability <= 2e-3 "
        "(the runs' own dt bias, measured below their noise at this step, counts against it)",
        details={"chi2_per_bin": ag["chi2_per_bin"], "max_rel": ag["max_rel"],
                 "mc_cpu": mcref["cpu"], "mc_wall": mcref["wall"]})]
    p = fpref["order"]
    ok = math.isfinite(p) and P_CLIP[0] <= p <= P_CLIP[1]
    order_row(COUETTE, "fokker_planck_hermite", "pdf_worst_bin", "grid (reference)", p, None,
              P_CLIP, True, f"observed order of the worst-bin changes between fp.refine = "
              f"{fpref['refine']}: the basis of the reference's error estimate")
    results.append(CheckResult(
        "work_precision_couette_fp_reference_order", ok, p, 1.0, list(P_CLIP),
        f"observed order of the Hermite form's worst-bin changes over the 99 % range, "
        f"fp.refine = {fpref['refine']} (changes {fpref['changes']})",
        "the Richardson extrapolation and its error estimate hold in the asymptotic range: "
        "first-order upwind transport with a limited second-order correction gives 1 to 2; "
        "the band allows the limiter's mixture",
        details={"reference_error": fpref["error"], "truncation_change":
                 fpref["truncation_change"], "modes": fpref["modes"]}))
    # rows
    for lv in st["matrix"]:
        for q in BIN_QUANTITIES:
            SECTION["monte_carlo"].append(mc_row(
                COUETTE, q, "dt x samples", {**lv["run"], "wall": lv["wall"], "cpu": lv["cpu"]},
                lv["errors"][q], None, 1 / st["period"], replicates=lv["R"],
                note="RMS over the seeds of the worst bin against the FP reference"))
    for b in st["fp_bins"]:  # each solve's worst-bin rows: its L1 row with the bin errors
        for q in BIN_QUANTITIES:
            SECTION["fokker_planck"].append(dict(b["pdf_L1_row"], quantity=q,
                                                 error=b["errors"][q]))
    trunc = st["truncation"]["run"]
    for q in BIN_QUANTITIES:
        SECTION["fokker_planck"].append({
            "scene": COUETTE, "quantity": q, "form": "hermite",
            "error": bin_errors(trunc["density"], fpref["density"], masks)[q],
            "wall_time": trunc["wall"], "cpu_time": trunc["cpu"], "memory": trunc["memory"],
            "peak_rss": trunc["peak_rss"], "grid": trunc["grid"],
            "unknowns": trunc["stats"].get("active_unknowns", trunc["stats"].get("unknowns")),
            "method": trunc["stats"].get("method"), "note": "truncation check (more modes)"})
    # targets by CPU time
    panels = []
    models = mc_bin_model(st["matrix"], fpref["density"], masks)
    for q, title in BIN_QUANTITIES.items():
        model = models[q]
        fp_pts = [{"error": b["errors"][q], "cpu": b["cpu"], "wall": b["wall"],
                   "label": b["label"]} for b in st["fp_bins"]]
        SECTION["targets_resolved"] += resolved_targets_table(
            COUETTE, q, fpref["error"][q], st["matrix"], model, fp_pts)
        SECTION["targets"] += targets_table(
            COUETTE, q, [(lv["errors"][q], lv["wall"]) for lv in st["matrix"]],
            [(b["errors"][q], b["wall"]) for b in st["fp_bins"]], ref_error=fpref["error"][q])
        SECTION["mc_cost_models"] = SECTION.get("mc_cost_models", []) + [
            {"scene": COUETTE, "quantity": q, "dt_factor": f,
             **{k: v for k, v in m.items() if k not in ("T_grid", "pred")}}
            for f, m in model.items()]
        series = {}
        for f in st["m_factors"]:
            series[f"MC dt = auto x {f:g} ({st['m_R']} seeds, RMS)"] = [
                (lv["errors"][q], lv["cpu"]) for lv in st["matrix"] if lv["factor"] == f]
        for form in FP_FORMS:
            series[f"FP {FP_LABELS[form]} (fp.refine sweep)"] = [
                (b["errors"][q], b["cpu"]) for b in st["fp_bins"] if b["form"] == form]
        panels.append((title, series, fpref["error"][q], model))
    fig = figure(Path(size.out) / "work_precision_couette-2006_bins.png",
                 "couette-2006, V = 0.01: P(v) bin by bin against the extrapolated Hermite "
                 "form (dotted: the Monte Carlo's bin-by-bin model, x100 beyond its runs)",
                 panels, clock="cpu")
    SECTION["figures"].append(fig)
    results[0].figures.append(fig)
    return results

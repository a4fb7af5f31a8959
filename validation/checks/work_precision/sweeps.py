"""The runs of cost against error: Monte-Carlo runs (timed, compile excluded) and their dt,
samples and (dt x samples) sweeps; Fokker-Planck solves in fresh subprocesses (peak memory
per solve) and their grid sweeps."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np

from validation.checks.work_precision.measures import bin_errors, errors_of, sampling_scatter
from validation.checks.work_precision.settings import (
    COUETTE,
    COUETTE_OVER,
    MC_DURATIONS,
    MC_FACTORS_FULL,
    MC_FACTORS_QUICK,
    MC_SEEDS,
    S_RESOLVED,
    THREADS,
)


def scene(name, duration, dt_factor=1.0, seed=1, **over):
    from stickslip.monte_carlo.effects import automatic_dt
    from stickslip.scene import load_scene

    base = dict(COUETTE_OVER) if name == COUETTE else {}
    base.update(over)
    s = load_scene(name, dict(base, duration=10.0))
    auto = automatic_dt(s, s.drives[0])
    return load_scene(
        name, dict(base, duration=float(duration), dt=auto * dt_factor, seed=int(seed))
    ), auto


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
        "edges": np.asarray(pdf["edges"]),
        "density": np.asarray(pdf["density"]),
        "below": float(pdf["mass_below"]),
        "above": float(pdf["mass_above"]),
        "stuck": float(r.stuck_fraction),
        "median_T_all": float(np.median(T)) if len(T) else math.nan,
        "median_T": float(np.median(T[big] if name == COUETTE else T)) if len(T) else math.nan,
        "slips": int(len(T)),
        "wall": wall,
        "cpu": cpu,
        "dt": r.dt,
        "auto_dt": auto,
        "dt_factor": dt_factor,
        "simulated_s": float(r.simulated_time),
        "seed": seed,
        "steps": int(r.counters["moving_steps"]),
    }


def mc_row(scene_name, quantity, sweep, run, error, sampling=None, samples_per_s=1.0, **extra):
    row = {
        "scene": scene_name,
        "quantity": quantity,
        "sweep": sweep,
        "error": error,
        "sampling_error": sampling,
        "wall_time": run["wall"],
        "cpu_time": run["cpu"],
        "dt": run["dt"],
        "dt_factor": run["dt_factor"],
        "simulated_s": run["simulated_s"],
        "samples": run["simulated_s"] * samples_per_s,
        "slips": run["slips"],
        "steps": run["steps"],
    }
    row.update(extra)
    return row


def sample_sweep(name, ref, ref_median, durations, replicates, dt_factor, samples_per_s):
    """Sampling sweep: per duration, ``replicates`` independent seeds; rows per quantity."""
    rows, levels = [], []
    for T in durations:
        runs = [mc_run(name, T, dt_factor, seed=1000 + 17 * j) for j in range(replicates)]
        errs = [errors_of(r, ref, ref_median) for r in runs]
        scat = sampling_scatter(runs)
        lvl = {
            "T": T,
            "wall": float(np.mean([r["wall"] for r in runs])),
            "cpu": float(np.mean([r["cpu"] for r in runs])),
            "errors": {},
            "scatter": scat,
        }
        for q in errs[0]:
            e = float(np.sqrt(np.mean([x[q] ** 2 for x in errs])))  # RMS over the seeds
            lvl["errors"][q] = e
            rows.append(
                mc_row(
                    name,
                    q,
                    "samples",
                    {**runs[0], "wall": lvl["wall"], "cpu": lvl["cpu"]},
                    e,
                    scat.get(q),
                    samples_per_s,
                    replicates=replicates,
                )
            )
        levels.append(lvl)
    return rows, levels


def dt_sweep(name, ref, ref_median, duration, factors, samples_per_s):
    """One run per dt factor: the rows (one per quantity) and the levels, each level holding
    its own rows by quantity (``rows``)."""
    rows, levels = [], []
    for f in factors:
        r = mc_run(name, duration, f, seed=7)
        e = errors_of(r, ref, ref_median)
        lvl = {
            "factor": f,
            "dt": r["dt"],
            "run": r,
            "errors": e,
            "rows": {q: mc_row(name, q, "dt", r, v, None, samples_per_s) for q, v in e.items()},
        }
        levels.append(lvl)
        rows += lvl["rows"].values()
    return rows, levels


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
    out = subprocess.run(
        [sys.executable, "-c", FP_CHILD, arg], capture_output=True, text=True, timeout=timeout
    )
    if out.returncode != 0:
        raise RuntimeError(
            f"FP solve {name} {grid} failed: {(out.stderr.strip().splitlines() or ['?'])[-1]}"
        )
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
            lvl["rows"][q] = {
                "scene": name,
                "quantity": q,
                "error": v,
                "wall_time": r["wall"],
                **({"form": form} if form else {}),
                "cpu_time": r["cpu"],
                "memory": r["memory"],
                "peak_rss": r["peak_rss"],
                "unknowns": r["stats"].get("active_unknowns", r["stats"].get("unknowns")),
                "grid": r["grid"] or g,
                "stuck_fraction": r["stuck"],
                "mean_velocity_rel": r["mean_velocity_rel"],
                "method": r["stats"].get("method"),
                "warnings": r["warnings"][:2],
            }
            rows.append(lvl["rows"][q])
    return rows, levels


def mc_matrix(size, fpref, masks):
    """Monte-Carlo runs of couette-2006 at each (dt factor, simulated time), several seeds
    each (P(v) only observed), judged against the Fokker-Planck reference."""
    factors = size.pick(MC_FACTORS_QUICK, MC_FACTORS_FULL)
    durations = size.pick(*MC_DURATIONS)
    R = size.pick(*MC_SEEDS)
    levels = []
    for i, f in enumerate(factors):
        for j, T in enumerate(durations):
            runs = [
                mc_run(COUETTE, T, f, seed=50000 + 1000 * i + 100 * j + k, observe="velocity_pdf")
                for k in range(R)
            ]
            errs = [bin_errors(r["density"], fpref["density"], masks) for r in runs]
            lvl = {
                "factor": f,
                "T": T,
                "dt": runs[0]["dt"],
                "R": R,
                "densities": [r["density"] for r in runs],
                "cpu": float(np.mean([r["cpu"] for r in runs])),
                "wall": float(np.mean([r["wall"] for r in runs])),
                "errors": {q: float(np.sqrt(np.mean([e[q] ** 2 for e in errs]))) for q in errs[0]},
                "stuck": [r["stuck"] for r in runs],
                "run": runs[0],
            }
            levels.append(lvl)
    return levels, factors, durations, R

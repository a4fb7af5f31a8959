"""Benchmark: the 3-D (v, x, u = k x - f) stationary Fokker-Planck solve of the couette-2006
scenes against the Monte Carlo: wall time and peak memory against unknowns, and the error each
grid buys (stuck fraction, P(v) on the Monte Carlo's logarithmic bins).

Each solve runs in a fresh subprocess so that the peak resident set size (ru_maxrss) belongs to
that solve alone.  The Monte Carlo reference (``--mc-seeds`` independent runs of 4
trajectories, :func:`stickslip.monte_carlo_reference`) gives the mean and its standard error;
P(v) is compared on the bins whose mean the runs resolve to 30 % (the "resolved range").  At
the automatic time step the Monte Carlo's P(v) below ~3e-5 rad/s is ~10 % low (its own
time-step error); ``--mc-dt-divisor 16`` removes that at ~5x the cost.  Usage::

    python validation/bench_fokker_planck.py [--cases c36:0.01,c36:0.1] \
        [--sizes 32x32x16,48x48x24,64x64x24] [--method direct,krylov] [--order 2] \
        [--mc-seeds 4] [--mc-dt-divisor 16]

Sizes are nv x nx x nu (nu: cells of the uniform u spacing; the graded cells at the release
line come on top).  "unknowns" counts the cells that can carry mass (the band |f| <= f_max);
the boundary-mass check is on (check = "auto"), so a size may be widened and "total s"
includes those re-solves.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np

import stickslip as ss

PRESETS = {"c36": "couette-2006", "k012": "couette-2006-k0.12", "k09": "couette-2006-k0.9"}
MC_DURATION = {1e-3: 1.5e6, 1e-2: 2e5, 1e-1: 4e4}
EFFECTS = "inertia,friction,brownian,confinement,stick"

CHILD = r"""
import json, resource, sys, time, warnings
import numpy as np
warnings.simplefilter("ignore")
from stickslip.scene import load_scene
from stickslip.fokker_planck import solve_stationary
preset, V, nv, nx, nu, order = sys.argv[1], float(sys.argv[2]), *map(int, sys.argv[3:7])
method = sys.argv[7]
edges = np.asarray(json.loads(sys.argv[8]))
scene = load_scene(preset, {"V": V, "effects": %r})
t = time.perf_counter()
g = {"nv": nv, "nx": nx, "nu": nu, "order": order}
sol = solve_stationary(scene, grid=g, check="auto", method=method)
total = time.perf_counter() - t
st = sol.stats
print(json.dumps({"grid": [nv, st["grid"]["x"], nu], "unknowns": st["active_unknowns"],
                  "nnz": st["nnz"], "method": st["method"], "solve_s": st["wall_time"],
                  "factor_s": st.get("factor_time", float("nan")),
                  "total_s": total,
                  "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "residual": st["residual"], "stuck_fraction": sol.stuck_fraction,
                  "mean_velocity_rel": sol.mean_velocity / sol.V - 1.0,
                  "pdf": sol.velocity_pdf(edges).tolist()}))
""" % EFFECTS


def compare(mc, pdf: np.ndarray) -> dict:
    """Errors of an FP P(v) against the MC on the bins it resolves to 30 %."""
    c = mc.compare_pdf(pdf, max_rel_sem=0.3)
    return {"max_z": float(c["z"].max()), "l1": c["l1"], "max_rel": float(np.abs(c["rel"]).max())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="c36:0.01")
    ap.add_argument("--sizes", default="32x32x16,48x48x24,48x64x24,64x80x24,96x96x32")
    ap.add_argument("--order", type=int, default=2)
    ap.add_argument("--method", default="auto",
                    help="auto, direct or krylov, or several comma-separated: each size is "
                         "solved by each, and 'x first' is the total time over that of the "
                         "first method that solved it")
    ap.add_argument("--mc-seeds", type=int, default=4)
    ap.add_argument("--mc-dt-divisor", type=float, default=1.0,
                    help="MC base step = automatic / this (16 removes its small-v bias)")
    args = ap.parse_args()
    methods = args.method.split(",")
    bad = [m for m in methods if m not in ("auto", "direct", "krylov")]
    if bad:
        ap.error(f"--method {bad[0]!r}: allowed auto, direct, krylov")
    for case in args.cases.split(","):
        key, V = case.split(":")
        preset, V = PRESETS[key], float(V)
        mc = ss.monte_carlo_reference(preset, V, runs=args.mc_seeds, effects=EFFECTS,
                                      duration=MC_DURATION.get(V, 2e5),
                                      dt_divisor=args.mc_dt_divisor)
        print(f"\n{preset} V = {V:g}: MC stuck fraction {mc.stuck_fraction:.4f} +- "
              f"{mc.stuck_fraction_sem:.4f} (standard error, {mc.runs} runs x 4 trajectories, "
              f"dt {mc.dt:.3g} s)")
        print(f"{'grid':>14} {'unknowns':>9} {'method':>7} {'factor s':>8} {'solve s':>8} "
              f"{'total s':>8} {'x first':>7} {'RSS MB':>7} {'stuck':>7} {'d stuck':>8} "
              f"{'P max z':>8} {'P max rel':>9} {'P L1':>7} {'<v>/V-1':>9}")
        for size in args.sizes.split(","):
            nv, nx, nu = size.split("x")
            first = None
            for method in methods:
                out = subprocess.run([sys.executable, "-c", CHILD, preset, str(V), nv, nx, nu,
                                      str(args.order), method, json.dumps(mc.edges.tolist())],
                                     capture_output=True, text=True)
                if out.returncode != 0:  # (no stderr: killed, e.g. out of memory)
                    why = (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[-1]
                    print(f"{size:>14} {method} failed: {why}")
                    continue
                r = json.loads(out.stdout.strip().splitlines()[-1])
                first = first or r["total_s"]
                e = compare(mc, np.asarray(r["pdf"]))
                g = "x".join(map(str, r["grid"]))
                print(f"{g:>14} {r['unknowns']:>9d} {r['method']:>7} {r['factor_s']:>8.2f} "
                      f"{r['solve_s']:>8.2f} {r['total_s']:>8.2f} {r['total_s'] / first:>7.2f} "
                      f"{r['peak_rss_MB']:>7.0f} {r['stuck_fraction']:>7.4f} "
                      f"{r['stuck_fraction'] - mc.stuck_fraction:>+8.4f} {e['max_z']:>8.1f} "
                      f"{e['max_rel']:>9.2f} {e['l1']:>7.4f} {r['mean_velocity_rel']:>9.1e}",
                      flush=True)


if __name__ == "__main__":
    main()

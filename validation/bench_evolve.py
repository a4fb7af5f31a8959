"""Benchmark: :func:`stickslip.fokker_planck.evolve` from rest to the stationary state on the
automatic grids, against the stationary solve of the same grid.

For each form (1-D ABBM, 2-D a = 0 couette-2006, the full model in the (v, x, u) finite volumes
and in the Hermite form) it prints the CPU time of the evolution (default method "auto",
end time 1e6 s, stopped by the stationarity test), its step and solve counts, the time at which
it became stationary, the CPU time of ``solve_stationary`` on the same grid, and the L1
distance between the two densities.  Each case runs in a fresh subprocess with a time limit
(``--limit``, wall s; a case that times out prints how far it got).  Usage::

    python validation/bench_evolve.py [--cases 1d,2d,xu,hermite] [--limit 300] [--rtol 1]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CASES = {
    "1d": ("abbm", {}),
    "2d": ("couette-2006", {"effects": ["inertia", "friction", "brownian", "stick"]}),
    "xu": ("couette-2006", {"fp.form": "xu"}),
    "hermite": ("couette-2006", {"fp.form": "hermite"}),
}

CHILD = r"""
import json, sys, time, warnings
import numpy as np
warnings.simplefilter("ignore")
from stickslip.scene import load_scene
from stickslip.fokker_planck import evolve, solve_stationary
from stickslip.fokker_planck import evolution
preset, over = sys.argv[1], json.loads(sys.argv[2])
rtol = None if sys.argv[3] == "default" else float(sys.argv[3])


class Progress(list):  # every 10th accepted step to stderr: how far a run that times out got
    def append(self, item):
        super().append(item)
        if len(self) % 10 == 0:
            t, dt, err = item
            print(f"step {len(self)} t {t:.3g} s dt {dt:.3g} s CPU {time.process_time() - t0:.1f} s",
                  file=sys.stderr, flush=True)


evolution.AdaptiveEulerSolver.trace = Progress()
scene = load_scene(preset, over)
t = time.process_time()
sol = solve_stationary(scene, check="off")
t_stat = time.process_time() - t
t0 = time.process_time()
res = evolve(scene, 1e6, disc=sol.disc, interval=1e5, rtol=rtol)
t_evol = time.process_time() - t0
si = res.info["solver"]
print(json.dumps({"unknowns": sol.disc.n_unknowns, "stationary_cpu_s": t_stat,
                  "evolve_cpu_s": t_evol, "steps": si["steps"], "rejected": si["rejected"],
                  "factorisations": si["factorisations"], "solves": si["solves"],
                  "gmres_steps": si["gmres_steps"], "stationary": res.final.stats["stationary"],
                  "t_stationary": res.final.stats["t_stationary"],
                  "L1_to_stationary": float(np.abs(res.final.masses - sol.masses).sum()),
                  "stuck_difference": res.final.stuck_fraction - sol.stuck_fraction}))
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--limit", type=float, default=300.0, help="time limit per case, s")
    ap.add_argument("--rtol", default="default",
                    help="evolve's rtol (step error, L1 of the masses); default its default")
    args = ap.parse_args(argv)
    print(f"{'case':8} {'unknowns':>9} {'evolve CPU s':>12} {'stationary CPU s':>16} "
          f"{'steps':>6} {'rej':>4} {'fact':>5} {'solves':>6} {'gmres':>6} {'t_stat s':>9} "
          f"{'L1':>8} {'d stuck':>8}")
    for case in args.cases.split(","):
        preset, over = CASES[case]
        try:
            out = subprocess.run([sys.executable, "-c", CHILD, preset, json.dumps(over), args.rtol],
                                 capture_output=True, text=True, timeout=args.limit)
        except subprocess.TimeoutExpired as exc:
            err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
            last = (err.strip().splitlines() or ["no step done"])[-1]
            print(f"{case:8} did not finish in {args.limit:g} s (wall); reached {last}")
            continue
        if out.returncode:
            print(f"{case:8} failed: {out.stderr.strip().splitlines()[-1]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{case:8} {r['unknowns']:9d} {r['evolve_cpu_s']:12.2f} "
              f"{r['stationary_cpu_s']:16.2f} {r['steps']:6d} {r['rejected']:4d} "
              f"{r['factorisations']:5d} {r['solves']:6d} {r['gmres_steps']:6d} "
              f"{r['t_stationary'] or float('nan'):9.3g} {r['L1_to_stationary']:8.1e} "
              f"{r['stuck_difference']:8.1e}",
              flush=True)


if __name__ == "__main__":
    main()

"""Benchmark: :func:`stickslip.fokker_planck.evolve` from rest to the stationary state on the
automatic grids, against the stationary solve of the same grid.

For each form (1-D ABBM, 2-D a = 0 couette-2006, the full model in the (v, x, u) finite volumes
and in the Hermite form) and each way of calling it (``--modes``: ``until``, the default call
``evolve(scene)``, until stationary without step error control; ``t_end``, the old default
``evolve(scene, 1e6)`` with the step error control at its default rtol; ``rtol=R``,
``evolve(scene, 1e6, rtol=R)``) it prints, side by side, the CPU time of the evolution, its
step, factorisation, solve and GMRES counts, the time at which it became stationary, the CPU
time of ``solve_stationary`` on the same grid, the L1 distance between the two densities (every
mode of the Hermite form), the stuck fractions' difference and the largest relative
difference of P(v) over the v cells holding more than 1e-5 of the moving time.  Each run is a
fresh subprocess with a time limit (``--limit``, wall s; one that times out prints how far it
got).  Usage::

    python -m validation.benchmarks.evolve [--cases 1d,2d,xu,hermite] [--modes until,t_end]
        [--limit 300]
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
from stickslip.fokker_planck.steppers import AdaptiveEulerSolver
preset, over, mode = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]


class Progress(list):  # every 10th accepted step to stderr: how far a run that times out got
    def append(self, item):
        super().append(item)
        if len(self) % 10 == 0:
            t, dt, err = item
            print(f"step {len(self)} t {t:.3g} s dt {dt:.3g} s CPU {time.process_time() - t0:.1f} s",
                  file=sys.stderr, flush=True)


AdaptiveEulerSolver.trace = Progress()
scene = load_scene(preset, over)
t = time.process_time()
sol = solve_stationary(scene, check="off")
t_stat = time.process_time() - t
t0 = time.process_time()
if mode == "until":
    res = evolve(scene, disc=sol.disc)
elif mode == "t_end":
    res = evolve(scene, 1e6, disc=sol.disc, interval=1e5)
else:
    res = evolve(scene, 1e6, disc=sol.disc, interval=1e5, rtol=float(mode.split("=")[1]))
t_evol = time.process_time() - t0
si = res.info["solver"]
fin = res.final
e, p1 = fin.marginal("v")
_, p0 = sol.marginal("v")
cell = p0 * np.diff(e)  # moving mass per v cell
keep = cell > 1e-5 * cell.sum()
both = [getattr(s, "modes", s.masses) for s in (fin, sol)]
print(json.dumps({"unknowns": sol.disc.n_unknowns, "stationary_cpu_s": t_stat,
                  "evolve_cpu_s": t_evol, "steps": si["steps"], "rejected": si["rejected"],
                  "factorisations": si["factorisations"], "solves": si["solves"],
                  "gmres_steps": si["gmres_steps"], "stationary": res.final.stats["stationary"],
                  "t_stationary": res.final.stats["t_stationary"],
                  "L1_to_stationary": float(np.abs(both[0] - both[1]).sum()),
                  "stuck_difference": fin.stuck_fraction - sol.stuck_fraction,
                  "pv_relative": float(np.abs(p1[keep] / p0[keep] - 1.0).max())}))
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument(
        "--modes",
        default="until,t_end",
        help="until (evolve(scene)), t_end (evolve(scene, 1e6)), rtol=R",
    )
    ap.add_argument("--limit", type=float, default=300.0, help="time limit per run, s")
    args = ap.parse_args(argv)
    print(
        f"{'case':8} {'call':9} {'unknowns':>9} {'evolve CPU s':>12} {'stationary CPU s':>16} "
        f"{'steps':>6} {'rej':>4} {'fact':>5} {'solves':>6} {'gmres':>6} {'t_stat s':>9} "
        f"{'L1':>8} {'d stuck':>8} {'P(v) rel':>8}"
    )
    for case in args.cases.split(","):
        preset, over = CASES[case]
        for mode in args.modes.split(","):
            try:
                out = subprocess.run(
                    [sys.executable, "-c", CHILD, preset, json.dumps(over), mode],
                    capture_output=True,
                    text=True,
                    timeout=args.limit,
                )
            except subprocess.TimeoutExpired as exc:
                err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
                last = (err.strip().splitlines() or ["no step done"])[-1]
                print(
                    f"{case:8} {mode:9} did not finish in {args.limit:g} s (wall); reached {last}",
                    flush=True,
                )
                continue
            if out.returncode:
                print(f"{case:8} {mode:9} failed: {out.stderr.strip().splitlines()[-1]}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(
                f"{case:8} {mode:9} {r['unknowns']:9d} {r['evolve_cpu_s']:12.2f} "
                f"{r['stationary_cpu_s']:16.2f} {r['steps']:6d} {r['rejected']:4d} "
                f"{r['factorisations']:5d} {r['solves']:6d} {r['gmres_steps']:6d} "
                f"{r['t_stationary'] or float('nan'):9.3g} {r['L1_to_stationary']:8.1e} "
                f"{r['stuck_difference']:8.1e} {r['pv_relative']:8.1e}",
                flush=True,
            )


if __name__ == "__main__":
    main()

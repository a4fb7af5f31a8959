"""Benchmark: the stationary solve of the Hermite form on its default grid (couette-2006
presets, 160 x 160 blocks, modes 0 .. 6, ~3.4e5 unknowns) with the linear-algebra settings
side by side.

Each setting runs in a fresh subprocess (so the peak memory is its own), alternating, ``--repeat``
times; it prints the CPU time of the whole ``solve_hermite``, the ILU's, the ILU entries, the
GMRES steps, the nonlinear iterations (Newton steps or defect-correction sweeps), the peak
resident memory, and the stuck fraction and P(v) (60 log bins from 1e-6 to 1 rad/s) against
the first setting's first run: the largest relative P(v) difference over the bins holding more
than 1e-5 of the moving time, and over all bins.  Usage::

    python -m validation.benchmarks.hermite_solve [--settings before-round3,default] [--repeat 2]
        [--preset couette-2006] [--V 0.001] [--modes 6]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np

#: name: module attributes set in the child ("module.NAME": value)
SETTINGS = {
    # the solver before flexible GMRES and Newton: plain cycles, defect correction
    "before": {"hermite_solve.KRYLOV_FLEXIBLE": False, "hermite_solve.HERMITE_NONLINEAR": "dc"},
    # flexible cycles with the defect correction (its inner solves then stop when asked)
    "flexible-dc": {"hermite_solve.HERMITE_NONLINEAR": "dc"},
    "flexible-dc-forcing1e-8": {
        "hermite_solve.HERMITE_NONLINEAR": "dc",
        "stationary.DC_FORCING": 1e-8,
    },
    "default": {},
    "newton-first1e-12": {"hermite_solve.FIRST_ACCEPT": 1e-12},
    "newton-first1e-10": {"hermite_solve.FIRST_ACCEPT": 1e-10},
    "newton-forcing1e-2": {"hermite_solve.NEWTON_FORCING": 1e-2},
    "newton-forcing1e-2-first1e-12": {
        "hermite_solve.NEWTON_FORCING": 1e-2,
        "hermite_solve.FIRST_ACCEPT": 1e-12,
    },
    "newton-forcing1e-1": {"hermite_solve.NEWTON_FORCING": 1e-1},
    "newton-tol1e-11": {"hermite_solve.NEWTON_TOL": 1e-11},
    "newton-tol1e-12": {"hermite_solve.NEWTON_TOL": 1e-12},
    "double-ilu": {"hermite_solve.ILU_SINGLE": False},
    "drop2e-3": {"linear.KRYLOV_DROP_TOL": 2e-3},
    "drop5e-3": {"linear.KRYLOV_DROP_TOL": 5e-3},
    "fill4": {"linear.KRYLOV_FILL_FACTOR": 4},  # failed at k = 0.12, N 10
    "restart-100": {"krylov.KRYLOV_RESTART": 100},
    "restart-40": {"krylov.KRYLOV_RESTART": 40},
    # the incomplete LU applied by SuperLU's own triangular solves (before CompiledFactor)
    "superlu-solve": {"hermite_solve.ILU_COMPILED": False},
    # the solver before the compiled ILU solves, MGS, the N >= 8 drop tolerance, the 0.3 GB
    # basis cap
    "before-round3": {
        "hermite_solve.ILU_COMPILED": False,
        "krylov.GRAM_SCHMIDT": "classical",
        "hermite_solve.HERMITE_DROP_TOL_MANY": 1e-3,
        "hermite_solve.KRYLOV_BASIS_BYTES": 8e8,
    },
    "basis-8e8": {"hermite_solve.KRYLOV_BASIS_BYTES": 8e8},
    "basis-8e8-drop1e-3": {
        "hermite_solve.KRYLOV_BASIS_BYTES": 8e8,
        "hermite_solve.HERMITE_DROP_TOL_MANY": 1e-3,
    },
    # classical Gram-Schmidt with a second pass where the first cancels (before MGS)
    "cgs2": {"krylov.GRAM_SCHMIDT": "classical"},
    "cgs2-superlu-solve": {"krylov.GRAM_SCHMIDT": "classical", "hermite_solve.ILU_COMPILED": False},
    "superlu-solve-drop2e-3": {"hermite_solve.ILU_COMPILED": False, "linear.KRYLOV_DROP_TOL": 2e-3},
}

CHILD = r"""
import json, resource, sys, time, warnings
import numpy as np
warnings.simplefilter("ignore")
from stickslip.scene import load_scene
from stickslip.blas import single_blas_thread
from stickslip.fokker_planck import discretise, krylov, linear, stationary
from stickslip.fokker_planck.forms import hermite_solve
mods = {"hermite_solve": hermite_solve, "krylov": krylov, "linear": linear, "stationary": stationary}
for key, value in json.loads(sys.argv[1]).items():
    mod, name = key.split(".")
    setattr(mods[mod], name, value)
preset, V, modes = sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
scene = load_scene(preset, {"fp.form": "hermite", "fp.modes": modes})
disc = discretise(scene, V)
t = time.process_time()
sol = single_blas_thread(hermite_solve.solve_hermite)(disc)  # as solve_stationary runs it
cpu = time.process_time() - t
st = sol.stats
edges = np.geomspace(1e-6, 1.0, 61)
print(json.dumps({"cpu": cpu, "ilu_wall": st["factor_time"], "ilu_nnz": st["ilu_nnz"],
                  "gmres": st["iterations"], "dc": st["dc_iterations"],
                  "residual": st["residual"], "unknowns": st["unknowns"],
                  "rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                  "stuck": sol.stuck_fraction, "pv": sol.velocity_pdf(edges).tolist(),
                  "moving_mass": (sol.velocity_pdf(edges) * np.diff(edges)).tolist()}))
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default="before-round3,default")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--preset", default="couette-2006")
    ap.add_argument("--V", type=float, default=1e-3)
    ap.add_argument("--modes", type=int, default=6)
    args = ap.parse_args(argv)
    names = args.settings.split(",")
    print(f"{args.preset}, V = {args.V:g}, modes {args.modes}")
    print(
        f"{'setting':24} {'CPU s':>6} {'ILU wall s':>10} {'ILU nnz':>8} {'GMRES':>6} "
        f"{'NL':>4} {'resid':>8} {'RSS GB':>7} {'d stuck':>9} {'dP/P bulk':>9} "
        f"{'dP/P all':>9}"
    )
    ref = None
    for _ in range(args.repeat):
        for name in names:
            out = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    CHILD,
                    json.dumps(SETTINGS[name]),
                    args.preset,
                    str(args.V),
                    str(args.modes),
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            r = json.loads(out.stdout.strip().splitlines()[-1])
            pv = np.array(r["pv"])
            if ref is None:
                ref = r
            pr = np.array(ref["pv"])
            rel = np.abs(pv - pr) / np.where(pr > 0.0, pr, np.inf)
            bulk = np.array(ref["moving_mass"]) > 1e-5 * (1.0 - ref["stuck"])
            print(
                f"{name:24} {r['cpu']:6.1f} {r['ilu_wall']:10.1f} {r['ilu_nnz']:8.2e} "
                f"{r['gmres']:6d} {r['dc']:4d} {r['residual']:8.1e} {r['rss_gb']:7.2f} "
                f"{r['stuck'] - ref['stuck']:9.1e} {rel[bulk].max():9.1e} {rel.max():9.1e}",
                flush=True,
            )


if __name__ == "__main__":
    main()

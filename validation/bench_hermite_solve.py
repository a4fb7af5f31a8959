"""Benchmark: the stationary solve of the Hermite form on its default grid (couette-2006,
V = 0.01, 160 x 160 blocks, modes 0 .. 6, 2.7e5 unknowns) with the linear-algebra settings
side by side.

Each setting runs in a fresh subprocess (so the peak memory is its own), alternating, ``--repeat``
times; it prints the CPU time of the whole solve, of the incomplete LU, the ILU entries, the
GMRES steps, the defect-correction sweeps, the peak resident memory, and the stuck fraction and
P(v) (60 log bins from 1e-6 to 1 rad/s) against the first setting's first run: the largest
relative P(v) difference over the bins holding more than 1e-5 of the moving time, and over all
bins.  Usage::

    python validation/bench_hermite_solve.py [--settings built-double-cgs2,u-major-single]
        [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np

SETTINGS = {  # name: (hermite.ILU_ORDER, hermite.ILU_SINGLE, stationary.REORTHOGONALISE)
    # the settings before this benchmark: the built order, a double ILU, Gram-Schmidt twice
    "built-double-cgs2": ("built", False, 2.0),
    "built-double": ("built", False, 0.7),
    "u-major-double": ("u-major", False, 0.7),
    "u-major-single-cgs2": ("u-major", True, 2.0),
    "u-major-single": ("u-major", True, 0.7),  # the defaults
}

CHILD = r"""
import json, resource, sys, time, warnings
import numpy as np
warnings.simplefilter("ignore")
from stickslip.scene import load_scene
from stickslip.blas import single_blas_thread
from stickslip.fokker_planck import discretise, hermite, stationary
hermite.ILU_ORDER, hermite.ILU_SINGLE = sys.argv[1], sys.argv[2] == "1"
stationary.REORTHOGONALISE = float(sys.argv[3])
scene = load_scene("couette-2006", {"fp.form": "hermite"})
disc = discretise(scene, 0.01)
t = time.process_time()
sol = single_blas_thread(hermite.solve_hermite)(disc)  # as solve_stationary runs it
cpu = time.process_time() - t
st = sol.stats
edges = np.geomspace(1e-6, 1.0, 61)
print(json.dumps({"cpu": cpu, "ilu_wall": st["factor_time"], "ilu_nnz": st["ilu_nnz"],
                  "gmres": st["iterations"], "dc": st["dc_iterations"],
                  "rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
                  "stuck": sol.stuck_fraction, "pv": sol.velocity_pdf(edges).tolist(),
                  "moving_mass": (sol.velocity_pdf(edges) * np.diff(edges)).tolist()}))
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default="built-double-cgs2,u-major-single")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    names = args.settings.split(",")
    print(f"{'setting':16} {'CPU s':>6} {'ILU wall s':>10} {'ILU nnz':>8} {'GMRES':>6} "
          f"{'DC':>4} {'RSS GB':>7} {'d stuck':>9} {'dP/P bulk':>9} {'dP/P all':>9}")
    ref = None
    for _ in range(args.repeat):
        for name in names:
            order, single, reorth = SETTINGS[name]
            out = subprocess.run([sys.executable, "-c", CHILD, order, str(int(single)),
                                  str(reorth)],
                                 capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            pv = np.array(r["pv"])
            if ref is None:
                ref = r
            pr = np.array(ref["pv"])
            rel = np.abs(pv - pr) / np.where(pr > 0.0, pr, np.inf)
            bulk = np.array(ref["moving_mass"]) > 1e-5 * (1.0 - ref["stuck"])
            print(f"{name:16} {r['cpu']:6.1f} {r['ilu_wall']:10.1f} {r['ilu_nnz']:8.2e} "
                  f"{r['gmres']:6d} {r['dc']:4d} {r['rss_gb']:7.2f} "
                  f"{r['stuck'] - ref['stuck']:9.1e} {rel[bulk].max():9.1e} {rel.max():9.1e}",
                  flush=True)


if __name__ == "__main__":
    main()

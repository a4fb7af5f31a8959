"""Benchmark: the full model's stationary Fokker-Planck solve (each form by name: the 3-D
(v, x, u = k x - f) finite volumes, the Hermite-in-f form) of the couette-2006 scenes against
the Monte Carlo: wall time and peak memory against unknowns, and the error each
grid buys (stuck fraction, P(v) on the Monte Carlo's logarithmic bins).

Each solve runs in a fresh subprocess so that the peak resident set size (ru_maxrss) belongs to
that solve alone.  The Monte Carlo reference (``--mc-seeds`` independent runs of 4
trajectories, :func:`stickslip.monte_carlo_reference`) gives the mean and its standard error;
P(v) is compared on the bins whose mean the runs resolve to 30 % (the "resolved range").  At
the automatic time step the Monte Carlo's P(v) below ~3e-5 rad/s is ~10 % low (its own
time-step error); the default ``--mc-dt-divisor 16`` (MC_DT_DIVISOR) removes that at ~5-15x
the cost (``--mc-dt-divisor 1`` for a quick look).  Usage::

    python -m validation.benchmarks.fokker_planck [--cases c36:0.01,c36:0.1] \
        [--sizes 32x32x16,48x48x24,64x64x24 | --refine 1,1.26,1.59,2] \
        [--method direct,krylov] [--order 2] [--mc-seeds 4] [--mc-dt-divisor 1] \
        [--form xu,hermite]

``--form`` names the forms (grid ``coords``; default both), each solved on every grid: with
``--refine`` each form's own automatic grid refined (so a changed default grid follows), with
``--sizes`` nv x nx x nu for ``xu`` and nv x nu x modes for ``hermite``.

``--refine`` solves the automatic grid refined by each factor (scene key ``fp.refine``: every
cell count times it, the graded u cells' growth to its root) instead of the given sizes: the
one knob's cost and accuracy.  Sizes are nv x nx x nu (nu: cells of the uniform u spacing;
the graded cells at the release line come on top); the "grid" column prints the cells of each
axis, graded u cells included.  "unknowns" counts the cells that can carry mass (the band |f| <= f_max);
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
from stickslip.fokker_planck.compare import MC_DT_DIVISOR
from stickslip.fokker_planck.discretisation import FULL_MODEL_FORMS

PRESETS = {"c36": "couette-2006", "k012": "couette-2006-k0.12", "k09": "couette-2006-k0.9"}
MC_DURATION = {1e-3: 1.5e6, 1e-2: 2e5, 1e-1: 4e4}
EFFECTS = "inertia,friction,brownian,confinement,stick"

CHILD = (
    r"""
import json, resource, sys, time, warnings
import numpy as np
warnings.simplefilter("ignore")
from stickslip.scene import load_scene
from stickslip.fokker_planck import solve_stationary
preset, V, g, method = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3]), sys.argv[4]
edges = np.asarray(json.loads(sys.argv[5]))
scene = load_scene(preset, {"V": V, "effects": %r})
t = time.perf_counter()
sol = solve_stationary(scene, grid=g, check="auto", method=method)
total = time.perf_counter() - t
st = sol.stats
print(json.dumps({"grid": list(st["grid"].values()), "unknowns": st["active_unknowns"],
                  "nnz": st["nnz"], "method": st["method"], "solve_s": st["wall_time"],
                  "factor_s": st.get("factor_time", float("nan")),
                  "total_s": total,
                  "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "residual": st["residual"], "stuck_fraction": sol.stuck_fraction,
                  "mean_velocity_rel": sol.mean_velocity / sol.V - 1.0,
                  "pdf": sol.velocity_pdf(edges).tolist()}))
"""
    % EFFECTS
)


def compare(mc, pdf: np.ndarray) -> dict:
    """Errors of an FP P(v) against the MC on the bins it resolves to 30 % (max z, L1, max
    relative error) and on the bins holding 99 % of the moving time from 1e-6 rad/s (max
    relative error: the slow tests' measure)."""
    c = mc.compare_pdf(pdf, max_rel_sem=0.3)
    ok = mc.bulk(0.99)
    rel99 = pdf[ok] / mc.velocity_pdf[ok] - 1.0
    return {
        "max_z": float(c["z"].max()),
        "l1": c["l1"],
        "max_rel": float(np.abs(c["rel"]).max()),
        "max_rel_99": float(np.abs(rel99).max()),
    }


def _parse_args() -> tuple[argparse.ArgumentParser, argparse.Namespace, list[str], list[str]]:
    """The command line, with the methods and forms checked against the allowed names."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="c36:0.01")
    ap.add_argument("--sizes", default="32x32x16,48x48x24,48x64x24,64x80x24,96x96x32")
    ap.add_argument(
        "--refine",
        default=None,
        help="comma-separated refinement factors of the automatic grid (replaces --sizes)",
    )
    ap.add_argument("--order", type=int, default=2)
    ap.add_argument(
        "--method",
        default="auto",
        help="auto, direct or krylov, or several comma-separated: each size is "
        "solved by each, and 'x first' is the total time over that of the "
        "first method that solved it",
    )
    ap.add_argument(
        "--form",
        default="xu,hermite",
        help="full-model forms by name (grid coords), comma-separated",
    )
    ap.add_argument("--mc-seeds", type=int, default=4)
    ap.add_argument(
        "--mc-dt-divisor",
        type=float,
        default=MC_DT_DIVISOR,
        help="MC base step = automatic / this (16 removes its small-v bias)",
    )
    args = ap.parse_args()
    methods = args.method.split(",")
    bad = [m for m in methods if m not in ("auto", "direct", "krylov")]
    if bad:
        ap.error(f"--method {bad[0]!r}: allowed auto, direct, krylov")
    forms = args.form.split(",")
    bad = [f for f in forms if f not in FULL_MODEL_FORMS]
    if bad:
        ap.error(f"--form {bad[0]!r}: allowed {', '.join(FULL_MODEL_FORMS)}")
    return ap, args, methods, forms


def _grids(ap: argparse.ArgumentParser, args: argparse.Namespace, forms: list[str]) -> list:
    """(form, label, grid keywords) for each form and each size or refinement factor."""
    keys = {"xu": ("nv", "nx", "nu"), "hermite": ("nv", "nu", "modes")}
    grids = []
    for form in forms:
        if args.refine is not None:
            try:
                grids += [
                    (form, f"refine {r}", {"coords": form, "refine": float(r), "order": args.order})
                    for r in args.refine.split(",")
                ]
            except ValueError as err:
                ap.error(f"--refine {args.refine!r}: {err}")
            continue
        for size in args.sizes.split(","):
            try:
                counts = list(map(int, size.split("x")))
                assert len(counts) == 3
            except (ValueError, AssertionError):
                ap.error(f"--sizes {size!r}: need " + " x ".join(keys[form]) + f" for {form}")
            grids.append(
                (form, size, {"coords": form, "order": args.order, **dict(zip(keys[form], counts))})
            )
    return grids


def _run_case(case: str, args: argparse.Namespace, grids: list, methods: list[str]) -> None:
    """One ``preset:V`` case: its MC reference, then one table row per grid and method."""
    key, V = case.split(":")
    preset, V = PRESETS[key], float(V)
    mc = ss.monte_carlo_reference(
        preset,
        V,
        runs=args.mc_seeds,
        effects=EFFECTS,
        duration=MC_DURATION.get(V, 2e5),
        dt_divisor=args.mc_dt_divisor,
    )
    print(
        f"\n{preset} V = {V:g}: MC stuck fraction {mc.stuck_fraction:.4f} +- "
        f"{mc.stuck_fraction_sem:.4f} (standard error, {mc.runs} runs x 4 trajectories, "
        f"dt {mc.dt:.3g} s)"
    )
    print(
        f"{'form':>7} {'grid':>14} {'unknowns':>9} {'method':>7} {'factor s':>8} {'solve s':>8} "
        f"{'total s':>8} {'x first':>7} {'RSS MB':>7} {'stuck':>7} {'d stuck':>8} "
        f"{'P max z':>8} {'P max rel':>9} {'P99 rel':>7} {'P L1':>7} {'<v>/V-1':>9}"
    )
    for form, size, grid in grids:
        first = None
        for method in methods:
            out = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    CHILD,
                    preset,
                    str(V),
                    json.dumps(grid),
                    method,
                    json.dumps(mc.edges.tolist()),
                ],
                capture_output=True,
                text=True,
            )
            if out.returncode != 0:  # (no stderr: killed, e.g. out of memory)
                why = (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[-1]
                print(f"{form:>7} {size:>14} {method} failed: {why}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            first = first or r["total_s"]
            e = compare(mc, np.asarray(r["pdf"]))
            g = "x".join(map(str, r["grid"]))
            print(
                f"{form:>7} {g:>14} {r['unknowns']:>9d} {r['method']:>7} {r['factor_s']:>8.2f} "
                f"{r['solve_s']:>8.2f} {r['total_s']:>8.2f} {r['total_s'] / first:>7.2f} "
                f"{r['peak_rss_MB']:>7.0f} {r['stuck_fraction']:>7.4f} "
                f"{r['stuck_fraction'] - mc.stuck_fraction:>+8.4f} {e['max_z']:>8.1f} "
                f"{e['max_rel']:>9.2f} {e['max_rel_99']:>7.3f} {e['l1']:>7.4f} "
                f"{r['mean_velocity_rel']:>9.1e}",
                flush=True,
            )


def main() -> None:
    ap, args, methods, forms = _parse_args()
    grids = _grids(ap, args, forms)
    for case in args.cases.split(","):
        _run_case(case, args, grids, methods)


if __name__ == "__main__":
    main()

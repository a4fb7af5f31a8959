"""The cost breakdown: CPU ns per moving step of the kernel and the plain loop, with and
without each observer, beside the figures before issue 22; optionally against another
checkout's package, in alternating fresh processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from stickslip.monte_carlo.fixed_step import make_fixed_step_kernel
from stickslip.monte_carlo.kernels import dummy_accumulators, make_kernel
from stickslip.monte_carlo.simulation import Problem
from validation import ROOT
from validation.benchmarks.benchlib import load
from validation.benchmarks.monte_carlo.runs import scene_for


BEFORE_NS = {
    1e-3: {"velocity_pdf,slips": 204.0, "none": 149.0},
    1e-2: {"velocity_pdf,slips": 196.0, "none": 142.0},
    1e-1: {"velocity_pdf,slips": 176.0, "none": 130.0},
}
#: the target of issue 22: ns CPU per moving step with the velocity histogram on
TARGET_NS = 100.0


BREAKDOWN_OBSERVE = ("velocity_pdf,slips", "velocity_pdf", "slips", None)


def breakdown_rows(quick, repeats):
    """Thread-CPU ns per step of each kernel with and without each observer (one thread), the
    minimum over ``repeats`` runs of the same seed; no printing."""
    out = []
    for V in (1e-3, 1e-2, 1e-1):
        T = {1e-3: 1e5, 1e-2: 2e4, 1e-1: 1e4}[V] / (5 if quick else 1)
        for observe in BREAKDOWN_OBSERVE:
            over = {} if observe is None else {"observe": observe}
            scene = scene_for(V, T, **over) if observe else scene_for(V, T, observe="slips")
            problem = Problem.from_scene(scene, V, 0)
            obs = problem.observers() if observe else []
            row = {"V": V, "observe": observe or "none"}
            for kind, factory in (("ours", make_kernel), ("plain", make_fixed_step_kernel)):
                kernel = factory(scene, obs)
                best = None
                for _ in range(repeats):  # same seed each time: the minimum CPU
                    rng = np.random.default_rng(1)
                    state = problem.initial_state(rng)
                    accs = tuple(o.allocate() for o in obs) or dummy_accumulators()
                    kernel(state, state[0], problem.p, rng, rng, accs, np.zeros(4, np.int64), 1)
                    stats = np.zeros(4, np.int64)
                    c0 = time.thread_time()
                    while kernel(state, T, problem.p, rng, rng, accs, stats, 1 << 40) != 0:
                        for o, a in zip(obs, accs):
                            o.flush(a)
                    cpu = time.thread_time() - c0
                    best = cpu if best is None else min(best, cpu)
                n = stats[0] + (stats[1] if kind == "plain" else 0)
                row[kind] = {
                    "ns_per_step": 1e9 * best / n,
                    "steps": int(n),
                    "moving_steps": int(stats[0]),
                    "events": int(stats[1]),
                }
            out.append(row)
    return out


def _rows_from(tree, quick):
    """:func:`breakdown_rows` (one repeat) in a fresh process on the package of another
    checkout ``tree`` (its ``src``), or of this one (None), measured by this script."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(Path(tree).resolve() / "src")
    args = [sys.executable, "-m", "validation.benchmarks.monte_carlo", "--breakdown-rows"]
    done = subprocess.run(
        args + (["--quick"] if quick else []),
        env=env,
        check=True,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def breakdown(quick, against=None):
    """The cost breakdown, printed: min of 3 (1 quick) per cell. With ``against`` (a checkout
    of the package, e.g. the commit before a change), that checkout's kernel is measured by the
    same code in alternating fresh processes, this tree's and its, and printed beside."""
    repeats = 1 if quick else 3
    print(
        "  cost breakdown, one thread, thread cpu (ns per moving step | plain: per step incl. "
        f"stuck steps), min of {repeats}; {load()}:"
    )
    if against is None:
        out = breakdown_rows(quick, repeats)
        base = None
    else:
        runs = {"this": [], "against": []}
        for _ in range(repeats):
            runs["this"].append(_rows_from(None, quick))
            runs["against"].append(_rows_from(against, quick))
        out, base = (
            [min(rs, key=lambda r: r[kind]["ns_per_step"]) for rs in zip(*runs[key])]
            for key, kind in (("this", "ours"), ("against", "ours"))
        )
        for row, rs in zip(out, zip(*runs["this"])):  # the plain loop: min over this tree's runs
            row["plain"] = min((r["plain"] for r in rs), key=lambda c: c["ns_per_step"])
        print(f"    (alternating fresh processes, this tree and {against}; {load()})")
    for i, row in enumerate(out):
        V = row["V"]
        before = BEFORE_NS.get(V, {}).get(row["observe"])
        row["ours_before_ns_per_step"] = before
        row["ours_over_plain"] = row["ours"]["ns_per_step"] / row["plain"]["ns_per_step"]
        if base is not None:
            row["against"] = str(against)
            row["ours_against_ns_per_step"] = base[i]["ours"]["ns_per_step"]
        print(
            f"    V={V:g} observe={row['observe']:<19} ours {row['ours']['ns_per_step']:6.0f}"
            + ("" if base is None else f" (against {base[i]['ours']['ns_per_step']:.0f})")
            + ("" if before is None else f" (before issue 22 {before:.0f})")
            + f"   plain {row['plain']['ns_per_step']:6.0f}"
            f" ({row['plain']['moving_steps']} moving of {row['plain']['steps']})"
            + (
                ""
                if "velocity_pdf" not in row["observe"]
                else f"   target {TARGET_NS:.0f}: "
                f"{'met' if row['ours']['ns_per_step'] <= TARGET_NS else 'not met'}"
            )
        )
    return out


# ---------------------------------------------------------------------------------------------

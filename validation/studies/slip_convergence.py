"""Convergence in the time step of the slip statistics (couette-2006 without its sensor).

Run:  python -m validation.studies.slip_convergence [--V 1e-3] [--duration 2e6] [--trajectories 16]

For dt = automatic_dt x {1, 1/4, 1/16}, each with its own seed (independent samples), it
simulates ``duration`` seconds in ``trajectories`` trajectories and reports, under the default
slip definition (:data:`stickslip.results.SLIP_DEFINITION`, merge time and minimum size of the
scene) and under threshold 0 alone (every excursion):

- the number of slips, micro-slips and excursions per 1e5 s;
- the duration and size quantiles (0.1 ... 0.9) and their relative difference from dt/16,
  ln(q(dt) / q(dt/16)), with its standard error from a bootstrap over trajectories (the
  trajectories are independent, the slips within one are not quite).

Prints a table, never asserts; writes validation/report/slip_convergence.json.

As a check of the validation suite (``slip_quantiles_dt16``, one record per V = 1e-3, 1e-2,
0.1): the duration and size quantiles 0.25, 0.5, 0.75, 0.9 of the default slip definition at
the default dt against dt/16 (independent seeds, :data:`CHECK_TRAJECTORIES` trajectories each;
sizes in :data:`CHECK_DURATIONS`).

- Full size (``python -m validation.suite --only slip_quantiles_dt16``): passes when every
  quantile is *shown* within 2 %, |d| + 2 se <= 0.02. A quantile whose true bias is 2 % passes
  with probability <= 2.3 %; the false alarm, failing although no quantile is biased, is
  sum_i erfc((0.02 - 2 se_i) / (sqrt(2) se_i)) for the measured standard errors (reported with
  the check: ~1e-3 at se ~ 0.4 %).
- Quick size (CI's quick validation): 1/100 to 1/20 of the data cannot resolve 2 % (standard
  errors 1-4 %); it passes when no quantile differs by more than 4 standard errors, a guard
  against gross bias with false alarm 8 x erfc(4 / sqrt(2)) = 5e-4 per V for normal errors.

The standard errors are bootstraps over the trajectories (independent; the slips within one
trajectory are not quite), so the trajectories must be many: with 16, the bootstrap of a broad
P(S) was seen to underestimate the spread; 64 are used.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from stickslip.monte_carlo.effects import automatic_dt
from stickslip.results import QUANTILES, slip_statistics
from stickslip.scene import load_scene
from stickslip.monte_carlo.simulation import Problem, compile_kernel, run_trajectory

from validation import REPORT_DIR
from validation.suite import CheckResult, check

EFFECTS = "inertia,friction,brownian,confinement,stick"
DIVISORS = (1, 4, 16)
REPORT = REPORT_DIR / "slip_convergence.json"
#: the quantiles of the 2 % criterion (issue 22)
CHECK_QUANTILES = (0.25, 0.5, 0.75, 0.9)
#: simulated s per dt level (quick, full) at each V: full sizes give standard errors of <= 0.5 %
#: on every quantile and false alarms ~1e-3 (docs/slips_and_sensor.md), 2-13 CPU minutes per V
CHECK_DURATIONS = {1e-3: (2e5, 4e7), 1e-2: (1e5, 6e6), 1e-1: (2e4, 4e5)}
#: trajectories per level: enough groups for the bootstrap's standard error to be trusted
CHECK_TRAJECTORIES = 64
#: the issue's bound on |ln(q(dt) / q(dt/16))|, and the standard errors a quick check allows
CHECK_BOUND, QUICK_Z = 0.02, 4.0


def slip_samples(V, dt, duration, trajectories, seed, threads=2, **run):
    """Per-trajectory raw excursions (start, T, S, peak) of couette-2006 without sensor.

    Returns
    -------
    list of ndarray, Problem
    """
    scene = load_scene(
        "couette-2006",
        {
            "V": V,
            "duration": duration,
            "effects": EFFECTS,
            "observe": "slips",
            "dt": dt,
            "seed": seed,
            "trajectories": trajectories,
            **run,
        },
    )
    problem = Problem.from_scene(scene, V, 0)
    observers = problem.observers()
    compile_kernel(problem, observers)
    seeds = np.random.SeedSequence(seed, spawn_key=(0,)).spawn(trajectories)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        trajs = list(pool.map(lambda s: run_trajectory(problem, observers, s), seeds))
    raw = [
        np.concatenate(t.records["slips"]) if t.records["slips"] else np.zeros((0, 4))
        for t in trajs
    ]
    return raw, problem


def resolved_groups(raw, merge_time, min_size):
    """The slips of each trajectory under the definition (list of (n_i, 4) arrays)."""
    return [slip_statistics([r], 0.0, merge_time, min_size)["records"] for r in raw]


def log_quantiles(groups, quantiles=QUANTILES):
    """ln of the duration and size quantiles of the pooled groups (T then S)."""
    a = np.concatenate(groups)
    return np.log(np.r_[np.quantile(a[:, 1], quantiles), np.quantile(a[:, 2], quantiles)])


def quantile_difference(groups_a, groups_b, quantiles=QUANTILES, n_boot=200, seed=0):
    """ln(q_a / q_b) for the duration and size quantiles, and its bootstrap standard error.

    The groups (trajectories) of each sample are resampled with replacement, each sample on
    its own (independent samples); the standard error is the bootstrap spread of the
    difference.

    Returns
    -------
    d, se : ndarray
        Length 2 len(quantiles): durations first, then sizes.
    """
    rng = np.random.default_rng(seed)
    d = log_quantiles(groups_a, quantiles) - log_quantiles(groups_b, quantiles)
    boot = []
    for _ in range(n_boot):
        ia = rng.integers(0, len(groups_a), len(groups_a))
        ib = rng.integers(0, len(groups_b), len(groups_b))
        boot.append(
            log_quantiles([groups_a[i] for i in ia], quantiles)
            - log_quantiles([groups_b[i] for i in ib], quantiles)
        )
    return d, np.std(boot, axis=0, ddof=1)


def quantile_check(V, duration, trajectories=CHECK_TRAJECTORIES, seed=31, full=True, save_raw=None):
    """The 2 % check at one V: ln(q(dt)/q(dt/16)) of :data:`CHECK_QUANTILES` (durations then
    sizes), bootstrap standard errors, and the verdict (see the module docstring).

    ``save_raw``: a folder to keep each level's raw excursions in (``.npz``, one array per
    trajectory), for analyses of other definitions without simulating again."""
    dt0 = automatic_dt(
        load_scene("couette-2006", {"V": V, "effects": EFFECTS, "observe": "slips"}), V
    )
    groups, cpu = [], []
    for j, div in enumerate((1, 16)):
        c0 = time.process_time()
        raw, problem = slip_samples(V, dt0 / div, duration, trajectories, seed=seed + j)
        cpu.append(time.process_time() - c0)
        if save_raw is not None:
            Path(save_raw).mkdir(parents=True, exist_ok=True)
            np.savez(
                Path(save_raw) / f"raw_V{V:g}_dt{div}.npz",
                **{f"t{i}": r for i, r in enumerate(raw)},
            )
        groups.append(resolved_groups(raw, problem.slip_merge_time, problem.slip_min_size))
    d, se = quantile_difference(*groups, quantiles=CHECK_QUANTILES)
    names = [f"T{q:g}" for q in CHECK_QUANTILES] + [f"S{q:g}" for q in CHECK_QUANTILES]
    if full:
        bound = np.abs(d) + 2.0 * se
        passed = bool(np.all(bound <= CHECK_BOUND))
        # P(fail) with every true bias 0: |d_i| > CHECK_BOUND - 2 se_i for some i
        false_alarm = sum(math.erfc(max(CHECK_BOUND - 2 * e, 0.0) / (math.sqrt(2) * e)) for e in se)
    else:
        bound = np.abs(d) / se
        passed = bool(np.all(bound <= QUICK_Z))
        false_alarm = len(se) * math.erfc(QUICK_Z / math.sqrt(2))
    return {
        "V": V,
        "dt": dt0,
        "duration": duration,
        "trajectories": trajectories,
        "slips": [int(sum(map(len, g))) for g in groups],
        "cpu_s": cpu,
        "log_ratio": dict(zip(names, d.tolist())),
        "se": dict(zip(names, se.tolist())),
        "bound": dict(zip(names, bound.tolist())),
        "passed": passed,
        "false_alarm": min(1.0, false_alarm),
    }


@check
def slip_quantiles_dt16(size):
    """Slip duration and size quantiles at the default dt within 2 % of dt/16 (issue 22)."""
    out = []
    for V, (tq, tf) in CHECK_DURATIONS.items():
        start = time.perf_counter()
        r = quantile_check(V, size.pick(tq, tf), full=not size.quick)
        worst = max(r["bound"], key=r["bound"].get)
        if size.quick:
            tol, what = (
                QUICK_Z,
                (
                    "max over the quantiles of |ln(q(dt)/q(dt/16))| / se (quick: "
                    "no bias beyond 4 standard errors)"
                ),
            )
            reason = (
                f"quick samples cannot resolve 2 %; {QUICK_Z:g} se per quantile: false "
                f"alarm {r['false_alarm']:.1g} per V over 8 quantiles for normal errors"
            )
        else:
            tol, what = (
                CHECK_BOUND,
                ("max over the quantiles of |ln(q(dt)/q(dt/16))| + 2 se (shown within 2 %)"),
            )
            reason = (
                "the 2 % criterion of issue 22, shown with a one-sided 97.7 % bound per "
                f"quantile (bootstrap se over {r['trajectories']} independent trajectories "
                f"per level); false alarm {r['false_alarm']:.1g} for the measured se"
            )
        out.append(
            CheckResult(
                f"slip_quantiles_dt16_V{V:g}",
                r["passed"],
                round(r["bound"][worst], 4),
                0.0,
                tol,
                f"couette-2006 (no sensor), V = {V:g}: duration and size quantiles "
                f"{', '.join(f'{q:g}' for q in CHECK_QUANTILES)} at dt = {r['dt']:.4g} s vs dt/16, "
                f"{r['duration']:g} s x 2 levels, {r['slips'][0]} and {r['slips'][1]} slips; {what}; "
                f"worst {worst}: d = {100 * r['log_ratio'][worst]:+.2f} +- "
                f"{100 * r['se'][worst]:.2f} %",
                reason,
                time.perf_counter() - start,
                details=r,
            )
        )
    return out


def _parse_args(argv):
    """The command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--V", type=float, default=1e-3)
    ap.add_argument("--duration", type=float, default=2e6, help="simulated s per time step")
    ap.add_argument("--trajectories", type=int, default=16)
    ap.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--out", type=Path, default=REPORT)
    ap.add_argument(
        "--check",
        action="store_true",
        help="only the 2 %% check (dt against dt/16, full-size verdict) at --V with "
        "--duration and --trajectories",
    )
    ap.add_argument(
        "--save-raw",
        type=Path,
        default=None,
        help="with --check: a folder for the raw excursions of each level",
    )
    args = ap.parse_args(argv)
    return args


def _run_check(args):
    """``--check``: the 2 % quantile check at ``--V``, printed and written to ``--out``."""
    V = args.V
    start = time.perf_counter()
    r = quantile_check(V, args.duration, args.trajectories, save_raw=args.save_raw)
    r.update(wall_s=time.perf_counter() - start, load_average=os.getloadavg()[0])
    for name in r["log_ratio"]:
        print(
            f"{name}: {100 * r['log_ratio'][name]:+.2f} +- {100 * r['se'][name]:.2f} % "
            f"(bound {100 * r['bound'][name]:.2f} %)"
        )
    print(f"slips {r['slips']}, CPU {r['cpu_s']}, passed {r['passed']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(r, indent=1) + "\n")


def _run_levels(args):
    """One Monte-Carlo run per step divisor; returns the record and each level's excursions."""
    V = args.V
    dt0 = automatic_dt(
        load_scene("couette-2006", {"V": V, "effects": EFFECTS, "observe": "slips"}), V
    )
    per_1e5 = 1e5 / args.duration
    out = {
        "V": V,
        "dt": dt0,
        "duration": args.duration,
        "trajectories": args.trajectories,
        "load_average": os.getloadavg()[0],
        "runs": {},
    }
    samples = {}
    for j, div in enumerate(DIVISORS):
        start = time.perf_counter()
        raw, problem = slip_samples(
            V, dt0 / div, args.duration, args.trajectories, seed=1000 + j, threads=args.threads
        )
        st = slip_statistics(
            raw, problem.slip_threshold, problem.slip_merge_time, problem.slip_min_size
        )
        samples[div] = (raw, problem)
        out["runs"][str(div)] = {
            "dt": dt0 / div,
            "wall": time.perf_counter() - start,
            "definition": st["definition"],
            "slips_per_1e5s": st["count"] * per_1e5,
            "micro_slips_per_1e5s": st["micro_slips"]["count"] * per_1e5,
            "excursions_per_1e5s": st["excursions"] * per_1e5,
            "duration_quantiles": st["duration_quantiles"],
            "size_quantiles": st["size_quantiles"],
        }
        print(
            f"dt/{div}: {out['runs'][str(div)]['slips_per_1e5s']:.0f} slips, "
            f"{out['runs'][str(div)]['micro_slips_per_1e5s']:.0f} micro-slips, "
            f"{out['runs'][str(div)]['excursions_per_1e5s']:.0f} excursions per 1e5 s "
            f"({out['runs'][str(div)]['wall']:.0f} s wall)",
            flush=True,
        )
    return out, samples


def _compare_levels(out, samples):
    """Each coarser level's slip quantiles and counts against the finest, added to ``out``."""
    ref_raw, ref_problem = samples[DIVISORS[-1]]
    names = [f"T{q}" for q in QUANTILES] + [f"S{q}" for q in QUANTILES]
    for label, merge, smin in (
        ("default", ref_problem.slip_merge_time, ref_problem.slip_min_size),
        ("threshold_only", 0.0, 0.0),
    ):
        ref = resolved_groups(ref_raw, merge, smin)
        n_ref = sum(map(len, ref))
        for div in DIVISORS[:-1]:
            groups = resolved_groups(samples[div][0], merge, smin)
            d, se = quantile_difference(groups, ref)
            n = sum(map(len, groups))
            dn = n / n_ref - 1
            dn_se = np.sqrt(1 / max(n, 1) + 1 / max(n_ref, 1))  # Poisson counts
            key = f"{label}_dt/{div}_vs_dt/{DIVISORS[-1]}"
            out[key] = {
                "quantile_log_ratio": dict(zip(names, d.tolist())),
                "standard_error": dict(zip(names, se.tolist())),
                "count_ratio_minus_1": dn,
                "count_ratio_se": dn_se,
                "slips": [n, n_ref],
            }
            print(f"\n{key}: slips {n} / {n_ref} ({100 * dn:+.1f} +- {100 * dn_se:.1f} %)")
            print(
                "   "
                + "  ".join(
                    f"{nm} {100 * a:+.1f}+-{100 * b:.1f}%" for nm, a, b in zip(names, d, se)
                )
            )


def main(argv=None):
    args = _parse_args(argv)
    if args.check:
        _run_check(args)
        return 0
    out, samples = _run_levels(args)
    _compare_levels(out, samples)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

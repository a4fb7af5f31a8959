"""Work-precision study of the kernel's local step limits (issue 22).

Run:  python -m validation.studies.step_limits V [--quick]

At one V, the kernel at auto dt x 16, 4 and 1 with one limit constant relaxed at a time
(:data:`stickslip.monte_carlo.effects.C_INSTABILITY`, ``C_THETA``, ``C_NOISE``; see :func:`levels`) and with
all three relaxed together, each against the kernel at auto dt/16 with the default constants
(16 trajectories per level, independent seeds; the errors of
``validation.benchmarks.monte_carlo.matched_errors``: L1 of P(v | moving) over the central 99 %, the stuck
fraction with its standard error, the slip quantiles). The constants are read from the
parameter vector, so no level recompiles. Prints a table; writes
``report/limit_study_V{V}.json``. Prints figures, never asserts.
"""

from __future__ import annotations

import argparse
import json
import sys

import stickslip.monte_carlo.effects as E
from stickslip.jsondata import to_json_data
from validation.benchmarks.monte_carlo import (
    MATCHED,
    MATCHED_TRAJECTORIES,
    REPORT,
    matched_errors,
    run,
    with_constants,
    scene_for,
)
from validation.benchmarks.benchlib import load

LIMITS = {"inst": "C_INSTABILITY", "theta": "C_THETA", "noise": "C_NOISE"}
FACTORS = (2.0, 4.0, 8.0)


def levels():
    """(dt / auto, label, {constant: multiplier}) of the study: at 16 x auto (where the limits
    set most steps) each constant x 2, 4, 8; at 4 x auto each x 8; all three x 8 at 16, 4, 1."""
    every = {name: 8.0 for name in LIMITS.values()}
    out = []
    for dtf, factors in ((16.0, FACTORS), (4.0, (8.0,)), (1.0, ())):
        out.append((dtf, "default", {}))
        for key, name in LIMITS.items():
            out += [(dtf, f"{key} x{f:g}", {name: f}) for f in factors]
        out.append((dtf, "all x8", every))
    return out


def _parse_args(argv):
    """The command line: V, --quick and the dt factors to run."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("V", type=float)
    ap.add_argument("--quick", action="store_true", help="1/20 of the simulated time")
    ap.add_argument(
        "--dt-factors",
        type=float,
        nargs="*",
        default=None,
        help="run only the levels at these dt / auto (default: all)",
    )
    a = ap.parse_args(argv)
    return a


def _level_row(out, ref, dtf, label, mult, T, N) -> dict:
    """One level's record against the reference, printed; ``failed`` where it never slipped."""
    r = out["result"]
    if min(map(len, out["raw"])) == 0:  # a trajectory without any slip: the scheme has
        # stepped over the weakening branch's instability into steady sliding
        row = {
            "dt_factor": dtf,
            "label": label,
            "multipliers": mult,
            "failed": True,
            "stuck_fraction": r.stuck_fraction,
            "slips_per_trajectory": [len(x) for x in out["raw"]],
            "cpu_per_1e5s": r.counters["thread_cpu"] * 1e5 / T,
        }
        print(
            f"  dt x{dtf:<3g} {label:<9} no slip in {row['slips_per_trajectory'].count(0)} "
            f"of {N} trajectories: steady sliding (stuck fraction {r.stuck_fraction:.2g})",
            flush=True,
        )
        return row
    e = matched_errors(out, ref)
    row = {
        "dt_factor": dtf,
        "label": label,
        "multipliers": mult,
        "cpu_per_1e5s": r.counters["thread_cpu"] * 1e5 / T,
        "moving_steps_per_1e5s": r.counters["moving_steps"] * 1e5 / T,
        "sticks_per_1e5s": r.counters["sticks"] * 1e5 / T,
        **e,
    }
    print(
        f"  dt x{dtf:<3g} {label:<9} cpu/1e5 s {row['cpu_per_1e5s']:6.3f}  steps/1e5 s "
        f"{row['moving_steps_per_1e5s']:.3g}  L1_99 bias {e['L1_99_bias']:.4f} (noise "
        f"{e['L1_99_noise']:.4f})  stuck {100 * e['stuck_rel']:+.3f}+-"
        f"{100 * e['stuck_rel_se']:.3f} %  max|dq| {100 * e['max_quantile']:.2f}+-"
        f"{100 * e['max_quantile_se']:.2f} % (bias {100 * e['max_quantile_bias']:.2f})",
        flush=True,
    )
    return row


def main(argv=None) -> int:
    a = _parse_args(argv)
    V = a.V
    T, div = MATCHED[V][0], MATCHED[V][1]
    T = T / 20 if a.quick else T
    N = MATCHED_TRAJECTORIES
    auto = E.automatic_dt(scene_for(V, 1e3), V)
    print(
        f"[limit study] V={V:g}: auto dt {auto:.4g} s, {T:g} s per level, {N} trajectories, "
        f"reference = default constants at auto/{div}; {load()}",
        flush=True,
    )
    run("ours", V, auto, 10.0, 2)  # compile outside the timings
    ref = run("ours", V, auto / div, T, N, seed=7000)
    rows = []
    for j, (dtf, label, mult) in enumerate(levels()):
        if a.dt_factors and dtf not in a.dt_factors:
            continue
        out = with_constants(mult, run, "ours", V, auto * dtf, T, N, seed=7101 + j)
        rows.append(_level_row(out, ref, dtf, label, mult, T, N))
    tag = "" if not a.dt_factors else "_dt" + "_".join(f"{f:g}" for f in a.dt_factors)
    path = REPORT.parent / f"limit_study_V{V:g}{tag}.json"
    path.write_text(
        json.dumps(
            to_json_data(
                {
                    "V": V,
                    "auto_dt": auto,
                    "simulated_s_per_level": T,
                    "trajectories": N,
                    "reference_dt": auto / div,
                    "levels": rows,
                    "load": load(),
                }
            ),
            indent=1,
        )
    )
    print(f"  wrote {path.name}; {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: the fit of a long synthetic signal (default 1e5 s at 1 kHz, couette-2006, V = 0.01),
its CPU and wall time on the threads given, and the recovered parameters against the truth and
the issue's targets (a, D, gamma within 10 %, F0 within 2 %).

    python -m validation.benchmarks.fit --duration 1e5 --threads 2

The signal is written to a temporary .npy (2.4 GB at 1e5 s) and read memory-mapped, as
`stickslip fit signal.npy` reads it. Quote CPU time on a loaded machine: wall time there is not
the method's.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import stickslip as ss
from stickslip.analysis import FIT_PARAMETERS, fit_signal, synthetic_signal

TARGETS = {"a": 0.10, "D": 0.10, "F0": 0.02, "gamma": 0.10}


def _parse_args(argv):
    """The command line: signal duration, threads, seed and the JSON output."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1e5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--out", default=None, help="also write the result as JSON here")
    args = ap.parse_args(argv)
    return args


def _make_and_fit(args):
    """A synthetic couette-2006 signal of ``--duration`` s, fitted; prints both costs."""
    scene = ss.load_scene("couette-2006", {"V": 0.01})
    p = scene.parameters
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "signal.npy"
        cpu, wall = time.process_time(), time.perf_counter()
        signal = synthetic_signal(
            scene, 0.01, args.duration, seed=args.seed, threads=args.threads, path=path
        )
        print(
            f"signal: {signal.duration:.3g} s, {len(signal.t)} samples, "
            f"{path.stat().st_size / 1e9:.2f} GB; made in {time.process_time() - cpu:.0f} s "
            f"CPU, {time.perf_counter() - wall:.0f} s wall",
            flush=True,
        )
        load = os.getloadavg()[0]
        cpu, wall = time.process_time(), time.perf_counter()
        res = fit_signal(
            signal,
            scene,
            I=p["I"],
            k=p["k"],
            V=0.01,
            sensor=dict(scene.sensor),
            seed=args.seed + 1,
            threads=args.threads,
            progress=True,
        )
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        del signal
    res.pop("_figure")
    sim = res["simulation"]
    print(
        f"fit: {cpu:.0f} s CPU, {wall:.0f} s wall on {args.threads} threads (load average "
        f"{load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end); "
        f"{sim['evaluations']} simulations of {sim['seconds_per_evaluation']:.3g} s; "
        f"errors: {res['errors']['method']}"
    )
    return p, res, sim, cpu, wall


def _parameter_rows(res, p) -> dict:
    """Each fitted parameter against its truth, printed and returned by name."""
    rows = {}
    for name in FIT_PARAMETERS:
        est, true = res["parameters"][name], p[name]
        rel = est["value"] / true - 1
        z = (est["value"] - true) / est["stderr"]
        target = TARGETS.get(name)
        rows[name] = {
            "value": est["value"],
            "stderr": est["stderr"],
            "truth": true,
            "relative_error": rel,
            "z": z,
            "target": target,
            "determined": est["determined"],
            "why": est.get("why"),
            "ln_stderr": {m: v[name] for m, v in res["errors"]["ln_stderr"].items()},
        }
        print(
            f"{name:>6}: {est['value']:.5g} +- {est['stderr']:.2g} (truth {true:g}, "
            f"{rel:+.1%}, z = {z:+.1f}"
            + (f", target {target:.0%})" if target else ")")
            + ("" if est["determined"] else f" not determined: {est['why']}")
        )
    print(
        "ln stderr by formula: "
        + "; ".join(
            f"{m} " + " ".join(f"{q} {v:.3g}" for q, v in errs.items())
            for m, errs in res["errors"]["ln_stderr"].items()
        )
    )
    return rows


def main(argv=None) -> int:
    args = _parse_args(argv)
    p, res, sim, cpu, wall = _make_and_fit(args)
    rows = _parameter_rows(res, p)
    if args.out:
        Path(args.out).write_text(
            json.dumps(
                {
                    "duration": args.duration,
                    "cpu_time": cpu,
                    "wall_time": wall,
                    "threads": args.threads,
                    "parameters": rows,
                    "simulation": sim,
                    "errors": {k: v for k, v in res["errors"].items() if k != "ln_stderr"},
                    "goodness_of_fit": {
                        k: v for k, v in res["goodness_of_fit"].items() if k != "statistics"
                    },
                },
                indent=1,
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Coverage of the fit's uncertainties: fit repeated synthetic signals with known parameters and
count, per parameter, how often the stated 1-sigma and 2-sigma intervals hold the truth.

    python -m validation.studies.fit_coverage --seeds 20 --duration 1000 --out fit_coverage.json

Each seed is an independent signal of the sensor model (couette-2006 at the drive given, the
paper's parameters) fitted with its own simulation seed. The JSON is rewritten after every seed,
so an interrupted run keeps what it did. For calibrated Gaussian errors the fractions are 0.683
and 0.954; with n seeds a fraction's binomial standard error is sqrt(p (1 - p) / n) (0.10 and
0.05 at n = 20).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import stickslip as ss
from stickslip.analysis import FIT_PARAMETERS, fit_signal, synthetic_signal


def _z(r, p, method):
    """(value - truth) / stderr of one run, with the stderr of ``method`` (None: the stated)."""
    v = r["fit"][p]
    if method is None:
        err = v["stderr"]
    else:
        ln_err = r.get("ln_stderr", {}).get(method, {}).get(p)
        err = None if ln_err is None else v["value"] * ln_err
    return None if not err else (v["value"] - r["truth"][p]) / err


def summarise(rows: list[dict], method: str | None = None) -> dict:
    """Per parameter: the fractions inside 1 and 2 stated sigmas (of ``method``'s errors, or
    the stated ones), the mean and scatter of the standardised error (value - truth) / stderr,
    the relative error, and how often the fit called the parameter determined."""
    out = {}
    for p in FIT_PARAMETERS:
        z = np.array([x for x in (_z(r, p, method) for r in rows) if x is not None])
        rel = np.array([r["fit"][p]["value"] / r["truth"][p] - 1 for r in rows])
        det = [r["fit"][p]["determined"] for r in rows if "determined" in r["fit"][p]]
        out[p] = {
            "n": int(len(z)),
            "inside_1_sigma": float(np.mean(np.abs(z) <= 1)) if len(z) else None,
            "inside_2_sigma": float(np.mean(np.abs(z) <= 2)) if len(z) else None,
            "z_mean": float(np.mean(z)) if len(z) else None,
            "z_std": float(np.std(z, ddof=1)) if len(z) > 1 else None,
            "relative_error_mean": float(np.mean(rel)),
            "relative_error_rms": float(np.sqrt(np.mean(rel**2))),
            "stated_relative_stderr_median": float(
                np.median(
                    [
                        r["fit"][p]["stderr"] / r["fit"][p]["value"]
                        for r in rows
                        if r["fit"][p]["stderr"]
                    ]
                )
            )
            if len(z)
            else None,
            "determined_fraction": float(np.mean(det)) if det else None,
        }
    return out


def summarise_methods(rows: list[dict]) -> dict:
    """:func:`summarise` for every error formula the runs carry."""
    methods = sorted({m for r in rows for m in r.get("ln_stderr", {})})
    return {m: summarise(rows, m) for m in methods}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=1000.0, help="signal length, s")
    ap.add_argument("--V", type=float, default=0.01, help="drive, rad/s")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="fit_coverage.json")
    args = ap.parse_args(argv)
    scene = ss.load_scene("couette-2006", {"V": args.V})
    truth = {p: float(scene.parameters[p]) for p in FIT_PARAMETERS}
    p, sensor = scene.parameters, dict(scene.sensor)
    rows = []
    for i in range(args.seeds):
        seed = args.first_seed + i
        cpu = time.process_time()
        signal = synthetic_signal(scene, args.V, args.duration, seed=seed, threads=args.threads)
        res = fit_signal(
            signal,
            scene,
            I=p["I"],
            k=p["k"],
            V=args.V,
            sensor=sensor,
            seed=100_000 + seed,
            threads=args.threads,
        )
        res.pop("_figure")
        rows.append(
            {
                "seed": seed,
                "truth": truth,
                "converged": res["converged"],
                "fit": {
                    q: {k: v[k] for k in ("value", "stderr", "determined", "why") if k in v}
                    for q, v in res["parameters"].items()
                },
                "error_method": res["errors"]["method"],
                "ln_stderr": res["errors"]["ln_stderr"],
                "jacobian_singular_values": res["errors"]["jacobian_singular_values"],
                "jacobian_noise": res["jacobian_noise"]["fraction_of_information"],
                "chi2_diagonal": res["goodness_of_fit"]["chi2_diagonal"],
                "dof": res["goodness_of_fit"]["dof"],
                "evaluations": res["simulation"]["evaluations"],
                "cpu_time": time.process_time() - cpu,
            }
        )
        doc = {
            "scene": "couette-2006",
            "V": args.V,
            "signal_seconds": args.duration,
            "seeds": [r["seed"] for r in rows],
            "summary": summarise(rows),
            "by_error_method": summarise_methods(rows),
            "runs": rows,
        }
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
        print(
            f"seed {seed}: "
            + ", ".join(
                f"{q} {v['value']:.4g}+-{v['stderr'] or 0:.2g}" for q, v in rows[-1]["fit"].items()
            )
            + f" ({rows[-1]['cpu_time']:.0f} s CPU)",
            flush=True,
        )
    for m, summ in summarise_methods(rows).items():
        print(
            m
            + ": "
            + "; ".join(
                f"{q} 1s {v['inside_1_sigma']:.2f} 2s {v['inside_2_sigma']:.2f} "
                f"zstd {v['z_std'] or float('nan'):.2f}"
                for q, v in summ.items()
                if v["n"]
            )
        )
    print(json.dumps(summarise(rows), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

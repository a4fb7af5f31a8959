"""All benchmarks in one run (``make bench``): Monte-Carlo speed and dt convergence, the
Fokker-Planck benchmark, the work-precision study and the peers, with a table at the end.

Run::

    python -m validation.benchmarks [--quick] [--out validation/report/bench] [--skip mc,fp,wp]

from the repository root.

Parts (each in the order given, each timed):

1. :mod:`validation.benchmarks.monte_carlo` (speed, dt convergence, plain fixed-step baseline),
   in a subprocess;
2. :mod:`validation.benchmarks.fokker_planck` (wall time and peak memory against unknowns), in a
   subprocess;
3. the work-precision checks and the peers (:mod:`validation.checks.work_precision`,
   :mod:`validation.benchmarks.peers`) through
   the validation suite, writing ``report.md``, ``results.json`` and the figures
   ``work_precision_abbm.png`` and ``work_precision_couette-2006.png`` into ``--out``.

``--quick`` runs every part at reduced size (under ~5 minutes on 2 shared cores); the full run
takes ~30 minutes. Timings: wall (perf_counter) and CPU (process_time); the machine may be shared,
the load average is printed at the start and at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from validation import REPORT_DIR, ROOT
from validation.benchmarks.benchlib import load

os.environ.setdefault("MPLBACKEND", "Agg")


def _sub(module: str, args, log: Path) -> tuple[int, float, str]:
    """Run ``python -m module args`` from the repository root (so that it imports as
    ``validation.*``), its output echoed and written to ``log``: (exit status, wall s, output)."""
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", module, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=str(ROOT),
        )
        lines = []
        for line in proc.stdout:
            print("  | " + line, end="", flush=True)
            fh.write(line)
            lines.append(line)
        rc = proc.wait()
    return rc, time.perf_counter() - t0, "".join(lines)


def _f(x, fmt="{:.3g}"):
    return "-" if x is None else fmt.format(x)


def parser() -> argparse.ArgumentParser:
    """The options of ``python -m validation.benchmarks``."""
    ap = argparse.ArgumentParser(
        prog="python -m validation.benchmarks", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true", help="reduced sizes (< ~5 min)")
    ap.add_argument("--out", default=str(REPORT_DIR / "bench"), help="output folder")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: mc, fp, wp")
    return ap


def main(argv=None) -> int:
    """Run the parts not skipped, then print the table; 1 if a part failed, else 0."""
    args = parser().parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    print(f"bench ({'quick' if args.quick else 'full'}): {load()}", flush=True)
    parts = []
    t_all = time.perf_counter()
    if "mc" not in skip:
        parts.append(run_monte_carlo(args.quick, out))
    if "fp" not in skip:
        parts.append(run_fokker_planck(args.quick, out))
    report = None
    if "wp" not in skip:
        report, part = run_work_precision(args.quick, out)
        parts.append(part)
    print("\n== summary", flush=True)
    print(f"  {'part':<28} {'status':>8} {'wall s':>9}")
    for name, rc, wall in parts:
        print(f"  {name:<28} {'ok' if rc == 0 else 'FAIL':>8} {wall:9.1f}")
    if "mc" not in skip:
        print_monte_carlo(REPORT_DIR / "bench_monte_carlo.json")
    if report is not None:
        print_work_precision(report)
    print(f"\n  total {time.perf_counter() - t_all:.0f} s; {load()}; report in {out}/report.md")
    return 0 if all(rc == 0 for _, rc, _ in parts) else 1


def run_monte_carlo(quick, out) -> tuple:
    """[1] The Monte-Carlo benchmark in a child process: (name, exit status, wall s)."""
    print("\n== [1] Monte-Carlo benchmark (validation.benchmarks.monte_carlo)", flush=True)
    rc, wall, _ = _sub(
        "validation.benchmarks.monte_carlo",
        ["--quick"] if quick else [],
        out / "bench_monte_carlo.log",
    )
    return "bench_monte_carlo", rc, wall


def run_fokker_planck(quick, out) -> tuple:
    """[2] The Fokker-Planck benchmark in a child process: (name, exit status, wall s)."""
    print("\n== [2] Fokker-Planck benchmark (validation.benchmarks.fokker_planck)", flush=True)
    # quick: small grids against a Monte Carlo at the automatic dt (its small-v bias shows)
    sizes = ["--sizes", "24x24x12,32x32x16", "--mc-dt-divisor", "1"] if quick else []
    rc, wall, _ = _sub(
        "validation.benchmarks.fokker_planck", sizes, out / "bench_fokker_planck.log"
    )
    return "bench_fokker_planck", rc, wall


def run_work_precision(quick, out) -> tuple:
    """[3] The work-precision checks and the peers through the suite, their report into
    ``out``: (the report, (name, exit status, wall s))."""
    print(
        "\n== [3] work-precision and peers (validation.checks.work_precision, "
        "validation.benchmarks.peers)",
        flush=True,
    )
    from validation import suite

    t0 = time.perf_counter()
    size = suite.Size(quick=quick, out=out)
    report = suite.run_checks(
        size,
        ["work_precision", "peer"],
        modules=("validation.checks.work_precision", "validation.benchmarks.peers"),
    )
    report["wall_time"] = time.perf_counter() - t0
    suite.write_report(report, out)
    failed = [c["name"] for c in report["checks"] if not c["passed"]]
    return report, ("work_precision + peers", 1 if failed else 0, report["wall_time"])


def print_monte_carlo(mcj: Path) -> None:
    """The Monte-Carlo benchmark's speed and baseline ratios, from its JSON report."""
    if not mcj.exists():
        return
    mc = json.loads(mcj.read_text())
    print("\n  Monte Carlo (couette-2006, 2 threads)")
    for s in mc.get("speed", []):
        print(
            f"    V={s['V']:<6g} wall {s['wall_s']:7.3f} s  cpu {s['process_cpu_s']:7.3f} s  "
            f"{s['ns_per_step_process_cpu']:6.0f} ns/step (process cpu)"
        )
    b = mc.get("baseline", {})
    if b:
        print(
            f"    ours/plain fixed-step wall ratio {_f(b.get('ratio_wall_ours_over_plain'))}, "
            f"cpu ratio {_f(b.get('ratio_cpu_ours_over_plain'))}"
        )


def print_work_precision(report: dict) -> None:
    """The observed orders, the targets, the peers and the checks of the work-precision part."""
    wp = report.get("work_precision", {})
    print(
        "\n  observed orders (slope of log error; samples: vs simulated time, dt: vs dt, "
        "grid: vs cells)"
    )
    print(
        f"    {'scene':<14} {'method':<14} {'quantity':<16} {'sweep':<8} {'slope':>8} "
        f"{'band':>16} {'ok':>4}"
    )
    for o in wp.get("orders", []):
        band = "-" if not o.get("band") else f"[{o['band'][0]:g}, {o['band'][1]:g}]"
        print(
            f"    {o['scene']:<14} {o['method']:<14} {o['quantity']:<16} {o['sweep']:<8} "
            f"{_f(o['slope'], '{:+.3f}'):>8} {band:>16} "
            f"{('yes' if o['passed'] else 'NO') if o['asserted'] else 'n/a':>4}"
        )
    print("\n  which method reaches a target accuracy first (wall s, measured points)")
    print(f"    {'scene':<14} {'quantity':<16} {'target':>8} {'MC':>9} {'FP':>9} {'first':>14}")
    for t in wp.get("targets", []):
        print(
            f"    {t['scene']:<14} {t['quantity']:<16} {t['target']:>8g} "
            f"{_f(t['mc_wall']):>9} {_f(t['fp_wall']):>9} {t['first'] or 'neither':>14}"
        )
    print("\n  peers (ratio = ours / peer wall time at matched accuracy; < 1: ours faster)")
    print(
        f"    {'peer':<44} {'ours s':>9} {'peer s':>9} {'ratio':>8} {'err ours':>9} {'err peer':>9}"
    )
    for p in report.get("peers", []):
        print(
            f"    {p['name'][:44]:<44} {_f(p['ours_wall_time']):>9} "
            f"{_f(p['peer_wall_time']):>9} {_f(p['ratio']):>8} {_f(p['error_ours']):>9} "
            f"{_f(p['error_peer']):>9}"
        )
    for fig in wp.get("figures", []):
        print(f"  figure: {fig}")
    failed = [c["name"] for c in report["checks"] if not c["passed"]]
    print(
        f"\n  checks: {len(report['checks']) - len(failed)} passed, {len(failed)} failed"
        + (f" ({', '.join(failed)})" if failed else "")
    )
    for k in report.get("skipped", []):
        print(f"  skipped {k['name']}: {k['missing']}; install: {k['install']}")


if __name__ == "__main__":
    sys.exit(main())

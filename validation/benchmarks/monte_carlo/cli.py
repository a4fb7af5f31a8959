"""The benchmark's command line: ``python -m validation.benchmarks.monte_carlo [--quick]
[--breakdown [--against CHECKOUT] | --matched V [V ...] | --redraw]``, one function per mode."""

from __future__ import annotations

import argparse
import json

from stickslip.jsondata import to_json_data
from validation.benchmarks.monte_carlo import __doc__ as DOC
from validation.benchmarks.monte_carlo.breakdown import breakdown, breakdown_rows
from validation.benchmarks.monte_carlo.full import run_full
from validation.benchmarks.monte_carlo.matched import MATCHED
from validation.benchmarks.monte_carlo.report import main_matched, report_lock, write_atomic
from validation.benchmarks.monte_carlo.runs import REPORT


def parser() -> argparse.ArgumentParser:
    """The benchmark's options."""
    ap = argparse.ArgumentParser(
        prog="python -m validation.benchmarks.monte_carlo", description=DOC.splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true", help="short runs (< ~2 min)")
    ap.add_argument(
        "--matched",
        type=float,
        nargs="+",
        metavar="V",
        help="only the matched-accuracy work-precision study at these V "
        f"(of {', '.join(f'{v:g}' for v in MATCHED)}), merged into the JSON",
    )
    ap.add_argument(
        "--breakdown",
        action="store_true",
        help="only the cost breakdown (ns per step, ours and the plain loop side by "
        "side, with and without observers), merged into the JSON",
    )
    ap.add_argument(
        "--against",
        metavar="CHECKOUT",
        help="with --breakdown: also measure the kernel of another checkout of the "
        "package (its src/), alternating fresh processes with this one",
    )
    ap.add_argument("--breakdown-rows", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument(
        "--redraw",
        action="store_true",
        help="recompute the matched-accuracy ratios from the JSON and redraw",
    )
    return ap


def main(argv=None) -> int:
    """Parse ``argv`` and run the mode it names (the full benchmark when none)."""
    ap = parser()
    args = ap.parse_args(argv)
    quick = args.quick
    if args.redraw:
        return main_matched([], quick)
    if args.breakdown_rows:
        return run_breakdown_rows(quick)
    if args.against and not args.breakdown:
        ap.error("--against goes with --breakdown")
    if args.breakdown:
        return run_breakdown(quick, args.against)
    if args.matched:
        bad = [v for v in args.matched if v not in MATCHED]
        if bad:
            ap.error(
                f"--matched {bad[0]:g}: V must be one of {', '.join(f'{v:g}' for v in MATCHED)}"
            )
        return main_matched(args.matched, quick)
    return run_full(quick)


def run_breakdown_rows(quick) -> int:
    """One repeat of the breakdown's rows, as JSON on the last line (the child of --against)."""
    print(json.dumps(to_json_data(breakdown_rows(quick, 1))))
    return 0


def run_breakdown(quick, against) -> int:
    """The cost breakdown alone, merged into the JSON report."""
    bd = breakdown(quick, against)
    with report_lock():
        report = json.loads(REPORT.read_text()) if REPORT.exists() else {}
        report["breakdown"] = bd
        write_atomic(REPORT, report)
    print(f"  wrote {REPORT}")
    return 0

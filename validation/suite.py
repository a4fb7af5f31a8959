"""The validation suite: every check of the Monte Carlo, the Fokker-Planck solver and the analytic
results against each other, with a report.

Run::

    python validation/suite.py [--quick] [--only SUBSTRING ...] [--out validation/report]

Writes ``report.md`` (for each check: what is compared, the reference, the measured value, the
tolerance and why, pass or fail, wall time), its figures, and ``results.json`` =
``{"checks": [{"name", "passed", "measured", "reference", "tolerance", "wall_time", ...}], ...}``.
``--quick`` runs every check at reduced size (the whole suite in under 10 minutes on 2 cores).

A check module (``validation/checks_*.py``) defines functions decorated with :func:`check`; each
takes a :class:`Size` and returns a list of :class:`CheckResult` (one check function may report
several named checks, e.g. one per drive).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

os.environ.setdefault("MPLBACKEND", "Agg")

CHECK_MODULES = ("checks_spectrum", "checks_abbm", "checks_fokker", "checks_duration_peak",
                 "checks_paper", "checks_stability", "checks_work_precision", "peers")

_REGISTRY: list = []


@dataclass(frozen=True)
class Size:
    """How big to make a check: ``quick`` for CI and ``make validate-quick``."""

    quick: bool
    out: Path

    def pick(self, quick, full):
        """``quick`` value in quick mode, else ``full``."""
        return quick if self.quick else full


@dataclass
class CheckResult:
    """One named check.

    ``measured``, ``reference`` and ``tolerance`` are numbers (or short lists / strings where a
    check compares curves); ``reason`` says why the tolerance is what it is; ``what`` says what
    is compared.
    """

    name: str
    passed: bool
    measured: object
    reference: object
    tolerance: object
    what: str
    reason: str
    wall_time: float = 0.0
    figures: list = field(default_factory=list)
    details: dict = field(default_factory=dict)


def check(func):
    """Register a check function (called with a :class:`Size`, returns a list of results)."""
    if func not in _REGISTRY:
        _REGISTRY.append(func)
    return func


def _jsonable(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _jsonable(obj.tolist())
    if hasattr(obj, "item"):
        return _jsonable(obj.item())
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value[:6]) + (", …" if len(value) > 6 else "") + "]"
    return str(value)


def run_checks(size: Size, only: list[str] | None = None, modules=CHECK_MODULES) -> dict:
    """Run the registered checks (optionally those whose function name contains a substring)."""
    for name in modules:  # importing registers; a module imported before stays registered
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
    size.out.mkdir(parents=True, exist_ok=True)
    results: list[CheckResult] = []
    extra: dict = {}
    for func in list(_REGISTRY):
        if only and not any(s in func.__name__ for s in only):
            continue
        start = time.perf_counter()
        try:
            out = func(size)
        except Exception as exc:  # a crashed check is a failed check, reported with its error
            out = [CheckResult(func.__name__, False, None, None, None,
                               f"{func.__module__}.{func.__name__}",
                               f"raised {type(exc).__name__}: {exc}",
                               details={"traceback": traceback.format_exc()})]
        elapsed = time.perf_counter() - start
        if isinstance(out, tuple):  # (results, extra sections for results.json)
            out, more = out
            extra.update(more)
        for r in out:
            if not r.wall_time:
                r.wall_time = elapsed / max(len(out), 1)
        results.extend(out)
        for r in out:
            print(f"{'PASS' if r.passed else 'FAIL'} {r.name:48s} measured {_fmt(r.measured):>14s}"
                  f"  reference {_fmt(r.reference):>12s}  tol {_fmt(r.tolerance):>10s}"
                  f"  {r.wall_time:6.1f} s", flush=True)
    report = {"quick": size.quick, "checks": [_jsonable(asdict(r)) for r in results]}
    report.update(_jsonable(extra))
    return report


def stability_table(matrix: list[dict]) -> list[str]:
    """The stability matrix as a Markdown table (the full rows are in results.json)."""
    lines = ["## stability matrix", "",
             "| row | MC CPU s | finished | steps/dt of moving time (bound) | MC <v>/V (tol) "
             "| MC stuck | FP | FP method | FP s | FP stuck | FP <v>/V | FP warnings | failures |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in matrix:
        fails = "; ".join(e.get("mc_failures", []) + e.get("fp_failures", [])) or "none"
        fails = fails.replace("|", "\\|").replace("\n", " ")  # (a cell of the table)
        lines.append(
            f"| {e['name']} | {_fmt(e.get('mc_cpu_time'))} | {e.get('finished')} "
            f"| {_fmt(e.get('steps_per_moving_second_x_dt'))} ({_fmt(e.get('steps_bound_x_dt'))}) "
            f"| {_fmt(e.get('mean_v_over_V'))} ({_fmt(e.get('mean_v_tol'))}) "
            f"| {_fmt(e.get('stuck_fraction'))} | {e.get('fp_status')} | {e.get('fp_method')} "
            f"| {_fmt(e.get('fp_wall_time'))} | {_fmt(e.get('fp_stuck_fraction'))} "
            f"| {_fmt(e.get('fp_mean_v_over_V'))} | {len(e.get('fp_warnings') or [])} | {fails} |")
    return lines + [""]


def write_report(report: dict, out: Path) -> None:
    """``results.json`` and ``report.md`` into ``out``."""
    (out / "results.json").write_text(json.dumps(report, indent=1) + "\n")
    checks = report["checks"]
    passed = sum(c["passed"] for c in checks)
    lines = [
        "# stickslip validation report",
        "",
        f"Mode: {'quick' if report['quick'] else 'full'}. {passed} of {len(checks)} checks passed.",
        "",
        "| check | passed | measured | reference | tolerance | wall (s) |",
        "|---|---|---|---|---|---|",
    ]
    for c in checks:
        lines.append(f"| {c['name']} | {'yes' if c['passed'] else '**no**'} | {_fmt(c['measured'])} "
                     f"| {_fmt(c['reference'])} | {_fmt(c['tolerance'])} | {c['wall_time']:.1f} |")
    lines.append("")
    for c in checks:
        lines += [f"## {c['name']}", "", f"- compared: {c['what']}",
                  f"- measured: {_fmt(c['measured'])}; reference: {_fmt(c['reference'])}",
                  f"- tolerance: {_fmt(c['tolerance'])} — {c['reason']}",
                  f"- result: {'pass' if c['passed'] else 'FAIL'} ({c['wall_time']:.1f} s)"]
        for fig in c.get("figures") or []:
            lines.append(f"\n![{c['name']}]({Path(fig).name})")
        lines.append("")
    if report.get("stability_matrix"):
        lines += stability_table(report["stability_matrix"])
    for key in report:
        if key not in ("checks", "quick", "stability_matrix"):
            lines += [f"## {key}", "", "```json", json.dumps(report[key], indent=1)[:20000], "```", ""]
    (out / "report.md").write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="reduced sizes (< 10 min)")
    parser.add_argument("--only", nargs="*", help="run checks whose function name contains these")
    parser.add_argument("--out", default=str(HERE / "report"), help="report folder")
    args = parser.parse_args(argv)
    size = Size(quick=args.quick, out=Path(args.out))
    start = time.perf_counter()
    report = run_checks(size, args.only)
    report["wall_time"] = time.perf_counter() - start
    write_report(report, size.out)
    failed = [c["name"] for c in report["checks"] if not c["passed"]]
    print(f"{len(report['checks']) - len(failed)} passed, {len(failed)} failed "
          f"in {report['wall_time']:.0f} s; report in {size.out}/report.md")
    return 1 if failed else 0


if __name__ == "__main__":
    # run through the importable module, so that the checks' @check registers in the same
    # registry that run_checks reads
    import suite

    sys.exit(suite.main())

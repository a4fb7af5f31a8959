"""The validation suite: every check of the Monte Carlo, the Fokker-Planck solver and the analytic
results against each other, the paper's claims tested on the model, with a report.

Run::

    python -m validation.suite [--quick] [--only SUBSTRING ...] [--out validation/report]

from the repository root.

Four kinds of record, kept apart in ``results.json`` and ``report.md``:

- **checks** -- correctness: the code against exact results, limits and each other. They must
  pass; they alone decide the exit status (1 if any check failed or crashed, else 0).
- **findings** -- a claim of the paper, tested on the model: reproduced or not, with the
  evidence (the measured numbers, the reference and the band). A claim the model does not
  reproduce is a result about the physics, not a failure of the code.
- **measurements** -- a figure reported beside its band but not asserted where it cannot be
  judged (an order slope fitted to too few seeds in the quick mode, say), with the reason. It
  never counts as a passed check and never sets the exit status.
- **skipped** -- what could not run because something is missing, and the command that
  installs it.

``results.json`` = ``{"quick", "checks": [{"name", "passed", "measured", "reference",
"tolerance", "what", "reason", "wall_time", ...}], "findings": [{"name", "claim",
"reproduced", "measured", "reference", "tolerance", "what", "reason", ...}], "measurements":
[{"name", "inside_band", "measured", "reference", "tolerance", "what", "reason", ...}], "skipped":
[{"name", "what", "missing", "install"}], ...}``. ``--quick`` runs everything at reduced size
(the whole suite in under 10 minutes on 2 cores).

A module of :data:`CHECK_MODULES` (``validation/checks/*.py`` and the few elsewhere) defines
functions decorated with :func:`check`; each takes a :class:`Size` and returns a list of
:class:`CheckResult` (one function may report several records, e.g. one per drive);
:func:`finding`, :func:`measurement` and :func:`skipped` make the other three kinds.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

from stickslip.jsondata import to_json_data  # noqa: E402 - after the backend is chosen
from validation import REPORT_DIR  # noqa: E402
from validation.benchmarks.benchlib import provenance  # noqa: E402

#: the modules whose checks the suite runs, in this order (importing one registers its checks)
CHECK_MODULES = (
    "validation.checks.spectrum",
    "validation.checks.abbm",
    "validation.checks.fokker_planck",
    "validation.checks.duration_peak",
    "validation.checks.paper",
    "validation.checks.stability",
    "validation.checks.work_precision",
    "validation.benchmarks.peers",
    "validation.studies.slip_convergence",
)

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
    #: "check" (must pass), "finding" (a claim of the paper; ``passed`` = reproduced),
    #: "measurement" (a figure reported beside its band but not asserted, e.g. an order slope
    #: too noisy in the quick mode; ``passed`` = inside the band, never the exit status) or
    #: "skipped" (could not run; ``install`` says how to get what is missing)
    kind: str = "check"
    claim: str = ""
    install: str = ""


KINDS = ("check", "finding", "measurement", "skipped")


def finding(
    name: str,
    reproduced: bool,
    measured,
    reference,
    tolerance,
    what: str,
    reason: str,
    claim: str,
    **kw,
) -> CheckResult:
    """A claim of the paper tested on the model: ``reproduced`` or not, with the evidence.

    ``claim`` states the paper's claim in a line; ``measured``, ``reference``, ``tolerance``
    and ``details`` are the evidence; ``reason`` says why the band is what it is.
    """
    return CheckResult(
        name,
        bool(reproduced),
        measured,
        reference,
        tolerance,
        what,
        reason,
        kind="finding",
        claim=claim,
        **kw,
    )


def measurement(
    name: str, inside: bool, measured, reference, tolerance, what: str, reason: str, **kw
) -> CheckResult:
    """A figure reported beside its band but not asserted (``inside`` = within the band).

    ``what`` says what is measured and why it is not asserted here (e.g. too few seeds in the
    quick mode to resolve an order), ``reason`` why the band is what it is; it is listed apart
    from the checks and never sets the exit status.
    """
    return CheckResult(
        name, bool(inside), measured, reference, tolerance, what, reason, kind="measurement", **kw
    )


def skipped(name: str, what: str, missing: str, install: str) -> CheckResult:
    """A record that could not run: ``missing`` (e.g. the ImportError) and the ``install``
    command that provides it."""
    return CheckResult(
        name, False, None, None, None, what, missing, kind="skipped", install=install
    )


def check(func):
    """Register a check function (called with a :class:`Size`, returns a list of results)."""
    if func not in _REGISTRY:
        _REGISTRY.append(func)
    return func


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
    chosen = [f for f in _REGISTRY if not only or any(s in f.__name__ for s in only)]
    if not chosen:
        raise SystemExit(
            f"validation.suite: --only {' '.join(only or [])}: no check's function name "
            f"contains it; the checks: {', '.join(f.__name__ for f in _REGISTRY)}"
        )
    size.out.mkdir(parents=True, exist_ok=True)
    results: list[CheckResult] = []
    extra: dict = {}
    for func in chosen:
        start = time.perf_counter()
        try:
            out = func(size)
        except Exception as exc:  # a crashed check is a failed check, reported with its error
            out = [
                CheckResult(
                    func.__name__,
                    False,
                    None,
                    None,
                    None,
                    f"{func.__module__}.{func.__name__}",
                    f"raised {type(exc).__name__}: {exc}",
                    details={"traceback": traceback.format_exc()},
                )
            ]
        elapsed = time.perf_counter() - start
        if isinstance(out, tuple):  # (results, extra sections for results.json)
            out, more = out
            extra.update(more)
        for r in out:
            if r.kind not in KINDS:
                raise ValueError(f"{r.name}: kind = {r.kind!r}; allowed: {', '.join(KINDS)}")
            if not r.wall_time:
                r.wall_time = elapsed / max(len(out), 1)
        results.extend(out)
        for r in out:
            print(_line(r), flush=True)
    report = {"quick": size.quick, "checks": [], "findings": [], "measurements": [], "skipped": []}
    for r in results:
        report[_SECTION[r.kind]].append(_record(r))
    report.update(to_json_data(extra))
    return report


_SECTION = {
    "check": "checks",
    "finding": "findings",
    "measurement": "measurements",
    "skipped": "skipped",
}


def _record(r: CheckResult) -> dict:
    """The results.json entry of one record (its kind's fields only)."""
    d = to_json_data(asdict(r))
    kind = d.pop("kind")
    claim, install = d.pop("claim"), d.pop("install")
    if kind == "finding":
        d = {"name": d.pop("name"), "claim": claim, "reproduced": d.pop("passed"), **d}
    elif kind == "measurement":
        d = {"name": d.pop("name"), "inside_band": d.pop("passed"), **d}
    elif kind == "skipped":
        d = {"name": r.name, "what": r.what, "missing": r.reason, "install": install}
    return d


def _line(r: CheckResult) -> str:
    """One console line: PASS / FAIL (checks), FINDING (not) reproduced, MEASURED (inside /
    outside its band, not asserted), SKIP."""
    if r.kind == "skipped":
        return f"SKIP {r.name:48s} {r.reason}; install: {r.install}"
    tag = {
        "check": "PASS" if r.passed else "FAIL",
        "finding": "FINDING reproduced" if r.passed else "FINDING not reproduced",
        "measurement": "MEASURED inside band" if r.passed else "MEASURED outside band",
    }[r.kind]
    return (
        f"{tag} {r.name:48s} measured {_fmt(r.measured):>14s}  reference "
        f"{_fmt(r.reference):>12s}  tol {_fmt(r.tolerance):>10s}  {r.wall_time:6.1f} s"
    )


def stability_table(matrix: list[dict]) -> list[str]:
    """The stability matrix as a Markdown table (the full rows are in results.json)."""
    header = [
        "row",
        "MC CPU s",
        "finished",
        "steps/dt of moving time (bound)",
        "MC <v>/V (tol)",
        "MC stuck",
        "FP",
        "FP form (dropped Hermite's negative mass)",
        "FP method",
        "FP s",
        "FP stuck",
        "FP <v>/V",
        "FP warnings",
        "failures",
    ]
    rows = []
    for e in matrix:
        fails = "; ".join(e.get("mc_failures", []) + e.get("fp_failures", [])) or "none"
        form = str(e.get("fp_form")) + (
            f" ({_fmt(e['fp_hermite_negative_mass'])})" if e.get("fp_hermite_negative_mass") else ""
        )
        rows.append(
            [
                e["name"],
                _fmt(e.get("mc_cpu_time")),
                e.get("finished"),
                f"{_fmt(e.get('steps_per_moving_second_x_dt'))} ({_fmt(e.get('steps_bound_x_dt'))})",
                f"{_fmt(e.get('mean_v_over_V'))} ({_fmt(e.get('mean_v_tol'))})",
                _fmt(e.get("stuck_fraction")),
                e.get("fp_status"),
                form,
                e.get("fp_method"),
                _fmt(e.get("fp_wall_time")),
                _fmt(e.get("fp_stuck_fraction")),
                _fmt(e.get("fp_mean_v_over_V")),
                len(e.get("fp_warnings") or []),
                fails.replace("\n", " "),
            ]
        )
    return _md_table("stability matrix", header, rows)


def _md_table(title: str, header: list[str], rows: list[list[str]]) -> list[str]:
    """A report section: ``## title`` and a Markdown table (nothing where there are no rows)."""
    if not rows:
        return []
    cell = lambda c: str(c).replace("|", "\\|")  # noqa: E731  (a "|" inside a cell)
    return (
        [f"## {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        + ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
        + [""]
    )


def _report_header(report: dict) -> list[str]:
    """The title and the one-paragraph summary (counts, mode, provenance) of ``report.md``."""
    checks = report["checks"]
    findings = report.get("findings", [])
    skips = report.get("skipped", [])
    measured = report.get("measurements", [])
    passed = sum(c["passed"] for c in checks)
    reproduced = sum(f["reproduced"] for f in findings)
    return [
        "# stickslip validation report",
        "",
        f"Mode: {'quick' if report['quick'] else 'full'}"
        + (
            f", commit {report['provenance']['commit']}, {report['provenance']['date']}"
            if "provenance" in report
            else ""
        )
        + f". Checks: {passed} of {len(checks)} passed "
        f"(the exit status). Findings (claims of the paper tested on the model): {reproduced} of "
        f"{len(findings)} reproduced. Measurements reported, not asserted: {len(measured)}. "
        f"Skipped: {len(skips)}."
        + (f" Wall time {report['wall_time']:.0f} s." if "wall_time" in report else ""),
        "",
    ]


def _summary_tables(checks: list, findings: list, measured: list, skips: list) -> list[str]:
    """The four overview tables of ``report.md``: checks, findings, measurements, skipped."""
    lines: list[str] = []
    yes = {True: "yes", False: "**no**"}
    lines += _md_table(
        "checks",
        ["check", "passed", "measured", "reference", "tolerance", "wall (s)"],
        [
            [
                c["name"],
                yes[c["passed"]],
                _fmt(c["measured"]),
                _fmt(c["reference"]),
                _fmt(c["tolerance"]),
                f"{c['wall_time']:.1f}",
            ]
            for c in checks
        ],
    )
    lines += _md_table(
        "findings",
        ["finding", "claim of the paper", "reproduced", "measured", "reference", "band"],
        [
            [
                f["name"],
                f["claim"],
                yes[f["reproduced"]],
                _fmt(f["measured"]),
                _fmt(f["reference"]),
                _fmt(f["tolerance"]),
            ]
            for f in findings
        ],
    )
    lines += _md_table(
        "measurements (reported beside their band, not asserted)",
        [
            "measurement",
            "inside band",
            "measured",
            "reference",
            "band",
            "what (and why not asserted)",
        ],
        [
            [
                m["name"],
                "yes" if m["inside_band"] else "no",
                _fmt(m["measured"]),
                _fmt(m["reference"]),
                _fmt(m["tolerance"]),
                m["what"],
            ]
            for m in measured
        ],
    )
    lines += _md_table(
        "skipped",
        ["record", "what", "missing", "install with"],
        [[k["name"], k["what"], k["missing"], f"`{k['install']}`"] for k in skips],
    )
    return lines


def _detail_sections(checks: list, findings: list) -> list[str]:
    """One ``###`` section per check and per finding, with its figures."""
    lines: list[str] = []
    for c in checks:
        lines += [
            f"### check {c['name']}",
            "",
            f"- compared: {c['what']}",
            f"- measured: {_fmt(c['measured'])}; reference: {_fmt(c['reference'])}",
            f"- tolerance: {_fmt(c['tolerance'])} — {c['reason']}",
            f"- result: {'pass' if c['passed'] else 'FAIL'} ({c['wall_time']:.1f} s)",
        ]
        for fig in c.get("figures") or []:
            lines.append(f"\n![{c['name']}]({Path(fig).name})")
        lines.append("")
    for f in findings:
        lines += [
            f"### finding {f['name']}",
            "",
            f"- claim: {f['claim']}",
            f"- tested: {f['what']}",
            f"- measured: {_fmt(f['measured'])}; reference: {_fmt(f['reference'])}",
            f"- band: {_fmt(f['tolerance'])} — {f['reason']}",
            f"- {'reproduced' if f['reproduced'] else 'NOT reproduced'} ({f['wall_time']:.1f} s)",
        ]
        for fig in f.get("figures") or []:
            lines.append(f"\n![{f['name']}]({Path(fig).name})")
        lines.append("")
    return lines


def _extra_sections(report: dict) -> list[str]:
    """The stability matrix table and every other top-level record as a JSON block."""
    lines: list[str] = []
    if report.get("stability_matrix"):
        lines += stability_table(report["stability_matrix"])
    for key in report:
        if key not in (
            "checks",
            "findings",
            "measurements",
            "skipped",
            "quick",
            "stability_matrix",
            "wall_time",
            "provenance",
        ):
            lines += [
                f"## {key}",
                "",
                "```json",
                json.dumps(report[key], indent=1)[:20000],
                "```",
                "",
            ]
    return lines


def write_report(report: dict, out: Path) -> None:
    """``results.json`` and ``report.md`` into ``out``: checks, findings and skipped apart."""
    (out / "results.json").write_text(json.dumps(report, indent=1) + "\n")
    checks = report["checks"]
    findings = report.get("findings", [])
    skips = report.get("skipped", [])
    measured = report.get("measurements", [])
    lines = _report_header(report)
    lines += _summary_tables(checks, findings, measured, skips)
    lines += _detail_sections(checks, findings)
    lines += _extra_sections(report)
    (out / "report.md").write_text("\n".join(lines) + "\n")


def exit_status(report: dict) -> int:
    """1 if a check failed (findings, measurements and skipped records never fail the suite),
    else 0."""
    return 1 if any(not c["passed"] for c in report["checks"]) else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m validation.suite", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="reduced sizes (< 10 min)")
    parser.add_argument("--only", nargs="*", help="run checks whose function name contains these")
    parser.add_argument("--out", default=str(REPORT_DIR), help="report folder")
    args = parser.parse_args(argv)
    size = Size(quick=args.quick, out=Path(args.out))
    start = time.perf_counter()
    report = {"provenance": provenance(), **run_checks(size, args.only)}
    report["wall_time"] = time.perf_counter() - start
    write_report(report, size.out)
    failed = [c["name"] for c in report["checks"] if not c["passed"]]
    findings = report["findings"]
    print(
        f"checks: {len(report['checks']) - len(failed)} passed, {len(failed)} failed"
        + (f" ({', '.join(failed)})" if failed else "")
    )
    print(
        f"findings: {sum(f['reproduced'] for f in findings)} of {len(findings)} claims of the "
        "paper reproduced"
        + "".join(
            f"\n  {'reproduced' if f['reproduced'] else 'NOT reproduced'}: "
            f"{f['name']} -- {f['claim']}"
            for f in findings
        )
    )
    print(f"measurements (not asserted): {len(report['measurements'])}")
    print(
        f"skipped: {len(report['skipped'])}"
        + "".join(
            f"\n  {k['name']}: {k['missing']}; install: {k['install']}" for k in report["skipped"]
        )
    )
    print(f"{report['wall_time']:.0f} s; report in {size.out}/report.md")
    return exit_status(report)


if __name__ == "__main__":
    # run through the importable module, so that the checks' @check registers in the same
    # registry that run_checks reads (this file runs as __main__, a module apart)
    from validation import suite

    sys.exit(suite.main())

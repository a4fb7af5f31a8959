"""A quick subset of the validation suite (validation/suite.py) runs in CI through pytest, with
the suite's record kinds and the ABBM histogram test's own statistics."""

import importlib
import json
import subprocess
import sys

import numpy as np
import pytest

from validation import ROOT, suite  # a broken suite must fail here, not skip


@pytest.mark.parametrize(
    "only",
    [
        ["lorentzian"],
        ["abbm_pdf_fp"],
        ["abbm_exponents"],
        ["abbm_cutoff"],
        ["unconfined"],
        ["within_statistical_error"],
    ],
)
def test_quick_checks_pass(only, tmp_path):
    report = suite.run_checks(suite.Size(quick=True, out=tmp_path), only)
    assert report["checks"], f"no check matched {only}"
    failed = [
        (c["name"], c["measured"], c["tolerance"], c["reason"])
        for c in report["checks"]
        if not c["passed"]
    ]
    assert not failed, failed
    suite.write_report(report, tmp_path)
    assert (tmp_path / "report.md").exists() and (tmp_path / "results.json").exists()


def _fake_module(passed_check):
    """A check function reporting one record of each kind."""

    def check_fake_kinds(size):
        return [
            suite.CheckResult("fake_check", passed_check, 1.0, 1.0, 0.1, "a check", "why"),
            suite.finding(
                "fake_claim", False, 0.28, -0.5, 0.44, "an exponent", "band", "T_p ~ sqrt(I/k)"
            ),
            suite.skipped(
                "fake_peer", "a peer", "not installed: No module named 'fake'", "pip install fake"
            ),
            suite.measurement(
                "fake_slope",
                False,
                -0.9,
                -0.5,
                [-0.65, -0.35],
                "a slope",
                "4 seeds cannot resolve it",
            ),
        ]

    return check_fake_kinds


@pytest.mark.parametrize("passed_check", [True, False])
def test_checks_alone_decide_the_exit_status(passed_check, tmp_path, monkeypatch):
    monkeypatch.setattr(suite, "_REGISTRY", [_fake_module(passed_check)])
    report = suite.run_checks(suite.Size(quick=True, out=tmp_path), modules=())
    assert [c["name"] for c in report["checks"]] == ["fake_check"]
    (f,) = report["findings"]
    assert (f["name"], f["claim"], f["reproduced"], f["measured"]) == (
        "fake_claim",
        "T_p ~ sqrt(I/k)",
        False,
        0.28,
    )
    assert report["skipped"] == [
        {
            "name": "fake_peer",
            "what": "a peer",
            "missing": "not installed: No module named 'fake'",
            "install": "pip install fake",
        }
    ]
    (m,) = report["measurements"]
    assert (m["name"], m["inside_band"], m["measured"]) == ("fake_slope", False, -0.9)
    # a finding that is not reproduced, a measurement outside its band and a skipped peer
    # never fail the suite, and a measurement is never counted as a check
    assert suite.exit_status(report) == (0 if passed_check else 1)
    suite.write_report(report, tmp_path)
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert set(on_disk) >= {"checks", "findings", "measurements", "skipped"}
    md = (tmp_path / "report.md").read_text()
    assert "## findings" in md and "NOT reproduced" in md and "`pip install fake`" in md
    assert "Checks: " + ("1 of 1" if passed_check else "0 of 1") + " passed" in md
    assert "| fake_slope | no | -0.9 |" in md


def _correlated_replicas(rng, n_sets, R=12, B=30, rho=0.9, shift=0.0):
    """``n_sets`` data sets of R replicas x B bins, neighbouring bins correlated by rho**|i-j|
    (a trajectory dwelling at some v fills neighbouring bins together), sd 10 % of the mass."""
    th = np.full(B, 1.0 / B)
    i = np.arange(B)
    L = np.linalg.cholesky(rho ** np.abs(np.subtract.outer(i, i)) * (0.1 * th[0]) ** 2)
    direction = np.linspace(-1.0, 1.0, B) * th  # a change of shape, as a wrong exponent makes
    mean = th + shift * 0.1 * direction
    return th, direction, [mean + rng.standard_normal((R, B)) @ L.T for _ in range(n_sets)]


def test_a_selection_that_names_no_check_is_refused_before_anything_is_written(
    tmp_path, monkeypatch
):
    """``--only`` matching no check would give a report of 0 of 0 checks that exits 0."""
    monkeypatch.setattr(suite, "_REGISTRY", [_fake_module(True)])
    out = tmp_path / "report"
    with pytest.raises(SystemExit, match="no_such_check: no check.*check_fake_kinds"):
        suite.run_checks(suite.Size(quick=True, out=out), ["no_such_check"], modules=())
    assert not out.exists()


@pytest.mark.parametrize("name", suite.CHECK_MODULES)
def test_every_module_of_the_suite_table_imports_as_a_check_module(name):
    """run_checks passes over a table entry that does not exist, so a misspelt one would
    drop its checks silently."""
    assert importlib.import_module(name).check is suite.check


def test_the_suite_runs_as_a_module_from_the_repository_root(tmp_path):
    """``python -m validation.suite`` (the Makefile's form): its table imports in a fresh
    process with no path set up but the working folder, and a selection that names no check
    is refused with the names of the checks before anything is written."""
    out = tmp_path / "report"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "validation.suite",
            "--quick",
            "--only",
            "no_such_check",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "validation.suite: --only no_such_check: no check's function name" in proc.stderr
    assert "work_precision_couette" in proc.stderr and not out.exists()


def test_the_report_records_the_commit_it_was_run_on(tmp_path, monkeypatch):
    for name in suite.CHECK_MODULES:  # imported first, main() would register them in the fake
        importlib.import_module(name)  # registry, lost to the tests after this one
    monkeypatch.setattr(suite, "_REGISTRY", [_fake_module(True)])
    assert suite.main(["--quick", "--only", "fake", "--out", str(tmp_path)]) == 0
    prov = json.loads((tmp_path / "results.json").read_text())["provenance"]
    assert set(prov) == {"commit", "date", "load"} and prov["commit"]
    assert f"commit {prov['commit']}" in (tmp_path / "report.md").read_text()


def test_abbm_replica_test_keeps_its_false_alarm_rate_with_correlated_bins():
    from scipy import stats

    from validation.checks import abbm as checks_abbm

    n = 1500
    th, direction, sets = _correlated_replicas(np.random.default_rng(20), n)
    res = [checks_abbm.replica_law_test(m, th, 0.0, 6.0, direction=direction) for m in sets]
    alpha = res[0]["alpha"]  # stated bound, 0.37 % for 30 bins and 12 replicas
    assert 0.0 < alpha < 0.01
    # 1500 null data sets: more rejections than the binomial's 1e-4 upper quantile at the stated
    # rate would refute the bound (a false alarm of this test itself at most 1e-4)
    limit = stats.binom.isf(1e-4, n, alpha)
    assert sum(r["rejected"] for r in res) <= limit
    # the criterion it replaces, mean z^2 < 2.5, rejects far more often than that under the
    # same correlated null (measured ~9 %): its null law depends on the bin correlations
    assert sum(r["mean_t2"] > 2.5 for r in res) > limit


def test_abbm_replica_test_rejects_a_shifted_law():
    from validation.checks import abbm as checks_abbm

    n = 200
    th, direction, sets = _correlated_replicas(np.random.default_rng(21), n, shift=2.0)
    res = [checks_abbm.replica_law_test(m, th, 0.0, 6.0, direction=direction) for m in sets]
    # a shape change of 2 replica sd at the end bins (0 in the middle): measured 100 % rejected,
    # by the projection alone in nearly all sets (the per-bin max |t| alone: 96 %)
    assert sum(r["rejected"] for r in res) >= 0.95 * n
    assert sum(abs(r["t_proj"]) >= r["t_proj_lim"] for r in res) >= 0.9 * n


class _DoneProcess:
    exitcode = 0

    def is_alive(self):
        return False

    def join(self, timeout=None):
        return None


@pytest.mark.parametrize("cpu, status", [(29.0, "solved"), (31.0, "over budget")])
def test_stability_fp_solve_is_judged_on_cpu_seconds(cpu, status):
    import multiprocessing as mp
    import time

    from validation.checks import stability as checks_stability

    parent, child = mp.Pipe(duplex=False)
    child.send({"status": "solved", "cpu": cpu, "wall": 10 * cpu})  # a loaded machine: wall >> cpu
    out = checks_stability.finish_fp((_DoneProcess(), parent, time.perf_counter()), 30.0)
    # judged on its CPU seconds, whatever the wall time
    assert out["status"] == status
    if status != "solved":
        assert checks_stability.judge_fp(out) == [f"FP over budget: {cpu:.1f} CPU s, budget 30 s"]

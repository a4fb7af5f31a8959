"""A quick subset of the validation suite (validation/suite.py) runs in CI through pytest."""

import sys
from pathlib import Path

import pytest

VALIDATION = Path(__file__).resolve().parents[1] / "validation"
sys.path.insert(0, str(VALIDATION))

suite = pytest.importorskip("suite")


@pytest.mark.parametrize("only", [["lorentzian"], ["abbm_pdf_fp"], ["abbm_exponents"], ["abbm_cutoff"], ["unconfined"],
                                  ["within_statistical_error"]])
def test_quick_checks_pass(only, tmp_path):
    report = suite.run_checks(suite.Size(quick=True, out=tmp_path), only)
    assert report["checks"], f"no check matched {only}"
    failed = [(c["name"], c["measured"], c["tolerance"], c["reason"])
              for c in report["checks"] if not c["passed"]]
    assert not failed, failed
    suite.write_report(report, tmp_path)
    assert (tmp_path / "report.md").exists() and (tmp_path / "results.json").exists()

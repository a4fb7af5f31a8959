"""The opt-in markers of tests/conftest.py: ``slow`` runs with --runslow, ``huge`` (also marked
slow) only with --runhuge, so ``make test-slow`` leaves the huge runs out."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

_CASES = '''
import pytest

def test_plain():
    pass

@pytest.mark.slow
def test_slow():
    pass

@pytest.mark.slow
@pytest.mark.huge
def test_huge():
    pass
'''


@pytest.mark.parametrize(
    "options,ran",
    [
        ([], {"test_plain"}),
        (["--runslow"], {"test_plain", "test_slow"}),
        (["--runhuge"], {"test_plain", "test_huge"}),
        (["--runslow", "--runhuge"], {"test_plain", "test_slow", "test_huge"}),
    ],
)
def test_slow_and_huge_are_opt_in_apart(tmp_path, options, ran):
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "pytest.ini").write_text(
        "[pytest]\naddopts = --strict-markers\nmarkers =\n    slow: slow\n    huge: huge\n"
    )
    (tmp_path / "test_cases.py").write_text(_CASES)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-rA",
            "-p",
            "no:cacheprovider",
            *options,
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    passed = {
        line.rsplit("::", 1)[1] for line in out.stdout.splitlines() if line.startswith("PASSED")
    }
    assert passed == ran, out.stdout

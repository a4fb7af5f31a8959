"""Test configuration: slow and huge tests are opt-in, floating-point errors are failures."""

import os
import shutil
import tempfile

import numpy as np
import pytest

# headless plotting in tests
os.environ.setdefault("MPLBACKEND", "Agg")

# compiled kernels go to a cache folder of this session (inherited by subprocesses and
# notebooks), never to the user's; removed when the session ends
_KERNEL_CACHE = tempfile.mkdtemp(prefix="stickslip-test-kernels-")
os.environ["STICKSLIP_CACHE_DIR"] = _KERNEL_CACHE
os.environ.pop("STICKSLIP_NO_CACHE", None)


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(_KERNEL_CACHE, ignore_errors=True)


def pytest_addoption(parser):
    parser.addoption(
        "--runslow",
        action="store_true",
        default=False,
        help="also run tests marked slow (long statistical runs)",
    )
    parser.addoption(
        "--runhuge",
        action="store_true",
        default=False,
        help="also run tests marked huge (over 10 min or 4 GB each)",
    )


def pytest_collection_modifyitems(config, items):
    # a huge test is also marked slow; --runhuge alone is enough to run it, --runslow is not
    runslow, runhuge = config.getoption("--runslow"), config.getoption("--runhuge")
    skip_slow = pytest.mark.skip(reason="slow: run with --runslow")
    skip_huge = pytest.mark.skip(reason="huge (over 10 min or 4 GB): run with --runhuge")
    for item in items:
        if "huge" in item.keywords:
            if not runhuge:
                item.add_marker(skip_huge)
        elif "slow" in item.keywords and not runslow:
            item.add_marker(skip_slow)


@pytest.fixture(autouse=True)
def _floating_point_errors_raise():
    """Overflow, division by zero and invalid operations raise instead of warning."""
    old = np.seterr(all="raise", under="ignore")
    yield
    np.seterr(**old)

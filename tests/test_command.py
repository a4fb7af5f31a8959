"""What keeps ``stickslip run`` fast without changing its numbers: the numpy Welch density that
spares importing scipy.signal, the imports a run leaves out, the fast sensor-signal writer and
the fixed-step baseline's kernels in the disk cache. No timings are asserted here; the times
are measured by ``validation/bench_command.py``."""

import numpy as np
import pytest

from stickslip.results import welch_density


@pytest.mark.parametrize("n, nperseg", [(100_000, 4096), (5000, 1001), (64, 64), (4095, 1024)])
def test_welch_density_is_scipys_welch(n, nperseg):
    """Odd and even segments, one segment, a partial last one; a drifting signal (the mean
    removal per segment matters). rtol 1e-12: the same sums in another order (measured
    2.5e-14)."""
    from scipy.signal import welch

    x = np.random.default_rng(n).standard_normal(n).cumsum() * 0.1 + 3.0
    f, p = welch(x, fs=7.0, nperseg=nperseg, detrend="constant")
    f2, p2 = welch_density(x, 7.0, nperseg)
    np.testing.assert_array_equal(f2, f)
    np.testing.assert_allclose(p2, p, rtol=1e-12)


def test_the_signal_file_reads_back_exactly(tmp_path):
    """write_signal's CSV reads back bit for bit through stickslip analyse's reader and numpy;
    its header is the one column list (results.SENSOR_COLUMNS); a trace with another number
    of columns is refused, an empty one is a header alone."""
    from stickslip.cli import write_signal
    from stickslip.measured import read_signal
    from stickslip.results import SENSOR_COLUMNS

    rng = np.random.default_rng(3)
    t = 12.345 + np.arange(5000) / 1000.0
    trace = np.column_stack([t, np.cumsum(rng.standard_normal(t.size)) * 1e-4])
    path = tmp_path / "sensor_V0.1.csv"
    write_signal(path, trace)
    assert path.read_text().splitlines()[0] == ",".join(SENSOR_COLUMNS)
    sig = read_signal(path)
    np.testing.assert_array_equal(sig.t, trace[:, 0])
    np.testing.assert_array_equal(sig.theta, trace[:, 1])
    np.testing.assert_array_equal(np.loadtxt(path, delimiter=",", skiprows=1), trace)
    with pytest.raises(ValueError, match="one column per name"):
        write_signal(tmp_path / "bad.csv", trace[:, :1])
    assert not (tmp_path / "bad.csv").exists()
    write_signal(tmp_path / "empty.csv", np.zeros((0, 2)))
    assert (tmp_path / "empty.csv").read_text() == ",".join(SENSOR_COLUMNS) + "\n"


IMPORTS_PROBE = r"""
import json, sys
from stickslip.cli import main
rc = main(sys.argv[1:])
heavy = ("scipy.signal", "matplotlib", "pandas", "pde", "dask")
print(json.dumps({"rc": rc, "loaded": [m for m in heavy if m in sys.modules]}))
"""


@pytest.mark.parametrize("figures", [False, True])
def test_run_imports_only_what_it_uses(tmp_path, figures):
    """``stickslip run`` of a scene with every observer (spectrum and sensor included) loads
    neither scipy.signal, pandas, py-pde nor dask; matplotlib only for the figures. A fresh
    interpreter, as the command line is."""
    import json
    import os
    import subprocess
    import sys

    args = ["run", "couette-2006", "--set", "duration=200", "--set", "trajectories=1",
            "--out", str(tmp_path / "out")] + ([] if figures else ["--no-figures"])
    proc = subprocess.run([sys.executable, "-c", IMPORTS_PROBE, *args], capture_output=True,
                          text=True, env=dict(os.environ), timeout=600)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["rc"] == 0
    assert res["loaded"] == (["matplotlib"] if figures else [])

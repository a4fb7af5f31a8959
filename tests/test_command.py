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

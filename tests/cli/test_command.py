"""What keeps ``stickslip run`` fast without changing its numbers: the numpy Welch density that
spares importing scipy.signal, the imports a run leaves out, the fast sensor-signal writer and
the fixed-step baseline's kernels in the disk cache. No timings are asserted here; the times
are measured by ``validation/benchmarks/command.py``."""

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
    from stickslip.cli.output import write_signal
    from stickslip.analysis import read_signal
    from stickslip.results import SENSOR_COLUMNS

    rng = np.random.default_rng(3)
    t = 12.345 + np.arange(5000) / 1000.0
    theta = np.cumsum(rng.standard_normal(t.size)) * 1e-4
    trace = np.column_stack([t, theta, 0.36 * (0.01 * t - theta)])
    path = tmp_path / "sensor_V0.1.csv"
    write_signal(path, trace)
    assert path.read_text().splitlines()[0] == ",".join(SENSOR_COLUMNS)
    sig = read_signal(path)
    np.testing.assert_array_equal(sig.t, trace[:, 0])
    np.testing.assert_array_equal(sig.theta, trace[:, 1])
    np.testing.assert_array_equal(sig.torque, trace[:, 2])
    np.testing.assert_array_equal(np.loadtxt(path, delimiter=",", skiprows=1), trace)
    with pytest.raises(ValueError, match="one column per name"):
        write_signal(tmp_path / "bad.csv", trace[:, :1])
    assert not (tmp_path / "bad.csv").exists()
    write_signal(tmp_path / "empty.csv", np.zeros((0, len(SENSOR_COLUMNS))))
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

    args = [
        "run",
        "couette-2006",
        "--set",
        "duration=200",
        "--set",
        "trajectories=1",
        "--out",
        str(tmp_path / "out"),
    ] + ([] if figures else ["--no-figures"])
    proc = subprocess.run(
        [sys.executable, "-c", IMPORTS_PROBE, *args],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["rc"] == 0
    assert res["loaded"] == (["matplotlib"] if figures else [])


def _sensor_run(skip: bool, duration: float = 2e4, V: float = 1e-3):
    """One trajectory of couette-2006 with its sensor skipping quiet sticks or not: (detected
    slips, trace, samples taken, the sensor)."""
    from stickslip.monte_carlo.observers import SensorObserver
    from stickslip.scene import load_scene
    from stickslip.monte_carlo.simulation import Problem, run_trajectory

    scene = load_scene("couette-2006", {"V": V, "duration": duration, "trajectories": 1})
    problem = Problem.from_scene(scene, V)
    observers = problem.observers()
    (sensor,) = [o for o in observers if isinstance(o, SensorObserver)]
    sensor.skip_quiet_sticks = skip
    tr = run_trajectory(problem, observers, np.random.SeedSequence(11))
    acc = tr.accs[observers.index(sensor)]
    found = tr.records["sensor"]
    return (np.concatenate(found) if found else np.zeros((0, 4)), sensor.trace(acc), acc[3], sensor)


def test_skipping_quiet_sticks_keeps_what_the_sensor_detects():
    """couette-2006, V = 1e-3, one trajectory of 2e4 s (~470 detected slips, 96 % of the time
    at rest), the same dynamics with and without skipping the middle of quiet sticks.

    Exact: the sample times and their number (the noise differs: the burn-in's sticks skip
    too, so the observation stream is elsewhere when the kept signal starts). Statistical:
    a slip of one run without a partner starting within 0.2 s in the other is a borderline one
    that the other noise did not push over the threshold (peak velocities measured 0.0103 to
    0.0133 rad/s for a threshold of 0.01); they were 13 of 1166 (1.1 % of a run's slips) over
    1e5 s, and 5-13 (mean 8.5) in both runs together over 2e4 s for 11 seeds. The test fails
    above 26 unmatched in both runs together: for a Poisson count of mean 10.3 (1.1 % of the
    ~940 slips) the false alarm is ~1e-5."""
    plain, trace0, n0, sensor = _sensor_run(False)
    quick, trace1, n1, _ = _sensor_run(True)
    assert sensor.false_slip_probability() < sensor.QUIET_STICK_P  # the default skips
    np.testing.assert_array_equal(trace1[:, 0], trace0[:, 0])
    assert n1 == n0
    assert len(plain) > 80

    def unmatched(a, b):
        return int(sum(np.min(np.abs(b[:, 0] - s)) > 0.2 for s in a[:, 0]))

    assert unmatched(plain, quick) + unmatched(quick, plain) <= 26


def test_a_noisy_sensor_samples_every_stick():
    """The skip is off where the noise could fake a slip: its bound, P(v >= threshold) times
    P(v >= low)^(min_duration rate - 1) for v = (n_k - n_(k-w)) noise rate / w, against the
    normal tail; off for the default noise without a minimum duration and for 10x the noise.
    (With the default 0.05 s, runs of 50 samples above the low threshold keep even 50x the
    noise from faking a slip: the bound is 5e-17 and the skip stays on.)"""
    from scipy.stats import norm

    from stickslip.monte_carlo.observers import SensorObserver

    sigma_v = np.sqrt(2.0) * 1e-4 * 1000.0 / 100
    bare = SensorObserver(1000.0, 1e-4, 0.01, 100, 60.0, 0.005, 0.0)  # no minimum duration
    # rtol 1e-10: erfc against scipy's normal tail, both to ~1e-15 relative
    assert bare.false_slip_probability() == pytest.approx(norm.sf(0.01 / sigma_v), rel=1e-10)
    assert not bare.skip_quiet_sticks  # 7.7e-13 a sample: too likely to skip
    quiet = SensorObserver(1000.0, 1e-4, 0.01, 100, 60.0, 0.005, 0.05)  # the defaults
    assert quiet.false_slip_probability() == pytest.approx(
        norm.sf(0.01 / sigma_v) * norm.sf(0.005 / sigma_v) ** 49, rel=1e-10
    )
    assert quiet.skip_quiet_sticks
    noisy = SensorObserver(1000.0, 1e-3, 0.01, 100, 60.0, 0.005, 0.0)
    assert noisy.false_slip_probability() > SensorObserver.QUIET_STICK_P
    assert not noisy.skip_quiet_sticks


def test_timings_name_every_phase(tmp_path, capsys):
    """``--timings`` prints one line per phase with its CPU and wall seconds (non-negative
    numbers; no values are asserted) and the time to the first step, on stderr."""
    from stickslip.cli import main

    assert (
        main(
            [
                "run",
                "deterministic",
                "--set",
                "duration=20",
                "--set",
                "trajectories=1",
                "--no-figures",
                "--timings",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 0
    )
    err = capsys.readouterr().err.splitlines()
    rows = {
        ln.split()[0]: ln.split()[1:]
        for ln in err[err.index(next(ln for ln in err if ln.startswith("phase "))) + 1 :]
        if not ln.startswith("first")
    }
    assert list(rows) == [
        "import",
        "scene",
        "compile",
        "simulate",
        "summary",
        "write",
        "signal",
        "commit",
        "total",
    ]
    for name, (cpu, wall) in rows.items():
        assert float(cpu) >= 0 and (wall == "-" or float(wall) >= 0), name
    assert any(ln.startswith("first step: ") for ln in err)

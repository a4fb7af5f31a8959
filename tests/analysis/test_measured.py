"""Measured signals: reading and checking a signal file, and what is derived from it."""

from __future__ import annotations

import re

import numpy as np
import pytest

from stickslip.errors import SignalError
from stickslip.analysis import (
    DRIVE_TOLERANCE,
    MIN_SAMPLES,
    MeasuredSignal,
    angle_noise,
    check_drive,
    read_signal,
)


def _write(path, rows, header="t,theta"):
    path.write_text(header + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
    return path


def _ramp(n=MIN_SAMPLES, rate=1000.0, V=0.01):
    t = np.arange(n) / rate
    return t, V * t


def test_reads_what_it_was_given(tmp_path):
    t, th = _ramp()
    torque = 0.5 + 0.0 * t
    path = _write(
        tmp_path / "s.csv", zip(t.tolist(), th.tolist(), torque.tolist()), header="t,theta,torque"
    )
    sig = read_signal(path)
    assert np.array_equal(sig.t, t) and np.array_equal(sig.theta, th)
    assert np.array_equal(sig.torque, torque)
    assert sig.rate == pytest.approx(1000.0, rel=1e-12)  # (n - 1) / span of exact decimals


def test_column_order_and_extra_columns_do_not_matter(tmp_path):
    t, th = _ramp()
    path = _write(
        tmp_path / "s.csv", zip(th.tolist(), [7] * len(t), t.tolist()), header="theta,channel,t"
    )
    sig = read_signal(path)
    assert np.array_equal(sig.t, t) and sig.torque is None


@pytest.mark.parametrize(
    "header,match",
    [
        ("time,theta", r"line 1: header 'time,theta' has no column t"),
        ("t,angle", r"has no column theta"),
    ],
)
def test_a_missing_column_is_named(tmp_path, header, match):
    t, th = _ramp()
    path = _write(tmp_path / "s.csv", zip(t.tolist(), th.tolist()), header=header)
    with pytest.raises(SignalError, match=match):
        read_signal(path)


@pytest.mark.parametrize(
    "entry,match",
    [
        ("abc", r"line 12: theta = 'abc' is not a number"),
        ("nan", r"line 12: theta = nan is not a finite number"),
        ("inf", r"line 12: theta = inf is not a finite number"),
    ],
)
def test_a_bad_entry_is_named_by_its_line(tmp_path, entry, match):
    t, th = _ramp()
    rows = [list(r) for r in zip(t.tolist(), th.tolist())]
    rows[10][1] = entry  # data row 10 is line 12 (the header is line 1)
    with pytest.raises(SignalError, match=match):
        read_signal(_write(tmp_path / "s.csv", rows))


def test_a_short_row_is_named_by_its_line(tmp_path):
    t, th = _ramp()
    rows = [list(r) for r in zip(t.tolist(), th.tolist())]
    rows[3] = [rows[3][0]]
    with pytest.raises(SignalError, match=r"line 5: 1 fields, the header has 2"):
        read_signal(_write(tmp_path / "s.csv", rows))


def test_time_must_increase_uniformly(tmp_path):
    t, th = _ramp()
    t2 = t.copy()
    t2[20] = t2[19]
    with pytest.raises(SignalError, match=r"line 22: t = .* does not increase"):
        read_signal(_write(tmp_path / "a.csv", zip(t2.tolist(), th.tolist())))
    t3 = t.copy()
    t3[30:] += 0.5e-3  # one gap of half a sample
    with pytest.raises(SignalError, match=r"line 32: spacing .* uniformly spaced"):
        read_signal(_write(tmp_path / "b.csv", zip(t3.tolist(), th.tolist())))


def test_too_few_samples(tmp_path):
    t, th = _ramp(n=MIN_SAMPLES - 1)
    with pytest.raises(SignalError, match=rf"{MIN_SAMPLES - 1} samples; at least {MIN_SAMPLES}"):
        read_signal(_write(tmp_path / "s.csv", zip(t.tolist(), th.tolist())))


def test_unreadable_file(tmp_path):
    with pytest.raises(SignalError, match="cannot be read"):
        read_signal(tmp_path / "absent.csv")


def test_arrays_get_the_same_checks():
    t, th = _ramp()
    th = th.copy()
    th[5] = np.nan
    with pytest.raises(SignalError, match=r"sample 5: theta = nan"):
        MeasuredSignal.from_arrays(t, th)
    with pytest.raises(SignalError, match="one length"):
        MeasuredSignal.from_arrays(t, th[:-1])


def test_a_drive_the_signal_contradicts_is_refused_with_both_numbers():
    t, th = _ramp(V=0.01)
    sig = MeasuredSignal.from_arrays(t, th)
    check_drive(sig, 0.01 * (1 + 0.9 * DRIVE_TOLERANCE))
    with pytest.raises(SignalError, match=r"V = 0.1 rad/s: the signal's mean slope is 0.01 rad/s"):
        check_drive(sig, 0.1)


def test_angle_noise_is_recovered_under_a_smooth_motion():
    """sigma from the second differences: 1e5 samples, so its relative standard error is
    ~0.5 % (MAD of a normal law); a smooth stick-slip-like motion does not move it."""
    rng = np.random.default_rng(3)
    t = np.arange(100_000) / 1000.0
    smooth = 0.01 * t + 0.02 * np.sin(0.5 * t) ** 2
    est = angle_noise(smooth + 1e-4 * rng.standard_normal(t.size))
    assert est == pytest.approx(1e-4, rel=0.03)  # 6 standard errors


# ---------------------------------------------------------------------------------------------
# analysis of a signal the sensor model wrote: a round trip through the file
# ---------------------------------------------------------------------------------------------

RUN_SECONDS = 400.0


@pytest.fixture(scope="module")
def sensed(tmp_path_factory):
    """couette-2006 at V = 0.1 for 400 s (about 140 slips), its sensor's signal written by the
    command line's writer and read back, with the true run."""
    import stickslip as ss
    from stickslip.cli.output import write_signal

    scene = ss.load_scene(
        "couette-2006",
        {"V": 0.1, "duration": RUN_SECONDS, "trajectories": 1, "sensor.record": RUN_SECONDS},
    )
    run = ss.simulate(scene, threads=1).runs[0]
    path = tmp_path_factory.mktemp("signal") / "sensor.csv"
    write_signal(path, run.sensor["trace"])
    return scene, run, read_signal(path)


def _analyse(scene, signal):
    from stickslip.analysis import analyse_signal
    from stickslip.monte_carlo.observers import log_edges

    s, r = scene.sensor, scene.run
    return analyse_signal(
        signal,
        scene.parameters["I"],
        scene.parameters["k"],
        0.1,
        window=s["window"],
        threshold=s["velocity_threshold"],
        low_threshold=s.get("velocity_threshold_low"),
        min_duration=s["min_duration"],
        edges=log_edges(r["v_min"], r["v_max"], r["bins_per_decade"]),
    )


def test_the_file_holds_the_sensor_signal_exactly(sensed):
    _, run, signal = sensed
    assert np.array_equal(signal.t, run.sensor["trace"][:, 0])
    assert np.array_equal(signal.theta, run.sensor["trace"][:, 1])


def test_analysis_finds_the_sensors_slips(sensed):
    """The analysis runs the sensor's own detector on the file: the same slips as the kernel
    found while it simulated, to the last bit (the file's decimals read back exactly)."""
    scene, run, signal = sensed
    out = _analyse(scene, signal)
    kernel = run.sensor["slips"]
    assert out["slips"]["count"] == kernel["count"] > 50
    assert out["slips"]["duration_quantiles"] == kernel["duration_quantiles"]
    assert out["slips"]["size_quantiles"] == kernel["size_quantiles"]


def test_analysis_agrees_with_the_true_run(sensed):
    """What the analysis measures against the same trajectory's exact values, so differences
    are the measurement's, not sampling noise: the angle noise within 3 % (5e5 second
    differences, ~0.2 % standard error, the plate's own acceleration adds < 1 %); the time
    outside detected slips is the true stuck time plus the time slower than the low threshold,
    within one detector window per detected slip (the window's average blurs each slip's ends
    by up to a window: 140 slips x 0.1 s of 400 s is 0.035; measured 0.004-0.021 over seeds
    1-3); P(v) over 0.02-0.3 rad/s, far above the thresholds, within 5 % in total (the window
    averages v over 0.1 s, a few % of a 2 s slip)."""
    scene, run, signal = sensed
    out = _analyse(scene, signal)
    assert out["signal"]["angle_noise"] == pytest.approx(scene.sensor["angle_noise"], rel=0.03)
    low = out["signal"]["resolution"]["low_threshold"]
    e = np.asarray(run.velocity_pdf["edges"])
    d_true = np.asarray(run.velocity_pdf["density"])
    below = np.sum(d_true * np.diff(e) * (e[1:] <= low)) + run.velocity_pdf["mass_below"]
    blur = out["slips"]["count"] * scene.sensor["window"] / scene.sensor["rate"] / RUN_SECONDS
    assert out["stuck_fraction"] == pytest.approx(run.stuck_fraction + below, abs=blur)
    band = (e[:-1] >= 0.02) & (e[1:] <= 0.3)
    d = np.asarray(out["velocity_pdf"]["density"])
    w = np.diff(e)
    assert np.sum(d[band] * w[band]) == pytest.approx(np.sum(d_true[band] * w[band]), rel=0.05)
    assert out["mean_velocity"] == pytest.approx(run.mean_velocity, rel=1e-3)


def test_lorentzian_fit_recovers_an_exact_ornstein_uhlenbeck_law():
    """An exact OU sequence along theta (a = 15 1/rad, D = 0.01 N^2 m^2/rad, 2^18 steps of
    0.005 rad: ~2600 correlation angles), fitted as the analysis fits: a and D within 5 %
    (their standard errors from the Welch average of ~500 segments are ~1-2 %)."""
    from stickslip.analysis import fit_lorentzian
    from stickslip.results import force_spectrum

    a, D, h, n = 15.0, 0.01, 0.005, 2**18
    rng = np.random.default_rng(7)
    rho = np.exp(-a * h)
    noise = np.sqrt(D / (2 * a) * (1 - rho**2)) * rng.standard_normal(n)
    f = np.empty(n)
    f[0] = np.sqrt(D / (2 * a)) * rng.standard_normal()
    for i in range(1, n):
        f[i] = rho * f[i - 1] + noise[i]
    q, S, _ = force_spectrum([f], h, nperseg=1024)
    sel = (q > 0) & (q <= 0.2 * np.pi / h)
    D_fit, a_fit = fit_lorentzian(q[sel], S[sel], (2 * D, 2 * a))
    assert a_fit == pytest.approx(a, rel=0.05) and D_fit == pytest.approx(D, rel=0.05)


def test_a_spectrum_too_short_for_the_block_fits_is_reported_without_them():
    """600 angle samples: enough for the spectrum (8 blocks of 64), too few for the blocks'
    Lorentzian fits (one spectrum point each in the fit range); the spectrum is reported and
    the fit left out, where scipy's curve_fit raised TypeError."""
    from stickslip.analysis.analyse import _fluctuation_spectrum

    n = 600
    friction = np.random.default_rng(1).normal(size=n)
    out = _fluctuation_spectrum(
        np.arange(n) * 1e-3,
        friction,
        np.zeros(n, int),
        np.ones(n, bool),
        np.array([0.0]),
        np.array([n]),
        1,
    )
    assert out is not None and len(out["density"]) == len(out["q"]) > 0
    assert "lorentzian_fit" not in out


def test_cli_analyse_writes_a_run_summary_and_refuses_bad_input(sensed, tmp_path, capsys):
    import json

    from stickslip.cli import main

    _, _, signal = sensed
    src = tmp_path / "signal.csv"
    _write(src, zip(signal.t.tolist(), signal.theta.tolist()))
    out = tmp_path / "out"
    assert (
        main(
            [
                "analyse",
                str(src),
                "--set",
                "I=0.03",
                "--set",
                "k=0.36",
                "--set",
                "V=0.1",
                "--out",
                str(out),
                "--no-figures",
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    (r,) = summary["runs"]
    assert {"velocity_pdf", "slips", "friction_curve", "stuck_fraction", "signal"} <= set(r)
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["analyse", str(src), "--set", "I=0.03", "--set", "V=0.1", "--out", str(bad)]) == 2
    assert "k not given" in capsys.readouterr().err
    assert (
        main(
            [
                "analyse",
                str(src),
                "--set",
                "I=0.03",
                "--set",
                "k=0.36",
                "--set",
                "V=1",
                "--out",
                str(bad),
            ]
        )
        == 2
    )
    # the message names the signal's measured slope: within 2 % of its drive 0.1 rad/s (the
    # spring's extension changes by about a slip's size over this 400 s; measured 0.09984)
    slope = re.search(r"mean slope is ([0-9.e+-]+) rad/s", capsys.readouterr().err)
    assert slope and abs(float(slope.group(1)) - 0.1) <= 0.002
    assert not bad.exists()


def test_the_sensor_writes_the_spring_torque(sensed):
    """The torque column is k x = k (V t - theta) + k x(t0), read with the angle's error: the
    residual torque - k (V t - theta) is one constant with the scatter of two independent angle
    errors, k sigma sqrt(2) (4e5 samples: its estimate is within 1 % at 1e-6 false alarm; 5 %
    allowed); at each detected slip start the torque is the release torque F0 + f, within
    6 sqrt(D/2a) of F0 (f at release has at most the stationary spread, false alarm < 1e-8)."""
    scene, run, signal = sensed
    p, s = scene.parameters, scene.sensor
    assert signal.torque is not None
    t, th = signal.t, signal.theta
    resid = signal.torque - p["k"] * (0.1 * (t - t[0]) - (th - th[0]))
    scatter = p["k"] * s["angle_noise"] * np.sqrt(2.0)
    assert np.std(resid) == pytest.approx(scatter, rel=0.05)
    from stickslip.detection import detect_slips

    slips = detect_slips(
        t,
        th,
        window=s["window"],
        threshold=s["velocity_threshold"],
        low_threshold=s.get("velocity_threshold_low"),
        min_duration=s["min_duration"],
        rate=signal.rate,
    )
    starts = np.searchsorted(t, slips[:, 0])
    spread = np.sqrt(p["D"] / (2 * p["a"]))
    assert len(starts) > 50
    assert np.all(np.abs(signal.torque[starts] - p["F0"]) < 6 * spread)


def test_binary_signals_read_as_csv_does(tmp_path):
    """.npy (n, 3) columns t, theta, torque (memory-mapped) and .npz named arrays give the
    same signal; a missing array or a wrong shape is one line naming the file."""
    t, th = _ramp()
    torque = 0.5 + 0.01 * t
    np.save(tmp_path / "s.npy", np.column_stack([t, th, torque]))
    np.savez(tmp_path / "s.npz", t=t, theta=th, torque=torque)
    for name in ("s.npy", "s.npz"):
        sig = read_signal(tmp_path / name)
        assert np.array_equal(sig.t, t) and np.array_equal(sig.theta, th)
        assert np.array_equal(sig.torque, torque)
    np.savez(tmp_path / "bad.npz", time=t, theta=th)
    with pytest.raises(SignalError, match=r"bad.npz: has no array t \(it holds time, theta\)"):
        read_signal(tmp_path / "bad.npz")
    np.save(tmp_path / "bad.npy", np.column_stack([t, th, th, th]))
    with pytest.raises(
        SignalError,
        match=r"bad.npy: a .npy signal must be a float array of "
        r"shape \(n, 2\) or \(n, 3\)",
    ):
        read_signal(tmp_path / "bad.npy")
    bad = np.column_stack([t, th])
    bad[7, 1] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    with pytest.raises(SignalError, match=r"sample 7: theta = nan is not a finite number"):
        read_signal(tmp_path / "nan.npy")

"""Measured signals: reading and checking a signal file, and what is derived from it."""

from __future__ import annotations

import numpy as np
import pytest

from stickslip.errors import SignalError
from stickslip.measured import (
    DRIVE_TOLERANCE, MIN_SAMPLES, MeasuredSignal, angle_noise, check_drive, read_signal,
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
    path = _write(tmp_path / "s.csv", zip(t.tolist(), th.tolist(), torque.tolist()),
                  header="t,theta,torque")
    sig = read_signal(path)
    assert np.array_equal(sig.t, t) and np.array_equal(sig.theta, th)
    assert np.array_equal(sig.torque, torque)
    assert sig.rate == pytest.approx(1000.0, rel=1e-12)  # (n - 1) / span of exact decimals


def test_column_order_and_extra_columns_do_not_matter(tmp_path):
    t, th = _ramp()
    path = _write(tmp_path / "s.csv", zip(th.tolist(), [7] * len(t), t.tolist()),
                  header="theta,channel,t")
    sig = read_signal(path)
    assert np.array_equal(sig.t, t) and sig.torque is None


@pytest.mark.parametrize("header,match", [
    ("time,theta", r"line 1: header 'time,theta' has no column t"),
    ("t,angle", r"has no column theta"),
])
def test_a_missing_column_is_named(tmp_path, header, match):
    t, th = _ramp()
    path = _write(tmp_path / "s.csv", zip(t.tolist(), th.tolist()), header=header)
    with pytest.raises(SignalError, match=match):
        read_signal(path)


@pytest.mark.parametrize("entry,match", [
    ("abc", r"line 12: theta = 'abc' is not a number"),
    ("nan", r"line 12: theta = nan is not a finite number"),
    ("inf", r"line 12: theta = inf is not a finite number"),
])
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

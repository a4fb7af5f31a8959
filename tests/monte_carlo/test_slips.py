"""Slip statistics: the default definition (merged re-sticks, minimum size) and the sensor's
detector (two thresholds, a minimum duration, the size from the angle)."""

import math

import numpy as np
import pytest

from stickslip import load_scene, simulate
from stickslip.errors import SceneError
from stickslip.detection import detect_slips, sensor_resolution
from stickslip.results import SLIP_MERGE_TIME, SLIP_MIN_SIZE, resolve_slips, slip_statistics
from stickslip.monte_carlo.simulation import Problem

NO_SENSOR = "inertia,friction,brownian,confinement,stick"

# ---------------------------------------------------------------------------------------------
# the definition
# ---------------------------------------------------------------------------------------------


def _records(*rows):
    return np.array(rows, dtype=float).reshape(-1, 4)


def test_resolve_merges_short_rests_and_splits_off_micro_slips():
    # excursions (start, T, S, peak): rests 0.05 s and 0.2 s after the first two
    rec = _records((1.0, 0.01, 1e-8, 1e-5), (1.06, 1.0, 0.2, 0.3), (2.26, 0.02, 2e-4, 1e-3))
    slips, micro = resolve_slips(rec, merge_time=0.1, min_size=1e-3)
    np.testing.assert_allclose(slips, [[1.0, 1.06, 0.2 + 1e-8, 0.3]])  # first two as one
    np.testing.assert_allclose(micro, [[2.26, 0.02, 2e-4, 1e-3]])
    slips, micro = resolve_slips(rec, merge_time=0.0, min_size=0.0)  # every excursion
    np.testing.assert_array_equal(slips, rec)
    assert len(micro) == 0
    # a rest equal to merge_time separates (rests shorter than it merge)
    slips, _ = resolve_slips(_records((0.0, 1.0, 1.0, 1.0), (1.5, 1.0, 1.0, 1.0)), 0.5, 0.0)
    assert len(slips) == 2


def test_statistics_never_merge_across_trajectories():
    a = _records((10.0, 1.0, 0.1, 0.2))
    b = _records((11.01, 1.0, 0.1, 0.2))  # would merge with a if they were one trajectory
    st = slip_statistics([a, b], 0.0, merge_time=0.1, min_size=0.0)
    assert st["count"] == 2 and st["excursions"] == 2
    assert slip_statistics([np.concatenate([a, b])], 0.0, 0.1, 0.0)["count"] == 1


def test_summary_states_the_definition_and_the_micro_slips():
    scene = load_scene(
        "couette-2006",
        {"duration": 400.0, "effects": NO_SENSOR, "observe": "slips", "trajectories": 2},
    )
    run = simulate(scene, threads=2).runs[0]
    sl = run.to_summary()["slips"]
    d = sl["definition"]
    assert (d["threshold"], d["merge_time"], d["min_size"]) == (0.0, SLIP_MERGE_TIME, SLIP_MIN_SIZE)
    assert "merge_time" in d["text"] and "min_size" in d["text"]
    assert sl["count"] + sl["micro_slips"]["count"] <= sl["excursions"]  # merging only joins
    assert sl["micro_slips"]["count"] > 0 and "dt" in sl["micro_slips"]["depends_on"]
    rec = run.slips["records"]
    assert (rec[:, 2] >= SLIP_MIN_SIZE).all()
    assert (run.slips["micro_slips"]["records"][:, 2] < SLIP_MIN_SIZE).all()


def test_definition_keys():
    inertial = Problem.from_scene(load_scene("couette-2006"), 0.01)
    assert (inertial.slip_merge_time, inertial.slip_min_size) == (SLIP_MERGE_TIME, SLIP_MIN_SIZE)
    abbm = Problem.from_scene(load_scene("abbm"), load_scene("abbm").drives[0])
    assert (abbm.slip_merge_time, abbm.slip_min_size) == (0.0, 0.0)  # the threshold defines them
    given = load_scene("couette-2006", {"slip_merge_time": 0.5, "slip_min_size": 0})
    p = Problem.from_scene(given, 0.01)
    assert (p.slip_merge_time, p.slip_min_size) == (0.5, 0.0)
    for key in ("slip_merge_time", "slip_min_size"):
        with pytest.raises(SceneError, match=key):
            load_scene("couette-2006", {key: -1.0})


# ---------------------------------------------------------------------------------------------
# the detector on synthetic signals
# ---------------------------------------------------------------------------------------------

RATE, NOISE, WINDOW, HIGH, LOW, MIN_T = 1000.0, 1e-4, 100, 0.01, 0.005, 0.05


def _signal(events, duration, seed=0, noise=NOISE):
    """Sampled angle of a plate at rest except for constant-velocity slips (start s, duration
    s, velocity rad/s), with Gaussian angle error."""
    t = np.arange(int(duration * RATE)) / RATE
    v = np.zeros_like(t)
    for s, d, u in events:
        v[(t >= s) & (t < s + d)] = u
    theta = np.concatenate([[0.0], np.cumsum(v[:-1]) / RATE])
    return t, theta + noise * np.random.default_rng(seed).standard_normal(len(t))


def test_detector_finds_slips_with_their_duration_and_size():
    events = [(2.0, 0.5, 0.1), (5.0, 2.0, 0.05), (9.0, 0.3, 0.5)]
    t, theta = _signal(events, 12.0)
    rec = detect_slips(t, theta, WINDOW, HIGH, LOW, MIN_T)
    assert len(rec) == len(events)
    span = WINDOW / RATE
    for (s, d, u), (start, dur, size, peak) in zip(events, rec):
        # a box slip seen through the window: its velocity ramps over one window each side,
        # so the run above the low threshold spans d + span less the ramps below it
        assert abs(dur - d) <= span
        assert abs(start - s) <= span
        assert size == pytest.approx(u * d, rel=0.02)  # the ramps' parts below LOW are lost
        assert peak == pytest.approx(u, abs=5 * math.sqrt(2) * NOISE / span)  # 5 sd of noise


def test_detector_sees_no_slip_in_noise_alone():
    # 1e6 samples at rest: the velocity noise is sqrt(2) 1e-4 / 0.1 s = 1.4e-3 rad/s, the high
    # threshold 7.1 sd; P(any sample above it) < 1e6 x 1e-12 (Gaussian tail)
    t, theta = _signal([], 1000.0, seed=3)
    assert len(detect_slips(t, theta, WINDOW, HIGH, LOW, MIN_T)) == 0


def test_hysteresis_keeps_one_slip_whose_velocity_hovers_at_the_threshold():
    # a slow slip at the high threshold itself: the noise crosses it hundreds of times; with
    # angle error 5e-5 rad the velocity noise is 7.1e-4 rad/s, the low threshold 7 sd below
    t, theta = _signal([(1.0, 5.0, HIGH)], 8.0, seed=5, noise=5e-5)
    one_threshold = detect_slips(t, theta, WINDOW, HIGH, HIGH, 0.0)
    assert len(one_threshold) > 10  # the single-threshold detector splits it
    rec = detect_slips(t, theta, WINDOW, HIGH, LOW, MIN_T)
    assert len(rec) == 1 and rec[0, 1] == pytest.approx(5.0, abs=WINDOW / RATE)


def test_detected_sizes_are_never_negative():
    # many small slips near the resolution in strong noise
    rng = np.random.default_rng(7)
    events = [(1.0 + 2.0 * i, rng.uniform(0.01, 0.2), rng.uniform(0.005, 0.05)) for i in range(200)]
    t, theta = _signal(events, 402.0, seed=8, noise=3e-4)
    rec = detect_slips(t, theta, WINDOW, HIGH, LOW, 0.0)
    assert len(rec) > 50 and (rec[:, 2] > 0).all()


def test_detector_input_errors():
    t, theta = _signal([], 1.0)
    with pytest.raises(SceneError, match="low_threshold"):
        detect_slips(t, theta, WINDOW, HIGH, 2 * HIGH)
    with pytest.raises(SceneError, match="uniformly"):
        detect_slips(np.r_[t[:10], t[10:] + 0.5], theta, WINDOW, HIGH)
    with pytest.raises(SceneError, match="equal length"):
        detect_slips(t, theta[:-1], WINDOW, HIGH)
    with pytest.raises(SceneError, match="sensor.velocity_threshold_low"):
        load_scene("couette-2006", {"sensor.velocity_threshold_low": 0.02})


# ---------------------------------------------------------------------------------------------
# the sensor in the simulation
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sensor_run():
    """couette-2006 at V = 0.1, one trajectory of 1000 s (~350 slips of ~2 s, 0.27 rad), the
    sampled signal kept whole; the true slips at the sensor's resolution: threshold = its low
    threshold, rests shorter than its window merged, sizes from threshold x window."""
    res = sensor_resolution(RATE, NOISE, WINDOW, HIGH, LOW, MIN_T)
    scene = load_scene(
        "couette-2006",
        {
            "V": 0.1,
            "duration": 1000.0,
            "trajectories": 1,
            "observe": "slips",
            "slip_threshold": res["velocity"],
            "slip_merge_time": res["time"],
            "slip_min_size": res["size"],
            "sensor.record": 1000.0,
            "sensor.rate": RATE,
            "sensor.angle_noise": NOISE,
            "sensor.window": WINDOW,
            "sensor.velocity_threshold": HIGH,
            "sensor.velocity_threshold_low": LOW,
            "sensor.min_duration": MIN_T,
        },
    )
    return simulate(scene, threads=1).runs[0], res


def test_kernel_detector_is_the_plain_function(sensor_run):
    run, _ = sensor_run
    trace = run.sensor["trace"]
    assert len(trace) == pytest.approx(run.simulated_time * RATE, abs=1)  # the whole signal
    offline = detect_slips(trace[:, 0], trace[:, 1], WINDOW, HIGH, LOW, MIN_T, rate=RATE)
    np.testing.assert_array_equal(offline, run.sensor["slips"]["records"])  # the same code
    inferred = detect_slips(trace[:, 0], trace[:, 1], WINDOW, HIGH, LOW, MIN_T)
    np.testing.assert_allclose(inferred, offline, rtol=1e-9)  # the rate from t: round-off


def test_sensor_settings_are_data_not_kernel_structure(sensor_run):
    """Another window and thresholds reuse the compiled kernel (cached by structure) and still
    detect as the plain function with those settings does."""
    from stickslip.monte_carlo.kernels import kernel_structure

    scene = load_scene(
        "couette-2006",
        {
            "V": 0.1,
            "duration": 200.0,
            "trajectories": 1,
            "observe": "slips",
            "sensor.record": 200.0,
            "sensor.window": 40,
            "sensor.velocity_threshold": 0.03,
            "sensor.velocity_threshold_low": 0.01,
            "sensor.min_duration": 0.02,
        },
    )
    first = load_scene(
        "couette-2006", {"V": 0.1, "duration": 1000.0, "trajectories": 1, "observe": "slips"}
    )
    obs = [Problem.from_scene(sc, 0.1).observers() for sc in (scene, first)]
    assert kernel_structure(scene, obs[0]) == kernel_structure(first, obs[1])  # one kernel
    run = simulate(scene, threads=1).runs[0]
    trace = run.sensor["trace"]
    offline = detect_slips(trace[:, 0], trace[:, 1], 40, 0.03, 0.01, 0.02, rate=RATE)
    assert len(offline) > 20
    np.testing.assert_array_equal(offline, run.sensor["slips"]["records"])


def test_sensor_agrees_with_the_true_slips_above_its_resolution(sensor_run):
    """Count, median duration and median size within 10 % (the issue's target) of the true
    slips the sensor can resolve: above its low threshold, rests under its window merged, size
    >= threshold x window, reaching its threshold and lasting its minimum duration. The
    measurement of the same trajectory: the difference is the detector's bias, not sampling."""
    run, res = sensor_run
    true = run.slips["records"]
    true = true[(true[:, 3] >= res["threshold"]) & (true[:, 1] >= res["min_duration"])]
    seen = run.sensor["slips"]["records"]
    assert len(true) > 200  # enough slips that 10 % is not one or two
    assert len(seen) == pytest.approx(len(true), rel=0.10)
    assert np.median(seen[:, 1]) == pytest.approx(np.median(true[:, 1]), rel=0.10)
    assert np.median(seen[:, 2]) == pytest.approx(np.median(true[:, 2]), rel=0.10)
    assert (seen[:, 2] > 0).all()
    summary = run.to_summary()["sensor"]
    assert summary["slips"]["resolution"] == res
    assert summary["signal"]["columns"] == ["t", "theta", "torque"]


# ---------------------------------------------------------------------------------------------
# convergence in dt (slow)
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_slip_quantiles_at_the_default_dt_are_within_2_percent_of_dt_over_16():
    """couette-2006 (no sensor) at V = 1e-3: 16 trajectories, 1e6 s in all, at dt and at dt/16,
    independent seeds (~25000 slips each). For each of the 10 duration and size quantiles,
    d = ln(q(dt)/q(dt/16)) with its bootstrap standard error over trajectories; the test fails
    if |d| > 0.02 + z se with z = 3.48 (two-sided 5e-4 per quantile, Bonferroni: false alarm
    <= 5e-3 over the ten when every |d| <= 2 %), and if the count differs by more than 2 % + z
    Poisson sd. The size quantiles' errors are 0.7-2 % here (P(S) is broad), so this guards
    against gross departures; docs/slips_and_sensor.md gives the measurement on 6x the data."""
    from validation.studies.slip_convergence import (
        quantile_difference,
        resolved_groups,
        slip_samples,
    )
    from stickslip.monte_carlo.effects import automatic_dt

    V, z = 1e-3, 3.48
    dt = automatic_dt(load_scene("couette-2006", {"effects": NO_SENSOR, "observe": "slips"}), V)
    groups = []
    for seed, div in ((21, 1), (22, 16)):
        raw, problem = slip_samples(V, dt / div, 1e6, 16, seed)
        groups.append(resolved_groups(raw, problem.slip_merge_time, problem.slip_min_size))
    d, se = quantile_difference(*groups)
    assert (np.abs(d) <= 0.02 + z * se).all(), (d, se)
    n1, n16 = (sum(map(len, g)) for g in groups)
    assert abs(n1 / n16 - 1) <= 0.02 + z * math.sqrt(1 / n1 + 1 / n16)

"""The fit of the model to a measured signal: its contract on the command line, its
reproducibility, and the round trip signal -> fit -> the parameters that made the signal."""

from __future__ import annotations

import json

import numpy as np
import pytest

import stickslip as ss
from stickslip.analysis import FIT_PARAMETERS, fit_signal, synthetic_signal

V = 0.01


@pytest.fixture(scope="module")
def scene():
    return ss.load_scene("couette-2006", {"V": V})


@pytest.fixture(scope="module")
def short_signal(scene):
    """300 s of the sensor model at couette-2006, V = 0.01 (about 60 slips)."""
    return synthetic_signal(scene, V, 300.0, seed=3)


def _apparatus(scene):
    p = scene.parameters
    return dict(I=p["I"], k=p["k"], V=V, sensor=dict(scene.sensor))


def test_synthetic_signal_is_the_same_whatever_the_threads_and_on_disk(scene, tmp_path):
    a = synthetic_signal(scene, V, 400.0, seed=5, chunk=200.0, threads=1)
    b = synthetic_signal(scene, V, 400.0, seed=5, chunk=200.0, threads=2, path=tmp_path / "s.npy")
    for col in ("t", "theta", "torque"):
        np.testing.assert_array_equal(getattr(a, col), getattr(b, col))
    assert len(a.t) == 400_000 and a.rate == pytest.approx(1000.0)
    assert a.mean_slope == pytest.approx(V, rel=0.1)  # the spring's range over 400 s


def test_fit_is_the_same_whatever_the_threads(scene, short_signal):
    """Common random numbers from one SeedSequence: the same numbers on 1 or 2 threads (one
    cheap Gauss-Newton iteration is enough to show it)."""
    kw = dict(_apparatus(scene), seed=9, sim_ratio=2.0, max_iterations=1, pilot_iterations=0)
    a = fit_signal(short_signal, scene, threads=1, **kw)
    b = fit_signal(short_signal, scene, threads=2, **kw)
    for name in FIT_PARAMETERS:
        assert a["parameters"][name] == b["parameters"][name]
    sa, sb = a["goodness_of_fit"]["statistics"], b["goodness_of_fit"]["statistics"]
    assert [r["name"] for r in sa] == [r["name"] for r in sb]
    # a statistic the short signal cannot give (no residual samples) is NaN on both sides
    for ra, rb in zip(sa, sb):
        np.testing.assert_array_equal(
            [ra["data"], ra["model"], ra["z"]],
            [rb["data"], rb["model"], rb["z"]],
            err_msg=ra["name"],
        )


def test_without_torque_F0_is_held_at_the_scene_value(scene, short_signal):
    """From theta alone F0 is not identifiable: it is reported fixed, without a stderr."""
    from stickslip.analysis import MeasuredSignal

    sig = MeasuredSignal.from_arrays(short_signal.t, short_signal.theta)
    res = fit_signal(
        sig,
        scene,
        seed=9,
        sim_ratio=2.0,
        max_iterations=1,
        pilot_iterations=0,
        threads=1,
        **_apparatus(scene),
    )
    F0 = res["parameters"]["F0"]
    assert F0["fixed"] and F0["stderr"] is None and F0["value"] == scene.parameters["F0"]
    assert all(res["parameters"][p]["stderr"] > 0 for p in FIT_PARAMETERS if p != "F0")
    assert not any("torque" in s["name"] for s in res["goodness_of_fit"]["statistics"])


def test_jacobian_noise_term_is_the_covariance_of_the_step_it_adds():
    """The sandwich+jacobian middle term E[dJ'W z z'W dJ] against a Monte Carlo of the step
    A^-1 dJ' z with dJ drawn from batch deviations and z from its covariance: 4000 draws of a
    3-parameter, 12-statistic problem; the Monte Carlo variance of each diagonal has a relative
    standard error sqrt(2 / 4000) = 2.2 %, so 10 % is a 4.5-sigma bound (false alarm < 1e-5)."""
    from stickslip.analysis.uncertainty import error_variants

    rng = np.random.default_rng(4)
    n_stat, n_par, n_b = 12, 3, 40
    Jw = rng.normal(size=(n_stat, n_par)) * 3
    L = rng.normal(size=(n_stat, n_stat)) / 3
    cov_sw = L @ L.T + np.eye(n_stat)
    dw = rng.normal(size=(n_par, n_b, n_stat)) * 0.5
    dw -= dw.mean(axis=1, keepdims=True)  # batch deviations, as difference_deviations gives
    c = 1.0 / (n_b * (n_b - 1))
    res = error_variants(Jw, cov_sw, dw, c, np.zeros(n_stat))
    extra = res["covariances"]["sandwich+jacobian"] - res["covariances"]["sandwich"]
    # the pooled difference's noise: a sum over batches of deviations with weights of the
    # batch-means covariance c, i.e. dJ = sqrt(c) * sum_b g_b dw[:, b, :] with g_b ~ N(0, 1)
    n = 4000
    Ainv = np.linalg.inv(Jw.T @ Jw)
    g = rng.normal(size=(n, n_b)) * np.sqrt(c)
    dJ = np.einsum("nb,ibk->nki", g, dw)  # (draws, statistics, parameters)
    z = rng.multivariate_normal(np.zeros(n_stat), cov_sw, size=n)
    steps = np.einsum("ij,nkj,nk->ni", Ainv, dJ, z)
    np.testing.assert_allclose(np.var(steps, axis=0), np.diag(extra), rtol=0.10)
    # without Jacobian noise every formula is the sandwich
    quiet = error_variants(Jw, cov_sw, np.zeros_like(dw), c, np.ones(n_stat))
    for m, cov in quiet["covariances"].items():
        np.testing.assert_allclose(cov, quiet["covariances"]["sandwich"], rtol=1e-12, err_msg=m)


def test_a_parameter_the_statistics_barely_see_is_not_determined():
    """A Jacobian column 100 times weaker than the others: its stated error is > 50 % and it
    is the weakest singular direction, so it is flagged with both reasons; the others not."""
    from stickslip.analysis.uncertainty import determined

    Jw = np.zeros((6, 3))
    Jw[0, 0], Jw[1, 1], Jw[2, 2] = 20.0, 30.0, 0.2
    su = 1.0 / np.abs(np.diag(Jw[:3]))  # identity covariance of the statistics
    svd = np.linalg.svd(Jw, full_matrices=False)[1:]
    out = determined(["gamma", "a", "D"], su, np.array([0.1, 0.1, 0.1]), *svd)
    assert out["gamma"] == {"determined": True} and out["a"] == {"determined": True}
    assert not out["D"]["determined"]
    assert "relative error 500.0% > 50%" in out["D"]["why"]
    assert "weakest direction" in out["D"]["why"]
    noisy = determined(["gamma", "a", "D"], su, np.array([0.1, 1.5, 0.1]), *svd)
    assert "within the simulation's noise" in noisy["a"]["why"]


@pytest.fixture(scope="module")
def quick_round_trip(scene):
    """1000 s of signal (about 200 slips) at the paper's parameters, fitted with the defaults
    (the first seed of validation/studies/fit_coverage.py: signal seed 1, simulation seed 100001)."""
    sig = synthetic_signal(scene, V, 1000.0, seed=1)
    return fit_signal(sig, scene, seed=100_001, threads=2, **_apparatus(scene))


def test_quick_round_trip_recovers_F0_and_matches_the_signal(scene, quick_round_trip):
    """F0 within 3 stated standard errors and 1 % (its release-torque statistics fix it to
    ~0.3 % at 1000 s; 3 sigma: 0.3 % false alarm for a calibrated Gaussian error), and the fitted
    model reproduces the signal's statistics: the sum of their squared z within
    dof + 3 sqrt(2 dof) (a chi-square bound; the statistics are positively correlated, which
    only narrows the sum's law about its mean)."""
    res = quick_round_trip
    F0 = res["parameters"]["F0"]
    assert abs(F0["value"] - scene.parameters["F0"]) <= 3 * F0["stderr"]
    assert F0["value"] == pytest.approx(scene.parameters["F0"], rel=0.01)
    g = res["goodness_of_fit"]
    assert g["chi2_diagonal"] <= g["dof"] + 3 * np.sqrt(2 * g["dof"])


def test_quick_round_trip_within_the_stated_uncertainties(scene, quick_round_trip):
    """Every parameter within 3 stated standard errors of the truth (false alarm ~1.4 % over
    five parameters for calibrated Gaussian errors; on 16 repeated 1000 s signals the
    linearised estimator's scatter was 0.7-1.3 of the stated errors, docs/measured_data.md).
    This seed is a hard case: its a is ~3 sigma high in the linearised estimate too."""
    for name in FIT_PARAMETERS:
        est, true = quick_round_trip["parameters"][name], scene.parameters[name]
        assert abs(est["value"] - true) <= 3 * est["stderr"], (name, est, true)


@pytest.mark.slow
@pytest.mark.huge
def test_full_round_trip_at_1e5_s(scene, tmp_path):
    """1e5 s at the paper's parameters (about 20 000 slips; 2.4 GB on disk, memory-mapped):
    a and D within 10 %, F0 within 2 %, gamma within 10 % (the issue's targets), and every
    parameter within 3 stated standard errors. Prints the CPU and wall time of the fit (the
    10-minute budget is the benchmark's, not asserted)."""
    import time

    sig = synthetic_signal(scene, V, 1e5, seed=21, threads=2, path=tmp_path / "long.npy")
    cpu, wall = time.process_time(), time.perf_counter()
    res = fit_signal(sig, scene, seed=22, threads=2, **_apparatus(scene))
    print(
        f"fit of {sig.duration:.3g} s: {time.process_time() - cpu:.0f} s CPU, "
        f"{time.perf_counter() - wall:.0f} s wall, {res['simulation']['evaluations']} "
        f"simulations of {res['simulation']['seconds_per_evaluation']:.3g} s"
    )
    for name in FIT_PARAMETERS:
        est, true = res["parameters"][name], scene.parameters[name]
        print(f"{name}: {est['value']:.5g} +- {est['stderr']:.2g} (truth {true:g})")
        assert abs(est["value"] - true) <= 3 * est["stderr"], (name, est, true)
    target = {"a": 0.10, "D": 0.10, "F0": 0.02, "gamma": 0.10}
    for name, rel in target.items():
        assert res["parameters"][name]["value"] == pytest.approx(scene.parameters[name], rel=rel)


@pytest.mark.slow
def test_stated_errors_match_the_spread_of_repeated_fits(scene):
    """Six independent 1000 s signals (signal seeds 1-6, simulation seeds 100001-100006: the
    first six of validation/studies/fit_coverage.py, so among the signals the error formula was chosen
    on), fitted with the defaults: the rms over the 30 standardised errors (fit - truth) /
    stderr lies within a factor 2.5 below and 2 above 1 (the errors are neither far too small
    nor far too large). For calibrated Gaussian errors the mean square is chi2(n)/n with n
    between 6 (parameters of a signal fully correlated) and 30 (independent): the false alarm is
    at most 1.4 % (P(chi2_6 < 0.96) 1.3 %, P(chi2_6 > 24) 0.05 %), under 1e-5 at n = 30.
    About 3 min CPU."""
    z = []
    for seed in range(1, 7):
        sig = synthetic_signal(scene, V, 1000.0, seed=seed)
        res = fit_signal(sig, scene, seed=100_000 + seed, threads=2, **_apparatus(scene))
        for name in FIT_PARAMETERS:
            est = res["parameters"][name]
            z.append((est["value"] - scene.parameters[name]) / est["stderr"])
    rms = float(np.sqrt(np.mean(np.square(z))))
    print(f"rms standardised error over {len(z)}: {rms:.2f}")
    assert 0.4 <= rms <= 2.0, (rms, np.round(z, 2))


# ---------------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------------

APPARATUS = ["--set", "I=0.03", "--set", "k=0.36", "--set", f"V={V}"]


def _save(path, sig):
    np.save(path, np.column_stack([sig.t, sig.theta, sig.torque]))
    return path


@pytest.mark.parametrize(
    "extra,words",
    [
        (["--set", "I=0.03", "--set", f"V={V}"], "k not given"),
        (
            ["--set", "I=0.03", "--set", "k=0.36", "--set", "V=1"],
            "V = 1 rad/s: the signal's mean slope is {slope:.4g} rad/s",
        ),
        (APPARATUS + ["--sim-ratio", "0"], "--sim-ratio = 0.0: must be in [0.1, 100]"),
    ],
)
def test_cli_fit_refuses_bad_input_with_one_line_and_writes_nothing(
    short_signal, tmp_path, capsys, extra, words
):
    from stickslip.cli import main

    src = _save(tmp_path / "s.npy", short_signal)
    out = tmp_path / "out"
    assert main(["fit", str(src), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    words = words.format(slope=short_signal.mean_slope)  # the message names both numbers
    assert words in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_fit_refuses_a_signal_without_slips(tmp_path, capsys):
    from stickslip.cli import main

    t = np.arange(20_000) / 1000.0
    rng = np.random.default_rng(0)
    np.save(tmp_path / "ramp.npy", np.column_stack([t, V * t + 1e-4 * rng.standard_normal(t.size)]))
    assert main(["fit", str(tmp_path / "ramp.npy"), "--out", str(tmp_path / "o"), *APPARATUS]) == 2
    err = capsys.readouterr().err
    assert "slips" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_cli_fit_writes_fit_json_and_the_figure(short_signal, tmp_path, capsys):
    from stickslip.cli import main

    src = _save(tmp_path / "s.npy", short_signal)
    out = tmp_path / "out"
    (tmp_path / "out").mkdir()
    (out / "mine.txt").write_text("a user's file")
    assert main(["fit", str(src), "--out", str(out), "--sim-ratio", "2", *APPARATUS]) == 0
    res = json.loads((out / "fit.json").read_text())
    assert set(res["parameters"]) == set(FIT_PARAMETERS)
    for v in res["parameters"].values():
        assert v["value"] > 0 and v["stderr"] > 0
        assert isinstance(v["determined"], bool) and (v["determined"] or v["why"])
    from stickslip.analysis import ERROR_METHOD, ERROR_METHODS

    errors = res["errors"]
    assert errors["method"] == ERROR_METHOD and set(errors["ln_stderr"]) == set(ERROR_METHODS)
    for name, v in res["parameters"].items():  # the stated error is the method's
        assert v["stderr"] == pytest.approx(
            v["value"] * errors["ln_stderr"][ERROR_METHOD][name], rel=1e-12
        )
    assert {"method", "goodness_of_fit", "simulation", "signal"} <= set(res)
    assert (out / "fit.png").stat().st_size > 10_000
    assert (out / "mine.txt").read_text() == "a user's file"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    printed = capsys.readouterr().out
    assert "wrote" in printed
    for name, v in res["parameters"].items():  # the not determined are said so, with why
        said = f"{name} is not determined by this signal: {v.get('why')}"
        assert (said in printed) == (not v["fixed"] and not v["determined"])

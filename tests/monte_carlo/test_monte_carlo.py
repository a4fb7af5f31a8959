"""Statistical and accuracy checks of the Monte Carlo against exact facts of the model.

Compiling a kernel costs seconds per distinct structure, so the fast tests reuse three (all
shared with tests/monte_carlo/test_numpy_replica.py): the couette scenes without their sensor, the deterministic
preset and the ABBM preset. The sensor only reads its own observation stream, so removing it
does not change a trajectory (checked, with the presets as shipped, in the slow tests).
Long variants are marked ``slow`` (``--runslow``).
"""

import math

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp

from stickslip import load_scene, preset_names, simulate
from stickslip.model import mean_friction

NO_SENSOR = {
    "effects": ["inertia", "friction", "brownian", "confinement", "stick"],
    "observe": ["velocity_pdf", "slips", "spectrum"],
}
ALPHA = 1e-3  # false-alarm rate of the distribution tests
Z = 5.0  # tolerance in standard errors for Gaussian estimates: two-sided false alarm 5.7e-7


def _scene(name, **overrides):
    base = dict(NO_SENSOR) if name.startswith("couette") else {}
    base.update(overrides)
    return load_scene(name, base)


@pytest.fixture(scope="module")
def couette():
    """couette-2006 without sensor: 2 x 20000 s, ~1.7e6 moving steps, ~1.2e5 force samples."""
    return simulate(_scene("couette-2006", duration=40000.0, trajectories=2), threads=2).runs[0]


@pytest.fixture(scope="module")
def deterministic():
    return simulate(load_scene("deterministic"), threads=1).runs[0]


@pytest.fixture(scope="module")
def abbm_short():
    """ABBM at its default step gamma/k/1000: 2 x 1000 s, 3.6e6 steps."""
    return simulate(load_scene("abbm", {"duration": 2000.0, "trajectories": 2}), threads=2).runs[0]


# ---------------------------------------------------------------------------------------------
# ABBM: the stationary velocity law is Gamma(c, v*)
# ---------------------------------------------------------------------------------------------


def _abbm_counts(result, dt):
    """Sample counts in (below v_min, log bins, above v_max) from the point-deposit histogram."""
    vp = result.velocity_pdf
    times = vp["density"] * np.diff(vp["edges"]) * result.simulated_time
    cells = np.concatenate(
        [
            [vp["mass_below"] * result.simulated_time],
            times,
            [vp["mass_above"] * result.simulated_time],
        ]
    )
    return cells / dt, vp["edges"]


def _gamma_gtest(counts, edges, shape, scale, inflation):
    """p-value of a G-test of binned counts against Gamma(shape, scale).

    Cells are (0, e0), the log bins, (e_last, inf); adjacent cells are merged until each expects
    at least 20 samples (merging uses only the hypothesised law). ``inflation`` bounds the
    variance inflation of the counts by correlation: G / inflation is then dominated by a
    chi-square with (cells - 1) degrees of freedom, so the test is conservative.
    """
    cdf = stats.gamma.cdf(edges, shape, scale=scale)
    probs = np.concatenate([[cdf[0]], np.diff(cdf), [1.0 - cdf[-1]]])
    n = counts.sum()
    obs, exp = [], []
    o_acc = e_acc = 0.0
    for o, p in zip(counts, probs):
        o_acc += o
        e_acc += n * p
        if e_acc >= 20.0:
            obs.append(o_acc)
            exp.append(e_acc)
            o_acc = e_acc = 0.0
    obs[-1] += o_acc
    exp[-1] += e_acc
    obs, exp = np.array(obs), np.array(exp)
    nz = obs > 0
    g = 2.0 * np.sum(obs[nz] * np.log(obs[nz] / exp[nz]))
    return stats.chi2.sf(g / inflation, len(obs) - 1), len(obs)


def _abbm_law(scene):
    p = scene.values(scene.drives[0])
    c = 2 * p["gamma"] * p["k"] * p["V"] / p["D"]
    vstar = p["D"] / (2 * p["k"] * p["gamma"])
    return c, vstar, p["gamma"] / p["k"]


def _check_gamma_law(n_samples, spacing_in_tau):
    """Run ABBM with the step = spacing * gamma/k (the CIR transition is exact for any step)."""
    scene0 = load_scene("abbm")
    c, vstar, tau = _abbm_law(scene0)
    dt = spacing_in_tau * tau
    trajectories = 2
    per = n_samples // trajectories
    scene = load_scene(
        "abbm",
        {
            "dt": dt,
            "duration": trajectories * per * dt,
            "burn_in": 10 * dt,
            "trajectories": trajectories,
            "v_min": 1e-8,
            "v_max": 10.0,
        },
    )
    counts, edges = _abbm_counts(simulate(scene, threads=2).runs[0], dt)
    assert counts.sum() == pytest.approx(trajectories * per, rel=1e-9)  # one sample per step
    # the CIR spectral gap is k/gamma: any function of v decorrelates at least as
    # e^{-k dt/gamma}, so the counts' variance is inflated at most (1 + rho)/(1 - rho)
    rho = math.exp(-spacing_in_tau)
    inflation = (1 + rho) / (1 - rho)
    p_true, cells = _gamma_gtest(counts, edges, c, vstar, inflation)
    p_wrong, _ = _gamma_gtest(counts, edges, 1.3 * c, vstar, inflation)
    return p_true, p_wrong, cells


def test_abbm_velocity_is_gamma():
    """Stationary P(v) of ABBM against the Gamma law, c = 2 gamma k V/D, v* = D/(2 k gamma).

    1e5 samples of the exact CIR chain spaced 5 gamma/k (the kernel's step set to that spacing),
    counted on 10 log bins per decade from 1e-8 to 10 rad/s plus the two tails, cells merged to
    >= 20 expected; G-test with the correlation inflation bound (1 + e^-5)/(1 - e^-5) = 1.013:
    false-alarm rate <= alpha = 1e-3. Negative control: shape 1.3 c (same v*) at the same size
    must be rejected at the same alpha.
    """
    p_true, p_wrong, cells = _check_gamma_law(100_000, 5.0)
    assert cells > 20
    assert p_true > ALPHA  # false alarm <= 1e-3 (see docstring)
    assert p_wrong < ALPHA  # negative control: the test has power against c -> 1.3 c


@pytest.mark.slow
def test_abbm_velocity_is_gamma_long():
    """As the fast test with 1e7 samples (alpha = 1e-3, negative control 1.3 c)."""
    p_true, p_wrong, _ = _check_gamma_law(10_000_000, 5.0)
    assert p_true > ALPHA  # false alarm <= 1e-3
    assert p_wrong < ALPHA  # negative control


@pytest.mark.slow
def test_abbm_preset_velocity_histogram_is_gamma():
    """The ABBM preset as is (default step gamma/k/1000, 4 x 5000 s, 3.6e7 steps).

    The point-deposit histogram counts every step; consecutive samples correlate as
    rho = e^{-1e-3}, so the G statistic is divided by the bound (1 + rho)/(1 - rho) ~ 2000
    (effective size ~ 1.8e4 samples). alpha = 1e-3; negative control 1.3 c.
    """
    scene = load_scene("abbm", {"v_min": 1e-8, "v_max": 10.0})
    c, vstar, tau = _abbm_law(scene)
    r = simulate(scene, threads=2).runs[0]
    counts, edges = _abbm_counts(r, r.dt)
    rho = math.exp(-r.dt / tau)
    inflation = (1 + rho) / (1 - rho)
    p_true, _ = _gamma_gtest(counts, edges, c, vstar, inflation)
    p_wrong, _ = _gamma_gtest(counts, edges, 1.3 * c, vstar, inflation)
    assert p_true > ALPHA  # false alarm <= 1e-3
    assert p_wrong < ALPHA  # negative control


# ---------------------------------------------------------------------------------------------
# random friction along theta: Var f = D/(2a), correlation e^{-a dtheta}
# ---------------------------------------------------------------------------------------------


def test_force_variance_and_correlation(couette):
    """F_f on the uniform theta grid is the stationary OU process of the model.

    With phi = e^{-a dtheta} (dtheta = 0.05/a, phi = 0.951) and N ~ 1.2e5 samples in two
    independent series: the estimate mean(f^2) of Var f (mean known: 0) has standard error
    sqrt(2/N (1 + phi^2)/(1 - phi^2)) Var f (~1.8 %), and the lag-m autocorrelation has Bartlett's
    AR(1) error sqrt(((1 + phi^2)(1 - phi^2m)/(1 - phi^2) - 2 m phi^2m)/N). Tolerance 5 standard
    errors each (Gaussian false alarm 5.7e-7 per check).
    """
    p = couette
    a, D = 15.0, 0.01
    dth = p.force_samples["dtheta"]
    series = [np.asarray(s) for s in p.force_samples["samples"]]
    N = sum(len(s) for s in series)
    assert N > 100_000
    phi = math.exp(-a * dth)
    var_true = D / (2 * a)
    var_hat = sum(np.sum(s * s) for s in series) / N
    se = var_true * math.sqrt(2.0 / N * (1 + phi**2) / (1 - phi**2))
    assert abs(var_hat - var_true) < Z * se  # 5 standard errors of a correlated OU series
    for m in (10, 20, 40):  # a dtheta m = 0.5, 1, 2
        num = sum(np.sum(s[:-m] * s[m:]) for s in series)
        den = sum(np.sum(s[:-m] * s[:-m]) for s in series)
        r_hat, r_true = num / den, math.exp(-a * dth * m)
        var_r = ((1 + phi**2) * (1 - phi ** (2 * m)) / (1 - phi**2) - 2 * m * phi ** (2 * m)) / N
        assert abs(r_hat - r_true) < Z * math.sqrt(var_r)  # 5 Bartlett standard errors


# ---------------------------------------------------------------------------------------------
# mean velocity = V
# ---------------------------------------------------------------------------------------------


def _bounded_extension_tolerance(r, scene):
    """|<v> - V| <= max |x(T) - x(0)| / T for a bounded extension.

    theta = V t - x exactly, so <v> - V = -sum(dx)/sum(T). A motion starts at a release
    x = (F0 + f)/k; during a stick x <= x_release; a recorded slip (v > 0) moves x by at most S
    down and V T up. A stop where k x - f >= F0 does not stick: the next slip record starts
    where the last ended, and the chain of such records moves x by at most sum(S + V T). So
    |dx| <= (f_max - f_min)/k + max over chains of sum(S + V T), with |f| <= 6 sigma_f (exceeded
    somewhere in the run with probability ~1e-5; f = 0 without random friction). The slips cut by
    the ends of the measurement are taken as no larger than the largest recorded chain.
    """
    p = scene.values(r.V)
    per = r.simulated_time / r.trajectories
    sigma_f = math.sqrt(p["D"] / (2 * p["a"])) if p["a"] > 0 else 0.0
    rec = r.slips["records"]
    reach = rec[:, 2] + r.V * rec[:, 1]
    joined = np.abs(rec[1:, 0] - rec[:-1, 0] - rec[:-1, 1]) <= 1e-9 * np.maximum(rec[1:, 0], 1.0)
    chain, worst = reach[0], reach[0]
    for j, r_j in zip(joined, reach[1:]):
        chain = chain + r_j if j else r_j
        worst = max(worst, chain)
    dx = 12 * sigma_f / p["k"] + worst
    return dx / per


@pytest.mark.parametrize("name", preset_names())
def test_mean_velocity_is_drive(name, couette, deterministic, abbm_short):
    """Time-averaged velocity equals V for every preset (fast: couette presets without sensor)."""
    if name == "couette-2006":
        r, scene = couette, _scene(name)
    elif name == "deterministic":
        r, scene = deterministic, load_scene(name)
    elif name == "abbm":
        r, scene = abbm_short, load_scene(name)
    else:
        scene = _scene(name, duration=20000.0, trajectories=2)
        r = simulate(scene, threads=2).runs[0]
    _check_mean_velocity(r, scene)


def _check_mean_velocity(r, scene):
    p = scene.values(r.V)
    if scene.is_abbm:
        # a = 0: x = (F0 + f + gamma v)/k with f a Brownian motion in theta, so per trajectory
        # <v> - V = -dx/T with Var dx = (D V T + Var(gamma dv))/k^2, Var dv <= 4 Var v =
        # 4 V v*; the mean of n trajectories has sd sqrt((D V T + 4 gamma^2 V v*)/n)/(k T)
        T, n = r.simulated_time / r.trajectories, r.trajectories
        vstar = p["D"] / (2 * p["k"] * p["gamma"])
        sd = math.sqrt((p["D"] * r.V * T + 4 * p["gamma"] ** 2 * r.V * vstar) / n) / (p["k"] * T)
        assert abs(r.mean_velocity - r.V) < Z * sd  # 5 sd of the unbounded spring extension
    else:
        tol = _bounded_extension_tolerance(r, scene)
        assert tol < 0.05 * r.V  # the bound is informative
        assert abs(r.mean_velocity - r.V) <= tol  # bounded extension: max |dx| / T


@pytest.mark.slow
@pytest.mark.parametrize("name", preset_names())
def test_mean_velocity_presets_as_is(name):
    """Every preset exactly as shipped (sensor included), its full duration."""
    scene = load_scene(name)
    _check_mean_velocity(simulate(scene, threads=2).runs[0], scene)


# ---------------------------------------------------------------------------------------------
# deterministic slip against an independent ODE solution
# ---------------------------------------------------------------------------------------------


def _ode_slip(scene, method):
    """Duration and size of a slip from release (x = F0/k, v = 0) by solve_ivp, rtol 1e-12."""
    p = scene.values(scene.drives[0])
    I, k, V, F0, g, v0 = p["I"], p["k"], p["V"], p["F0"], p["gamma"], p["v0"]

    def rhs(t, y):
        v, x, _ = y
        u = max(v, 0.0)  # trial stages may step just below v = 0 before the event
        F = F0 + g * (u - 2 * v0 * math.log1p(u / v0)) - g * min(v, 0.0)
        return [(k * x - F) / I, V - v, v]

    def stop(t, y):
        return y[0]

    stop.terminal, stop.direction = True, -1
    sol = solve_ivp(
        rhs, (0.0, 100.0), [0.0, F0 / k, 0.0], method=method, rtol=1e-12, atol=1e-15, events=stop
    )
    T = sol.t_events[0][0]
    v, x, S = sol.y_events[0][0]
    assert k * x < F0  # the plate sticks at the end of the slip
    return T, S


@pytest.fixture(scope="module")
def ode_slip():
    scene = load_scene("deterministic")
    T, S = _ode_slip(scene, "DOP853")
    T2, S2 = _ode_slip(scene, "Radau")
    assert T2 == pytest.approx(T, rel=1e-10)  # two independent integrators agree
    assert S2 == pytest.approx(S, rel=1e-10)
    return T, S


def _kernel_slip(dt):
    r = simulate(load_scene("deterministic", {"dt": dt, "duration": 12.0}), threads=1).runs[0]
    rec = r.slips["records"]
    assert len(rec) >= 3
    # periodic: every slip starts from the same release state
    assert np.ptp(rec[:, 1]) <= 1e-10 * rec[0, 1]  # only rounding separates them
    return rec[:, 1].mean(), rec[:, 2].mean()


def test_deterministic_slip_matches_ode(ode_slip):
    """At dt = 2.5e-4 s (ROS2 error ~ 3e-7) duration and size match solve_ivp to 1e-6."""
    T_ref, S_ref = ode_slip
    T, S = _kernel_slip(2.5e-4)
    assert T == pytest.approx(T_ref, rel=1e-6)  # required accuracy; the ODE error is ~1e-12
    assert S == pytest.approx(S_ref, rel=1e-6)


def test_deterministic_slip_converges_at_second_order(ode_slip):
    """Slope of log |T(dt) - T| against log dt over dt = 5e-3 ... 3.1e-4 (uniform steps there)."""
    T_ref, _ = ode_slip
    dts = 5e-3 / 2.0 ** np.arange(5)
    err = np.array([abs(_kernel_slip(dt)[0] - T_ref) for dt in dts])
    slope = np.polyfit(np.log(dts), np.log(err), 1)[0]
    assert 1.7 <= slope <= 2.3  # ROS2 is second order; band for the pre-asymptotic terms


# ---------------------------------------------------------------------------------------------
# reproducibility, normalisation
# ---------------------------------------------------------------------------------------------


def _numbers(run):
    vp, sl = run.velocity_pdf, run.slips
    return [
        np.array(
            [
                run.simulated_time,
                run.stuck_fraction,
                run.mean_velocity,
                vp["mass_below"],
                vp["mass_above"],
            ]
        ),
        np.array(
            [run.counters[k] for k in ("moving_steps", "sticks", "located_stops", "rest_steps")]
        ),
        vp["density"],
        sl["records"],
        *run.force_samples["samples"],
    ]


def test_threads_do_not_change_numbers():
    scene = _scene("couette-2006", duration=400.0, trajectories=3, seed=11)
    one = _numbers(simulate(scene, threads=1).runs[0])
    two = _numbers(simulate(scene, threads=2).runs[0])
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a, b)  # identical, not merely close
    other = _numbers(simulate(scene.replace(seed=12), threads=2).runs[0])
    assert not np.array_equal(one[3], other[3])  # another seed: other slips


@pytest.mark.slow
def test_sensor_does_not_change_trajectory():
    """The sensor reads its own stream: with and without it the dynamics are identical."""
    with_sensor = load_scene("couette-2006", {"duration": 400.0, "trajectories": 2})
    a = simulate(with_sensor, threads=2).runs[0]
    b = simulate(
        _scene(
            "couette-2006",
            duration=400.0,
            trajectories=2,
            observe=["velocity_pdf", "slips", "friction_curve", "spectrum"],
        ),
        threads=1,
    ).runs[0]
    np.testing.assert_array_equal(a.slips["records"], b.slips["records"])
    assert a.mean_velocity == b.mean_velocity
    a2 = simulate(with_sensor, threads=1).runs[0]
    np.testing.assert_array_equal(a.sensor["trace"], a2.sensor["trace"])  # threads: same trace


def test_friction_curve_is_the_mean_friction_law_without_noise(deterministic):
    """D = 0: the measured friction k x - I dv/dt in each velocity bin is F(v) of Eq. (2).
    Tolerance 1e-4 N m (F0 = 0.55): F varies by up to 1e-4 across one log bin and the in-step
    estimate of I dv/dt is second order; measured 2.4e-5."""
    fc = deterministic.friction_curve
    e, mean, t = fc["edges"], fc["mean_friction"], fc["time"]
    sc = load_scene("deterministic")
    p = sc.values(sc.drives[0])
    F = mean_friction(np.sqrt(e[:-1] * e[1:]), p["F0"], p["gamma"], p["v0"])
    seen = t > 0
    assert seen.sum() >= 20
    assert np.all(np.abs(mean[seen] - F[seen]) <= 1e-4)
    assert np.all(np.isnan(mean[~seen]))


def test_friction_curve_with_noise_stays_within_the_random_friction():
    """couette-2006: the measured friction is F(v) + <F_f | v>, so in every visited bin it lies
    within 6 sigma_f of F(v) (measured: 1.9 sigma_f over 57 bins, from 1e-6 rad/s)."""
    sc = _scene(
        "couette-2006", duration=4000.0, trajectories=2, observe=["velocity_pdf", "friction_curve"]
    )
    fc = simulate(sc, threads=2).runs[0].friction_curve
    e, mean, t = fc["edges"], fc["mean_friction"], fc["time"]
    p = sc.values(sc.drives[0])
    F = mean_friction(np.sqrt(e[:-1] * e[1:]), p["F0"], p["gamma"], p["v0"])
    seen = t > 0
    assert seen[:4].all()  # the lowest bins are visited (slips start from rest)
    assert np.all(np.abs(mean[seen] - F[seen]) <= 6.0 * math.sqrt(p["D"] / (2.0 * p["a"])))


def test_fresh_accumulators_hold_no_data():
    """Only the header of a new accumulator may be non-zero (a value written past it would be
    added to every trajectory's data); the velocity histogram's edge table, after its bins, is
    configuration too."""
    from stickslip.monte_carlo.observers import FrictionCurve, SlipRecorder, VelocityHistogram
    from stickslip.monte_carlo.simulation import Problem

    sc = load_scene("couette-2006", {"observe": "velocity_pdf,slips,friction_curve,spectrum"})
    for obs in Problem.from_scene(sc, sc.drives[0]).observers():
        if isinstance(obs, (FrictionCurve, SlipRecorder, VelocityHistogram)):
            acc = obs.allocate()
            data = (
                VelocityHistogram.times(acc)[0]
                if isinstance(obs, VelocityHistogram)
                else acc[type(obs).HEADER :]
            )
            assert not np.any(data), type(obs).__name__
            if isinstance(obs, VelocityHistogram):  # the edge table, increasing, ends at v_max
                table = acc[VelocityHistogram.HEADER + len(data) :]
                assert len(table) == len(data) + 1 and np.all(np.diff(table) > 0)
                np.testing.assert_allclose(table, obs.edges, rtol=1e-12)


@pytest.mark.parametrize("which", ["couette", "deterministic", "abbm_short"])
def test_velocity_pdf_mass(which, request):
    r = request.getfixturevalue(which)
    assert 0.0 <= r.stuck_fraction <= 1.0
    vp = r.velocity_pdf
    mass = np.sum(vp["density"] * np.diff(vp["edges"])) + r.stuck_fraction
    mass += vp["mass_below"] + vp["mass_above"]
    # sums of ~1e6 step times: rounding ~1e-16 each
    assert mass == pytest.approx(1.0, abs=1e-9)
    if which != "abbm_short":
        assert 0.0 < r.stuck_fraction < 1.0  # stick-slip: both phases occur


def test_one_minus_exp_is_expm1_to_rounding():
    """The series of effects.one_minus_exp (below 1/64) and libm's expm1 (above) against numpy's
    expm1 on 2.2e5 points of [0, 0.1] (both sides of the switch, and tiny y down to 1e-300):
    within 2 ulp, and the compiled piece returns the Python function's value bit for bit (the
    replica test relies on both rounding alike)."""
    from stickslip.monte_carlo.effects import Q_SERIES_MAX, _one_minus_exp, one_minus_exp

    y = np.concatenate(
        [
            np.linspace(0.0, 0.1, 200001),
            np.geomspace(1e-300, 0.1, 20001),
            np.nextafter(Q_SERIES_MAX, [0.0, 1.0]),
        ]
    )
    got = np.array([one_minus_exp(float(t)) for t in y])
    want = -np.expm1(-y)
    ulp = np.spacing(np.maximum(want, np.finfo(float).tiny))
    assert np.all(np.abs(got - want) <= 2 * ulp)  # the series' roundings, at most 2 ulp
    compiled = np.array([_one_minus_exp(float(t)) for t in y[::97]])
    assert np.array_equal(compiled, got[::97])


@pytest.mark.parametrize("v0", [0.0, 0.03])
def test_mean_friction_slope_comes_as_a_fraction(v0):
    """make_mean_friction returns (F, n, d) with d > 0 and n / d = dF/dv: against the closed
    form gamma (v - v0)/(v + v0) (gamma for linear friction) and a central difference of F
    on v in [1e-6, 10] rad/s, and the continuation -gamma below 0."""
    from stickslip.monte_carlo.effects import N_PARAMS, P_F0, P_GAMMA, P_V0, MeanFriction

    friction = MeanFriction(0.55, 0.2, v0).make_mean_friction()
    p = np.zeros(N_PARAMS)
    p[P_F0], p[P_GAMMA], p[P_V0] = 0.55, 0.2, v0
    for v in np.geomspace(1e-6, 10.0, 60):
        F, n, d = friction(v, p)
        assert d > 0
        slope = 0.2 if v0 == 0 else 0.2 * (v - v0) / (v + v0)
        assert n / d == pytest.approx(slope, rel=1e-14, abs=1e-16)  # two roundings apart
        e = 1e-6 * v
        fd = (friction(v + e, p)[0] - friction(v - e, p)[0]) / (2 * e)
        # central difference: truncation ~ e^2 F(3) and rounding ~ ulp(F)/e = 1e-16/1e-12
        assert n / d == pytest.approx(fd, rel=1e-4, abs=1e-3)
    F, n, d = friction(-1e-3, p)
    # below 0: the C1 continuation F0 - gamma v (weakening), the straight line (linear)
    assert (F, n / d) == pytest.approx((0.55 + 0.2e-3, -0.2) if v0 else (0.55 - 0.2e-3, 0.2))


# ---------------------------------------------------------------------------------------------
# the lowest velocity bins at the default step (effects.C_NOISE_RELEASE and the release floor)
# ---------------------------------------------------------------------------------------------

#: the accuracy asked of the default step's P(v) bin by bin (docs/monte_carlo.md)
LOW_BAND = 0.02
#: standard errors allowed beyond the band: 20 bins, Student t with ~30 degrees of freedom, a
#: false alarm of 1e-4 per bin, below 2e-3 in all (Bonferroni)
LOW_Z = 4.5
LOW_V, LOW_RUNS, LOW_DURATION = 0.1, 16, 2500.0  # 16 runs x 2500 s: 4e4 simulated s, ~5e6 steps


def _low_bins(dt_divisor, seed):
    """P(v) per bin from 1e-6 to 1e-4 rad/s at V = 0.1 (mean and standard error over 16 runs)."""
    from stickslip.monte_carlo.effects import automatic_dt

    base = _scene("couette-2006", V=LOW_V)
    scene = _scene(
        "couette-2006",
        V=",".join([repr(LOW_V)] * LOW_RUNS),
        duration=LOW_DURATION,
        trajectories=1,
        seed=seed,
        dt=automatic_dt(base, LOW_V) / dt_divisor,
    )
    runs = simulate(scene, threads=2).runs
    e = np.asarray(runs[0].velocity_pdf["edges"])
    low = np.sqrt(e[1:] * e[:-1]) < 1e-4
    d = np.array([r.velocity_pdf["density"] for r in runs])[:, low]
    return d.mean(0), d.std(0, ddof=1) / math.sqrt(LOW_RUNS)


def _beyond_band(run, ref):
    """The largest |P/P_ref - 1| beyond LOW_BAND + LOW_Z standard errors (> 0: rejected)."""
    (m, se), (mr, ser) = run, ref
    rel = m / mr - 1.0
    return float(np.max(np.abs(rel) - LOW_BAND - LOW_Z * np.hypot(se, ser) / mr))


@pytest.fixture(scope="module")
def low_bins_fine():
    """The reference: the same kernel at 1/8 of the automatic step (its own seeds)."""
    return _low_bins(8.0, seed=501)


def test_lowest_velocity_bins_at_default_step(low_bins_fine):
    """At V = 0.1 and the default step, every P(v) bin from 1e-6 to 1e-4 rad/s is within 2 % of
    the run at dt/8, up to 4.5 standard errors (20 bins; false alarm < 2e-3)."""
    assert _beyond_band(_low_bins(1.0, seed=502), low_bins_fine) <= 0.0


def test_lowest_velocity_bins_reject_the_old_release_floor(low_bins_fine, monkeypatch):
    """Negative control: the floor eps min(I k V/D, I/gamma) at every small velocity after any
    release (C_NOISE_RELEASE = C_RELEASE_FLOOR = 0.2 for all time: the kernel before this
    limit) puts the bins near the first step's end velocity ~6 % high at V = 0.1; the test above
    must reject it (5.7-6.3 standard errors beyond the band with seeds 502-504)."""
    from stickslip.monte_carlo import effects as E

    monkeypatch.setattr(E, "C_NOISE_RELEASE", 0.2)
    monkeypatch.setattr(E, "C_RELEASE_FLOOR", 0.2)
    monkeypatch.setattr(E, "C_DRIVE", math.inf)
    assert _beyond_band(_low_bins(1.0, seed=502), low_bins_fine) > 0.0

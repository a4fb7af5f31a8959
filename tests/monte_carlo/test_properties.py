"""Property-based tests: over random valid scenes spanning the stability matrix, the Monte Carlo
gives finite output, v >= 0, a stuck fraction in [0, 1], a velocity histogram that partitions
the simulated time, the exact angle bookkeeping <v> = V - Δx/T, and no collapse of the step.

Runtime: each example simulates EVENTS times the smallest deterministic step limit (_h_limits:
the base step, 0.1 I/gamma on the weakening branch, 0.1/(a v)), so it costs at most about
EVENTS/NOISE_FLOOR moving steps whatever the scales (a stiff, weakening scene can legitimately
take steps of 0.1 I/gamma, 1e-4 of the base step: simulating a fixed number of base steps made
such examples take minutes); 4 kernel structures are compiled once (linear or weakening
friction, a = 0 or a > 0)."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import stickslip as ss
from stickslip.monte_carlo import effects as E
from stickslip.monte_carlo.simulation import Problem, run_trajectory

FULL = "inertia,friction,brownian,confinement,stick"


def log_uniform(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: float(10.0**e))


# ranges of issue 6's matrix: I 1e-5..1e3 x paper, V 1e-5..1, k 0.01..100, D 1e-6..1,
# a 0..1e3, gamma 1e-3..10, v0 0..1
scenes = st.fixed_dictionaries(
    {
        "I": log_uniform(0.03e-5, 0.03e3),
        "V": log_uniform(1e-5, 1.0),
        "k": log_uniform(0.01, 100.0),
        "D": log_uniform(1e-6, 1.0),
        "a": st.one_of(st.just(0.0), log_uniform(1e-2, 1e3)),
        "gamma": log_uniform(1e-3, 10.0),
        "v0": st.one_of(st.just(0.0), log_uniform(1e-4, 1.0)),
    }
)


def _vmax(vals):
    """A loose cap on the velocity: V + (F0 + 10 sigma_f)/sqrt(k I) (a > 0)."""
    sigma = math.sqrt(vals["D"] / (2 * vals["a"]))
    return vals["V"] + (vals["F0"] + 10 * sigma) / math.sqrt(vals["k"] * vals["I"])


def _h_limits(vals, dt):
    """The design's local step limits below the base step: the weakening limit
    0.1 I/|F'| >= 0.1 I/gamma (v0 > 0 only) and the correlation-angle limit 0.1/(a v)."""
    h = dt
    if vals["v0"] > 0:
        h = min(h, E.C_INSTABILITY * vals["I"] / vals["gamma"])
    if vals["a"] > 0:
        h = min(h, E.C_THETA / (vals["a"] * _vmax(vals)))
    return h


def _h_floor(vals, dt):
    """The smallest step the design admits: the limits above and the noise limit, which never
    goes below NOISE_FLOOR dt (effects.C_NOISE)."""
    return min(_h_limits(vals, dt), E.NOISE_FLOOR * dt)


#: simulated time per example, in units of the smallest deterministic step limit: at least
#: EVENTS moving steps where nothing shortens the step, at most EVENTS/NOISE_FLOOR (1e6 steps,
#: ~0.5 s) if the noise limit sits at its floor everywhere
EVENTS = 10000


def _scene(p, events=EVENTS):
    ov = {key: repr(val) for key, val in p.items()}
    ov.update(
        {
            "effects": FULL,
            "observe": "velocity_pdf,slips",
            "trajectories": "1",
            "seed": "3",
            "duration": "1.0",
            "burn_in": "0",
        }
    )
    scene = ss.load_scene("couette-2006", ov)
    prob = Problem.from_scene(scene, scene.drives[0])
    h = _h_limits(scene.values(scene.drives[0]), prob.dt)
    return scene.replace(duration=repr(events * h))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes)
def test_invariants_over_random_scenes(p):
    scene = _scene(p)
    V = scene.drives[0]
    prob = Problem.from_scene(scene, V)
    obs = prob.observers()
    tr = run_trajectory(prob, obs, np.random.SeedSequence(11))
    t0, v0_, x0, f0, th0, st0 = tr.state0[:6]  # [6]: the last release time
    t1, v1_, x1, f1, th1, st1 = tr.state[:6]
    T = t1 - t0
    assert np.all(np.isfinite(tr.state))
    assert v1_ >= 0.0
    assert math.isclose(T, prob.per_trajectory, rel_tol=1e-12)
    stuck = (st1 - st0) / T
    assert -1e-12 <= stuck <= 1 + 1e-12
    # angle bookkeeping: theta = V t - x exactly, so <v> = V - Δx/T up to round-off of the sums
    mean_v = (th1 - th0) / T
    scale = abs(V) + abs(x1 - x0) / T + abs(x0) * 1e-12 / T
    assert abs(mean_v - (V - (x1 - x0) / T)) <= 1e-9 * scale + 1e-12 * (abs(x0) + abs(x1)) / T
    # the velocity histogram partitions the moving time; with the stuck time, all of it
    hist = obs[0]
    times, below, above, moving = hist.times(tr.accs[0])
    assert np.all(times >= 0) and below >= 0 and above >= 0
    assert math.isclose(times.sum() + below + above, moving, rel_tol=1e-9, abs_tol=1e-12 * T)
    assert math.isclose(moving + (st1 - st0), T, rel_tol=1e-9)
    # no collapse of the step: the local limits are 0.1 I/|F'| <= 0.1 I/gamma and 0.1/(a v), so
    # moving steps are bounded by the moving time over the smallest admissible step
    moving_steps = tr.stats[0]
    vals = scene.values(V)
    h_floor = _h_floor(vals, prob.dt)
    assert moving_steps <= moving / h_floor + 2 * tr.stats[1] + 10
    # a stick costs one event: events are bounded by steps plus sticks, no stepping through
    assert tr.stats[1] <= moving_steps + 1

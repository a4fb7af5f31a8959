"""The numba kernels against the plain-numpy replica (:mod:`stickslip.monte_carlo.numpy_replica`).

Both run the same algorithm on the same random streams (the same SeedSequence spawned the same
way), so they must agree to rounding. Tolerance: 1e-12 relative. The replica performs the same
floating-point operations in the same order, so the only possible differences are one-ulp
differences between the transcendental functions of LLVM (numba) and of CPython's libm (exp,
expm1, log1p), carried along by the dynamics over a few thousand steps and possibly moving an
Illinois stop location within its 1e-13 h bracket; 1e-12 leaves a margin of ~10^3 ulp over that
while still failing on any algorithmic difference (a different step, draw or branch changes the
numbers at the 1e-3 level or more). In practice the two agree bit for bit.
"""

import numpy as np
import pytest

from stickslip import load_scene
from stickslip.monte_carlo.observers import ForceSampler, SlipRecorder, VelocityHistogram
from stickslip.monte_carlo.numpy_replica import replica_trajectory
from stickslip.monte_carlo.simulation import Problem, run_trajectory

RTOL = 1e-12  # see the module docstring: ulp-level libm differences, amplified over ~1e4 steps

NO_SENSOR = ["inertia", "friction", "brownian", "confinement", "stick"]
CASES = {
    # ~2000 moving steps and ~14 sticks in 40 s
    "couette-confined": (
        "couette-2006",
        {
            "effects": NO_SENSOR,
            "observe": ["velocity_pdf", "slips", "spectrum"],
            "duration": 40.0,
            "trajectories": 1,
        },
    ),
    # a = 0: Brownian random friction; spectrum on a 1e-3 rad grid (the Brownian bridge)
    "couette-unconfined": (
        "couette-2006",
        {
            "effects": ["inertia", "friction", "brownian", "stick"],
            "observe": ["velocity_pdf", "slips", "spectrum"],
            "duration": 40.0,
            "trajectories": 1,
        },
    ),
    # ~3400 moving steps, ~15 identical slips
    "deterministic": ("deterministic", {"duration": 40.0, "trajectories": 1}),
    # overdamped exact CIR: ~3600 steps of gamma/k/1000
    "abbm": ("abbm", {"duration": 2.0, "trajectories": 1}),
}


def _slot(observers, cls):
    return next((i for i, o in enumerate(observers) if isinstance(o, cls)), None)


@pytest.fixture(scope="module", params=list(CASES))
def pair(request):
    name, overrides = CASES[request.param]
    scene = load_scene(name, overrides)
    problem = Problem.from_scene(scene, scene.drives[0])
    observers = problem.observers()
    entropy = 20240611
    # two equal, fresh SeedSequences: spawn() counts children, so one object cannot be reused
    tr = run_trajectory(problem, observers, np.random.SeedSequence(entropy, spawn_key=(0,)))
    ref = replica_trajectory(problem, np.random.SeedSequence(entropy, spawn_key=(0,)))
    return request.param, problem, observers, tr, ref


def test_states_and_counters_agree(pair):
    name, problem, observers, tr, ref = pair
    assert tr.stats[0] > 1000, "the comparison must span at least a thousand steps"
    np.testing.assert_array_equal(tr.stats, ref.stats)  # integer counters: exact
    np.testing.assert_allclose(tr.state0, ref.state0, rtol=RTOL, atol=0)  # see RTOL
    # stuck time and v may be exactly 0 at the end; atol is 1e-12 of the scale of each entry
    scale = np.maximum(np.abs(tr.state), [1.0, problem.V, 1.0, 1e-2, 1.0, 1.0, 1.0])
    np.testing.assert_array_less(np.abs(tr.state - ref.state), RTOL * scale)
    if problem.scene.inertial:
        assert tr.stats[1] > 5, "the comparison must include several stick events"


def test_slip_records_agree(pair):
    name, problem, observers, tr, ref = pair
    recs = tr.records[SlipRecorder.name]
    slips = np.concatenate(recs) if recs else np.zeros((0, 4))
    assert len(slips) >= 5, "the comparison must include several slips"
    assert slips.shape == ref.slips.shape
    np.testing.assert_allclose(slips, ref.slips, rtol=RTOL, atol=0)  # see RTOL


def test_velocity_histogram_agrees(pair):
    name, problem, observers, tr, ref = pair
    acc = tr.accs[_slot(observers, VelocityHistogram)]
    times, below, above, moving = VelocityHistogram.times(acc)
    assert moving > 0
    # each bin sums per-step pieces of at most h: rounding is relative to the total moving time
    tol = RTOL * moving
    np.testing.assert_allclose(times, ref.velocity_times, rtol=0, atol=tol)
    assert abs(below - ref.velocity_below) <= tol
    assert abs(above - ref.velocity_above) <= tol
    assert moving == pytest.approx(ref.moving_time, rel=RTOL)  # a sum of the same steps


def test_force_samples_agree(pair):
    name, problem, observers, tr, ref = pair
    slot = _slot(observers, ForceSampler)
    if slot is None:  # no spectrum observed: the replica must not invent samples
        assert ref.force_samples is None
        return
    acc = tr.accs[slot]
    samples = acc[ForceSampler.HEADER : ForceSampler.HEADER + int(acc[2])]
    assert len(samples) > 100
    assert ref.force_samples is not None and len(ref.force_samples) == len(samples)
    # bridge draws from the observation stream: same draws, same arithmetic (see RTOL)
    np.testing.assert_allclose(
        samples, ref.force_samples, rtol=RTOL, atol=RTOL * np.abs(samples).max()
    )

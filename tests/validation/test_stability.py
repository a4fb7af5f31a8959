"""Issue 6, fast CI variant: the hardest rows of the stability matrix stay numerically stable.

Each test runs one short trajectory of a row of ``validation/checks/stability.py`` (couette-2006
with one or two parameters changed) through the inertial kernel with the probe observer that
watches every step, and asserts the matrix's invariants (``judge_mc``):

* finite state, v >= 0 after every step;
* <v> = V - Δx/T exactly (to the rounding of the running sums, max(1e-9, 2 n eps) relative),
  and |<v>/V - 1| <= (x_max - x_min)/(V T), with the measured extension range below its
  a-priori bound;
* stuck fraction in [0, 1]; the velocity histogram holds all the moving time;
* no step collapse: no full step below the smallest step the design admits
  (min(dt, 0.1 I/gamma, 0.1/(a v_peak), NOISE_FLOOR dt)), moving steps <= moving time/h_floor
  + stops;
* no stepping through sticks: every slip ends at a located stop, a stick is one event (no rest
  steps);

plus row-specific bounds stated in each test. Run lengths are short (a few CPU seconds in all
after the one numba compile); the full-size matrix is the validation check.
"""

import math

import pytest

from validation.checks import stability as cs

#: base steps and 1/(a-priori extension bound/(V T)) of the short runs
N_BASE, N_X = 2e4, 2.0
CPU_BUDGET = 20.0  # s; a run that needs more has collapsed (they take < 1 s)


def _run(over):
    scene = cs.make_scene(over, duration=cs.run_length(cs.make_scene(over), N_BASE, N_X))
    r = cs.run_mc(scene, CPU_BUDGET)
    fails, d = cs.judge_mc(scene, r)
    assert not fails, fails
    return scene, r, d


def test_stiff_plate_I_1em5_paper():
    # I = 3e-7: I/gamma = 1.5e-6 s against dt = 5.6e-3 s; the implicit damping keeps the
    # step at dt except on the weakening branch (0.1 I/gamma = 1.5e-7 s)
    scene, r, d = _run({"I": 3e-7})
    assert r["min_h"] >= 0.1 * 3e-7 / 0.2 * (1 - 1e-9)
    # average cost per moving second is far below the weakening floor's (3.7e4 dt^-1): the
    # small steps are only taken while v < v0 (measured 11.6)
    assert d["steps_per_moving_second_x_dt"] <= 100
    assert r["sticks"] > 100


def test_very_long_sticks_V_1em5():
    # V = 1e-5: the plate is stuck > 99 % of the time; sticks are skipped in one event, and a
    # slip costs a bounded number of moving steps (measured: mean 23, max 559)
    scene, r, d = _run({"V": 1e-5})
    assert r["stuck_fraction"] > 0.99
    assert r["rest_steps"] == 0
    assert r["sticks"] > 1000
    assert r["moving_steps"] / r["sticks"] <= 100
    assert r["max_slip_steps"] <= 5000
    # the longest stick is skipped in one event whatever its length
    assert r["max_stick"] > 1e3 * r["dt"]


def test_continuous_sliding_V_1():
    # V = 1 > v0: steady sliding is stable, the plate never sticks, steps are the base step
    scene, r, d = _run({"V": 1.0})
    assert r["sticks"] == 0 and r["stuck_fraction"] == 0.0
    assert r["min_v"] > 0.0
    assert d["steps_per_moving_second_x_dt"] <= 1.01
    assert abs(r["mean_v"] - 1.0) <= 1e-3


def test_stiff_spring_k_100():
    scene, r, d = _run({"k": 100.0})
    assert r["sticks"] > 10
    assert d["steps_per_moving_second_x_dt"] <= 5


def test_short_correlation_a_1e3():
    # a = 1e3: the correlation-angle limit 0.1/(a v) sets the step during fast slips; just after
    # a release the noise limit may go lower, down to its floor NOISE_FLOOR dt, and no step
    # goes below the smaller of the two
    from stickslip.monte_carlo.effects import NOISE_FLOOR

    scene, r, d = _run({"a": 1e3})
    floor = min(0.1 / (1e3 * r["v_peak"]), NOISE_FLOOR * r["dt"])
    assert r["min_h"] >= floor * (1 - 1e-9)
    assert r["sticks"] > 100


def test_stiff_plate_and_spring_corner():
    scene, r, d = _run({"k": 100.0, "I": 3e-7})
    assert r["sticks"] > 100


@pytest.mark.parametrize(
    "over",
    [
        {"I": 3e-7},
        {"k": 100.0},
        # (v, x, u) form: f is smeared onto the band edge at this grid; one widening of the band
        # raises the edge's leak (3.3 % -> 5.8 % of V), so the solver stops widening f there and
        # warns (measured 7-12 s; four widenings took 47 s before)
        {"V": 1e-5},
    ],
    ids=lambda o: cs.row_name(o),
)
def test_fokker_planck_hard_rows(over):
    # coarse grid: the solver must either give a positive, normalised null vector with a small
    # residual (and <v> = V within FP_MEAN_V_TOL unless it warned that it cannot resolve the
    # scene) or refuse with a ResolutionError that says what to change
    out = cs.finish_fp(cs.start_fp(over, {"nv": 24, "nx": 48, "form": "xu"}), 60.0)
    assert out["status"] in ("solved", "resolution_error"), out
    assert not cs.judge_fp(out), cs.judge_fp(out)
    if out["status"] == "solved":
        assert math.isfinite(out["mean_v_over_V"])

"""Issue 6: hard cases stay numerically stable — a matrix of extreme scenes run by both solvers.

The matrix
----------
Every row is ``couette-2006`` (I = 0.03, k = 0.36, V = 0.01, F0 = 0.55, gamma = 0.2, v0 = 0.03,
D = 0.01, a = 15; effects inertia, friction, brownian, confinement, stick; no sensor) with a few
parameters overridden. One-at-a-time variations over issue 6's ranges:

=========  ===========================================  =============================
parameter  quick values                                 full adds
=========  ===========================================  =============================
I          3e-7 (1e-5 x paper), 30 (1e3 x paper)        3e-5, 3e-3, 3
V          1e-5 (very long sticks), 1 (sliding)         1e-4, 1e-3, 0.1
k          0.01, 100                                    0.1, 10
D          1e-6, 1                                      1e-4
a          0 (Brownian F_f, unbounded x), 1e3           1
gamma      1e-3, 10                                     1e-2, 1
v0         0 (linear friction), 1                       1e-3
=========  ===========================================  =============================

plus the unmodified scene (``stability_base``) and corner combinations (``stability_corner_*``):
stiff and fast (I = 3e-7, V = 1), heavy and slow (I = 30, V = 1e-5), stiff spring and stiff
plate (k = 100, I = 3e-7), short correlation at high speed (a = 1e3, V = 1), almost undamped and
slow (gamma = 1e-3, V = 1e-5), unconfined strong noise (a = 0, D = 1); full mode adds soft spring
and slow (k = 0.01, V = 1e-5) and stiff plate, strong damping (I = 3e-7, gamma = 10).

What each row checks
--------------------
Monte Carlo (one trajectory, burn-in 2 %, run through the inertial kernel with a probe observer
that watches every step; the run length T is chosen so that the a-priori spring-extension bound
X (rad, below) satisfies X/(V T) <= 1/N_X, and T >= N_BASE base steps):

* finite state and output; v >= 0 after every step (the probe counts steps ending at v < 0 and
  non-finite values);
* the exact angle identity <v> = V - Δx/T (to the rounding of the running sums over the run's
  n events, max(1e-9, 2 n eps) relative), and |<v>/V - 1| = |Δx|/(V T) within
  (x_max - x_min)/(V T), the measured range of the extension, which must itself be below the
  a-priori bound X = (3 F0 + 2 gamma max(V, v0, v_peak) + 16 sigma_f)/k (a > 0,
  sigma_f = sqrt(D/2a)) or with 16 sigma_f replaced by 10 sqrt(D V T) (a = 0: F_f is a Brownian
  motion in theta and x follows it, unbounded);
* stuck fraction in [0, 1]; the velocity histogram partitions the moving time;
* no collapse of the step: the smallest full (not located, not final) step is >= h_floor, the
  smallest step the design admits, h_floor = min(dt, 0.1 I/gamma [v0 > 0], 0.1/(a v_peak),
  NOISE_FLOOR dt), and moving steps <= moving time/h_floor + located stops + 2 sticks + 10;
* no stepping through long sticks: every stick is one event (rest steps, i.e. steps spent at
  v = 0 that could not move, are reported), stick events = slips +- 2, and the most moving steps in
  one slip is reported (bounded by the slip duration over h_floor);
* bounded wall time: the run must finish its simulated time within a CPU budget
  (:data:`MC_CPU_BUDGET_QUICK`, scaled with the run length in full mode).

Fokker-Planck (``solve_stationary`` on the same scene, in a child process within a CPU budget,
:data:`FP_CPU_BUDGET`, with a wall-clock guard of :data:`FP_WALL_GUARD` times it against a hang;
quick mode on a coarser grid; the full model in its automatic form, the Hermite form with the
(v, x, u) finite volumes where the Hermite density stays negative): either a solution with min
density >= -1e-10 (positivity; for a Hermite answer, negative mode-0 mass <= NEGATIVE_MASS_TOL,
as its truncated expansion is not non-negative by construction), mass error <= 1e-9, residual <= 1e-8, 0 <= stuck fraction <= 1 and |<v>/V - 1| <= FP_MEAN_V_TOL unless
the solver warned that the grid cannot resolve the scene (its warnings say what to raise) — or
a :class:`ResolutionError` whose message says what to change (recorded as
``resolution_error``, not a failure). Any other exception, a solve over its CPU budget or a
hang is a failure of the row. The FP <v>/V and stuck fraction are recorded next to the MC values (not compared with
them: the short quick runs and coarse grids are not accuracy checks; see validation.checks.fokker_planck).

Results: one CheckResult per row, ``measured`` = MC <v>/V, and a ``stability_matrix`` section.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
import traceback
import warnings

import numba as nb
import numpy as np

import stickslip as ss
from stickslip.monte_carlo import effects as E
from stickslip.errors import ResolutionError, ResolutionWarning
from stickslip.fokker_planck import solve_stationary
from stickslip.fokker_planck.forms.hermite import NEGATIVE_MASS_TOL
from stickslip.model import sigma_f
from stickslip.monte_carlo.kernels import make_kernel
from stickslip.monte_carlo.observers import Observer, VelocityHistogram
from stickslip.monte_carlo.simulation import Problem

from validation.suite import CheckResult, check

BASE = "couette-2006"
EFFECTS = "inertia,friction,brownian,confinement,stick"

# ---------------------------------------------------------------------------------------------
# the matrix
# ---------------------------------------------------------------------------------------------

#: one-at-a-time values: (quick values, extra values in full mode)
ONE_AT_A_TIME = {
    "I": ([3e-7, 30.0], [3e-5, 3e-3, 3.0]),
    "V": ([1e-5, 1.0], [1e-4, 1e-3, 0.1]),
    "k": ([0.01, 100.0], [0.1, 10.0]),
    "D": ([1e-6, 1.0], [1e-4]),
    "a": ([0.0, 1e3], [1.0]),
    "gamma": ([1e-3, 10.0], [1e-2, 1.0]),
    "v0": ([0.0, 1.0], [1e-3]),
}
#: corner combinations: (overrides, in quick mode too)
CORNERS = [
    ({"I": 3e-7, "V": 1.0}, True),
    ({"I": 30.0, "V": 1e-5}, True),
    ({"k": 100.0, "I": 3e-7}, True),
    ({"a": 1e3, "V": 1.0}, True),
    ({"gamma": 1e-3, "V": 1e-5}, True),
    ({"a": 0.0, "D": 1.0}, True),
    ({"k": 0.01, "V": 1e-5}, False),
    ({"I": 3e-7, "gamma": 10.0}, False),
]


def row_name(over: dict) -> str:
    if not over:
        return "stability_base"
    if len(over) == 1:
        ((k, v),) = over.items()
        return f"stability_{k}_{v:g}"
    return "stability_corner_" + "_".join(f"{k}{v:g}" for k, v in over.items())


def matrix_rows(quick: bool) -> list[dict]:
    rows = [{}]
    for key, (q, extra) in ONE_AT_A_TIME.items():
        for val in sorted(q + ([] if quick else extra)):
            rows.append({key: val})
    rows += [dict(o) for o, in_quick in CORNERS if in_quick or not quick]
    return rows


def make_scene(over: dict, duration: float = 1.0, seed: int = 6, fp: dict | None = None):
    ov = {key: repr(float(v)) for key, v in over.items()}
    ov.update(
        {
            "effects": EFFECTS,
            "observe": "velocity_pdf",
            "trajectories": "1",
            "seed": str(seed),
            "duration": repr(float(duration)),
        }
    )
    for key, v in (fp or {}).items():
        ov[f"fp.{key}"] = str(v)
    return ss.load_scene(BASE, ov)


# ---------------------------------------------------------------------------------------------
# a probe observer: watches every step of the kernel
# ---------------------------------------------------------------------------------------------

# accumulator slots
(
    _T_END,
    _MIN_H,
    _MIN_V,
    _NONFINITE,
    _X_MIN,
    _X_MAX,
    _V_MAX,
    _IN_SLIP_STEPS,
    _MAX_SLIP_STEPS,
    _NEG_V,
    _SLIPS,
    _STICKS,
    _MAX_STICK,
    _STICK_MIN_DUR,
    _MOVING_TIME,
    _MIN_H_ANY,
) = range(16)
_PROBE_SIZE = 16


class StabilityProbe(Observer):
    """Per-step watch: smallest full step, v < 0, non-finite values, x range, peak v, steps per
    slip, slips (maximal runs with v > 0), stick events and their durations."""

    name = "stability_probe"

    def allocate(self):
        acc = np.zeros(_PROBE_SIZE)
        acc[_T_END] = np.inf
        acc[_MIN_H] = acc[_MIN_V] = acc[_X_MIN] = acc[_STICK_MIN_DUR] = acc[_MIN_H_ANY] = np.inf
        acc[_X_MAX] = acc[_V_MAX] = -np.inf
        return acc

    def start(self, acc, state):
        acc[_IN_SLIP_STEPS] = 0.0
        acc[_X_MIN] = acc[_X_MAX] = state[2]

    def make_hooks(self, slot):
        @nb.njit
        def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
            acc = accs[slot]
            if not (
                math.isfinite(v1)
                and math.isfinite(x1)
                and math.isfinite(f1)
                and math.isfinite(h)
                and math.isfinite(dth)
            ):
                acc[_NONFINITE] += 1.0
            if v1 < 0.0:
                acc[_NEG_V] += 1.0
            acc[_MIN_V] = min(acc[_MIN_V], v1)
            acc[_V_MAX] = max(acc[_V_MAX], v1)
            acc[_X_MIN] = min(acc[_X_MIN], x1)
            acc[_X_MAX] = max(acc[_X_MAX], x1)
            acc[_MOVING_TIME] += h
            acc[_MIN_H_ANY] = min(acc[_MIN_H_ANY], h)
            # a full step: not cut at a located stop (v1 = 0) and not the last one (t_end)
            if v1 > 0.0 and t + h < acc[_T_END]:
                acc[_MIN_H] = min(acc[_MIN_H], h)
            if v1 > 0.0:
                if acc[_IN_SLIP_STEPS] == 0.0:
                    acc[_SLIPS] += 1.0
                acc[_IN_SLIP_STEPS] += 1.0
                acc[_MAX_SLIP_STEPS] = max(acc[_MAX_SLIP_STEPS], acc[_IN_SLIP_STEPS])
            else:
                acc[_IN_SLIP_STEPS] = 0.0
            return False

        @nb.njit
        def on_stick(accs, t, dur, x, f, th, p, orng):
            acc = accs[slot]
            acc[_MAX_STICK] = max(acc[_MAX_STICK], dur)
            if t + dur < acc[_T_END]:  # a completed stick (the kernel counts those)
                acc[_STICKS] += 1.0
                acc[_STICK_MIN_DUR] = min(acc[_STICK_MIN_DUR], dur)
            acc[_X_MAX] = max(acc[_X_MAX], x + p[E.P_V] * dur)
            acc[_IN_SLIP_STEPS] = 0.0
            return False

        return on_step, on_stick


# ---------------------------------------------------------------------------------------------
# the Monte Carlo of one row
# ---------------------------------------------------------------------------------------------


def extension_bound(vals, T: float, v_peak: float) -> float:
    """A-priori bound (rad) on the range of the spring extension x over a run of length T.

    k x = F(v) + f + I dv/dt: at a stick k x - f < F0, at a release k x = F0 + f; during a slip the
    inertial overshoot keeps k x above about F0 - 2 (F0 - F_min) >= -F0. So the range of k x is
    below 3 F0 + 2 gamma max(V, v0, v_peak) plus the range of f: 16 sigma_f (a > 0; 8 sigma either
    side) or 10 sqrt(D V T) (a = 0: Brownian in theta over the angle V T).
    """
    k, F0, g = vals["k"], vals["F0"], vals["gamma"]
    noise = (
        16 * sigma_f(vals["D"], vals["a"])
        if vals["a"] > 0
        else 10 * math.sqrt(vals["D"] * vals["V"] * T)
    )
    return (3 * F0 + 2 * g * max(vals["V"], vals["v0"], v_peak) + noise) / k


def run_length(scene, n_base: float, n_x: float) -> float:
    """Simulated time: >= n_base base steps, and X/(V T) <= 1/n_x for the a-priori bound X
    (the peak velocity taken as V; for a = 0 solved for T with the sqrt(D V T) term)."""
    V = scene.drives[0]
    vals = scene.values(V)
    dt = E.automatic_dt(scene, V)
    T = n_base * dt
    if vals["a"] > 0:
        T = max(T, n_x * extension_bound(vals, 0.0, V) / V)
    else:  # the bounded part only: the Brownian part 10 sqrt(D V T)/k of X is not made small
        T = max(T, n_x * extension_bound(vals, 0.0, V) / V)
    return T


def h_floor(vals, dt: float, v_peak: float) -> float:
    """The smallest step the design admits (see kernels.step_size and effects.C_*)."""
    h = dt
    if vals["v0"] > 0:  # weakening branch: |dF/dv| <= gamma (at v = 0)
        h = min(h, E.C_INSTABILITY * vals["I"] / vals["gamma"])
    if vals["a"] > 0 and v_peak > 0:
        h = min(h, E.C_THETA / (vals["a"] * v_peak))
    if vals["D"] > 0:
        h = min(h, E.NOISE_FLOOR * dt)
    return h


def _mc_record(done, T, burn, prob, cpu, wall, s0, state, stats, accs) -> dict:
    """The record of one :func:`run_mc` trajectory: its state change, counters and probe."""
    pr = accs[1]
    times, below, above, moving = VelocityHistogram.times(accs[0])
    Tm = state[0] - s0[0]
    th = state[4] - s0[4]
    dx = state[2] - s0[2]
    return {
        "finished": bool(done),
        "T": float(T),
        "T_reached": float(Tm),
        "burn_in": burn,
        "dt": prob.dt,
        "cpu": cpu,
        "wall": wall,
        "state0": s0.tolist(),
        "state": state.tolist(),
        "mean_v": th / Tm if Tm > 0 else math.nan,
        "dx": float(dx),
        "stuck_fraction": (state[5] - s0[5]) / Tm if Tm > 0 else math.nan,
        "moving_steps": int(stats[0]),
        "sticks": int(stats[1]),
        "located_stops": int(stats[2]),
        "rest_steps": int(stats[3]),
        "hist_sum": float(times.sum() + below + above),
        "moving_time": float(moving),
        "hist_min": float(times.min()) if len(times) else 0.0,
        "min_h": float(pr[_MIN_H]),
        "min_h_any": float(pr[_MIN_H_ANY]),
        "min_v": float(pr[_MIN_V]),
        "neg_v": int(pr[_NEG_V]),
        "nonfinite": int(pr[_NONFINITE]),
        "x_min": float(pr[_X_MIN]),
        "x_max": float(pr[_X_MAX]),
        "v_peak": float(pr[_V_MAX]),
        "max_slip_steps": int(pr[_MAX_SLIP_STEPS]),
        "slips": int(pr[_SLIPS]),
        "probe_sticks": int(pr[_STICKS]),
        "max_stick": float(pr[_MAX_STICK]),
        "min_stick": float(pr[_STICK_MIN_DUR]),
    }


def run_mc(scene, cpu_budget: float, seed: int = 11, burn_fraction: float = 0.02) -> dict:
    """One trajectory of the inertial kernel with the probe; stops early past ``cpu_budget``
    CPU seconds of this thread (the run is then reported unfinished)."""
    V = scene.drives[0]
    prob = Problem.from_scene(scene, V)
    hist = prob.observers()[0]
    probe = StabilityProbe()
    observers = [hist, probe]
    kernel = make_kernel(scene, observers)
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    orng = np.random.default_rng(0)
    state = prob.initial_state(rng)
    stats = np.zeros(4, dtype=np.int64)
    T = prob.per_trajectory
    burn = burn_fraction * T
    # compile outside the timing: a zero-length call
    kernel(
        state.copy(),
        state[0],
        prob.p,
        np.random.default_rng(0),
        orng,
        (hist.allocate(), probe.allocate()),
        np.zeros(4, dtype=np.int64),
        1,
    )
    c0 = time.thread_time()
    w0 = time.perf_counter()

    def drive(accs, t_end):
        budget = 1 << 14
        while True:
            s0 = time.thread_time()
            status = kernel(state, t_end, prob.p, rng, orng, accs, stats, budget)
            el = time.thread_time() - s0
            if status == 0:
                return True
            if status == 2:
                budget = int(min(max(budget * 0.25 / max(el, 1e-6), 1024), 1 << 30))
            if time.thread_time() - c0 > cpu_budget:
                return False

    scratch = (hist.allocate(), probe.allocate())
    scratch[1][_T_END] = burn
    done = drive(scratch, burn)
    stats[:] = 0
    s0 = state.copy()
    accs = (hist.allocate(), probe.allocate())
    accs[1][_T_END] = burn + T
    probe.start(accs[1], state)
    if done:
        done = drive(accs, burn + T)
    cpu = time.thread_time() - c0
    wall = time.perf_counter() - w0
    return _mc_record(done, T, burn, prob, cpu, wall, s0, state, stats, accs)


def _judge_sums(V, vals, r: dict, T: float, fails: list, d: dict) -> None:
    """The running-sum identities, extension bound and histogram total of one MC run."""
    mean_v, dx = r["mean_v"], r["dx"]
    ident = abs(mean_v - (V - dx / T))
    # t, theta, x and the stuck time are running sums over the run's n events: recursive
    # summation is exact to (n - 1) eps of the summed magnitudes, so the identities hold to
    # max(1e-9, 2 n eps) relative (1e-9 covered <= 4.5e6 events; the full matrix's V = 1e-5
    # row has ~1.4e8 steps and broke the identity by 1.9e-9 of V)
    rel_sum = max(1e-9, 2.0 * (r["moving_steps"] + r["sticks"] + 1) * np.finfo(float).eps)
    d["summation_tol"] = rel_sum
    ident_tol = rel_sum * (V + abs(dx) / T) + 1e-15 * (abs(r["state"][4]) + abs(r["state"][2])) / T
    d["identity_defect"] = ident
    if not ident <= ident_tol:
        fails.append(f"<v> = V - dx/T broken by {ident:.3g} (tol {ident_tol:.3g})")
    x_range = r["x_max"] - r["x_min"]
    X = extension_bound(vals, T, max(r["v_peak"], 0.0))
    d["x_range"], d["x_bound"] = x_range, X
    rel = abs(mean_v / V - 1.0)
    d["mean_v_rel_err"] = rel
    d["mean_v_tol"] = x_range / (V * T)
    if not rel <= x_range / (V * T) * (1 + 1e-9) + 1e-12:
        fails.append(
            f"|<v>/V - 1| = {rel:.3g} > measured extension range/(V T) = {x_range / (V * T):.3g}"
        )
    if not x_range <= X:
        fails.append(f"extension range {x_range:.3g} rad above the bound {X:.3g}")
    if r["finished"] and not rel <= X / (V * T):
        fails.append(f"|<v>/V - 1| = {rel:.3g} above X/(V T) = {X / (V * T):.3g}")
    sf = r["stuck_fraction"]
    if not (-1e-12 <= sf <= 1 + 1e-12):
        fails.append(f"stuck fraction {sf} outside [0, 1]")
    moving = r["moving_time"]
    if (
        not math.isclose(r["hist_sum"], moving, rel_tol=rel_sum, abs_tol=1e-12 * T)
        or r["hist_min"] < 0
    ):
        fails.append(f"velocity histogram holds {r['hist_sum']:.6g} s of {moving:.6g} s moving")
    if not math.isclose(moving + (r["state"][5] - r["state0"][5]), T, rel_tol=rel_sum):
        fails.append(
            f"moving + stuck time = {moving + (r['state'][5] - r['state0'][5]):.12g} "
            f"!= T = {T:.12g} (rel tol {rel_sum:.2g})"
        )


def _judge_steps(V, vals, r: dict, moving: float, fails: list, d: dict) -> None:
    """The step-collapse and stick-counting invariants of one MC run."""
    # step collapse
    hf = h_floor(vals, r["dt"], max(r["v_peak"], V))
    d["h_floor"] = hf
    d["steps_per_moving_second_x_dt"] = r["moving_steps"] * r["dt"] / moving if moving > 0 else 0.0
    d["steps_bound_x_dt"] = r["dt"] / hf
    if r["min_h"] < hf * (1 - 1e-9):
        fails.append(f"step collapse: smallest full step {r['min_h']:.3g} s < floor {hf:.3g} s")
    n_allowed = moving / hf + r["located_stops"] + 2 * r["sticks"] + 10
    if r["moving_steps"] > n_allowed:
        fails.append(
            f"{r['moving_steps']} moving steps > moving time/h_floor + stops = {n_allowed:.3g}"
        )
    # stepping through sticks: every slip ends at a located stop (v = 0 inside a step), where
    # the stick rule either sticks (one event to the release) or, if k x - f >= F0 with the
    # force updated over the step, lets the plate move on (a zero-length stop); a stick never
    # costs steps (rest steps: steps at v = 0 that could not move)
    d["zero_length_stops"] = r["located_stops"] - r["sticks"]
    if abs(r["slips"] - r["located_stops"]) > 1:
        fails.append(f"slips {r['slips']} != located stops {r['located_stops']}")
    if r["rest_steps"] > 0.01 * r["sticks"] + 2:
        fails.append(f"{r['rest_steps']} rest steps for {r['sticks']} sticks")
    if r["probe_sticks"] != r["sticks"]:
        fails.append("stick counters disagree")
    if r["sticks"] > r["located_stops"] + 1:
        fails.append(f"{r['sticks']} sticks but {r['located_stops']} located stops")


def judge_mc(scene, r: dict) -> tuple[list[str], dict]:
    """The invariants of one MC run: a list of failures (empty = pass) and derived numbers."""
    V = scene.drives[0]
    vals = scene.values(V)
    fails = []
    d: dict = {}
    if not r["finished"]:
        fails.append(
            f"did not finish: {r['T_reached']:.3g} of {r['T']:.3g} s in "
            f"{r['cpu']:.1f} CPU s ({r['moving_steps']} moving steps)"
        )
    if not all(math.isfinite(x) for x in r["state"]) or r["nonfinite"]:
        fails.append(f"non-finite state/steps ({r['nonfinite']} steps)")
    if r["neg_v"] or r["state"][1] < 0 or r["min_v"] < 0:
        fails.append(f"v < 0 ({r['neg_v']} steps, min {r['min_v']:.3g})")
    T = r["T_reached"]
    if not T > 0:
        fails.append("no simulated time")
        return fails, d
    _judge_sums(V, vals, r, T, fails, d)
    _judge_steps(V, vals, r, r["moving_time"], fails, d)
    return fails, d


# ---------------------------------------------------------------------------------------------
# the Fokker-Planck solve of one row, in a child process with a timeout
# ---------------------------------------------------------------------------------------------


def _fp_child(over, fp, conn):
    try:
        scene = make_scene(over, fp=fp)
        t0, c0 = time.perf_counter(), time.process_time()
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            sol = solve_stationary(scene)
        st = sol.stats
        conn.send(
            {
                "status": "solved",
                "wall": time.perf_counter() - t0,
                "cpu": time.process_time() - c0,
                "stuck_fraction": float(sol.stuck_fraction),
                "mean_v_over_V": float(sol.mean_velocity / scene.drives[0]),
                "mass_error": float(st["mass_error"]),
                "residual": float(st["residual"]),
                "min_density": float(st["min_density"]),
                "unknowns": int(st["unknowns"]),
                "grid": {k: int(v) for k, v in st["grid"].items()},
                "dimension": st["dimension"],
                "boundary_mass": {k: float(v) for k, v in st["boundary_mass"].items()},
                "warnings": [str(x.message) for x in w],
                "resolution_warnings": sum(issubclass(x.category, ResolutionWarning) for x in w),
                "method": st["method"],
                "krylov_failure": st.get("krylov_failure"),
                "form": st.get("form_answered"),
                "form_reason": st.get("form_reason"),
                "negative_mass": float(st.get("negative_mass", 0.0)),
                "joint_density_min_relative": st.get("joint_density_min_relative"),
                "hermite_negative_mass": (st.get("hermite_attempt") or {}).get("negative_mass"),
                "hermite_cpu": (st.get("hermite_attempt") or {}).get("cpu_time"),
            }
        )
    except ResolutionError as exc:
        conn.send({"status": "resolution_error", "message": str(exc)})
    except BaseException as exc:  # noqa: BLE001 - any crash is a finding
        conn.send(
            {
                "status": "crash",
                "message": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc()[-3000:],
            }
        )
    finally:
        conn.close()


def start_fp(over: dict, fp: dict | None):
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_fp_child, args=(over, fp or {}, child), daemon=True)
    proc.start()
    child.close()
    return proc, parent, time.perf_counter()


#: CPU budget (s) of a row's Fokker-Planck solve, quick / full: its cost is bounded in CPU
#: seconds, which a loaded machine does not change (the wall time of the quick rows measured
#: up to 10x their CPU time with the machine shared)
FP_CPU_BUDGET = (30.0, 150.0)
#: a child without an answer after this many times its CPU budget in wall time is hung
FP_WALL_GUARD = 10.0


def finish_fp(handle, cpu_budget: float) -> dict:
    proc, conn, t0 = handle
    guard = FP_WALL_GUARD * cpu_budget
    left = max(guard - (time.perf_counter() - t0), 0.0)
    if conn.poll(left):
        try:
            out = conn.recv()
        except EOFError:
            out = {"status": "crash", "message": f"child died (exit code {proc.exitcode})"}
        if out.get("status") == "solved" and not out["cpu"] <= cpu_budget:
            out = {
                **out,
                "status": "over budget",
                "message": f"{out['cpu']:.1f} CPU s, budget {cpu_budget:g} s",
            }
    else:
        out = {
            "status": "timeout",
            "message": f"no answer within {guard:g} s of wall time "
            f"({FP_WALL_GUARD:g} x the CPU budget {cpu_budget:g} s): hung",
        }
    if proc.is_alive():
        proc.terminate()
    proc.join(5)
    out["elapsed"] = time.perf_counter() - t0
    return out


#: Largest |<v>/V - 1| of a Fokker-Planck row without a resolution warning: the quick grid's
#: rows without warnings measured <= 3.1 % (v0 = 1; the others <= 0.2 %).
FP_MEAN_V_TOL = 0.05


def judge_fp(fp: dict) -> list[str]:
    if fp["status"] == "resolution_error":
        return [] if len(fp.get("message", "")) > 20 else ["ResolutionError without a message"]
    if fp["status"] != "solved":
        return [f"FP {fp['status']}: {fp.get('message', '')}"]
    fails = []
    if fp.get("form") == "hermite":
        # the truncated Hermite expansion is not non-negative by construction: its negative
        # mode-0 mass is what the solver bounds (the automatic form falls back on (v, x, u) above it)
        if not fp["negative_mass"] <= NEGATIVE_MASS_TOL:
            fails.append(
                f"FP (Hermite) negative mass {fp['negative_mass']:.3g} > {NEGATIVE_MASS_TOL:g}"
            )
    elif not fp["min_density"] >= -1e-10:
        fails.append(f"FP negative density {fp['min_density']:.3g}")
    if not fp["mass_error"] <= 1e-9:
        fails.append(f"FP mass error {fp['mass_error']:.3g}")
    if not fp["residual"] <= 1e-8:
        fails.append(f"FP residual {fp['residual']:.3g}")
    if not (0.0 <= fp["stuck_fraction"] <= 1.0) or not math.isfinite(fp["mean_v_over_V"]):
        fails.append(f"FP stuck fraction {fp['stuck_fraction']} / <v>/V {fp['mean_v_over_V']}")
    # <v> = V holds for the exact stationary density, so a larger defect must come with the
    # solver's own message that its grid does not resolve the scene and what to raise or
    # widen: any ResolutionWarning (f smeared, drift held back at an edge, or mass at an edge)
    told = fp.get("resolution_warnings", 0) > 0
    if abs(fp["mean_v_over_V"] - 1.0) > FP_MEAN_V_TOL and not told:
        fails.append(
            f"FP <v>/V = {fp['mean_v_over_V']:.4g} off by more than {FP_MEAN_V_TOL:g} "
            "without a resolution warning"
        )
    return fails


# ---------------------------------------------------------------------------------------------
# the check
# ---------------------------------------------------------------------------------------------


#: MC CPU budget of a quick row (s).  The slowest quick row (gamma = 1e-3, V = 1e-5: 2.6e7
#: legitimate steps at ~320 ns with the probe) takes 8.6 s of it.
MC_CPU_BUDGET_QUICK = 12.0
#: Full rows simulate FULL_LENGTH_FACTOR x the quick rows' time (both terms of run_length
#: scale by it), so their budget scales by it too: the cost per simulated second is what is
#: bounded, not the total (the same row in full mode needs ~2.6e8 steps, ~85 s).
FULL_LENGTH_FACTOR = 10.0


def quick_fp_grid(scene) -> dict:
    """The coarse grid of a quick row's Fokker-Planck solve, in the keys of the scene's form:
    24 v cells, and 48 u cells (``nu``: the 2-D form and the Hermite blocks, the automatic
    form of the full model, whose (v, x, u) fallback keeps nv 24 on its own automatic x and u
    cells) or, in the (v, x, u) form, 48 x cells (``nx``)."""
    from stickslip.fokker_planck.discretisation import choose_dimension, full_model_form

    dim = choose_dimension(scene)
    if dim == 2 or (dim == 3 and full_model_form(scene) == "hermite"):
        return {"nv": 24, "nu": 48}
    return {"nv": 24, "nx": 48}


def run_row(over: dict, quick: bool) -> dict:
    scale = 1.0 if quick else FULL_LENGTH_FACTOR
    n_base, n_x = 2e5 * scale, 10.0 * scale
    cpu_budget = MC_CPU_BUDGET_QUICK * scale
    fp_grid = quick_fp_grid(make_scene(over)) if quick else {}
    fp_budget = FP_CPU_BUDGET[0] if quick else FP_CPU_BUDGET[1]
    handle = start_fp(over, fp_grid)  # runs on the other core while the MC runs here
    scene0 = make_scene(over)
    T = run_length(scene0, n_base, n_x)
    scene = make_scene(over, duration=T)
    try:
        mc = run_mc(scene, cpu_budget)
        fails, derived = judge_mc(scene, mc)
    except Exception as exc:  # noqa: BLE001
        mc, derived = {"error": f"{type(exc).__name__}: {exc}"}, {}
        fails = [f"MC raised {type(exc).__name__}: {exc}"]
    fp = finish_fp(handle, fp_budget)
    fp_fails = judge_fp(fp)
    return {
        "overrides": over,
        "mc": mc,
        "derived": derived,
        "fp": fp,
        "mc_failures": fails,
        "fp_failures": fp_fails,
    }


def matrix_entry(name: str, row: dict) -> dict:
    mc, fp, d = row["mc"], row["fp"], row["derived"]
    V = make_scene(row["overrides"]).drives[0]
    return {
        "name": name,
        "overrides": row["overrides"],
        "mc_wall_time": mc.get("wall"),
        "mc_cpu_time": mc.get("cpu"),
        "simulated_time": mc.get("T_reached"),
        "finished": mc.get("finished"),
        "dt": mc.get("dt"),
        "moving_steps": mc.get("moving_steps"),
        "sticks": mc.get("sticks"),
        "slips": mc.get("slips"),
        "located_stops": mc.get("located_stops"),
        "zero_length_stops": d.get("zero_length_stops"),
        "rest_steps": mc.get("rest_steps"),
        "max_steps_in_one_slip": mc.get("max_slip_steps"),
        "steps_per_moving_second_x_dt": d.get("steps_per_moving_second_x_dt"),
        "steps_bound_x_dt": d.get("steps_bound_x_dt"),
        "min_step_over_dt": (mc["min_h"] / mc["dt"]) if "min_h" in mc else None,
        "mean_v_over_V": (mc["mean_v"] / V) if "mean_v" in mc else None,
        "mean_v_tol": d.get("mean_v_tol"),
        "x_range": d.get("x_range"),
        "x_bound": d.get("x_bound"),
        "stuck_fraction": mc.get("stuck_fraction"),
        "v_peak": mc.get("v_peak"),
        "max_stick_s": mc.get("max_stick"),
        "fp_status": fp["status"],
        "fp_message": fp.get("message"),
        "fp_mass_error": fp.get("mass_error"),
        "fp_min_density": fp.get("min_density"),
        "fp_residual": fp.get("residual"),
        "fp_stuck_fraction": fp.get("stuck_fraction"),
        "fp_cpu_time": fp.get("cpu"),
        "fp_mean_v_over_V": fp.get("mean_v_over_V"),
        "fp_wall_time": fp.get("wall"),
        "fp_grid": fp.get("grid"),
        "fp_warnings": fp.get("warnings"),
        "fp_method": fp.get("method"),
        "fp_krylov_failure": fp.get("krylov_failure"),
        "fp_form": fp.get("form"),
        "fp_form_reason": fp.get("form_reason"),
        "fp_negative_mass": fp.get("negative_mass"),
        "fp_joint_density_min_relative": fp.get("joint_density_min_relative"),
        "fp_hermite_negative_mass": fp.get("hermite_negative_mass"),
        "fp_hermite_cpu_time": fp.get("hermite_cpu"),
        "mc_failures": row["mc_failures"],
        "fp_failures": row["fp_failures"],
    }


@check
def stability_matrix(size):
    results, matrix = [], []
    for over in matrix_rows(size.quick):
        name = row_name(over)
        t0 = time.perf_counter()
        row = run_row(over, size.quick)
        wall = time.perf_counter() - t0
        entry = matrix_entry(name, row)
        matrix.append(entry)
        fails = row["mc_failures"] + row["fp_failures"]
        results.append(
            CheckResult(
                name=name,
                passed=not fails,
                measured=entry["mean_v_over_V"],
                reference=1.0,
                tolerance=entry["mean_v_tol"],
                what=(
                    f"couette-2006 with {over or 'no change'}: MC finite, v >= 0, <v> = V - dx/T, "
                    "|<v>/V - 1| within the measured extension range/(V T) and the a-priori bound, "
                    "stuck fraction in [0, 1], no step collapse, one event per stick, bounded CPU; "
                    "FP positive, mass-conserving, small residual, or a ResolutionError"
                ),
                reason=(
                    "<v> = V - dx/T is exact, so the tolerance on <v>/V is the measured range of "
                    "the spring extension over V T; step floor from the design's local limits; "
                    f"FP: {entry['fp_status']}"
                    + (f" ({entry['fp_message']})" if entry["fp_message"] else "")
                    + ("; failures: " + "; ".join(fails) if fails else "")
                ),
                wall_time=wall,
                details=entry,
            )
        )
    return results, {"stability_matrix": matrix}


if (
    __name__ == "__main__"
):  # probe: python -m validation.checks.stability [quick|full] [row names...]
    import sys

    quick = len(sys.argv) < 2 or sys.argv[1] != "full"
    want = sys.argv[2:]
    for over in matrix_rows(quick):
        name = row_name(over)
        if want and name not in want:
            continue
        t0 = time.perf_counter()
        row = run_row(over, quick)
        e = matrix_entry(name, row)
        e = {
            k: (math.nan if v is None and k not in ('fp_message', 'fp_krylov_failure') else v)
            for k, v in e.items()
        }
        print(
            f"{name:36s} {time.perf_counter() - t0:6.1f}s T={e['simulated_time']:.3g} "
            f"cpu={e['mc_cpu_time']:.2f} steps={e['moving_steps']} sticks={e['sticks']} "
            f"slips={e['slips']} zero={e['zero_length_stops']} rest={e['rest_steps']} maxslip={e['max_steps_in_one_slip']} "
            f"r={e['steps_per_moving_second_x_dt']:.3g}/{e['steps_bound_x_dt']:.3g} "
            f"hmin/dt={e['min_step_over_dt']:.3g} v/V={e['mean_v_over_V']:.6f}"
            f"±{e['mean_v_tol']:.2g} sf={e['stuck_fraction']:.3f} | FP {e['fp_status']} "
            f"sf={e['fp_stuck_fraction']} v/V={e['fp_mean_v_over_V']} "
            f"{(e['fp_message'] or '')[:150]} {e['fp_wall_time']} {e['fp_method']} "
            f"form={e['fp_form']} neg={e['fp_negative_mass']} "
            f"jrel={e['fp_joint_density_min_relative']} herm_neg={e['fp_hermite_negative_mass']} "
            f"herm_cpu={e['fp_hermite_cpu_time']} fp_cpu={e['fp_cpu_time']} "
            f"{'krylov failed ' if e['fp_krylov_failure'] else ''}"
            f"warnings={len(w) if isinstance(w := e['fp_warnings'], list) else 0}",
            flush=True,
        )
        for f in e["mc_failures"] + e["fp_failures"]:
            print("    FAIL", f, flush=True)

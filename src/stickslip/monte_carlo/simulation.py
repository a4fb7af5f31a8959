"""The Monte-Carlo solve function: scene -> problem -> kernel -> result.

:func:`simulate` runs every drive V of a scene. For each, ``trajectories`` independent
trajectories share the simulated ``duration``; each has its own random streams, spawned from
``SeedSequence(seed, spawn_key=(index of V,))``: one for the dynamics and one for the
observation (sensor noise, bridge samples), so observing does not change the dynamics.
Trajectories run in parallel threads (the kernels release the GIL) and are combined in index
order, so the numbers do not depend on the number of threads.
"""

from __future__ import annotations

import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .effects import automatic_dt, effects_of, parameter_vector
from .kernels import dummy_accumulators, make_kernel
from .observers import (
    ForceSampler,
    FrictionCurve,
    SensorObserver,
    SlipRecorder,
    VelocityHistogram,
    log_edges,
)
from ..inputs import drive_arguments, simulate_arguments
from ..interrupt import STOP
from ..results import (
    SLIP_MERGE_TIME,
    SLIP_MIN_SIZE,
    DriveResult,
    SimulationResult,
    slip_statistics,
)
from ..scene import Scene


@dataclass(frozen=True)
class Problem:
    """One drive of a scene, resolved to numbers: what the kernel runs.

    Attributes
    ----------
    scene : Scene
    V : float
        Drive velocity, rad/s.
    dt : float
        Base time step, s.
    per_trajectory : float
        Measured simulated time per trajectory, s.
    burn_in : float
        Discarded simulated time at the start of each trajectory, s.
    slip_threshold : float
        Velocity above which the plate is in a slip, rad/s.
    slip_merge_time, slip_min_size : float
        The slip definition's merge time (s) and minimum size (rad), see
        :func:`stickslip.results.slip_statistics`.
    p : ndarray
        The parameter vector of :mod:`stickslip.monte_carlo.effects`.
    """

    scene: Scene
    V: float
    index: int
    dt: float
    per_trajectory: float
    burn_in: float
    slip_threshold: float
    slip_merge_time: float
    slip_min_size: float
    p: np.ndarray = field(repr=False)

    @classmethod
    def from_scene(cls, scene: Scene, V: float, index: int = 0) -> "Problem":
        run = scene.run
        dt = run["dt"] if run["dt"] is not None else automatic_dt(scene, V)
        per = run["duration"] / run["trajectories"]
        burn = run["burn_in"] if run["burn_in"] is not None else 0.02 * per
        thr = run["slip_threshold"]
        if thr is None:
            # overdamped: v touches 0 on a fractal set, so slips are excursions above a small
            # threshold; 1e-4 of the velocity scale v* = D/(2 k gamma) keeps the power-law
            # range of P(T) and P(S) clean (the exact transition resolves it at any step)
            vals = scene.values(V)
            thr = 0.0 if scene.inertial else 1e-4 * vals["D"] / (2 * vals["k"] * vals["gamma"])
        # inertial scenes: threshold 0 counts every re-stick of a noisy start from rest,
        # whose number grows as dt shrinks; merged and cut at the sensor's resolution
        merge, smin = run["slip_merge_time"], run["slip_min_size"]
        if merge is None:
            merge = SLIP_MERGE_TIME if scene.inertial else 0.0
        if smin is None:
            smin = SLIP_MIN_SIZE if scene.inertial else 0.0
        return cls(
            scene,
            float(V),
            index,
            float(dt),
            per,
            burn,
            float(thr),
            float(merge),
            float(smin),
            parameter_vector(scene, V, dt),
        )

    def observers(self) -> list:
        """The observers the scene asks for, in a fixed order."""
        s, run = self.scene, self.scene.run
        edges = log_edges(run["v_min"], run["v_max"], run["bins_per_decade"])
        obs = []
        if s.observes("velocity_pdf"):
            obs.append(
                VelocityHistogram(
                    edges,
                    run["bins_per_decade"],
                    point=not s.inertial,
                    friction=effects_of(s)["friction"],
                )
            )
        if s.observes("slips"):
            obs.append(SlipRecorder(self.slip_threshold))
        if s.observes("friction_curve"):
            obs.append(FrictionCurve(edges, run["bins_per_decade"]))
        if s.observes("spectrum"):
            a = s.confinement
            dtheta = run["spectrum_dtheta"] or (0.05 / a if a > 0 else 1e-3)
            obs.append(ForceSampler(dtheta, run["spectrum_points"], confined=a > 0))
        if s.sensor is not None:
            sn = s.sensor
            obs.append(SensorObserver.from_settings(sn))
        return obs

    def initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """Start: at release (inertial) or at v = V (overdamped), F_f from its stationary law.

        ``[t, v, x, f, theta, stuck_time, t_release]`` (see :mod:`stickslip.monte_carlo.kernels`)."""
        v = self.scene.values(self.V)
        f = 0.0
        if v["D"] > 0 and v["a"] > 0:
            f = rng.normal(0.0, math.sqrt(v["D"] / (2 * v["a"])))
        if self.scene.inertial:
            return np.array([0.0, 0.0, (v["F0"] + f) / v["k"], f, 0.0, 0.0, 0.0])
        return np.array(
            [0.0, self.V, (v["F0"] + f + v["gamma"] * self.V) / v["k"], f, 0.0, 0.0, 0.0]
        )


@dataclass
class Trajectory:
    """Everything one trajectory produced."""

    accs: list
    records: dict
    state0: np.ndarray
    state: np.ndarray
    stats: np.ndarray
    cpu_time: float  # CPU seconds of the thread that ran it


#: Target wall time of one kernel call (s): how often progress is shown and a cancel is seen.
CALL_SECONDS = 0.25


def _drive(
    kernel, state, t_end, problem, rng, orng, accs, stats, observers, records, progress, cancel
):
    """Call the kernel until ``t_end``; flush full buffers; budget events per call by wall time.

    The event budget only decides when the kernel returns (it never cuts a step), so the
    trajectory does not depend on it.
    """
    budget = 4096
    while True:
        t_before = state[0]
        start = time.perf_counter()
        status = kernel(state, t_end, problem.p, rng, orng, accs, stats, budget)
        elapsed = time.perf_counter() - start
        if status == 1 and records is not None:
            for o, acc in zip(observers, accs):
                rec = o.flush(acc)
                if rec is not None and len(rec):
                    records[o.name].append(rec)
        elif status == 1:
            for o, acc in zip(observers, accs):
                o.flush(acc)
        if status == 2:
            budget = int(min(max(budget * CALL_SECONDS / max(elapsed, 1e-6), 1024), 1 << 40))
        if progress is not None and records is not None:
            progress.update(state[0] - t_before)
        if STOP.is_set() or (cancel is not None and cancel.is_set()):
            raise KeyboardInterrupt
        if status == 0:
            return


def run_trajectory(
    problem: Problem,
    observers: list,
    seed: np.random.SeedSequence,
    progress=None,
    cancel=None,
    kernel=None,
) -> Trajectory:
    """Burn in, then measure one trajectory; records are flushed whenever a buffer fills.

    ``kernel`` defaults to the scene's compiled kernel; any function with its calling convention
    (e.g. the baseline of :mod:`stickslip.monte_carlo.fixed_step`) runs with the same seeds and observers.
    """
    kernel = kernel or make_kernel(problem.scene, observers)
    dyn_seed, obs_seed = seed.spawn(2)
    rng, orng = np.random.default_rng(dyn_seed), np.random.default_rng(obs_seed)
    state = problem.initial_state(rng)
    stats = np.zeros(4, dtype=np.int64)
    start = time.thread_time()  # CPU time of this thread: not inflated by a loaded machine
    # burn-in: into scratch accumulators, records discarded
    scratch = tuple(o.allocate() for o in observers) or dummy_accumulators()
    _drive(
        kernel,
        state,
        problem.burn_in,
        problem,
        rng,
        orng,
        scratch,
        stats,
        observers,
        None,
        None,
        cancel,
    )
    del scratch
    stats[:] = 0
    state0 = state.copy()
    accs = tuple(o.allocate() for o in observers) or dummy_accumulators()
    for o, acc in zip(observers, accs):
        o.start(acc, state)
    records: dict = {o.name: [] for o in observers}
    _drive(
        kernel,
        state,
        state0[0] + problem.per_trajectory,
        problem,
        rng,
        orng,
        accs,
        stats,
        observers,
        records,
        progress,
        cancel,
    )
    for o, acc in zip(observers, accs):
        rec = o.flush(acc)
        if rec is not None and len(rec):
            records[o.name].append(rec)
    return Trajectory(list(accs), records, state0, state, stats, time.thread_time() - start)


def simulate(scene: Scene, threads: int | None = None, progress: bool = False) -> SimulationResult:
    """Run the Monte Carlo for every drive V of ``scene``.

    Parameters
    ----------
    scene : Scene, str or Path
        The scene, or a preset name (``"couette-2006"``) / TOML path loaded with
        :func:`~stickslip.load_scene`.
    threads : int, optional
        Worker threads, >= 1 (default: all cores). The result does not depend on it.
    progress : bool
        Show a progress bar on stderr (only for runs longer than a second).

    Returns
    -------
    SimulationResult

    Raises
    ------
    SceneError
        A bad argument (:class:`~stickslip.errors.InputTypeError` for one of the wrong kind).
    """
    scene, threads = simulate_arguments(scene, threads, progress)
    threads = threads or os.cpu_count() or 1
    bar = None
    if progress:
        from tqdm import tqdm

        total = scene.run["duration"] * len(scene.drives)
        bar = tqdm(
            total=total,
            disable=None,
            unit="sim s",
            delay=1.0,
            leave=False,
            dynamic_ncols=True,
            bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} simulated s [{elapsed}<{remaining}]",
        )
    runs = []
    try:
        for index, V in enumerate(scene.drives):
            runs.append(simulate_drive(scene, V, index, threads, bar))
    finally:
        if bar is not None:
            bar.close()
    return SimulationResult(scene, runs)


def compile_kernel(problem: Problem, observers: list, kernel=None) -> float:
    """Compile the kernel for this problem by a zero-length call; returns the seconds spent."""
    kernel = kernel or make_kernel(problem.scene, observers)
    start = time.perf_counter()
    state = problem.initial_state(np.random.default_rng(0))
    accs = tuple(o.allocate() for o in observers) or dummy_accumulators()
    rng = np.random.default_rng(0)
    kernel(state, state[0], problem.p, rng, rng, accs, np.zeros(4, dtype=np.int64), 1)
    return time.perf_counter() - start


def simulate_drive(
    scene: Scene, V: float, index: int = 0, threads: int | None = None, progress=None
) -> DriveResult:
    """Run all trajectories of one drive and combine them (see :func:`simulate`).

    ``V`` is one drive (rad/s, finite, > 0), ``index`` (>= 0) picks the drive's random
    streams; the other arguments are those of :func:`simulate`.
    """
    scene, V, index, threads = drive_arguments(scene, V, index, threads)
    problem = Problem.from_scene(scene, V, index)
    observers = problem.observers()
    compile_kernel(problem, observers)  # compile once, outside the timed threads
    seeds = np.random.SeedSequence(scene.run["seed"], spawn_key=(index,)).spawn(
        scene.run["trajectories"]
    )
    start = time.perf_counter()
    threads = threads or os.cpu_count() or 1
    if threads == 1:
        trajs = [run_trajectory(problem, observers, s, progress) for s in seeds]
    else:
        cancel = threading.Event()
        with ThreadPoolExecutor(max_workers=threads) as pool:
            futures = [
                pool.submit(run_trajectory, problem, observers, s, progress, cancel) for s in seeds
            ]
            try:
                trajs = [f.result() for f in futures]
            except BaseException:
                cancel.set()  # workers stop within one kernel call
                for f in futures:
                    f.cancel()
                raise
    wall = time.perf_counter() - start
    return combine(problem, observers, trajs, wall)


def _friction_curve(accs: list, edges: np.ndarray) -> dict:
    """The mean friction per velocity bin (N m) and the time in it (s), from the
    :class:`FrictionCurve` accumulators of all trajectories."""
    n = len(edges) - 1
    sums = np.sum([a[FrictionCurve.HEADER : FrictionCurve.HEADER + n] for a in accs], axis=0)
    weights = np.sum([a[FrictionCurve.HEADER + n :] for a in accs], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(weights > 0, sums / np.where(weights > 0, weights, 1.0), np.nan)
    return {"edges": edges, "mean_friction": mean, "time": weights}


def _sensor_result(o, problem: Problem, trajs: list[Trajectory], accs: list) -> dict:
    """The sensor's detected slips, trace and settings, from the :class:`SensorObserver`
    records and accumulators of all trajectories."""
    recs = [r for tr in trajs for r in tr.records[o.name]]
    records = np.concatenate(recs) if recs else np.zeros((0, 4))
    slips = slip_statistics(records, o.thr)
    del slips["micro_slips"], slips["excursions"]  # the detector defines its slips
    slips["definition"] = {
        "text": "detect_slips: runs of the measured velocity (finite difference over "
        "window samples) at or above low_threshold that reach threshold and "
        "last min_duration; size = rise of the window's moving mean of theta",
        "window": o.window,
        "threshold": o.thr,
        "low_threshold": o.low,
        "min_duration": o.min_duration,
    }
    slips["resolution"] = o.resolution()
    return {
        "slips": slips,
        "trace": o.trace(accs[0]),
        "record": problem.scene.sensor["record"],
        "trajectory_seconds": trajs[0].state[0] - trajs[0].state0[0],
        "trajectories": len(trajs),
        "rate": o.rate,
        "angle_noise": o.noise,
        "dropped": int(sum(a[8] for a in accs)),
    }


def combine(problem: Problem, observers: list, trajs: list[Trajectory], wall: float) -> DriveResult:
    """Merge trajectories, in index order, into one :class:`DriveResult`."""
    sim_time = sum(tr.state[0] - tr.state0[0] for tr in trajs)
    stuck = sum(tr.state[5] - tr.state0[5] for tr in trajs)
    angle = sum(tr.state[4] - tr.state0[4] for tr in trajs)
    stats = np.sum([tr.stats for tr in trajs], axis=0)
    run = problem.scene.run
    edges = log_edges(run["v_min"], run["v_max"], run["bins_per_decade"])
    result = DriveResult(
        V=problem.V,
        dt=problem.dt,
        simulated_time=sim_time,
        wall_time=wall,
        stuck_fraction=stuck / sim_time,
        mean_velocity=angle / sim_time,
        trajectories=len(trajs),
        counters={
            "moving_steps": int(stats[0]),
            "sticks": int(stats[1]),
            "located_stops": int(stats[2]),
            "rest_steps": int(stats[3]),
            "cpu_time": sum(tr.cpu_time for tr in trajs),
        },
    )
    for i, o in enumerate(observers):
        accs = [tr.accs[i] for tr in trajs]
        if isinstance(o, VelocityHistogram):
            times = np.sum([VelocityHistogram.times(a)[0] for a in accs], axis=0)
            below = sum(VelocityHistogram.times(a)[1] for a in accs)
            above = sum(VelocityHistogram.times(a)[2] for a in accs)
            result.velocity_pdf = {
                "edges": edges,
                "density": times / (np.diff(edges) * sim_time),
                "mass_below": below / sim_time,
                "mass_above": above / sim_time,
            }
        elif isinstance(o, SlipRecorder):
            per_traj = [
                np.concatenate(tr.records[o.name]) if tr.records[o.name] else np.zeros((0, 4))
                for tr in trajs
            ]
            result.slips = slip_statistics(
                per_traj, problem.slip_threshold, problem.slip_merge_time, problem.slip_min_size
            )
        elif isinstance(o, FrictionCurve):
            result.friction_curve = _friction_curve(accs, edges)
        elif isinstance(o, ForceSampler):
            samples = [a[ForceSampler.HEADER : ForceSampler.HEADER + int(a[2])] for a in accs]
            result.force_samples = {"dtheta": o.dtheta, "samples": samples}
        elif isinstance(o, SensorObserver):
            result.sensor = _sensor_result(o, problem, trajs, accs)
    return result

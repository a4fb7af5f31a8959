"""Simulated signals: the sensor model's traces from Monte-Carlo trajectories at given
parameters, with common random numbers (one ``SeedSequence`` for any parameter set), as the
fit's chunk records (:func:`simulate_records`) or as a measured signal
(:func:`synthetic_signal`)."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .design import FIT_PARAMETERS, MAX_CHUNK_SECONDS
from .signal import MeasuredSignal, read_signal
from .statistics import FitDesign, chunk_record

__all__ = ["simulate_records", "synthetic_signal"]


def _sensor_scene(
    scene,
    values: dict,
    sensor: dict,
    seconds: float,
    chunks: int,
    seed: int,
    burn_in: float | None = None,
):
    """The scene simulating ``chunks`` trajectories of ``seconds`` each (after ``burn_in`` s,
    default the scene's) at the parameters ``values``, every one recorded by the sensor with
    the measured signal's settings."""
    from ..scene import load_scene

    data = scene.to_dict()
    effects = list(data.get("effects", []))
    if "sensor" not in effects:
        effects.append("sensor")
    data["effects"] = effects
    data["observe"] = []
    over = {
        **{k: float(v) for k, v in values.items()},
        "duration": seconds * chunks,
        "trajectories": int(chunks),
        "seed": int(seed),
        "sensor.record": float(seconds),
    }
    if burn_in is not None:
        over["burn_in"] = float(burn_in)
    over.update({f"sensor.{k}": v for k, v in sensor.items() if v is not None})
    return load_scene(data, over)


def simulate_records(
    scene,
    V: float,
    values: dict,
    sensor: dict,
    seconds: float,
    chunks: int,
    seed: int,
    design: FitDesign | None,
    threads: int = 1,
    keep=None,
    burn_in: float | None = None,
):
    """Simulate ``chunks`` sensor signals of ``seconds`` each (trajectories of one
    ``SeedSequence(seed)``: the same random numbers for any ``values``) and return their
    :class:`ChunkRecord` (``design`` given) or, with ``keep``, pass each (t, theta, torque)
    trace to ``keep(index, trace)`` in index order."""
    from ..monte_carlo.kernels import make_kernel
    from ..monte_carlo.observers import SensorObserver
    from ..monte_carlo.simulation import Problem, compile_kernel, run_trajectory

    sc = _sensor_scene(scene, values, sensor, seconds, chunks, seed, burn_in)
    problem = Problem.from_scene(sc, V, 0)
    sn = sc.sensor
    observers = [SensorObserver.from_settings(sn)]
    kernel = make_kernel(sc, observers)
    compile_kernel(problem, observers, kernel)
    seeds = np.random.SeedSequence(int(seed)).spawn(int(chunks))

    def one(i):
        traj = run_trajectory(problem, observers, seeds[i], kernel=kernel)
        trace = observers[0].trace(traj.accs[0])
        if keep is not None:
            return trace
        return chunk_record(trace[:, 0], trace[:, 1], trace[:, 2], design)

    out = []
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        # in batches of ``threads`` chunks, so that at most that many traces are held at once
        for b0 in range(0, chunks, max(1, threads)):
            batch = range(b0, min(chunks, b0 + max(1, threads)))
            for i, res in zip(batch, pool.map(one, batch)):
                if keep is not None:
                    keep(i, res)
                else:
                    out.append(res)
    return None if keep is not None else out


def synthetic_signal(
    scene,
    V: float,
    seconds: float,
    seed: int,
    chunk: float = MAX_CHUNK_SECONDS,
    sensor: dict | None = None,
    threads: int = 1,
    path=None,
):
    """A measured signal the sensor model writes: independent stationary pieces of ``chunk``
    seconds joined end to end (t continued, theta shifted to continue), as a
    :class:`~stickslip.analysis.MeasuredSignal` with columns t, theta, torque.

    Each piece is a trajectory burnt in as ``stickslip run`` burns one in; the joins are where
    the detector's state restarts, which the fit's chunking also does.  With ``path`` (a new
    ``.npy`` file) the samples are written there piece by piece, (n, 3) columns t, theta,
    torque, and the signal returned is read back memory-mapped: a 1e5 s signal at 1 kHz is
    2.4 GB, held on disk rather than in memory.
    """
    n = max(1, int(math.ceil(seconds / chunk)))
    piece = seconds / n
    values = {k: scene.parameters[k] for k in FIT_PARAMETERS}
    sensor = {} if sensor is None else sensor
    rate = float(scene.sensor["rate"] if "rate" not in sensor else sensor["rate"])
    m = int(round(piece * rate))  # samples per piece (the sensor samples at t0 + i / rate)
    state = {"th_off": 0.0}
    out = None
    if path is not None:
        out = np.lib.format.open_memmap(path, mode="w+", dtype=float, shape=(n * m, 3))
    else:
        out = np.empty((n * m, 3))

    def keep(i, tr):
        tr = tr[:m]
        if len(tr) != m:
            raise RuntimeError(f"piece {i}: {len(tr)} samples, expected {m}")
        rows = out[i * m : (i + 1) * m]
        rows[:, 0] = (i * m + np.arange(m)) / rate
        rows[:, 1] = tr[:, 1] - tr[0, 1] + state["th_off"]
        rows[:, 2] = tr[:, 2]
        state["th_off"] = rows[-1, 1] + V / rate

    simulate_records(scene, V, values, sensor, piece, n, seed, None, threads, keep=keep)
    source = f"synthetic ({scene.name}, V = {V:g}, seed {seed})"
    if path is not None:
        out.flush()
        del out
        return read_signal(path)
    return MeasuredSignal.from_arrays(out[:, 0], out[:, 1], out[:, 2], source=source)

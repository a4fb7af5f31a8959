"""Result objects of the Monte Carlo and the ``summary.json`` schema.

Conventions
-----------
- ``velocity_pdf["density"]``: density per unit velocity (s/rad) as a fraction of *all* time, so
  ``sum(density * width) + stuck_fraction + mass_below + mass_above == 1``.
- Slip PDFs (``duration_pdf``, ``size_pdf``): densities normalised over all slips, on
  logarithmic bins.
- Force spectrum: the *two-sided* density S(q) = ∫ C(r) e^{-iqr} dr along the angle, whose
  Lorentzian is D/(a^2 + q^2) (the paper's Eq. 4 is the one-sided 2D/(a^2 + q^2)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scene import Scene

QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)
DURATION_EDGES = 10.0 ** np.arange(-5, 4.0001, 0.1)  # s
SIZE_EDGES = 10.0 ** np.arange(-10, 3.0001, 0.1)  # rad
SLIP_FIELDS = ("start", "duration", "size", "peak_velocity")


#: Columns of the sensor's sampled signal (``SensorObserver.trace``, ``sensor_V*.csv``): t (s),
#: measured theta (rad), measured spring torque k x (N m). The one list the writer, the summary
#: and the trace share (``observers.TRACE_COLUMNS`` is taken from its length).
SENSOR_COLUMNS = ("t", "theta", "torque")


def sensor_signal_name(V: float) -> str:
    """File name of the sensor's sampled signal for drive V (CSV, header :data:`SENSOR_COLUMNS`)."""
    return f"sensor_V{V:g}.csv"


def log_density(values: np.ndarray, edges: np.ndarray) -> dict:
    """Histogram density normalised over all values (including those outside the edges)."""
    counts, _ = np.histogram(values, bins=edges)
    n = max(len(values), 1)
    return {"edges": edges, "density": counts / (n * np.diff(edges)), "counts": counts}


#: Default slip definition of inertial scenes (threshold 0, where the re-sticks of a noisy start
#: from rest multiply as dt shrinks): rests shorter than this (s) inside a slip are merged, the
#: time resolution of couette-2006's sensor (100 samples at 1 kHz)
SLIP_MERGE_TIME = 0.1
#: ... and slips smaller than this (rad) are micro-slips: that sensor's size resolution
#: (0.01 rad/s over 0.1 s), ten times the experiment's angle error
SLIP_MIN_SIZE = 1e-3

SLIP_DEFINITION = (
    "a slip is a maximal interval with v > threshold, re-sticks shorter than "
    "merge_time (s) inside it merged (its duration spans them, its size sums "
    "the parts); slips smaller than min_size (rad) are counted as micro-slips"
)


def resolve_slips(
    records: np.ndarray, merge_time: float = 0.0, min_size: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Merge re-sticks shorter than ``merge_time`` and split off slips below ``min_size``.

    Parameters
    ----------
    records : ndarray, shape (n, 4)
        One trajectory's excursions above the threshold in time order: start (s), duration
        (s), size (rad), peak velocity (rad/s).
    merge_time : float
        Consecutive excursions separated by a rest shorter than this (s) are one slip, from
        the first start to the last end; sizes add, the peak is the largest.
    min_size : float
        Merged slips smaller than this (rad) are micro-slips.

    Returns
    -------
    slips, micro : ndarray, shape (m, 4)
        The slips (size >= ``min_size``) and the micro-slips, same columns.
    """
    records = np.asarray(records, dtype=float).reshape(-1, 4)
    if len(records) and merge_time > 0.0:
        start, end = records[:, 0], records[:, 0] + records[:, 1]
        new = np.r_[True, start[1:] - end[:-1] >= merge_time]
        first = np.flatnonzero(new)
        last = np.r_[first[1:], len(records)] - 1
        records = np.column_stack(
            [
                start[first],
                end[last] - start[first],
                np.add.reduceat(records[:, 2], first),
                np.maximum.reduceat(records[:, 3], first),
            ]
        )
    keep = records[:, 2] >= min_size
    return records[keep], records[~keep]


def slip_statistics(
    records, threshold: float, merge_time: float = 0.0, min_size: float = 0.0
) -> dict:
    """Count, PDFs and quantiles of slips under the definition :data:`SLIP_DEFINITION`.

    Parameters
    ----------
    records : ndarray (n, 4) or list of them
        Excursions above ``threshold`` (start s, duration s, size rad, peak velocity rad/s),
        one array per trajectory in time order (merging never crosses trajectories).
    threshold : float
        Velocity above which the plate moves, rad/s.
    merge_time, min_size : float
        The definition's parameters (s, rad); 0 and 0 count every excursion.

    Returns
    -------
    dict
        ``count``, ``records`` (the slips), ``duration_pdf``, ``size_pdf``, quantiles, means,
        ``definition`` (text and parameters), ``micro_slips`` (their count and records) and
        ``excursions`` (the number of intervals above the threshold before merging).
    """
    parts = [records] if isinstance(records, np.ndarray) else list(records)
    resolved = [resolve_slips(r, merge_time, min_size) for r in parts]
    slips = np.concatenate([s for s, _ in resolved]) if resolved else np.zeros((0, 4))
    micro = np.concatenate([m for _, m in resolved]) if resolved else np.zeros((0, 4))
    T, S = slips[:, 1], slips[:, 2]
    out = {
        "count": int(len(slips)),
        "threshold": float(threshold),
        "definition": {
            "text": SLIP_DEFINITION,
            "threshold": float(threshold),
            "merge_time": float(merge_time),
            "min_size": float(min_size),
        },
        "excursions": int(sum(len(np.reshape(r, (-1, 4))) for r in parts)),
        "micro_slips": {
            "count": int(len(micro)),
            "records": micro,
            "total_size": float(micro[:, 2].sum()),
        },
        "records": slips,
        "duration_pdf": log_density(T, DURATION_EDGES),
        "size_pdf": log_density(S, SIZE_EDGES),
    }
    if len(slips):
        out["duration_quantiles"] = {str(q): float(np.quantile(T, q)) for q in QUANTILES}
        out["size_quantiles"] = {str(q): float(np.quantile(S, q)) for q in QUANTILES}
        out["mean_duration"] = float(T.mean())
        out["mean_size"] = float(S.mean())
    else:
        out["duration_quantiles"] = {str(q): None for q in QUANTILES}
        out["size_quantiles"] = {str(q): None for q in QUANTILES}
    return out


def force_spectrum(samples: list[np.ndarray], dtheta: float, nperseg: int | None = None):
    """Two-sided spectral density of F_f along the angle, averaged over trajectories.

    Parameters
    ----------
    samples : list of ndarray
        F_f on a uniform angle grid (N m), one array per trajectory.
    dtheta : float
        Grid spacing, rad.

    Returns
    -------
    q : ndarray
        Angular wavenumber, 1/rad (q = 2 pi nu).
    S : ndarray
        Two-sided density (N^2 m^2 rad): Var F_f = ∫ S dq / 2 pi over all q. Welch's one-sided
        density per cycle equals 2 S(2 pi nu).
    n_segments : int
    """
    usable = [s for s in samples if len(s) >= 64]
    if not usable:
        return np.zeros(0), np.zeros(0), 0
    n = min(len(s) for s in usable)
    nperseg = nperseg or min(4096, n)
    dens = []
    for s in usable:
        nu, p = welch_density(s, 1.0 / dtheta, nperseg)
        dens.append(p)
    segments = sum((len(s) - nperseg // 2) // (nperseg // 2) for s in usable)
    return 2 * np.pi * nu, 0.5 * np.mean(dens, axis=0), segments


def welch_density(x: np.ndarray, fs: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.welch(x, fs, nperseg=nperseg, detrend="constant")`` in numpy alone.

    Periodic Hann window, half-overlapping segments, each less its mean, one-sided density
    (per unit of ``fs``'s frequency), averaged over the segments. Written here because
    importing ``scipy.signal`` costs about a second of CPU, a third of a ``stickslip run``.

    Parameters
    ----------
    x : ndarray
        Uniformly sampled signal (any unit u), at least ``nperseg`` long.
    fs : float
        Sampling frequency (per unit of the sampling variable: Hz for time, 1/rad for angle).
    nperseg : int
        Segment length.

    Returns
    -------
    f : ndarray
        Frequencies, in the unit of ``fs``.
    P : ndarray
        One-sided spectral density, u^2 per unit of ``fs``.
    """
    x = np.asarray(x, dtype=float)
    step = nperseg - nperseg // 2
    window = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(nperseg) / nperseg)  # periodic Hann
    segs = np.lib.stride_tricks.sliding_window_view(x, nperseg)[::step]
    spec = np.fft.rfft(window * (segs - segs.mean(axis=1, keepdims=True)), axis=1)
    p = (spec.real**2 + spec.imag**2).mean(axis=0) / (fs * np.sum(window**2))
    p[1 : -1 if nperseg % 2 == 0 else None] *= 2  # one-sided: all but 0 (and Nyquist) twice
    return np.fft.rfftfreq(nperseg, 1.0 / fs), p


@dataclass
class DriveResult:
    """The Monte-Carlo result for one drive V. Units SI (s, rad, N m).

    Attributes
    ----------
    V, dt, simulated_time, wall_time : float
        Drive (rad/s), base step (s), measured simulated time (s), wall-clock time (s).
    stuck_fraction : float
        Fraction of time at rest.
    mean_velocity : float
        Angle slipped over simulated time, rad/s (equals V in the stationary state).
    counters : dict
        Moving steps, stick events, located stops, rest steps, CPU time.
    velocity_pdf, slips, friction_curve, force_samples, sensor : dict or None
        Present when the scene observes them (see module docstring for conventions).
    """

    V: float
    dt: float
    simulated_time: float
    wall_time: float
    stuck_fraction: float
    mean_velocity: float
    trajectories: int
    counters: dict
    velocity_pdf: dict | None = None
    slips: dict | None = None
    friction_curve: dict | None = None
    force_samples: dict | None = None
    sensor: dict | None = None
    status: int = 0
    message: str = "completed"

    @property
    def ns_per_step(self) -> float:
        """CPU nanoseconds per moving step (all work of the kernel included)."""
        steps = max(self.counters["moving_steps"], 1)
        return 1e9 * self.counters["cpu_time"] / steps

    def force_spectrum(self):
        """(q, two-sided S(q), segments) of F_f along theta; see :func:`force_spectrum`."""
        if self.force_samples is None:
            raise ValueError("the scene does not observe 'spectrum'")
        return force_spectrum(self.force_samples["samples"], self.force_samples["dtheta"])

    def to_summary(self) -> dict:
        """This run as a JSON-ready dict (the ``runs`` entries of ``summary.json``)."""
        out = {
            "V": self.V,
            "dt": self.dt,
            "simulated_time": self.simulated_time,
            "wall_time": self.wall_time,
            "trajectories": self.trajectories,
            "stuck_fraction": self.stuck_fraction,
            "mean_velocity": self.mean_velocity,
            "status": self.status,
            "message": self.message,
            "counters": dict(self.counters, ns_per_step=self.ns_per_step),
        }
        if self.velocity_pdf is not None:
            vp = self.velocity_pdf
            out["velocity_pdf"] = {
                "edges": vp["edges"].tolist(),
                "density": vp["density"].tolist(),
                "mass_below": vp["mass_below"],
                "mass_above": vp["mass_above"],
                "convention": "density per unit v (s/rad) as a fraction of all time; "
                "sum(density*width) + stuck_fraction + mass outside edges = 1",
            }
        if self.slips is not None:
            out["slips"] = slips_summary(self.slips)
        if self.friction_curve is not None:
            fc = self.friction_curve
            out["friction_curve"] = {
                "edges": fc["edges"].tolist(),
                "mean_friction": [None if np.isnan(m) else float(m) for m in fc["mean_friction"]],
                "time": fc["time"].tolist(),
            }
        if self.force_samples is not None:
            q, S, nseg = self.force_spectrum()
            out["force_spectrum"] = {
                "q": q.tolist(),
                "density": S.tolist(),
                "segments": nseg,
                "convention": "two-sided along theta: D/(a^2+q^2); one-sided (paper Eq. 4) is twice",
                "variance": float(np.mean([np.var(s) for s in self.force_samples["samples"]])),
            }
        if self.sensor is not None:
            sn = self.sensor
            out["sensor"] = {
                "slips": slips_summary(sn["slips"]),
                "dropped_slips": sn["dropped"],
                "rate": sn["rate"],
                "angle_noise": sn["angle_noise"],
                "signal": dict(
                    {"file": sensor_signal_name(self.V), "columns": list(SENSOR_COLUMNS)},
                    **signal_extent(sn),
                ),
            }
        return out


def signal_extent(sensor: dict) -> dict:
    """What part of the sensor's signal ``sensor_V*.csv`` holds, and why (for ``summary.json``).

    ``sensor`` is :attr:`DriveResult.sensor`: its ``trace`` (the kept samples of the first
    trajectory), ``record`` (the scene's ``sensor.record``, s), ``trajectory_seconds`` (the
    first trajectory's measured time, s), ``trajectories`` and ``rate`` (Hz).

    Returns
    -------
    dict
        ``samples``; ``start`` and ``seconds`` (s: the simulated time of the first sample, the
        span written); ``trajectory_seconds``; ``complete`` (the whole first trajectory is
        written); ``limit``, a sentence saying what bounds the file (``sensor.record``, the
        trajectory's end) and how to keep more.
    """
    from .scene import MAX_SIGNAL_SAMPLES

    trace, rate = sensor["trace"], sensor["rate"]
    n = int(len(trace))
    total = sensor.get("trajectory_seconds")
    record = sensor.get("record")
    seconds = n / rate
    complete = total is not None and seconds >= total - 1.0 / rate
    of = f"trajectory 1 of {sensor.get('trajectories', 1)}"
    if total is not None:
        of += f" ({total:g} s measured)"
    if complete:
        limit = (
            f"the whole measured part of {of}: sensor.record = {record:g} s covers it; one "
            "signal of the whole run needs trajectories = 1"
        )
    else:
        limit = (
            f"the first {seconds:g} s of {of}: sensor.record = {record:g} s; a larger "
            f"sensor.record keeps more, up to the trajectory's end or "
            f"{MAX_SIGNAL_SAMPLES:.0e} samples"
        )
    return {
        "samples": n,
        "start": float(trace[0, 0]) if n else None,
        "seconds": seconds,
        "trajectory_seconds": total,
        "complete": bool(complete),
        "limit": limit,
        "note": "the first trajectory's measured signal (noise included), CSV with header "
        "t,theta,torque; stickslip.detection.detect_slips finds these slips in it",
    }


def slips_summary(s: dict) -> dict:
    """The JSON-ready part of :func:`slip_statistics`' result (no per-slip records)."""
    out = {
        "count": s["count"],
        "threshold": s["threshold"],
        "duration_pdf": {
            "edges": s["duration_pdf"]["edges"].tolist(),
            "density": s["duration_pdf"]["density"].tolist(),
        },
        "size_pdf": {
            "edges": s["size_pdf"]["edges"].tolist(),
            "density": s["size_pdf"]["density"].tolist(),
        },
        "duration_quantiles": s["duration_quantiles"],
        "size_quantiles": s["size_quantiles"],
    }
    for key in ("definition", "excursions", "resolution"):
        if key in s:
            out[key] = s[key]
    if "micro_slips" in s:
        m = s["micro_slips"]
        out["micro_slips"] = {
            "count": m["count"],
            "total_size": m["total_size"],
            "depends_on": "min_size (their number grows with it), merge_time (unmerged, the "
            "re-sticks of a noisy start from rest multiply as dt shrinks), the "
            "threshold and, less, dt (the smallest are not all resolved at the "
            "default step)",
        }
    return out


@dataclass
class SimulationResult:
    """All drives of one scene: ``runs[i]`` is the :class:`DriveResult` of ``scene.drives[i]``."""

    scene: Scene
    runs: list = field(default_factory=list)

    def to_summary(self) -> dict:
        """The ``summary.json`` object: ``{"scene": {...}, "runs": [...]}``."""
        return {"scene": self.scene.to_dict(), "runs": [r.to_summary() for r in self.runs]}

"""Measured signals: read a sampled plate angle (an encoder, or the ``sensor`` effect's files) and
derive from it what the Monte Carlo reports for a run.

A signal file is CSV with a header line naming its columns, comma separated, one sample a line:

    t,theta[,torque]
    0.000,0.0
    0.001,1.2e-5

``t`` in s (strictly increasing, uniformly spaced), ``theta`` the plate angle in rad, ``torque``
(optional) the spring's torque k x in N m. Other columns are ignored. The ``sensor_V*.csv`` files
that ``stickslip run`` writes for a scene with the ``sensor`` effect are such files.  A long
signal can be binary: ``.npy`` with an (n, 2) or (n, 3) float array of columns t, theta[, torque]
(memory-mapped), or ``.npz`` with arrays named t, theta[, torque].

What is derived (:func:`analyse_signal`), with the conventions of ``summary.json``:

- the angle noise sigma_theta, from the second differences of theta (robust: the median absolute
  deviation, which the few samples of fast acceleration do not move);
- the velocity, the derivative of the ``window``-sample moving mean of theta (the one the slip
  detector uses), and its resolution sqrt(2) sigma_theta rate / window;
- slips by the sensor's hysteresis detector (:func:`stickslip.detection.detect_slips`), the stuck
  fraction as the time outside them, and P(v) over the samples inside them;
- the friction curve torque - I dv/dt binned in v (without a torque column, k (V t - theta), whose
  offset k x(0) is unknown and set to 0);
- the spectrum of the friction's fluctuation about its mean at the same velocity, along theta,
  with a Lorentzian fit D / (a^2 + q^2) (two-sided convention) whose standard errors come from
  the scatter of independent blocks of the signal.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SignalError

__all__ = ["MeasuredSignal", "read_signal", "check_drive", "angle_noise", "window_velocity",
           "analyse_signal", "MIN_SAMPLES", "DRIVE_TOLERANCE"]

#: Fewest samples a signal must have: the detector's window, the velocity histogram and the
#: spectrum's blocks need several thousand to say anything.
MIN_SAMPLES = 1000
#: Largest relative difference between the drive V and the signal's mean slope: over a stationary
#: signal they differ by the spring extension's range over its duration, which stays below this
#: for any signal holding more than a few slips.
DRIVE_TOLERANCE = 0.25
#: Relative jitter of the sample spacing still taken as uniform sampling.
UNIFORM_JITTER = 1e-6
REQUIRED_COLUMNS = ("t", "theta")
OPTIONAL_COLUMNS = ("torque",)


@dataclass(frozen=True)
class MeasuredSignal:
    """A sampled plate angle.

    Attributes
    ----------
    t : ndarray
        Sample times, s (strictly increasing, uniform spacing).
    theta : ndarray
        Plate angle, rad.
    torque : ndarray or None
        Spring torque k x, N m, where measured.
    source : str
        Where it came from (a file name, or a description).
    """

    t: np.ndarray
    theta: np.ndarray
    torque: np.ndarray | None = None
    source: str = "<array>"

    @property
    def rate(self) -> float:
        """Sampling rate, Hz."""
        return (len(self.t) - 1) / (self.t[-1] - self.t[0])

    @property
    def duration(self) -> float:
        """Time spanned, s."""
        return float(self.t[-1] - self.t[0])

    @property
    def mean_slope(self) -> float:
        """Angle slipped over time spanned, rad/s (the drive V in a stationary signal)."""
        return float((self.theta[-1] - self.theta[0]) / self.duration)

    @classmethod
    def from_arrays(cls, t, theta, torque=None, source: str = "<array>") -> "MeasuredSignal":
        """A signal from arrays, checked as :func:`read_signal` checks a file."""
        cols = {"t": np.asarray(t, float), "theta": np.asarray(theta, float)}
        if torque is not None:
            cols["torque"] = np.asarray(torque, float)
        lengths = {len(c) for c in cols.values()}
        if len(lengths) != 1 or any(c.ndim != 1 for c in cols.values()):
            raise SignalError(f"{source}: t, theta (and torque) must be 1-D arrays of one length")
        return _checked(cols, source, first_line=0, unit="sample")


def _checked(cols: dict[str, np.ndarray], source: str, first_line: int, unit: str):
    """The signal, after the checks of its entries and sampling (``first_line``: the line or
    index of row 0, named ``unit`` in messages)."""
    for name, col in cols.items():
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise SignalError(f"{source}: {unit} {bad[0] + first_line}: {name} = "
                              f"{float(col[bad[0]])!r} is not a finite number")
    t = cols["t"]
    n = len(t)
    if n < MIN_SAMPLES:
        raise SignalError(f"{source}: {n} samples; at least {MIN_SAMPLES} are needed")
    dt = np.diff(t)
    bad = np.flatnonzero(~(dt > 0))
    if bad.size:
        i = bad[0] + 1
        raise SignalError(f"{source}: {unit} {i + first_line}: t = {float(t[i])!r} does not increase "
                          f"(previous {float(t[i - 1])!r}); t must be strictly increasing")
    step = np.median(dt)
    jitter = np.abs(dt - step)
    bad = np.flatnonzero(jitter > UNIFORM_JITTER * step + 4 * np.spacing(np.abs(t[1:])))
    if bad.size:
        i = bad[0] + 1
        raise SignalError(f"{source}: {unit} {i + first_line}: spacing {float(dt[i - 1]):.6g} s differs "
                          f"from the median {float(step):.6g} s; the samples must be uniformly spaced "
                          f"(relative jitter <= {UNIFORM_JITTER:g})")
    return MeasuredSignal(t, cols["theta"], cols.get("torque"), source)


def read_signal(path: str | Path) -> MeasuredSignal:
    """Read a signal file (CSV with a header line; see the module docstring).

    Raises
    ------
    SignalError
        One line naming the file, the line and what is wrong: a missing column, a non-numeric or
        non-finite entry, t not strictly increasing or not uniformly spaced, too few samples.
    """
    path = Path(path)
    src = str(path)
    if path.suffix.lower() in (".npy", ".npz"):
        return _read_numpy(path)
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline()
    except OSError as exc:
        raise SignalError(f"{src}: cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise SignalError(f"{src}: not a text (CSV) file") from None
    names = [h.strip() for h in header.strip().split(",")]
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise SignalError(f"{src}: line 1: header {header.strip()!r} has no column "
                          f"{', '.join(missing)}; columns t (s) and theta (rad) are required, "
                          f"torque (N m) is optional")
    wanted = [c for c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS) if c in names]
    usecols = [names.index(c) for c in wanted]
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=usecols, ndmin=2,
                          encoding="utf-8")
    except ValueError:
        raise SignalError(_first_bad_line(path, usecols, wanted, len(names))) from None
    cols = {name: data[:, j].copy() for j, name in enumerate(wanted)}
    return _checked(cols, src, first_line=2, unit="line")


def _read_numpy(path: Path) -> MeasuredSignal:
    """A binary signal: ``.npy`` holding an (n, 2) or (n, 3) float array of columns t, theta
    [, torque] (memory-mapped, so a long signal is not read at once), or ``.npz`` with arrays
    named t, theta [, torque]."""
    src = str(path)
    try:
        if path.suffix.lower() == ".npy":
            data = np.load(path, mmap_mode="r", allow_pickle=False)
            if data.ndim != 2 or data.shape[1] not in (2, 3) or data.dtype.kind != "f":
                raise SignalError(f"{src}: a .npy signal must be a float array of shape (n, 2) "
                                  f"or (n, 3) (columns t, theta[, torque]); it is "
                                  f"{data.dtype} {data.shape}")
            cols = {name: data[:, j] for j, name in
                    enumerate((*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)[:data.shape[1]])}
        else:
            with np.load(path, allow_pickle=False) as z:
                missing = [c for c in REQUIRED_COLUMNS if c not in z.files]
                if missing:
                    raise SignalError(f"{src}: has no array {', '.join(missing)} (it holds "
                                      f"{', '.join(z.files) or 'none'}); t (s) and theta (rad) "
                                      "are required, torque (N m) is optional")
                cols = {c: np.asarray(z[c], float) for c in (*REQUIRED_COLUMNS,
                                                             *OPTIONAL_COLUMNS) if c in z.files}
            if len({len(c) for c in cols.values()}) != 1 or any(c.ndim != 1
                                                                 for c in cols.values()):
                raise SignalError(f"{src}: t, theta (and torque) must be 1-D arrays of one "
                                  "length")
    except OSError as exc:
        raise SignalError(f"{src}: cannot be read ({exc.strerror or exc})") from None
    except ValueError as exc:
        if isinstance(exc, SignalError):
            raise
        raise SignalError(f"{src}: not a readable numpy file ({exc})") from None
    return _checked(cols, src, first_line=0, unit="sample")


def _first_bad_line(path: Path, usecols: list[int], wanted: list[str], width: int) -> str:
    """The message for the first line numpy could not read (scanned only once it failed)."""
    with open(path, encoding="utf-8") as fh:
        fh.readline()
        for lineno, line in enumerate(fh, start=2):
            fields = line.rstrip("\r\n").split(",")
            if len(fields) != width:
                return (f"{path}: line {lineno}: {len(fields)} fields, the header has {width}")
            for j, name in zip(usecols, wanted):
                try:
                    float(fields[j])
                except ValueError:
                    return (f"{path}: line {lineno}: {name} = {fields[j].strip()!r} is not a "
                            f"number")
    return f"{path}: not readable as comma-separated numbers"


def check_drive(signal: MeasuredSignal, V: float) -> None:
    """Refuse a drive V that the signal's mean slope contradicts (:data:`DRIVE_TOLERANCE`)."""
    slope = signal.mean_slope
    if not abs(slope - V) <= DRIVE_TOLERANCE * V:
        raise SignalError(
            f"V = {V:g} rad/s: the signal's mean slope is {slope:.4g} rad/s; they must agree "
            f"within {DRIVE_TOLERANCE:.0%} (is V the drive of this signal?)", )


def angle_noise(theta: np.ndarray) -> float:
    """Standard deviation of white angle noise, rad, from theta's second differences.

    A second difference of white noise of variance s^2 has variance 6 s^2; the median absolute
    deviation (times 1.4826 for a normal law) ignores the minority of samples where the plate
    accelerates, so the estimate holds for any signal that is mostly smooth at the sample scale.
    """
    d2 = np.diff(np.asarray(theta, float), 2)
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / np.sqrt(6.0))


def window_velocity(signal: MeasuredSignal, window: int) -> tuple[np.ndarray, np.ndarray]:
    """(times, velocity): (theta_k - theta_{k-w}) rate / w at the window's centre, rad/s.

    This is the derivative of the ``window``-sample moving mean of theta, the detector's velocity.
    """
    w = int(window)
    rate = signal.rate
    v = (signal.theta[w:] - signal.theta[:-w]) * rate / w
    return signal.t[w:] - 0.5 * w / rate, v


def lorentzian(q, D, a):
    """Two-sided spectral density D / (a^2 + q^2) of an Ornstein-Uhlenbeck process along theta
    (N^2 m^2 rad for q in 1/rad, D in N^2 m^2/rad, a in 1/rad)."""
    return D / (a**2 + q**2)


def fit_lorentzian(q: np.ndarray, S: np.ndarray, p0: tuple[float, float]) -> np.ndarray:
    """(D, a) of a Lorentzian fitted to a spectrum by least squares with relative weights,
    iterated so that the weights follow the fitted curve (a periodogram's scatter is
    proportional to its mean)."""
    from scipy.optimize import curve_fit

    p = np.array(p0, dtype=float)
    for _ in range(4):
        p, _ = curve_fit(lorentzian, q, S, p0=p, sigma=lorentzian(q, *p))
    return np.abs(p)  # the law depends on a^2 only


#: Independent blocks of the angle axis whose Lorentzian fits give the standard errors.
SPECTRUM_BLOCKS = 8
#: Fewest velocity samples in a bin for its mean friction to be reported.
FRICTION_MIN_COUNT = 20


def _inside(tc: np.ndarray, slips: np.ndarray) -> np.ndarray:
    """Which of the times ``tc`` fall inside a slip [start, start + duration)."""
    if not len(slips):
        return np.zeros(tc.shape, bool)
    start, end = slips[:, 0], slips[:, 0] + slips[:, 1]
    j = np.searchsorted(start, tc, side="right") - 1
    return (j >= 0) & (tc < end[np.maximum(j, 0)])


def analyse_signal(signal: MeasuredSignal, I: float, k: float, V: float, *, window: int,
                   threshold: float, low_threshold: float | None, min_duration: float,
                   edges: np.ndarray) -> dict:
    """What a run reports, from a measured signal: one ``runs`` entry of ``summary.json``.

    Parameters
    ----------
    signal : MeasuredSignal
    I, k, V : float
        Inertia (kg m^2), spring stiffness (N m/rad) and drive (rad/s) of the apparatus.
    window, threshold, low_threshold, min_duration
        The slip detector's settings (see :func:`stickslip.detection.detect_slips`): samples of
        the velocity's window, high and low velocity thresholds (rad/s), shortest slip (s).
    edges : ndarray
        Velocity-histogram edges, rad/s (those of the velocity distribution and friction curve).

    Returns
    -------
    dict
        Keys of a Monte-Carlo run's summary (``V``, ``stuck_fraction``, ``mean_velocity``,
        ``velocity_pdf``, ``slips``, ``friction_curve``, ``force_spectrum``) plus ``signal``:
        how it was measured and what that resolves.
    """
    from scipy.signal import savgol_filter

    from .detection import detect_slips, sensor_resolution
    from .results import slip_statistics, slips_summary

    check_drive(signal, V)
    rate = signal.rate
    w = int(window)
    sigma = angle_noise(signal.theta)
    low = threshold / 2 if low_threshold is None else low_threshold
    resolved = sensor_resolution(rate, sigma, w, threshold, low, min_duration)
    resolution = resolved["velocity_noise"]
    tc, v = window_velocity(signal, w)
    slips = detect_slips(signal.t, signal.theta, window=w, threshold=threshold,
                         low_threshold=low, min_duration=min_duration, rate=rate)
    inside = _inside(tc, slips)
    n = len(v)
    edges = np.asarray(edges, float)
    moving = v[inside]
    counts, _ = np.histogram(moving, bins=edges)
    velocity_pdf = {
        "edges": edges.tolist(), "density": (counts / (n * np.diff(edges))).tolist(),
        "mass_below": float((moving < edges[0]).sum() / n),
        "mass_above": float((moving >= edges[-1]).sum() / n),
        "convention": "density per unit v (s/rad) as a fraction of all time over the samples "
                      "inside detected slips; sum(density*width) + stuck_fraction + mass "
                      "outside edges = 1",
    }

    # one local quadratic over 2 window + 1 samples gives theta, v and dv/dt consistently
    span = 2 * w + 1
    th_s = savgol_filter(signal.theta, span, 2, mode="interp")
    v_s = savgol_filter(signal.theta, span, 2, deriv=1, delta=1.0 / rate, mode="interp")
    a_s = savgol_filter(signal.theta, span, 2, deriv=2, delta=1.0 / rate, mode="interp")
    if signal.torque is not None:
        spring = savgol_filter(signal.torque, span, 2, mode="interp")
        offset = "measured"
    else:
        spring = k * (V * (signal.t - signal.t[0]) - (th_s - th_s[0]))
        offset = "unknown: k (V t - theta) with x(t0) = 0 (give a torque column to fix it)"
    friction = spring - I * a_s
    in_slip = _inside(signal.t, slips) & (v_s > 3.0 * resolution)
    fv, ff = v_s[in_slip], friction[in_slip]
    b = np.searchsorted(edges, fv, side="right") - 1
    ok = (b >= 0) & (b < len(edges) - 1)
    nb = np.bincount(b[ok], minlength=len(edges) - 1)
    sums = np.bincount(b[ok], weights=ff[ok], minlength=len(edges) - 1)
    mean_friction = np.where(nb >= FRICTION_MIN_COUNT, sums / np.maximum(nb, 1), np.nan)
    friction_curve = {
        "edges": edges.tolist(),
        "mean_friction": [None if np.isnan(m) else float(m) for m in mean_friction],
        "time": (nb / rate).tolist(),
        "offset": offset,
        "derivative": f"Savitzky-Golay quadratic over {span} samples ({span / rate:g} s)",
    }

    spectrum = _fluctuation_spectrum(th_s[in_slip], ff, b, ok, mean_friction, nb, w)

    out = {
        "V": float(V),
        "simulated_time": signal.duration,
        # time outside detected slips: at rest, or slower than the detector's low threshold
        "stuck_fraction": float(1.0 - inside.sum() / n),
        "mean_velocity": signal.mean_slope,
        "trajectories": 1,
        "status": 0,
        "message": "analysed",
        "velocity_pdf": velocity_pdf,
        "slips": dict(slips_summary(slip_statistics(slips, low)), resolution=resolved),
        "friction_curve": friction_curve,
        "signal": {
            "source": signal.source, "samples": len(signal.t), "rate": rate,
            "duration": signal.duration, "torque_measured": signal.torque is not None,
            "angle_noise": sigma,
            "velocity": f"derivative of the {w}-sample moving mean of theta "
                        f"({w / rate:g} s window)",
            "velocity_noise": resolution,
            "resolution": resolved,
        },
    }
    if spectrum is not None:
        out["force_spectrum"] = spectrum
    return out


def _fluctuation_spectrum(theta, friction, b, ok, mean_friction, nb, w):
    """Spectrum along theta of the friction minus its mean at the same velocity, with a
    Lorentzian fit per block; None when the signal's slips span too short an angle."""
    from .results import force_spectrum

    use = ok & (nb[np.where(ok, b, 0)] >= FRICTION_MIN_COUNT)
    if use.sum() < 64 * SPECTRUM_BLOCKS:
        return None
    th = np.maximum.accumulate(theta[use])  # the angle never goes back; noise may
    r = friction[use] - mean_friction[b[use]]
    # an angle step of w samples' advance: the derivatives smooth out anything finer
    dtheta = float(w * (th[-1] - th[0]) / len(th))
    grid = np.arange(th[0], th[-1], dtheta)
    if len(grid) < 64 * SPECTRUM_BLOCKS or not dtheta > 0:
        return None
    samples = np.interp(grid, th, r)
    blocks = np.array_split(samples, SPECTRUM_BLOCKS)
    q, S, segments = force_spectrum([samples], dtheta, nperseg=len(blocks[-1]) // 4)
    qmax = 0.2 * np.pi / dtheta  # below the smoothing's roll-off
    fit = (q > 0) & (q <= qmax)
    var = float(np.var(samples))
    est = []
    for blk in blocks:
        qb, Sb, _ = force_spectrum([blk], dtheta, nperseg=len(blocks[-1]) // 4)
        sel = (qb > 0) & (qb <= qmax)
        a0 = 2.0 * np.pi / (len(blk) * dtheta) * 10
        try:
            est.append(fit_lorentzian(qb[sel], Sb[sel], (2 * a0 * var, a0)))
        except RuntimeError:  # no convergence in this block
            continue
    out = {"q": q.tolist(), "density": S.tolist(), "segments": segments, "dtheta": dtheta,
           "variance": var, "fit_range": [float(q[fit][0]), float(qmax)],
           "convention": "two-sided along theta: D/(a^2+q^2); the friction minus its mean at "
                         "the same velocity (the mean friction removed), so it is F_f less "
                         "its conditional mean <F_f | v>"}
    if len(est) >= 2:
        est = np.array(est)
        mean, err = est.mean(0), est.std(0, ddof=1) / np.sqrt(len(est))
        out["lorentzian_fit"] = {"D": {"value": float(mean[0]), "stderr": float(err[0])},
                                 "a": {"value": float(mean[1]), "stderr": float(err[1])},
                                 "blocks": len(est)}
    return out

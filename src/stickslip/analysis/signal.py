"""A measured signal: a sampled plate angle (an encoder, or the ``sensor`` effect's files), read
from a file or arrays and checked, and cut into chunks.

A signal file is CSV with a header line naming its columns, comma separated, one sample a line:

    t,theta[,torque]
    0.000,0.0
    0.001,1.2e-5

``t`` in s (strictly increasing, uniformly spaced), ``theta`` the plate angle in rad, ``torque``
(optional) the spring's torque k x in N m. Other columns are ignored. The ``sensor_V*.csv`` files
that ``stickslip run`` writes for a scene with the ``sensor`` effect are such files.  A long
signal can be binary: ``.npy`` with an (n, 2) or (n, 3) float array of columns t, theta[, torque]
(memory-mapped), or ``.npz`` with arrays named t, theta[, torque].
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SignalError

__all__ = [
    "MeasuredSignal",
    "read_signal",
    "check_drive",
    "signal_chunks",
    "MIN_SAMPLES",
    "DRIVE_TOLERANCE",
]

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
            raise SignalError(
                f"{source}: {unit} {bad[0] + first_line}: {name} = "
                f"{float(col[bad[0]])!r} is not a finite number"
            )
    t = cols["t"]
    n = len(t)
    if n < MIN_SAMPLES:
        raise SignalError(f"{source}: {n} samples; at least {MIN_SAMPLES} are needed")
    dt = np.diff(t)
    bad = np.flatnonzero(~(dt > 0))
    if bad.size:
        i = bad[0] + 1
        raise SignalError(
            f"{source}: {unit} {i + first_line}: t = {float(t[i])!r} does not increase "
            f"(previous {float(t[i - 1])!r}); t must be strictly increasing"
        )
    step = np.median(dt)
    jitter = np.abs(dt - step)
    bad = np.flatnonzero(jitter > UNIFORM_JITTER * step + 4 * np.spacing(np.abs(t[1:])))
    if bad.size:
        i = bad[0] + 1
        raise SignalError(
            f"{source}: {unit} {i + first_line}: spacing {float(dt[i - 1]):.6g} s differs "
            f"from the median {float(step):.6g} s; the samples must be uniformly spaced "
            f"(relative jitter <= {UNIFORM_JITTER:g})"
        )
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
        raise SignalError(
            f"{src}: line 1: header {header.strip()!r} has no column "
            f"{', '.join(missing)}; columns t (s) and theta (rad) are required, "
            f"torque (N m) is optional"
        )
    wanted = [c for c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS) if c in names]
    usecols = [names.index(c) for c in wanted]
    try:
        data = np.loadtxt(
            path, delimiter=",", skiprows=1, usecols=usecols, ndmin=2, encoding="utf-8"
        )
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
                raise SignalError(
                    f"{src}: a .npy signal must be a float array of shape (n, 2) "
                    f"or (n, 3) (columns t, theta[, torque]); it is "
                    f"{data.dtype} {data.shape}"
                )
            cols = {
                name: data[:, j]
                for j, name in enumerate((*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)[: data.shape[1]])
            }
        else:
            with np.load(path, allow_pickle=False) as z:
                missing = [c for c in REQUIRED_COLUMNS if c not in z.files]
                if missing:
                    raise SignalError(
                        f"{src}: has no array {', '.join(missing)} (it holds "
                        f"{', '.join(z.files) or 'none'}); t (s) and theta (rad) "
                        "are required, torque (N m) is optional"
                    )
                cols = {
                    c: np.asarray(z[c], float)
                    for c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS)
                    if c in z.files
                }
            if len({len(c) for c in cols.values()}) != 1 or any(c.ndim != 1 for c in cols.values()):
                raise SignalError(f"{src}: t, theta (and torque) must be 1-D arrays of one length")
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
                return f"{path}: line {lineno}: {len(fields)} fields, the header has {width}"
            for j, name in zip(usecols, wanted):
                try:
                    float(fields[j])
                except ValueError:
                    return f"{path}: line {lineno}: {name} = {fields[j].strip()!r} is not a number"
    return f"{path}: not readable as comma-separated numbers"


def check_drive(signal: MeasuredSignal, V: float) -> None:
    """Refuse a drive V that the signal's mean slope contradicts (:data:`DRIVE_TOLERANCE`)."""
    slope = signal.mean_slope
    if not abs(slope - V) <= DRIVE_TOLERANCE * V:
        raise SignalError(
            f"V = {V:g} rad/s: the signal's mean slope is {slope:.4g} rad/s; they must agree "
            f"within {DRIVE_TOLERANCE:.0%} (is V the drive of this signal?)",
        )


def signal_chunks(signal: MeasuredSignal, seconds: float):
    """(t, theta, torque) slices of a :class:`MeasuredSignal` of about ``seconds`` (s) each (a
    last piece shorter than half of it joins the one before); torque is None when not
    measured."""
    n = len(signal.t)
    m = max(int(round(seconds * signal.rate)), 1)
    bounds = list(range(0, n, m)) + [n]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] < m // 2:
        del bounds[-2]
    for i0, i1 in zip(bounds[:-1], bounds[1:]):
        yield (
            signal.t[i0:i1],
            signal.theta[i0:i1],
            None if signal.torque is None else signal.torque[i0:i1],
        )

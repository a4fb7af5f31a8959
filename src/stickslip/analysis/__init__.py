"""Measured signals: read and check a sampled plate angle, analyse it as a Monte-Carlo run
(``stickslip analyse``), and fit the model's F0, gamma, v0, a and D to it (``stickslip fit``).

Modules, in the order the fit uses them:

- :mod:`~stickslip.analysis.signal`: :class:`MeasuredSignal`, :func:`read_signal` (CSV, .npy,
  .npz) and the checks of a signal and its drive;
- :mod:`~stickslip.analysis.kinematics`: angle noise, finite-difference velocity and
  acceleration, which samples lie in slips;
- :mod:`~stickslip.analysis.analyse`: :func:`analyse_signal`, a signal's ``summary.json`` run;
- :mod:`~stickslip.analysis.statistics`: the fit's summary statistics and their batch-means
  covariance;
- :mod:`~stickslip.analysis.design`: the fitted parameters, the statistics' design and the
  pilot estimates;
- :mod:`~stickslip.analysis.simulate`: sensor signals simulated with common random numbers,
  :func:`synthetic_signal`;
- :mod:`~stickslip.analysis.uncertainty`: the standard-error formulas and the ``determined``
  flags;
- :mod:`~stickslip.analysis.fit`: :func:`fit_signal`, the Gauss-Newton driver;
- :mod:`~stickslip.analysis.figure`: :func:`plot_fit`, ``fit.png``.
"""

from .analyse import analyse_signal, fit_lorentzian, lorentzian
from .design import FIT_PARAMETERS, MIN_FIT_SLIPS, UNITS
from .figure import plot_fit
from .fit import fit_signal
from .kinematics import angle_noise, window_velocity
from .signal import DRIVE_TOLERANCE, MIN_SAMPLES, MeasuredSignal, check_drive, read_signal
from .simulate import synthetic_signal
from .statistics import ChunkRecord, FitDesign, chunk_record, statistics
from .uncertainty import ERROR_METHOD, ERROR_METHODS

__all__ = [
    "MeasuredSignal",
    "read_signal",
    "check_drive",
    "angle_noise",
    "window_velocity",
    "analyse_signal",
    "lorentzian",
    "fit_lorentzian",
    "MIN_SAMPLES",
    "DRIVE_TOLERANCE",
    "FIT_PARAMETERS",
    "UNITS",
    "MIN_FIT_SLIPS",
    "FitDesign",
    "ChunkRecord",
    "chunk_record",
    "statistics",
    "fit_signal",
    "synthetic_signal",
    "plot_fit",
    "ERROR_METHOD",
    "ERROR_METHODS",
]

"""Fit the model to a measured signal: F0, gamma, v0, a and D from a sampled plate angle (and
spring torque), by a minimum-distance fit of summary statistics of simulated sensor signals.

Why not fit the pieces one by one: the measured friction curve is F(v) + <F_f | v>, not F(v)
(the plate slips where the random friction is low), and the fluctuation spectrum is that of F_f
less its conditional mean, smoothed by the derivatives; both are biased estimators of the
parameters.  Here the same statistics (:mod:`stickslip.analysis.statistics`) are computed, by
the same code, on the signal and on signals the sensor model writes from simulations
(:mod:`stickslip.analysis.simulate`), and the parameters are those whose simulated statistics
match the measured ones (indirect inference, with common random numbers: a fixed
``SeedSequence`` for every parameter set).

The fit is Gauss-Newton on ln(parameters) with forward-difference Jacobians, weighted by the
statistics' standard errors; the uncertainties are the sandwich (J'WJ)^-1 J'W S W J (J'WJ)^-1
with S the statistics' covariance for the signal's length, from batch means over the simulated
chunks at the estimate, times (1 + signal length / simulated length) for the simulation's own
noise, with the variance the finite-difference Jacobian's simulation noise adds to the step
J'W z in its middle (:data:`~stickslip.analysis.uncertainty.ERROR_METHODS`; the coverage that
chose it: docs/measured_data.md).  Each parameter is flagged ``determined`` or not, with the
reason (:func:`~stickslip.analysis.uncertainty.determined`).

:func:`fit_signal` runs the steps in order: the setup (design, the data's statistics and the
simulation's size, :func:`_setup`), the pilot and full Gauss-Newton stages
(:class:`_GaussNewton`), the error estimates (:func:`_error_estimates`), one last step, and the
result (:func:`_result`).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from ..errors import SignalError
from .design import FIT_PARAMETERS, MAX_CHUNK_SECONDS, MIN_FIT_SLIPS, UNITS, make_design
from .signal import check_drive, signal_chunks
from .simulate import simulate_records
from .statistics import (
    BATCH_MIN_SLIPS,
    FitDesign,
    batch_covariance,
    chunk_record,
    difference_deviations,
    pool,
    statistic_names,
    statistics,
)
from .uncertainty import ERROR_METHOD, ERROR_METHODS, determined, error_variants

__all__ = ["fit_signal", "default_sim_ratio", "LOG_STEPS", "PILOT_ITERATIONS", "MIN_BATCHES"]

#: Forward-difference steps in ln(parameter): large enough that a step moves the statistics
#: by more than the simulation's noise, small against the curvature; F0 only shifts the torque
#: (the common random numbers then give the same trajectory), so its step can be small.
LOG_STEPS = {"F0": 0.02, "gamma": 0.25, "v0": 0.25, "a": 0.25, "D": 0.25}
#: Gauss-Newton iterations of the pilot stage (a quarter of the simulated time each).
PILOT_ITERATIONS = 4
#: Fewest batches the simulation at the estimate is given, so that its covariance has more
#: degrees of freedom than there are parameters several times over.
MIN_BATCHES = 16
#: Largest Gauss-Newton step in each ln(parameter): a factor of 2.
MAX_LOG_STEP = 0.7
#: Half-width of the box about the pilot the parameters stay in, in ln units (a factor 20).
BOX = math.log(20.0)


def default_sim_ratio(duration: float) -> float:
    """Simulated seconds per second of signal (``duration`` in s): 4e4 simulated s per
    evaluation, between 1/4 and 8 times the signal (the simulation's noise adds 1/ratio to the
    estimates' variance, so a long signal's estimates are up to sqrt(5) less precise than they
    could be: the price of a fit in minutes)."""
    return float(np.clip(4e4 / duration, 0.25, 8.0))


@dataclass
class _Setup:
    """What is fixed before the first simulation: the design and pilot, the data's chunks and
    statistics, the fitted parameters and the simulation's size (chunks of ``chunk`` s)."""

    design: FitDesign
    pilot: dict
    F0_fixed: float
    chunk: float
    data_records: list
    n_slips: int
    s_data: np.ndarray
    cov_data: np.ndarray
    fitted: list
    sim_chunks: int
    sim_seconds: float
    sensor_sim: dict
    burn_in: float
    duration: float


def _setup(signal, scene, I, k, V, sensor, sim_ratio) -> _Setup:
    """The design, the data's statistics and covariance, and the simulation's size."""
    F0_fixed = float(scene.parameters["F0"])
    design, pilot = make_design(
        signal, I, k, V, sensor, F0_fixed, {p: scene.parameters[p] for p in FIT_PARAMETERS}
    )
    chunk = min(MAX_CHUNK_SECONDS, signal.duration / 8)
    data_records = [chunk_record(t, th, tq, design) for t, th, tq in signal_chunks(signal, chunk)]
    n_slips = sum(len(r.durations) for r in data_records)
    if n_slips < MIN_FIT_SLIPS:
        raise SignalError(
            f"{signal.source}: {n_slips} slips detected; the fit needs at least "
            f"{MIN_FIT_SLIPS} (a longer signal, or a drive with more slips)"
        )
    ratio = default_sim_ratio(signal.duration) if sim_ratio is None else float(sim_ratio)
    # at least MIN_BATCHES batches of BATCH_MIN_SLIPS slips, for the covariance
    per_chunk = n_slips * chunk / signal.duration
    sim_chunks = max(
        8,
        int(round(ratio * signal.duration / chunk)),
        int(math.ceil(MIN_BATCHES * BATCH_MIN_SLIPS / max(per_chunk, 1e-9))),
    )
    sensor_sim = {
        "rate": signal.rate,
        "angle_noise": pilot["angle_noise"],
        "window": design.window,
        "velocity_threshold": design.threshold,
        "velocity_threshold_low": design.low_threshold,
        "min_duration": design.min_duration,
    }
    # the simulated chunks start at a release: burn in over about five slip cycles
    burn_in = float(min(chunk / 2, max(0.02 * chunk, 5 * signal.duration / n_slips)))
    return _Setup(
        design,
        pilot,
        F0_fixed,
        chunk,
        data_records,
        n_slips,
        statistics(data_records, design),
        batch_covariance(data_records, design),
        [p for p in FIT_PARAMETERS if design.torque or p != "F0"],
        sim_chunks,
        sim_chunks * chunk,
        sensor_sim,
        burn_in,
        signal.duration,
    )


class _GaussNewton:
    """The simulations and Gauss-Newton iterations of one fit, on u = ln(fitted parameters).

    The distance is sum z^2 with z = (data - simulated statistics) * weights, the weights the
    data's standard errors (then the pilot simulation's); every simulation uses the same seed.
    """

    def __init__(self, setup: _Setup, scene, V, seed, threads, bar):
        self.s, self.scene, self.V, self.seed, self.threads, self.bar = (
            setup,
            scene,
            V,
            seed,
            threads,
            bar,
        )
        sd = np.sqrt(np.maximum(np.diag(setup.cov_data), 0))
        self.good = np.isfinite(setup.s_data) & (sd > 0)
        self.wgt = np.where(self.good, 1.0 / np.where(self.good, sd, 1.0), 0.0)
        u = np.array([math.log(setup.pilot[p]) for p in setup.fitted])
        self.u0, self.lo, self.hi = u, u - BOX, u + BOX  # a box about the pilot, for safety
        self.evaluations, self.history = [], []

    def simulate_at(self, uu, chunks):
        """(chunk records, statistics) of the simulation at u = ``uu`` over ``chunks``."""
        s = self.s
        values = {
            p: (math.exp(uu[s.fitted.index(p)]) if p in s.fitted else s.F0_fixed)
            for p in FIT_PARAMETERS
        }
        recs = simulate_records(
            self.scene,
            self.V,
            values,
            s.sensor_sim,
            s.chunk,
            chunks,
            self.seed,
            s.design,
            self.threads,
            burn_in=s.burn_in,
        )
        self.evaluations.append(values)
        if self.bar is not None:
            self.bar.update(1)
        return recs, statistics(recs, s.design)

    def objective(self, stats):
        """(sum z^2, z) of simulated statistics ``stats``."""
        z = np.where(self.good, (self.s.s_data - stats) * self.wgt, 0.0)
        # a statistic the simulation cannot form (no slips, say) counts as far off
        z = np.where(np.isfinite(z), z, 1e3)
        return float(np.sum(z**2)), z

    def weighted(self, J):
        """The Jacobian of z (statistics, parameters), non-finite entries 0."""
        Jw = np.where(self.good[:, None], J * self.wgt[:, None], 0.0)
        return np.where(np.isfinite(Jw), Jw, 0.0)

    def note(self, stage, u, obj):
        self.history.append(
            {
                "stage": stage,
                "parameters": dict(zip(self.s.fitted, np.exp(u).tolist())),
                "objective": obj,
            }
        )

    def jacobian(self, u, recs, s_now, chunks):
        """Forward differences, with the chunk records of each (for their noise)."""
        J = np.zeros((len(self.s.s_data), len(self.s.fitted)))
        jac = [recs]
        for j, p in enumerate(self.s.fitted):
            uj = u.copy()
            uj[j] += LOG_STEPS[p]
            recs_j, s_j = self.simulate_at(uj, chunks)
            J[:, j] = (s_j - s_now) / LOG_STEPS[p]
            jac.append(recs_j)
        return J, jac

    def iterate(self, u, chunks, iterations, stage):
        """Up to ``iterations`` steps from ``u``, each halved up to twice until the distance
        falls; returns (u, records, statistics, J, converged, the Jacobian's records)."""
        recs, s_now = self.simulate_at(u, chunks)
        obj, z = self.objective(s_now)
        self.note(stage, u, obj)
        J, converged, jac = None, False, None
        for _ in range(iterations):
            J, jac = self.jacobian(u, recs, s_now, chunks)
            Jw = self.weighted(J)
            A = Jw.T @ Jw
            step = np.linalg.solve(
                A + 1e-6 * np.diag(np.diag(A)) + 1e-12 * np.eye(len(self.s.fitted)), Jw.T @ z
            )
            step = step * min(1.0, MAX_LOG_STEP / max(np.max(np.abs(step)), 1e-300))
            accepted = False
            for _ in range(3):
                u_new = np.clip(u + step, self.lo, self.hi)
                recs_new, s_new = self.simulate_at(u_new, chunks)
                obj_new, z_new = self.objective(s_new)
                if obj_new <= obj:
                    accepted = True
                    break
                step = step / 2
            if not accepted:
                converged = True  # no step lowers the distance: at its minimum within the noise
                break
            u, recs, s_now, obj, z = u_new, recs_new, s_new, obj_new, z_new
            self.note(stage, u, obj)
            # a step within 0.2 of the data's standard errors: further steps are noise
            if np.all(np.abs(step) <= 0.2 / np.sqrt(np.maximum(np.diag(A), 1e-300))):
                converged = True
                break
        return u, recs, s_now, J, converged, jac

    def reweight(self, recs_p, pilot_chunks):
        """Weights from the pilot simulation's standard errors for the signal's length (batch
        means over more chunks than the signal has is the steadier estimate)."""
        s = self.s
        sd_p = np.sqrt(
            np.maximum(np.diag(batch_covariance(recs_p, s.design)), 0)
            * (pilot_chunks * s.chunk / s.duration)
        )
        ok = self.good & (sd_p > 0)
        self.wgt[:] = np.where(ok, 1.0 / np.where(ok, sd_p, 1.0), 0.0)


def _iterate_stages(gn, setup, max_iterations: int, pilot_iterations: int | None):
    """The Gauss-Newton stages of :func:`fit_signal` from ``gn.u0``: (u, records, statistics,
    Jacobian, converged, its simulations) at the end of the full stage."""
    # a cheap pilot stage on a quarter of the simulated time, then the full one from there,
    # weighted by the pilot simulation's standard errors
    u = gn.u0
    pilot_chunks = max(8, setup.sim_chunks // 4)
    pilot_iterations = PILOT_ITERATIONS if pilot_iterations is None else int(pilot_iterations)
    if pilot_chunks < setup.sim_chunks and pilot_iterations > 0:
        u, recs_p = gn.iterate(u, pilot_chunks, pilot_iterations, "pilot")[:2]
        gn.reweight(recs_p, pilot_chunks)
    u, recs, s_now, J, converged, jac = gn.iterate(u, setup.sim_chunks, max_iterations, "full")
    if J is None:  # no iteration asked for: the Jacobian at the start, for the errors
        J, jac = gn.jacobian(u, recs, s_now, setup.sim_chunks)
    return u, recs, s_now, J, converged, jac


def fit_signal(
    signal,
    scene,
    *,
    I: float,
    k: float,
    V: float,
    sensor: dict,
    seed: int = 2006,
    sim_ratio: float | None = None,
    threads: int | None = None,
    max_iterations: int = 3,
    pilot_iterations: int | None = None,
    progress: bool = False,
) -> dict:
    """Fit F0, gamma, v0, a and D to a measured signal (see the module docstring).

    Parameters
    ----------
    signal : MeasuredSignal
        The sampled plate angle (and spring torque: without it F0 is held at the scene's).
    scene : Scene
        Gives the model's effects and the value of F0 when it is held; the other parameters'
        values in it are not used.
    I, k, V : float
        Inertia kg m^2, stiffness N m/rad, drive rad/s.
    sensor : dict
        The slip detector's settings (``window``, ``velocity_threshold``,
        ``velocity_threshold_low``, ``min_duration``).
    seed : int
        Seed of the simulations' ``SeedSequence`` (common random numbers).
    sim_ratio : float, optional
        Simulated seconds per second of signal (default :func:`default_sim_ratio`).
    threads : int, optional
        Worker threads for the simulations (default: all cores); the result does not depend on it.
    max_iterations : int
        Gauss-Newton iterations on the full simulated time, each 1 + (fitted parameters)
        simulations (up to 3 more when a step must be shortened); they follow up to
        ``pilot_iterations`` (default :data:`PILOT_ITERATIONS`) on a quarter of it.
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    dict
        The content of ``fit.json``; the key ``"_figure"`` holds what the figure needs (the
        data's and the fitted model's pooled records), removed before writing.
    """
    cpu0, wall0 = time.process_time(), time.perf_counter()
    check_drive(signal, V)
    threads = threads or os.cpu_count() or 1
    setup = _setup(signal, scene, I, k, V, sensor, sim_ratio)
    bar = _progress_bar(setup, max_iterations) if progress else None
    gn = _GaussNewton(setup, scene, V, seed, threads, bar)
    u, recs, s_now, J, converged, jac = _iterate_stages(gn, setup, max_iterations, pilot_iterations)
    if bar is not None:
        bar.close()
    est = _error_estimates(gn, recs, s_now, J, jac)
    # the estimate: one Gauss-Newton step from the last point, taken whatever the simulated
    # distance there says (the step-halving test compares two noisy simulations, and stopping
    # where it refuses leaves the estimate short of the linearised minimum)
    final_step = np.clip(est["Ainv"] @ (est["Jw"].T @ est["z"]), -MAX_LOG_STEP, MAX_LOG_STEP)
    u_last = u
    u = np.clip(u + final_step, gn.lo, gn.hi)
    recs, s_now = gn.simulate_at(u, setup.sim_chunks)  # the fitted model's statistics and figure
    gn.note("final step", u, gn.objective(s_now)[0])
    out = _result(signal, setup, gn, est, u, s_now, converged, u - u_last, (I, k, V), seed)
    out["cpu_time"] = time.process_time() - cpu0
    out["wall_time"] = time.perf_counter() - wall0
    out["_figure"] = {"data": pool(setup.data_records), "model": pool(recs), "design": setup.design}
    return out


def _progress_bar(setup: _Setup, max_iterations: int):
    """A tqdm bar counting the simulations (at most this many are run)."""
    from tqdm import tqdm

    return tqdm(
        total=(max_iterations + PILOT_ITERATIONS) * (len(setup.fitted) + 1) + 3,
        unit="simulation",
        leave=False,
        dynamic_ncols=True,
        file=None,
        disable=None,
        desc=f"fit ({setup.sim_seconds:.3g} simulated s each)",
    )


def _error_estimates(gn: _GaussNewton, recs, s_now, J, jac) -> dict:
    """The linearisation at the last point and the covariances of ln(parameters): the
    statistics' covariance for the signal's length (``cov_s``), the weighted Jacobian ``Jw``,
    the last residual ``z``, :func:`error_variants`' output (``errors``, ``Ainv``), the stated
    errors ``su`` and the finite differences' ``noise_share`` of J'WJ's diagonal."""
    s = gn.s
    cov_sim = batch_covariance(recs, s.design) * (s.sim_seconds / s.duration)
    cov_s = cov_sim * (1.0 + s.duration / s.sim_seconds)
    Jw = gn.weighted(J)
    Ww = np.where(gn.good, gn.wgt, 0.0)
    cov_sw = np.nan_to_num(cov_s * np.outer(Ww, Ww))
    # the Jacobian's own simulation noise, by batch means of the paired differences over the
    # chunks (covariance of the pooled weighted differences / step, per statistic pair)
    dev = difference_deviations(jac, s.design)  # (columns, batches, statistics)
    c = 1.0 / (dev.shape[1] * max(dev.shape[1] - 1, 1))
    steps = np.array([LOG_STEPS[p] for p in s.fitted])
    dw = np.nan_to_num(dev * Ww[None, None, :]) / steps[:, None, None]
    z = gn.objective(s_now)[1]
    errors = error_variants(Jw, cov_sw, dw, c, z)
    su = np.sqrt(np.maximum(np.diag(errors["covariances"][ERROR_METHOD]), 0))
    dA = np.diag(Jw.T @ Jw)
    noise_share = np.diag(errors["noise_A"]) / np.where(dA > 0, dA, 1.0)
    return {
        "cov_s": cov_s,
        "Jw": Jw,
        "z": z,
        "errors": errors,
        "Ainv": errors["Ainv"],
        "su": su,
        "noise_share": noise_share,
    }


def _parameters(setup: _Setup, u, su, det) -> dict:
    """``fit.json``'s "parameters": value, stderr (both in the parameter's unit), pilot and
    whether determined, per parameter; F0 without a torque column is held fixed."""
    theta_hat = np.exp(u)
    params = {}
    for p in FIT_PARAMETERS:
        if p in setup.fitted:
            j = setup.fitted.index(p)
            params[p] = {
                "value": float(theta_hat[j]),
                "stderr": float(theta_hat[j] * su[j]),
                "unit": UNITS[p],
                "pilot": float(setup.pilot[p]),
                "fixed": False,
                **det[p],
            }
        else:
            params[p] = {
                "value": setup.F0_fixed,
                "stderr": None,
                "unit": UNITS[p],
                "fixed": True,
                "determined": False,
                "why": "no torque column: from theta alone the spring extension, and "
                "so F0, is known only up to the initial extension; held at the "
                "scene's value",
            }
    return params


def _goodness_of_fit(setup: _Setup, good, s_now, cov_s) -> dict:
    """``fit.json``'s "goodness_of_fit": each statistic's z in the total standard error."""
    sd_total = np.sqrt(np.maximum(np.diag(cov_s), 0))
    zfin = np.where(
        good & (sd_total > 0), (setup.s_data - s_now) / np.where(sd_total > 0, sd_total, 1), np.nan
    )
    names = statistic_names(setup.design)
    return {
        "chi2_diagonal": float(np.nansum(zfin**2)),
        "statistics_used": int(np.sum(np.isfinite(zfin))),
        "dof": int(np.sum(np.isfinite(zfin))) - len(setup.fitted),
        "max_abs_z": float(np.nanmax(np.abs(zfin))),
        "note": "chi2_diagonal sums the squared z of each statistic alone; the statistics "
        "are correlated, so it is a guide (about dof when the model fits), not a "
        "chi-square test",
        "statistics": [
            {"name": n, "data": float(a), "model": float(b), "z": float(c)}
            for n, a, b, c in zip(names, setup.s_data, s_now, zfin)
        ],
    }


#: ``fit.json``'s "method".
METHOD = (
    "minimum distance (indirect inference): Gauss-Newton on ln(parameters) matching "
    "summary statistics of the signal (slip rate and duration/size quantiles, release "
    "and re-stick torque quantiles, stuck fraction, ln v quantiles, binned friction "
    "curve, the friction residual's variance and correlation along theta) to those of "
    "sensor-model simulations with common random numbers (a fixed SeedSequence), "
    "weighted by batch-means standard errors; stderr: "
)


def _result(
    signal,
    setup: _Setup,
    gn: _GaussNewton,
    est: dict,
    u,
    s_now,
    converged,
    final_step,
    apparatus,
    seed,
) -> dict:
    """The content of ``fit.json`` (without the timings and the figure's records)."""
    fitted, errors, su = setup.fitted, est["errors"], est["su"]
    cov_u = errors["covariances"][ERROR_METHOD]
    det = determined(fitted, su, est["noise_share"], errors["singular_values"], errors["vt"])
    su_safe = np.where(su > 0, su, 1.0)
    I, k, V = apparatus
    return {
        "parameters": _parameters(setup, u, su, det),
        "method": METHOD + ERROR_METHODS[ERROR_METHOD],
        "goodness_of_fit": _goodness_of_fit(setup, gn.good, s_now, est["cov_s"]),
        "correlation": {
            "parameters": fitted,
            "matrix": (cov_u / np.outer(su_safe, su_safe)).tolist(),
        },
        "errors": {
            "method": ERROR_METHOD,
            "description": ERROR_METHODS[ERROR_METHOD],
            "ln_stderr": {
                m: dict(zip(fitted, np.sqrt(np.maximum(np.diag(cv), 0)).tolist()))
                for m, cv in errors["covariances"].items()
            },
            "jacobian_singular_values": errors["singular_values"],
            "weakest_direction": dict(zip(fitted, errors["weakest"])),
            "note": "ln_stderr: the standard error of ln(parameter) by each formula "
            "(stderr in 'parameters' is the one of 'method' times the value); "
            "singular values of the weighted Jacobian d z / d ln(parameter)",
        },
        "jacobian_noise": {
            "fraction_of_information": est["noise_share"].tolist(),
            "note": "share of each diagonal of J'WJ that is the finite differences' simulation "
            "noise (large shares make the errors optimistic)",
        },
        "converged": bool(converged),
        "final_step": dict(zip(fitted, final_step.tolist())),
        "iterations": gn.history,
        "simulation": {
            "seconds_per_evaluation": setup.sim_seconds,
            "chunk_seconds": setup.chunk,
            "burn_in": setup.burn_in,
            "chunks": setup.sim_chunks,
            "seed": int(seed),
            "evaluations": len(gn.evaluations),
            "sensor": setup.sensor_sim,
        },
        "signal": {
            "source": signal.source,
            "duration": signal.duration,
            "rate": signal.rate,
            "samples": len(signal.t),
            "slips": setup.n_slips,
            "torque_measured": setup.design.torque,
            "angle_noise": setup.pilot["angle_noise"],
            "chunks": len(setup.data_records),
        },
        "apparatus": {"I": I, "k": k, "V": V},
    }

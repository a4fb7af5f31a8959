"""The Monte-Carlo reference a Fokker-Planck solution is compared with.

One function builds it for the tests, the validation checks and the benchmark, so that all
three compare against the same thing: ``runs`` independent Monte-Carlo runs of a scene at one
drive (each with its own random streams), their mean stuck fraction and P(v) and the standard
errors of those means over the runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..inputs import reference_arguments

__all__ = ["MonteCarloReference", "monte_carlo_reference", "MC_DT_DIVISOR", "MC_DT_DIVISOR_STRICT"]


#: Time-step divisor of the Monte-Carlo references the Fokker-Planck is compared with (tests,
#: validation, benchmark): the automatic dt biases the Monte Carlo's small-v P(v) by ~10 %.
MC_DT_DIVISOR = 16
#: Time-step divisor of a reference to be matched within the Monte Carlo's *statistical*
#: error (:meth:`MonteCarloReference.statistical_agreement`): dt/16's bias exceeds that error.
MC_DT_DIVISOR_STRICT = 64


@dataclass(frozen=True)
class MonteCarloReference:
    """Mean and standard error over independent Monte-Carlo runs at one drive.

    Attributes
    ----------
    V : float
        Drive velocity, rad/s.
    dt : float
        Base time step of the runs, s.
    duration : float
        Simulated time per run, s.
    stuck_fractions : ndarray
        Stuck fraction of each run.
    densities : ndarray, shape (runs, bins)
        P(v) of each run on ``edges``, (rad/s)^-1 (moving part; integrates to 1 - stuck).
    edges : ndarray
        Logarithmic velocity-bin edges, rad/s.
    """

    V: float
    dt: float
    duration: float
    stuck_fractions: np.ndarray
    densities: np.ndarray
    edges: np.ndarray

    @property
    def runs(self) -> int:
        """Number of independent runs."""
        return int(self.stuck_fractions.size)

    @property
    def stuck_fraction(self) -> float:
        """Mean stuck fraction over the runs (fraction of time)."""
        return float(self.stuck_fractions.mean())

    @property
    def stuck_fraction_sem(self) -> float:
        """Standard error of :attr:`stuck_fraction` (NaN for a single run)."""
        if self.runs < 2:
            return float("nan")
        return float(self.stuck_fractions.std(ddof=1) / np.sqrt(self.runs))

    @property
    def velocity_pdf(self) -> np.ndarray:
        """Mean P(v) over the runs on :attr:`edges`, (rad/s)^-1."""
        return self.densities.mean(axis=0)

    @property
    def velocity_pdf_sem(self) -> np.ndarray:
        """Standard error of :attr:`velocity_pdf` per bin (NaN for a single run)."""
        if self.runs < 2:
            return np.full(self.densities.shape[1], np.nan)
        return self.densities.std(axis=0, ddof=1) / np.sqrt(self.runs)

    def resolved(self, max_rel_sem: float = 0.2) -> np.ndarray:
        """Bins whose mean P(v) the runs resolve: positive, with relative standard error
        below ``max_rel_sem``."""
        m, s = self.velocity_pdf, self.velocity_pdf_sem
        return (m > 0) & (s > 0) & (s < max_rel_sem * m)

    def bulk(
        self, moving_share: float = 0.99, v_min: float = 1e-6, max_rel_sem: float = 0.3
    ) -> np.ndarray:
        """Bins from ``v_min`` (rad/s) that the runs resolve to ``max_rel_sem``, up to the bin
        above which less than ``1 - moving_share`` of the moving time lies (the far tail
        beyond holds the rest)."""
        w = np.diff(self.edges)
        above = np.cumsum((self.velocity_pdf * w)[::-1])[::-1]
        return (
            self.resolved(max_rel_sem)
            & (self.edges[:-1] >= v_min)
            & (above >= (1.0 - moving_share) * above[0])
        )

    def t_bound(self, alpha: float, tests: int = 1) -> float:
        """Bound on ``|estimate - mean| / sem`` that an exact value exceeds with probability at
        most ``alpha`` over ``tests`` comparisons: the two-sided Student-t quantile with
        ``runs - 1`` degrees of freedom at level ``alpha / tests`` (Bonferroni).

        Raises
        ------
        ValueError
            With fewer than 2 runs or alpha outside (0, 1).
        """
        from scipy import stats

        if self.runs < 2:
            raise ValueError(f"a Student-t bound needs >= 2 runs, not {self.runs}")
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha = {alpha}: need 0 < alpha < 1")
        return float(stats.t.ppf(1.0 - alpha / (2.0 * tests), self.runs - 1))

    def _check_pdf(self, pdf) -> np.ndarray:
        pdf = np.asarray(pdf, float)
        if pdf.shape != (self.edges.size - 1,):
            raise ValueError(
                f"pdf has shape {pdf.shape}; the reference has {self.edges.size - 1} bins"
            )
        return pdf

    def compare_pdf(self, pdf: np.ndarray, max_rel_sem: float = 0.2) -> dict:
        """Differences of a P(v) on :attr:`edges` from the reference, on the resolved bins.

        Parameters
        ----------
        pdf : ndarray, shape (bins,)
            The density to compare, (rad/s)^-1, averaged over the bins :attr:`edges`.
        max_rel_sem : float
            Largest relative standard error of a bin that counts as resolved.

        Returns
        -------
        dict
            ``mask`` (resolved bins), ``z`` (|difference| in standard errors), ``rel``
            (pdf / reference - 1) and ``l1`` (integrated |difference| over the resolved bins,
            a fraction of all time).

        Raises
        ------
        ValueError
            With fewer than 2 runs (no standard errors), a pdf of the wrong length, or no
            resolved bin.
        """
        if self.runs < 2:
            raise ValueError(f"compare_pdf needs >= 2 runs for standard errors, not {self.runs}")
        pdf = self._check_pdf(pdf)
        ok = self.resolved(max_rel_sem)
        if not ok.any():
            raise ValueError(
                f"no bin is resolved to a relative standard error "
                f"{max_rel_sem:g}: run the reference longer"
            )
        m, s = self.velocity_pdf[ok], self.velocity_pdf_sem[ok]
        w = np.diff(self.edges)[ok]
        return {
            "mask": ok,
            "z": np.abs(pdf[ok] - m) / s,
            "rel": pdf[ok] / m - 1.0,
            "l1": float(np.sum(np.abs(pdf[ok] - m) * w)),
        }

    def statistical_agreement(
        self,
        pdf: np.ndarray,
        stuck_fraction: float,
        alpha: float = 1e-3,
        moving_share: float = 0.99,
    ) -> dict:
        """Whether a P(v) and a stuck fraction agree with the reference *within its
        statistical error*, with no allowance for anything else.

        The test: on the :meth:`bulk` bins (from 1e-6 rad/s up to ``moving_share`` of the
        moving time), every ``|pdf - mean| / sem`` is at most the Student-t quantile with
        ``runs - 1`` degrees of freedom at the two-sided level ``alpha / bins`` (Bonferroni:
        the chance that a density equal to the expected one fails on *any* bin is at most
        ``alpha``), and the stuck fraction's ``|difference| / sem`` is at most the quantile
        at ``alpha``.  The runs must be independent (they are: one random stream each).

        Parameters
        ----------
        pdf : ndarray, shape (bins,)
            The density to test on :attr:`edges`, (rad/s)^-1, as a fraction of all time.
        stuck_fraction : float
            Its stuck fraction (fraction of time).
        alpha : float
            False-alarm rate of each of the two tests, in (0, 1).
        moving_share : float
            Share of the moving time the tested bins cover, see :meth:`bulk`.

        Returns
        -------
        dict
            ``passed`` (bool), ``z`` (per tested bin), ``max_z``, ``critical`` (the bins'
            bound), ``chi2_per_bin`` (mean z^2: ~ (runs-1)/(runs-3) for an exact density),
            ``bins``, ``stuck_z``, ``stuck_critical``, ``max_rel`` (largest |pdf/mean - 1|).

        Raises
        ------
        ValueError
            With fewer than 4 runs (the t law needs >= 3 degrees of freedom for a finite
            chi2_per_bin), alpha outside (0, 1), a pdf of the wrong length, no tested bin or
            no scatter of the stuck fraction.
        """
        if self.runs < 4:
            raise ValueError(f"statistical_agreement needs >= 4 runs, not {self.runs}")
        pdf = self._check_pdf(pdf)
        if not self.stuck_fraction_sem > 0.0:
            raise ValueError(
                "the runs' stuck fractions are all equal: no standard error to test against"
            )
        ok = self.bulk(moving_share)
        n = int(ok.sum())
        if n == 0:
            raise ValueError("no bin is resolved: run the reference longer")
        m, s = self.velocity_pdf[ok], self.velocity_pdf_sem[ok]
        z = (pdf[ok] - m) / s
        crit, crit1 = self.t_bound(alpha, n), self.t_bound(alpha)
        zs = float((stuck_fraction - self.stuck_fraction) / self.stuck_fraction_sem)
        max_z = float(np.abs(z).max())
        return {
            "passed": bool(max_z <= crit and abs(zs) <= crit1),
            "z": z,
            "max_z": max_z,
            "critical": crit,
            "chi2_per_bin": float(np.mean(z * z)),
            "bins": n,
            "stuck_z": zs,
            "stuck_critical": crit1,
            "max_rel": float(np.abs(pdf[ok] / m - 1.0).max()),
        }


def monte_carlo_reference(
    scene: str,
    V: float,
    *,
    runs: int,
    duration: float,
    effects: str | None = None,
    seed: int = 1000,
    dt_divisor: float = 1.0,
    trajectories: int | None = None,
    threads: int = 2,
) -> MonteCarloReference:
    """Run ``runs`` independent Monte-Carlo runs of a scene at drive ``V``.

    Parameters
    ----------
    scene : str
        Preset name or scene file.
    V : float
        Drive velocity, rad/s.
    runs : int
        Independent runs (each its own random streams), >= 1; the standard errors need >= 2.
    duration : float
        Simulated time per run, s.
    effects : str, optional
        Comma-separated effects, replacing the scene's.
    seed : int
        Root seed.
    dt_divisor : float
        The base step is the automatic one divided by this (>= 1): a reference with the
        integrator's time-step error reduced, e.g. at small velocities where it is largest.
    trajectories : int, optional
        Trajectories per run (pooled within a run); default the scene's.
    threads : int
        Worker threads (the results do not depend on it).

    Returns
    -------
    MonteCarloReference

    Raises
    ------
    SceneError
        A bad argument (a :class:`ValueError`; see :mod:`stickslip.inputs`).

    Notes
    -----
    The base step is always the automatic one divided by ``dt_divisor`` (a ``dt`` set in the
    scene is replaced), and the root seed is ``seed`` (not the scene's), so that references
    for different scenes are built alike.
    """
    import stickslip as ss
    from ..monte_carlo.effects import automatic_dt

    V = reference_arguments(scene, V, runs, duration, dt_divisor, trajectories, threads)
    over = {"V": V} if effects is None else {"V": V, "effects": effects}
    dt = automatic_dt(ss.load_scene(scene, over), V) / dt_divisor
    over.update(
        {
            "V": ",".join([repr(float(V))] * runs),
            "duration": duration,
            "seed": seed,
            "dt": dt,
            "observe": "velocity_pdf",
        }
    )
    if trajectories is not None:
        over["trajectories"] = trajectories
    res = ss.simulate(ss.load_scene(scene, over), threads=threads)
    edges = [np.asarray(r.velocity_pdf["edges"], float) for r in res.runs]
    if any(not np.array_equal(e, edges[0]) for e in edges):
        raise AssertionError("runs of one scene with different velocity bins")  # a bug
    return MonteCarloReference(
        V=float(V),
        dt=float(dt),
        duration=float(duration),
        stuck_fractions=np.array([r.stuck_fraction for r in res.runs]),
        densities=np.array([r.velocity_pdf["density"] for r in res.runs]),
        edges=edges[0],
    )

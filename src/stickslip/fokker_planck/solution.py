"""The stationary solution of a Fokker-Planck form: its masses, marginals, P(v) on any bins and
the checks of its resolution (:class:`FokkerPlanckSolution`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .discretisation import Discretisation


def log_edges(v_min: float, v_max: float, bins_per_decade: int) -> np.ndarray:
    """Logarithmic velocity-histogram edges from v_min to v_max (rad/s).

    ``round(bins_per_decade * log10(v_max / v_min))`` bins (at least 1), the same convention
    as the Monte Carlo histograms.
    """
    nb = max(1, int(round(bins_per_decade * np.log10(v_max / v_min))))
    return np.geomspace(v_min, v_max, nb + 1)


def _has_sliding_f_law(disc: Discretisation) -> bool:
    """Whether f can be read off the cells (the 3-D (v, x, u) form: f = k x - u)."""
    return disc.dimension == 3 and disc.coords[1:] == ("x", "u")


@dataclass
class FokkerPlanckSolution:
    """Stationary (or evolved) Fokker-Planck density of one scene at one drive.

    Attributes
    ----------
    disc : Discretisation
        Grid, generator and layout.
    masses : ndarray
        Probability in each unknown (moving cells, then stuck cells); sums to 1.
    stats : dict
        Solver information: ``dimension``, ``form``, ``grid`` (cells per axis), ``unknowns``,
        ``nnz``, ``method``, ``wall_time`` (s), ``residual`` (``|G m|_1 / |diag(G) m|_1``),
        ``mass_error`` (``|sum m - 1|``), ``min_density`` (smallest mass before clipping),
        ``negative_mass`` (total clipped, see :func:`clip_negative_masses`),
        ``boundary_mass`` (per side), ``mean_velocity_defect``.
    """

    disc: Discretisation
    masses: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)

    # --- basic quantities ---------------------------------------------------------------
    @property
    def V(self) -> float:
        """Drive velocity (rad/s)."""
        return float(self.disc.params["V"])

    @property
    def dimension(self) -> int:
        return self.disc.dimension

    @property
    def coords(self) -> tuple[str, ...]:
        """Axis names of the moving density (``("v",)``, ``("v", "u")`` or ``("v", "f", "x")``)."""
        return self.disc.coords

    def edges(self, name: str) -> np.ndarray:
        """Cell edges of axis ``name`` (v in rad/s, f and u in N m, x in rad)."""
        return self.disc.axes[name].edges

    def centers(self, name: str) -> np.ndarray:
        """Cell centres of axis ``name``."""
        return self.disc.axes[name].centers

    @property
    def moving(self) -> np.ndarray:
        """Moving masses, array over the axes ``coords`` (dimensionless, time fraction)."""
        return self.disc.split(self.masses)[0]

    @property
    def stuck(self) -> np.ndarray | None:
        """Stuck masses over the transverse axes (``coords[1:]``); None in 1-D."""
        return self.disc.split(self.masses)[1]

    @property
    def joint_density(self) -> np.ndarray:
        """Moving density per unit cell volume (units 1/(rad/s * [f] * [x]))."""
        vol = np.ones(self.moving.shape)
        for i, name in enumerate(self.coords):
            w = self.disc.axes[name].widths
            shape = [1] * vol.ndim
            shape[i] = w.size
            vol = vol * w.reshape(shape)
        return self.moving / vol

    @property
    def stuck_fraction(self) -> float:
        """Fraction of time at v = 0 (the atom of the velocity distribution); 0 in 1-D,
        where the overdamped plate has no finite stick phase."""
        q = self.stuck
        return 0.0 if q is None else float(q.sum())

    @property
    def mean_velocity(self) -> float:
        """Time-averaged velocity, rad/s (stuck time counts as v = 0)."""
        p = self.moving
        pv = p.reshape(p.shape[0], -1).sum(axis=1)
        return float(np.dot(self.disc.v_mean, pv))

    # --- distributions ------------------------------------------------------------------
    def velocity_cdf_moving(self, v: float | np.ndarray) -> float | np.ndarray:
        """Moving mass below v (rad/s): the fraction of all time spent moving slower than v.

        Exact at the v cell edges (the cell masses); in between, the monotone cubic (PCHIP)
        through those values in log v, so the density it implies is non-negative and smooth
        across cells.  A piecewise-uniform density instead makes P(v) on bins finer than the
        cells alternate by +-10 % from bin to bin (the mapped v cells near 1e-3 rad/s span
        about two of the Monte Carlo's 10-per-decade bins).  The first cell [0, v_lo] is
        uniform.
        """
        from scipy.interpolate import PchipInterpolator

        p = self.moving
        pv = p.reshape(p.shape[0], -1).sum(axis=1)
        e = self.disc.axes["v"].edges
        cum = np.concatenate([[0.0], np.cumsum(pv)])
        shape = np.shape(v)
        v = np.atleast_1d(np.asarray(v, float))
        out = np.interp(v, e[:2], cum[:2])
        hi = v > e[1]
        if np.any(hi):
            cdf = PchipInterpolator(np.log(e[1:]), cum[1:], extrapolate=False)
            out[hi] = cdf(np.log(np.minimum(v[hi], e[-1])))
        return float(out[0]) if shape == () else out.reshape(shape)

    def velocity_pdf(self, edges: np.ndarray) -> np.ndarray:
        """Continuous part of the velocity distribution averaged over bins.

        Parameters
        ----------
        edges : array_like
            Bin edges in rad/s (ascending, > 0 for logarithmic bins).

        Returns
        -------
        ndarray
            Density per unit v (s/rad) as a fraction of *all* time, so that
            ``sum(density * diff(edges)) + stuck_fraction = 1`` up to the moving mass outside
            the edges.
        """
        edges = np.asarray(edges, float)
        return np.diff(self.velocity_cdf_moving(edges)) / np.diff(edges)

    def marginal(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Marginal density of one coordinate, moving plus stuck mass.

        Parameters
        ----------
        name : str
            ``"v"`` (moving part only; the stuck atom is :attr:`stuck_fraction`), or one of
            :attr:`coords` (``"u"`` in 2-D, ``"x"`` or ``"u"`` in the 3-D (v, x, u) form); the
            Hermite form's solution also gives ``"f"`` and ``"x"`` (from its modes). Another
            name raises ``KeyError`` naming the coordinates there are.

        Returns
        -------
        edges, density : ndarray
            Cell edges and density per unit of the coordinate, total integral 1 (v: 1 minus
            the stuck fraction).
        """
        if name not in self.coords:
            raise KeyError(
                f"no coordinate {name!r}; this {self.dimension}-D solution has "
                f"{', '.join(self.coords)}"
            )
        i = self.coords.index(name)
        p = self.moving
        axes = tuple(j for j in range(p.ndim) if j != i)
        mass = p.sum(axis=axes) if axes else p.copy()
        if name != "v" and self.stuck is not None:
            q = self.stuck
            qaxes = tuple(j for j in range(q.ndim) if j != i - 1)
            mass = mass + (q.sum(axis=qaxes) if qaxes else q)
        ax = self.disc.axes[name]
        return ax.edges.copy(), mass / ax.widths

    def stuck_marginal(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Density of the stuck mass along one transverse coordinate."""
        if self.stuck is None or name == "v":
            raise KeyError(f"no stuck density along {name!r}")
        i = self.coords.index(name) - 1
        q = self.stuck
        qaxes = tuple(j for j in range(q.ndim) if j != i)
        mass = q.sum(axis=qaxes) if qaxes else q
        ax = self.disc.axes[name]
        return ax.edges.copy(), mass / ax.widths

    def sliding_f_moments(self) -> tuple[float, float, float]:
        """Mean and variance of the random friction per unit slip, and the variance's relative
        error against the exact law (3-D forms).

        In the slip angle theta (d theta = v dt) the random friction is an Ornstein-Uhlenbeck
        process, ``df = -a f d theta + sqrt(D) dW_theta``, whatever v does; so f weighted by
        the velocity, ``sum v m g(f) / sum v m``, is exactly N(0, D / 2a).  The excess variance
        measures how much the grid smears f (the x flux and u chain of the (v, x, u) form).

        Returns
        -------
        mean : float
            N m.
        variance : float
            (N m)^2.
        variance_error : float
            ``variance / (D / 2a) - 1``.
        """
        d = self.disc
        if not _has_sliding_f_law(d):
            raise ValueError(f"sliding_f_moments needs a 3-D (v, x, u) solution, not {d.coords}")
        k, D, a = d.params["k"], d.params["D"], d.params["a"]
        c1, c2 = d.axes[d.coords[1]].centers, d.axes["u"].centers
        f = (
            k * c1[:, None] - c2[None, :]
            if d.coords[1] == "x"
            else np.broadcast_to(c1[:, None], (c1.size, c2.size))
        )
        w = np.tensordot(d.axes["v"].centers, self.moving, axes=(0, 0))  # v-weighted, (n1, n2)
        W = w.sum()
        mean = float((w * f).sum() / W)
        var = float((w * (f - mean) ** 2).sum() / W)
        return mean, var, var / (D / (2.0 * a)) - 1.0

    def boundary_mass(self) -> dict[str, float]:
        """Mass in the two outermost cells of each truncated side."""
        return {side: float(self.masses[ix].sum()) for side, ix in self.disc.boundary.items()}

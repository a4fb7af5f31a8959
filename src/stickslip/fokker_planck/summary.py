"""Per-drive summaries for the command line, and figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..inputs import summary_arguments
from ..jsondata import to_json_data
from .solution import FokkerPlanckSolution, log_edges
from .stationary import solve_stationary

__all__ = ["fp_summary", "plot_fp"]


def fp_summary(scene, grid: dict[str, Any] | None = None, keep: bool = False) -> dict[str, Any]:
    """Stationary Fokker-Planck results for every drive of a scene (JSON-ready).

    Parameters
    ----------
    scene : stickslip.scene.Scene, str or Path
        The scene (or a preset name / TOML path); one stationary solve per ``scene.drives``.
    grid : dict, optional
        Grid overrides (default ``scene.fp``).
    keep : bool
        Also return the :class:`FokkerPlanckSolution` objects under ``"solutions"`` (not
        JSON-serialisable).

    Returns
    -------
    dict
        ``{"scene": {...resolved...}, "runs": [per-V dict, ...]}`` with per-V dicts
        ``{"V" (rad/s), "stuck_fraction", "mean_velocity" (rad/s),
        "velocity_pdf": {"edges" (rad/s), "density" (s/rad, fraction of all time)},
        "solver": stats}``.  The edges are logarithmic from ``run.v_min`` to ``run.v_max``
        with ``run.bins_per_decade`` bins per decade, as in the Monte Carlo.
    """
    scene, grid = summary_arguments(scene, grid, keep)
    edges = log_edges(scene.run["v_min"], scene.run["v_max"], scene.run["bins_per_decade"])
    runs, sols = [], []
    for V in scene.drives:
        sol = solve_stationary(scene, V, grid)
        runs.append(
            {
                "V": float(V),
                "stuck_fraction": sol.stuck_fraction,
                "mean_velocity": sol.mean_velocity,
                "velocity_pdf": {
                    "edges": edges.tolist(),
                    "density": sol.velocity_pdf(edges).tolist(),
                },
                "solver": to_json_data(sol.stats),
            }
        )
        sols.append(sol)
    out: dict[str, Any] = {"scene": scene.to_dict(), "runs": runs}
    if keep:
        out["solutions"] = sols
    return out


def _fp_curves(result, edges):
    """The solutions of :func:`plot_fp`'s ``result`` and its P(v) curves, as (V, edges, density,
    stuck fraction) in rad/s, rad/s, s/rad and a fraction of time."""
    if isinstance(result, dict):
        curves = [
            (
                r["V"],
                np.asarray(r["velocity_pdf"]["edges"]),
                np.asarray(r["velocity_pdf"]["density"]),
                r["stuck_fraction"],
            )
            for r in result["runs"]
        ]
        sols: list[FokkerPlanckSolution] = []
    else:
        sols = [result] if isinstance(result, FokkerPlanckSolution) else list(result)
        curves = []
        for s in sols:
            e = edges if edges is not None else log_edges(1e-6, s.edges("v")[-1], 10)
            curves.append((s.V, np.asarray(e), s.velocity_pdf(e), s.stuck_fraction))
    return sols, curves


def _plot_joint(fig, axs, s: FokkerPlanckSolution) -> None:
    """The joint density in (v, last coordinate) and the marginals of ``s`` on ``axs[0, 1:]``."""
    dens = s.moving
    other = s.coords[-1]
    vm = np.concatenate([[s.edges("v")[1] * 0.5], s.edges("v")[1:]])
    pvx = dens.sum(axis=1) if dens.ndim == 3 else dens
    wv, wx = np.diff(s.edges("v")), np.diff(s.edges(other))
    img = pvx / wv[:, None] / wx[None, :]
    ax = axs[0, 1]
    pc = ax.pcolormesh(
        s.edges(other), vm, np.log10(np.maximum(img, 1e-12)), shading="flat", cmap="viridis"
    )
    ax.set_yscale("log")
    ax.set_xlabel(f"{other} ({s.disc.axes[other].unit})")
    ax.set_ylabel("v (rad/s)")
    ax.set_title(f"log10 density, (v, {other}), V = {s.V:g}")
    fig.colorbar(pc, ax=ax)
    ax = axs[0, 2]
    for name in s.coords[1:]:
        e, d = s.marginal(name)
        ax.plot(0.5 * (e[1:] + e[:-1]), d, label=f"{name} (all)")
        e, d = s.stuck_marginal(name)
        ax.plot(0.5 * (e[1:] + e[:-1]), d, "--", label=f"{name} (stuck)")
    ax.set_xlabel("coordinate")
    ax.set_ylabel("marginal density")
    ax.legend(fontsize=7)


def plot_fp(
    result: FokkerPlanckSolution | Sequence[FokkerPlanckSolution] | dict[str, Any],
    path: str | Path | None = None,
    edges: np.ndarray | None = None,
):
    """Figure of P(v) on log axes and, for solutions, projections of the joint density.

    Parameters
    ----------
    result : FokkerPlanckSolution, list of them, or an :func:`fp_summary` dict
        What to plot.  A summary dict gives the P(v) panel only.
    path : str or Path, optional
        Where to save (format from the suffix); the figure is returned either way.
    edges : array_like, optional
        Velocity bins for solutions (rad/s); default 10 per decade from 1e-6 to the grid end.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    sols, curves = _fp_curves(result, edges)
    ncol = 1 + (2 if sols and sols[0].dimension > 1 else 0)
    fig, axs = plt.subplots(1, ncol, figsize=(4.5 * ncol, 3.8), squeeze=False)
    ax = axs[0, 0]
    for V, e, d, sf in curves:
        c = np.sqrt(e[1:] * e[:-1])
        ok = d > 0
        ax.loglog(c[ok], d[ok], "o-", ms=3, label=f"V = {V:g} rad/s, stuck {sf:.3f}")
    ax.set_xlabel("v (rad/s)")
    ax.set_ylabel("P(v) (s/rad, fraction of all time)")
    ax.set_title("Fokker-Planck velocity PDF")
    ax.legend(fontsize=7)
    if ncol > 1:
        _plot_joint(fig, axs, sols[0])
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig

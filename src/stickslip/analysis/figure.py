"""The fit's figure (``fit.png``): the signal against the fitted model, side by side."""

from __future__ import annotations

import numpy as np

from .statistics import LNV_BINS, ChunkRecord

__all__ = ["plot_fit", "residual_spectrum"]


def residual_spectrum(rec: ChunkRecord, dtheta: float) -> tuple[np.ndarray, np.ndarray]:
    """(q 1/rad, two-sided density N^2 m^2 rad) of the friction residual along theta: the
    Blackman-Tukey estimate from its correlation up to the accumulated lag (Bartlett window)."""
    c = rec.r_sums / np.maximum(rec.r_counts, 1)
    m = np.arange(len(c))
    cw = c * (1 - m / len(c))
    q = np.linspace(0.0, np.pi / dtheta / 4, 200)[1:]
    S = dtheta * (cw[0] + 2 * np.cos(np.outer(q, m[1:] * dtheta)) @ cw[1:])
    return q, S


def plot_fit(figure: dict, path) -> None:
    """Data against the fitted model, side by side: P(v), P(T), P(S), the friction curve and
    the friction residual's spectrum along theta."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data, model, design = figure["data"], figure["model"], figure["design"]
    fig, axes = plt.subplots(1, 5, figsize=(22, 4.2))
    for rec, style, label in ((data, "k.", "signal"), (model, "C1-", "fitted model")):
        # P(v) per unit v, as a fraction of all time, over 10 merged ln v bins
        c = rec.lnv_counts.reshape(-1, 10).sum(1)
        e = np.exp(LNV_BINS[::10])
        dens = c / (rec.samples * np.diff(e))
        keep = dens > 0
        axes[0].loglog(np.sqrt(e[:-1] * e[1:])[keep], dens[keep], style, label=label)
        for ax, vals in ((axes[1], rec.durations), (axes[2], rec.sizes)):
            vals = vals[vals > 0]
            if len(vals) < 2:
                continue
            edges = np.geomspace(vals.min(), vals.max(), 25)
            h, _ = np.histogram(vals, edges, density=True)
            ok = h > 0
            ax.loglog(np.sqrt(edges[:-1] * edges[1:])[ok], h[ok], style, label=label)
        cen = np.sqrt(design.residual_edges[:-1] * design.residual_edges[1:])
        ok = rec.fine_counts > 20
        axes[3].semilogx(cen[ok], rec.fine_sums[ok] / rec.fine_counts[ok], style, label=label)
        q, S = residual_spectrum(rec, design.dtheta)
        ok = S > 0
        axes[4].loglog(q[ok], S[ok], style, label=label)
    titles = [
        ("v (rad/s)", "P(v) (s/rad, of all time)", "velocity in slips"),
        ("T (s)", "P(T) (1/s)", "slip duration"),
        ("S (rad)", "P(S) (1/rad)", "slip size"),
        ("v (rad/s)", "torque - I dv/dt (N m)", "friction curve"),
        ("q (1/rad)", "S(q) (N^2 m^2 rad, two-sided)", "friction less its mean at v, along theta"),
    ]
    for ax, (xl, yl, t) in zip(axes, titles):
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(t, fontsize=10)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

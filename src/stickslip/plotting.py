"""Figures in the style of the paper: P(v), P(S), P(T) for several V on log axes, vertically
shifted for clarity (Figs. 1-3), the friction-velocity curve (Fig. 4a) and the force spectrum
(Fig. 4b, two-sided convention)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import LogFormatter, NullLocator

#: Vertical shift between successive drives (a factor, as in the paper's figures).
SHIFT = 10.0

#: Figure size (inches) and resolution (dots per inch) of the summary figures.
FIGSIZE, DPI = (5.5, 4.5), 120

#: zlib level of the PNG files: 1 instead of Pillow's 6 takes a sixth off a figure's CPU
#: time for files ~15 % larger (~40 kB each).
PNG_OPTIONS = {"pil_kwargs": {"compress_level": 1}}

_SUPERSCRIPT = str.maketrans(
    "-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079"
)


class _LogLabels(LogFormatter):
    """Log-axis tick labels in plain text, 10⁻³ and 2×10⁻³: matplotlib's default writes
    them in mathtext, whose parser took half of the figures' time. Which ticks get a label is
    matplotlib's choice (:class:`matplotlib.ticker.LogFormatter`)."""

    def _num_to_string(self, x, vmin, vmax):
        e = math.floor(math.log10(x) + 1e-9)
        m = round(x / 10.0**e, 6)
        power = f"10{str(e).translate(_SUPERSCRIPT)}"
        return power if m == 1 else f"{m:g}\u00d7{power}"


def _figure(figsize=FIGSIZE, left=0.16, bottom=0.12, right=0.97, top=0.92):
    """A figure with one axes and fixed margins (no pyplot, no tight layout: a layout pass
    draws every text once more)."""
    fig = Figure(figsize=figsize)
    fig.subplots_adjust(left=left, bottom=bottom, right=right, top=top)
    return fig, fig.add_subplot()


def _log_labels(ax, x=True, y=True):
    """Plain-text labels (:class:`_LogLabels`) on the log axes named; minor ticks only on an
    axis spanning under two decades (each tick is a few artists: on wide axes they were most of
    a figure's drawing time, and such an axis is read from its decades)."""
    for on, axis, limits in ((x, ax.xaxis, ax.get_xlim), (y, ax.yaxis, ax.get_ylim)):
        if not on:
            continue
        axis.set_major_formatter(_LogLabels(labelOnlyBase=False))
        lo, hi = sorted(limits())
        if lo > 0 and hi / lo > 100.0:
            axis.set_minor_locator(NullLocator())
        else:
            axis.set_minor_formatter(_LogLabels(labelOnlyBase=False))


def _title(ax, text):
    """The axes' title at its usual place above the frame, given explicitly: left to matplotlib,
    the title's position is found from the bounding box of the top axis, which lays out every
    tick a second time (a third of a figure's drawing)."""
    ax.set_title(text, y=1.0)


def _centers(edges):
    edges = np.asarray(edges)
    return np.sqrt(edges[:-1] * edges[1:])


def _shifted_pdf(ax, curves, xlabel, ylabel, title):
    """curves: list of (label, edges, density); curve i is multiplied by SHIFT**i."""
    for i, (label, edges, density) in enumerate(curves):
        density = np.asarray(density, dtype=float)
        keep = density > 0
        if not keep.any():
            continue
        x = _centers(edges)[keep]
        ax.loglog(
            x,
            density[keep] * SHIFT**i,
            "o-",
            ms=3,
            lw=1,
            label=f"{label}" + (f" (×{SHIFT:g}$^{i}$)" if i else ""),
        )
    _log_labels(ax)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    _title(ax, title)
    ax.legend(fontsize=8)


def plot_summary(summary: dict, out_dir: Path | None, path_for=None) -> list[Path]:
    """Write the figures of a ``summary.json``-like dict; returns the paths.

    Each figure ``name`` (``velocity_pdf.png``, ...) goes to ``out_dir / name``, or to
    ``path_for(name)`` when that callable is given (the command line's temporary files).
    """
    runs = summary["runs"]
    written = []

    def save(fig, name):
        path = path_for(name) if path_for is not None else Path(out_dir) / name
        fig.savefig(path, dpi=DPI, **PNG_OPTIONS)
        written.append(path)

    if any("velocity_pdf" in r for r in runs):
        fig, ax = _figure()
        _shifted_pdf(
            ax,
            [
                (f"V = {r['V']:g} rad/s", r["velocity_pdf"]["edges"], r["velocity_pdf"]["density"])
                for r in runs
                if "velocity_pdf" in r
            ],
            "v (rad/s)",
            "P(v) (s/rad), moving part",
            "Velocity distribution",
        )
        save(fig, "velocity_pdf.png")
    if any("slips" in r for r in runs):
        for key, xlabel, name, title in (
            ("size_pdf", "S (rad)", "size_pdf.png", "Slip sizes"),
            ("duration_pdf", "T (s)", "duration_pdf.png", "Slip durations"),
        ):
            fig, ax = _figure()
            _shifted_pdf(
                ax,
                [
                    (f"V = {r['V']:g} rad/s", r["slips"][key]["edges"], r["slips"][key]["density"])
                    for r in runs
                    if "slips" in r
                ],
                xlabel,
                f"P({xlabel[0]})",
                title,
            )
            save(fig, name)
    if any("friction_curve" in r for r in runs):
        fig, ax = _figure()
        for r in runs:
            if "friction_curve" not in r:
                continue
            fc = r["friction_curve"]
            m = np.array([np.nan if v is None else v for v in fc["mean_friction"]], dtype=float)
            keep = np.isfinite(m)
            ax.semilogx(_centers(fc["edges"])[keep], m[keep], "o-", ms=3, label=f"V = {r['V']:g}")
        _log_labels(ax, y=False)
        ax.set_xlabel("v (rad/s)")
        ax.set_ylabel(r"$\langle k x - I\,dv/dt \rangle$ (N m)")
        _title(ax, "Mean friction against velocity")
        ax.legend(fontsize=8)
        save(fig, "friction_curve.png")
    if any("force_spectrum" in r for r in runs):
        fig, ax = _figure()
        for r in runs:
            if "force_spectrum" not in r:
                continue
            sp = r["force_spectrum"]
            q, S = np.asarray(sp["q"]), np.asarray(sp["density"])
            ax.loglog(q[1:], S[1:], lw=1, label=f"V = {r['V']:g}")
        params = summary["scene"]["parameters"]
        if "a" in params and "D" in params and params["a"] > 0:
            q = np.logspace(-1, 3, 200)
            ax.loglog(q, params["D"] / (params["a"] ** 2 + q**2), "k--", label="D/(a²+q²)")
        _log_labels(ax)
        ax.set_xlabel("q (1/rad)")
        ax.set_ylabel(r"two-sided $S(q)$ (N$^2$m$^2$ rad)")
        _title(ax, "Spectrum of the random friction along θ")
        ax.legend(fontsize=8)
        save(fig, "force_spectrum.png")
    return written


def plot_trace(trace: np.ndarray, definition: dict, path: Path) -> Path:
    """The sensor's velocity (finite difference over its window) against time, with its two
    thresholds; ``trace`` columns are t (s) and measured theta (rad)."""
    from .detection import sensor_velocity

    t, v = sensor_velocity(trace[:, 0], trace[:, 1], definition["window"])
    fig, ax = _figure(figsize=(7, 3), left=0.11, bottom=0.17, right=0.98, top=0.95)
    ax.plot(t - trace[0, 0], v, lw=0.5)
    ax.axhline(definition["threshold"], color="r", lw=0.8, ls="--", label="threshold")
    ax.axhline(definition["low_threshold"], color="r", lw=0.8, ls=":", label="low threshold")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("measured v (rad/s)")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=DPI, **PNG_OPTIONS)
    return path


def plot_velocity_comparison(fp_summary: dict, mc_summary: dict | None, path: Path) -> Path:
    """P(v) from the Fokker-Planck solution (lines) with the Monte-Carlo histogram over it
    (points) where a Monte-Carlo summary with the same V is given; shifted per V."""
    fig, ax = _figure()
    mc_runs = {r["V"]: r for r in (mc_summary or {}).get("runs", []) if "velocity_pdf" in r}
    for i, r in enumerate(fp_summary["runs"]):
        e, d = np.asarray(r["velocity_pdf"]["edges"]), np.asarray(r["velocity_pdf"]["density"])
        keep = d > 0
        (line,) = ax.loglog(
            _centers(e)[keep],
            d[keep] * SHIFT**i,
            "-",
            label=f"FP V = {r['V']:g} (stuck {r['stuck_fraction']:.3f})",
        )
        if r["V"] in mc_runs:
            m = mc_runs[r["V"]]
            me, md = (
                np.asarray(m["velocity_pdf"]["edges"]),
                np.asarray(m["velocity_pdf"]["density"]),
            )
            k = md > 0
            ax.loglog(
                _centers(me)[k],
                md[k] * SHIFT**i,
                "o",
                ms=3,
                color=line.get_color(),
                label=f"MC (stuck {m['stuck_fraction']:.3f})",
            )
    ax.set_xlabel("v (rad/s)")
    ax.set_ylabel("P(v) (s/rad), moving part, shifted ×10 per V")
    _title(ax, "Velocity distribution: Fokker–Planck and Monte Carlo")
    _log_labels(ax)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=DPI, **PNG_OPTIONS)
    return Path(path)

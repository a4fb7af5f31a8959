"""Figures in the style of the paper: P(v), P(S), P(T) for several V on log axes, vertically
shifted for clarity (Figs. 1-3), the friction-velocity curve (Fig. 4a) and the force spectrum
(Fig. 4b, two-sided convention)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: Vertical shift between successive drives (a factor, as in the paper's figures).
SHIFT = 10.0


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
        ax.loglog(x, density[keep] * SHIFT**i, "o-", ms=3, lw=1,
                  label=f"{label}" + (f" (×{SHIFT:g}$^{i}$)" if i else ""))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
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
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)

    if any("velocity_pdf" in r for r in runs):
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        _shifted_pdf(ax, [(f"V = {r['V']:g} rad/s", r["velocity_pdf"]["edges"],
                           r["velocity_pdf"]["density"]) for r in runs if "velocity_pdf" in r],
                     "v (rad/s)", "P(v) (s/rad), moving part", "Velocity distribution")
        save(fig, "velocity_pdf.png")
    if any("slips" in r for r in runs):
        for key, xlabel, name, title in (
            ("size_pdf", "S (rad)", "size_pdf.png", "Slip sizes"),
            ("duration_pdf", "T (s)", "duration_pdf.png", "Slip durations"),
        ):
            fig, ax = plt.subplots(figsize=(5.5, 4.5))
            _shifted_pdf(ax, [(f"V = {r['V']:g} rad/s", r["slips"][key]["edges"],
                               r["slips"][key]["density"]) for r in runs if "slips" in r],
                         xlabel, f"P({xlabel[0]})", title)
            save(fig, name)
    if any("friction_curve" in r for r in runs):
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        for r in runs:
            if "friction_curve" not in r:
                continue
            fc = r["friction_curve"]
            m = np.array([np.nan if v is None else v for v in fc["mean_friction"]], dtype=float)
            keep = np.isfinite(m)
            ax.semilogx(_centers(fc["edges"])[keep], m[keep], "o-", ms=3, label=f"V = {r['V']:g}")
        ax.set_xlabel("v (rad/s)")
        ax.set_ylabel(r"$\langle k x - I\,dv/dt \rangle$ (N m)")
        ax.set_title("Mean friction against velocity")
        ax.legend(fontsize=8)
        save(fig, "friction_curve.png")
    if any("force_spectrum" in r for r in runs):
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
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
        ax.set_xlabel("q (1/rad)")
        ax.set_ylabel(r"two-sided $S(q)$ (N$^2$m$^2$ rad)")
        ax.set_title("Spectrum of the random friction along θ")
        ax.legend(fontsize=8)
        save(fig, "force_spectrum.png")
    return written


def plot_trace(trace: np.ndarray, definition: dict, path: Path) -> Path:
    """The sensor's velocity (finite difference over its window) against time, with its two
    thresholds; ``trace`` columns are t (s) and measured theta (rad)."""
    from .observers import sensor_velocity

    t, v = sensor_velocity(trace[:, 0], trace[:, 1], definition["window"])
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t - trace[0, 0], v, lw=0.5)
    ax.axhline(definition["threshold"], color="r", lw=0.8, ls="--", label="threshold")
    ax.axhline(definition["low_threshold"], color="r", lw=0.8, ls=":", label="low threshold")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("measured v (rad/s)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_velocity_comparison(fp_summary: dict, mc_summary: dict | None, path: Path) -> Path:
    """P(v) from the Fokker-Planck solution (lines) with the Monte-Carlo histogram over it
    (points) where a Monte-Carlo summary with the same V is given; shifted per V."""
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    mc_runs = {r["V"]: r for r in (mc_summary or {}).get("runs", []) if "velocity_pdf" in r}
    for i, r in enumerate(fp_summary["runs"]):
        e, d = np.asarray(r["velocity_pdf"]["edges"]), np.asarray(r["velocity_pdf"]["density"])
        keep = d > 0
        line, = ax.loglog(_centers(e)[keep], d[keep] * SHIFT**i, "-",
                          label=f"FP V = {r['V']:g} (stuck {r['stuck_fraction']:.3f})")
        if r["V"] in mc_runs:
            m = mc_runs[r["V"]]
            me, md = np.asarray(m["velocity_pdf"]["edges"]), np.asarray(m["velocity_pdf"]["density"])
            k = md > 0
            ax.loglog(_centers(me)[k], md[k] * SHIFT**i, "o", ms=3, color=line.get_color(),
                      label=f"MC (stuck {m['stuck_fraction']:.3f})")
    ax.set_xlabel("v (rad/s)")
    ax.set_ylabel("P(v) (s/rad), moving part, shifted ×10 per V")
    ax.set_title("Velocity distribution: Fokker–Planck and Monte Carlo")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)

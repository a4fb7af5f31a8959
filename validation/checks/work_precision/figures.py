"""The work-precision figures: error against wall or CPU time, log-log."""

from __future__ import annotations

import math

import numpy as np

from validation.checks.work_precision.settings import RESOLVED_SHARE, TARGETS

#: the time axis of each kind of work-precision figure: its label and one panel's size (in)
CLOCKS = {
    "wall": ("wall time (s, 2 cores, shared)", (5.2, 4.2)),
    "cpu": ("CPU s per run / solve (compile excluded)", (6.0, 4.6)),
}


def figure(path, title, panels, clock="wall"):
    """One log-log PNG of error against time (``clock``: a key of CLOCKS), a panel per entry
    of ``panels``: (title, {label: [(error, seconds), ...]}) or (title, series, the
    reference's own error, Monte-Carlo model {factor: fit}), the last two to shade the targets
    the reference does not resolve and draw the model's predicted curves (dotted).

    Series by label: "MC dt sweep ..." the dt sweep, the other "MC ..." a colour each (in the order
    of the model's factors), "FP ...Hermite..." and the other Fokker-Planck forms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xlabel, (width, height) = CLOCKS[clock]
    fig, axes = plt.subplots(1, len(panels), figsize=(width * len(panels), height), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        sub, series, ref_err, model = (*panel, None, None)[:4]
        for i, (f, m) in enumerate(sorted((model or {}).items(), reverse=True)):
            T = np.asarray(m["T_grid"])
            keep = (T >= m["T_range"][0]) & (T <= 100 * m["T_range"][1])
            ax.loglog(
                T[keep] * m["cpu_per_s"],
                np.asarray(m["pred"])[keep],
                ":",
                color=plt.cm.viridis(i / 4.5),
                lw=1,
            )
        mc_i = 0
        for label, pts in series.items():
            pts = [(e, t) for e, t in pts if e and t and math.isfinite(e) and e > 0]
            if not pts:
                continue
            e, t = zip(*sorted(pts, key=lambda x: x[1]))
            if label.startswith("MC dt sweep"):
                fmt, color = "s--", "C2"
            elif label.startswith("MC"):
                fmt, color = "o-", plt.cm.viridis(mc_i / 4.5)
                mc_i += 1
            elif "Hermite" in label:
                fmt, color = "^-", "C3"
            else:
                fmt, color = "v--", "C1"
            ax.loglog(t, e, fmt, color=color, label=label, ms=5)
        for target in TARGETS:
            ax.axhline(target, color="0.85", lw=0.6, zorder=0)
        if ref_err and math.isfinite(ref_err):
            ax.axhspan(
                ax.get_ylim()[0],
                ref_err / RESOLVED_SHARE,
                color="0.9",
                zorder=-1,
                label=f"not resolved (< {ref_err / RESOLVED_SHARE:.2g}: "
                f"{1 / RESOLVED_SHARE:g} x the reference's error)",
            )
        ax.set_xlabel(xlabel)
        ax.set_ylabel("error")
        ax.set_title(sub, fontsize=10)
        ax.legend(fontsize=6.5)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)

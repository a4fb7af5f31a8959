"""The benchmark's JSON report (written atomically, under a lock, the matched study merged
per V) and the matched study's figure."""

from __future__ import annotations

import contextlib
import json

import numpy as np

from stickslip.jsondata import to_json_data
from validation.benchmarks.monte_carlo.matched import (
    add_plain_level_speedups,
    add_speedups,
    matched_study,
)
from validation.benchmarks.monte_carlo.runs import REPORT


def _figure_column(axes, col: int, st: dict) -> None:
    """One V's column of :func:`matched_figure`: the three error panels against CPU."""
    for kind, style in (("ours", "o-"), ("plain", "s--")):
        rows = [r for r in st["levels"] if r["kind"] == kind]
        label = "stickslip kernel" if kind == "ours" else "plain fixed-step loop"
        cpu = [r["cpu_per_1e5s"] for r in rows]
        ax = axes[0, col]
        ax.loglog([max(r["L1_99_bias"], 1e-4) for r in rows], cpu, style, label=label)
        ax = axes[1, col]
        ax.errorbar(
            [100 * r["max_quantile"] for r in rows],
            cpu,
            xerr=[100 * r["max_quantile_se"] for r in rows],
            fmt=style,
            label=label,
            capsize=2,
        )
        ax.set_yscale("log")
        if all("stuck_rel_se" in r for r in rows):  # the stuck fraction's relative error
            ax = axes[2, col]
            ax.errorbar(
                [100 * abs(r["stuck_rel"]) for r in rows],
                cpu,
                xerr=[100 * r["stuck_rel_se"] for r in rows],
                fmt=style,
                label=label,
                capsize=2,
            )
            ax.set_xscale("symlog", linthresh=0.01)
            ax.set_yscale("log")
        for r in rows:
            for ax_, x in (
                (axes[0, col], max(r["L1_99_bias"], 1e-4)),
                (axes[1, col], 100 * r["max_quantile"]),
            ):
                ax_.annotate(
                    f"{r['factor']:g}",
                    (x, r["cpu_per_1e5s"]),
                    fontsize=7,
                    textcoords="offset points",
                    xytext=(3, 3),
                )
    # the plain loop's errors at auto and auto/4: the ratios plain/ours are read there
    for r in st["levels"]:
        if r["kind"] != "plain" or r["factor"] not in (1.0, 0.25):
            continue
        ls = "-." if r["factor"] == 1.0 else (0, (1, 3))
        lab = f"plain at auto x {r['factor']:g}"
        axes[0, col].axvline(max(r["L1_99_bias"], 1e-4), ls=ls, c="C1", lw=0.8, label=lab)
        axes[1, col].axvline(100 * r["max_quantile"], ls=ls, c="C1", lw=0.8, label=lab)
        if "stuck_rel" in r:
            axes[2, col].axvline(100 * abs(r["stuck_rel"]), ls=ls, c="C1", lw=0.8, label=lab)
    noise = float(np.median([r["L1_99_noise"] for r in st["levels"]]))
    axes[0, col].axvline(noise, ls=":", c="grey", label="L1 noise floor")
    axes[0, col].set_title(f"couette-2006, V = {st['V']:g} rad/s")
    axes[0, col].set_xlabel("L1 of P(v | moving), 99 % range, above noise")
    axes[1, col].set_xlabel("max |ln q / q_ref| of slip quantiles (%), +- se")
    axes[2, col].set_xlabel("|stuck fraction error| (%), +- se")
    for r_ in (0, 1, 2):
        axes[r_, col].set_ylabel("CPU s per 1e5 simulated s")
        axes[r_, col].legend(fontsize=7)


def matched_figure(studies, path):
    """CPU per 1e5 simulated s against the error, the kernel and the plain loop, one column per
    V: the P(v) L1 above its noise (the noise floor dotted), and the largest slip-quantile
    |ln ratio| with its standard error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(studies)
    fig, axes = plt.subplots(3, n, figsize=(4.2 * n, 9.6), squeeze=False)
    for col, st in enumerate(studies):
        _figure_column(axes, col, st)
    ref = studies[0].get("reference", {}) if studies else {}
    fig.suptitle(
        "dt / auto dt next to each point; reference: the kernel at auto dt / 16"
        + (f" with C_NOISE = {ref['C_NOISE']:g}" if "C_NOISE" in ref else ""),
        fontsize=9,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def matched_path(V):
    """The study of one V, written by the process that ran it (two ``--matched`` processes at
    different V never write the same file)."""
    return REPORT.parent / f"matched_V{V:g}.json"


def write_atomic(path, data):
    """``data`` as indented JSON at ``path``, replaced in one step (a reader never sees half;
    :func:`stickslip.cli.output.write_atomic`)."""
    from stickslip.cli.output import write_atomic as replace_whole

    text = json.dumps(to_json_data(data), indent=1)
    replace_whole(path, lambda tmp: tmp.write_text(text))


@contextlib.contextmanager
def report_lock():
    """Exclusive lock around a read-modify-write of the shared JSON report."""
    import fcntl

    REPORT.parent.mkdir(parents=True, exist_ok=True)
    with open(REPORT.with_name(REPORT.name + ".lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def main_matched(Vs, quick) -> int:
    """Run :func:`matched_study` for each V, each into its own file (:func:`matched_path`);
    then, under :func:`report_lock`, merge every V's file (and older sections of the JSON for
    a V without one) into the JSON's ``matched_accuracy`` and draw the figure. No V: only
    recompute the ratios and redraw."""
    for V in Vs:
        st = matched_study(V, quick)
        st["quick"] = quick
        write_atomic(matched_path(V), st)
    with report_lock():
        return _merge_matched()


def _merge_matched() -> int:
    report = json.loads(REPORT.read_text()) if REPORT.exists() else {}
    section = {float(k): v for k, v in report.get("matched_accuracy", {}).items()}
    for path in REPORT.parent.glob("matched_V*.json"):
        st = json.loads(path.read_text())
        section[float(st["V"])] = st
    for st in section.values():
        for r in st["levels"]:  # rows from before the noise-subtracted quantile error
            if "max_quantile_bias" not in r:
                d = np.array(list(r["quantile_log_ratio"].values()))
                e = np.array(list(r["quantile_se"].values()))
                r["max_quantile_bias"] = float(np.max(np.sqrt(np.maximum(d * d - e * e, 0))))
                r["worst"] = max(r["L1_99_bias"], r["max_quantile_bias"])
        add_speedups(st)
        st.pop("error_cost_laws", None)
        if all("stuck_bias" in r for r in st["levels"]):
            add_plain_level_speedups(st)
    report["matched_accuracy"] = {f"{k:g}": v for k, v in sorted(section.items())}
    write_atomic(REPORT, report)
    fig = REPORT.parent / "work_precision_mc_vs_plain.png"
    matched_figure([section[k] for k in sorted(section)], fig)
    print(f"\n  wrote {REPORT} and {fig}")
    return 0

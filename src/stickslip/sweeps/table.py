"""A sweep's table (one row per point: its parameters, status and summary scalars; CSV and
Parquet) and its figure (the main scalars against the swept keys)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

from ..cli.output import write_atomic
from .plan import SweepPlan

__all__ = ["TABLE_SCALARS", "build_table", "write_table", "read_table", "plot_sweep"]

#: Quantile levels of the slip durations and sizes in the table (those of the summaries).
QUANTILE_KEYS = ("0.1", "0.25", "0.5", "0.75", "0.9")
#: The summary scalars of a row.
TABLE_SCALARS = (
    "stuck_fraction",
    "mean_velocity",
    "mean_velocity_over_V",
    "simulated_time",
    "slip_count",
    *(f"slip_duration_q{q}" for q in QUANTILE_KEYS),
    *(f"slip_size_q{q}" for q in QUANTILE_KEYS),
    "solver_unknowns",
    "solver_residual",
    "solver_wall_time",
)


def _row(record: dict | None, index: int, plan: SweepPlan) -> dict:
    """One table row: the point's parameters, status and scalars (NaN where absent)."""
    params = plan.points[index]["parameters"]
    row: dict[str, Any] = {"index": index, **params}
    if "V" not in params:
        row["V"] = plan.points[index]["scene"].drives[0]
    row.update(
        {
            "status": "pending",
            "error": None,
            "wall_time": math.nan,
            "worker": None,
            "solver_form": None,
            "warnings": 0,
        }
    )
    row.update({k: math.nan for k in TABLE_SCALARS})
    if record is None:
        return row
    point = record["point"]
    row.update(
        status=point["status"],
        error=point["error"],
        worker=point.get("worker"),
        wall_time=_num(point.get("wall_time")),
        warnings=len(point.get("warnings", [])),
    )
    if not record.get("runs"):
        return row
    run = record["runs"][0]
    row["stuck_fraction"] = _num(run.get("stuck_fraction"))
    row["mean_velocity"] = _num(run.get("mean_velocity"))
    row["mean_velocity_over_V"] = row["mean_velocity"] / run["V"]
    row["simulated_time"] = _num(run.get("simulated_time"))
    slips = run.get("slips")
    if slips is not None:
        row["slip_count"] = float(slips["count"])
        for q in QUANTILE_KEYS:
            row[f"slip_duration_q{q}"] = _num(slips["duration_quantiles"].get(q))
            row[f"slip_size_q{q}"] = _num(slips["size_quantiles"].get(q))
    solver = run.get("solver")
    if solver is not None:
        row["solver_form"] = solver.get("form")
        row["solver_unknowns"] = _num(solver.get("unknowns"))
        row["solver_residual"] = _num(solver.get("residual"))
        row["solver_wall_time"] = _num(solver.get("total_time", solver.get("wall_time")))
    else:
        row["solver_wall_time"] = _num(run.get("wall_time"))
    return row


def _num(x: Any) -> float:
    """``x`` as a float, NaN for None."""
    return math.nan if x is None else float(x)


def build_table(out: Path, plan: SweepPlan):
    """The tidy table (a pandas DataFrame), one row per point by index, from the points' files."""
    import pandas as pd

    from .run import read_point

    rows = [_row(read_point(out, i), i, plan) for i in range(len(plan.points))]
    table = pd.DataFrame(rows)
    for col in ("status", "error", "worker", "solver_form"):
        table[col] = table[col].astype("string")
    for col in ("slip_count", "solver_unknowns", "warnings"):
        table[col] = table[col].astype("Int64")  # counts, missing where the solver has none
    return table


def write_table(out: Path, table) -> None:
    """table.csv and table.parquet, each replaced whole."""
    write_atomic(out / "table.csv", lambda tmp: table.to_csv(tmp, index=False))
    write_atomic(out / "table.parquet", lambda tmp: table.to_parquet(tmp, index=False))


def read_table(out: str | Path):
    """A sweep's table.parquet as a pandas DataFrame."""
    import pandas as pd

    return pd.read_parquet(Path(out) / "table.parquet")


#: The scalars of the figure, with their axis labels.
FIGURE_SCALARS = (
    ("stuck_fraction", "stuck fraction"),
    ("mean_velocity_over_V", "<v>/V"),
    ("slip_count", "slips"),
    ("slip_duration_q0.5", "median slip duration (s)"),
)


def _label(key: str) -> str:
    """An axis label: the key and its unit (``V (rad/s)``)."""
    from ..scene import TABLES

    table, _, sub = key.rpartition(".")
    specs = [TABLES[table]] if table in TABLES else [TABLES["parameters"], TABLES["run"]]
    unit = next((sp[sub].unit for sp in specs if sub in sp), "")
    return f"{key} ({unit})" if unit else key


def plot_sweep(table, keys: Sequence[str], path: str | Path | None = None):
    """The main scalars against the first swept key, one line per value of the others.

    Parameters
    ----------
    table : pandas.DataFrame
        A sweep's table (:func:`build_table`, :func:`read_table`).
    keys : sequence of str
        The swept keys; with none, V is the abscissa.
    path : str or Path, optional
        Where to save the PNG (replaced atomically).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    keys = list(keys) or ["V"]
    xkey, others = keys[0], keys[1:]
    scalars = [(c, label) for c, label in FIGURE_SCALARS if table[c].notna().any()]
    scalars = scalars or FIGURE_SCALARS[:1]
    fig, axs = plt.subplots(1, len(scalars), figsize=(3.6 * len(scalars), 3.3), squeeze=False)
    groups = list(table.groupby(others, sort=False)) if others else [((), table)]
    x_all = table[xkey].astype(float)
    logx = bool((x_all > 0).all() and x_all.max() >= 10 * x_all.min())  # a decade or more
    for ax, (col, label) in zip(axs[0], scalars):
        for name, group in groups:
            name = name if isinstance(name, tuple) else (name,)
            lab = ", ".join(
                f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in zip(others, name)
            )
            group = group.sort_values(xkey)
            ax.plot(
                group[xkey].astype(float),
                group[col].astype(float),
                "o-",
                ms=3,
                lw=1,
                label=lab or None,
            )
        if logx:
            ax.set_xscale("log")
        if col.startswith("slip_duration") and (table[col].astype(float) > 0).any():
            ax.set_yscale("log")
        ax.set_xlabel(_label(xkey))
        ax.set_ylabel(label)
    if others and len(groups) <= 12:
        axs[0, -1].legend(fontsize=7)
    failed = int((table["status"] != "ok").sum())
    fig.suptitle(
        f"{len(table)} points" + (f", {failed} not ok (gaps)" if failed else ""), fontsize=9
    )
    fig.tight_layout()
    if path is not None:
        write_atomic(Path(path), lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    return fig

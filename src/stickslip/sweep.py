"""Parameter sweeps on dask.distributed: :func:`run_sweep` and ``stickslip sweep``.

A sweep is the Cartesian product of every list-valued key of the ``--set`` overrides
(``V=1e-3,1e-2``, or the ranges ``V=log:1e-4:1e-1:7`` and ``k=lin:0.1:0.9:5``), the last key
varying fastest.  Each point is one task: a Monte-Carlo run of the point's single drive, built
exactly as ``stickslip run`` builds one (:func:`~stickslip.monte_carlo.simulation.simulate_drive`, random streams
from ``SeedSequence(seed, spawn_key=(point index,))``), or a stationary Fokker-Planck solve as in
``stickslip fp`` (:func:`~stickslip.fokker_planck.fp_summary`).  A point's numbers therefore depend
only on the scene, the point and the seed, never on the workers or the order they finish in.

Output folder::

    sweep.json               what was swept (scene, keys, values, solver): a re-run must match it
    points/<index>/summary.json   one per finished or failed point, written atomically
    table.csv, table.parquet      one row per point: its parameters and summary scalars
    sweep.png                     the main scalars against the swept keys

Running the same sweep again skips every point whose summary.json says ``"status": "ok"`` and
recomputes the failed and missing ones.  dask.distributed is imported only here, and only when a
sweep runs on a cluster (the ``distributed`` extra: ``pip install 'stickslip[distributed]'``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import socket
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .errors import SceneError
from .jsondata import to_json_data
from .scene import Scene, _parse_text_value, load_scene, parse_assignments

__all__ = ["SweepPlan", "SweepOutcome", "plan_sweep", "run_sweep", "run_point", "read_table",
           "plot_sweep", "sweep_command"]

#: Keys whose value is a list without being a sweep.
LIST_KEYS = ("effects", "observe")
#: Largest number of points one sweep may have (the plan holds every point's scene in memory).
MAX_POINTS = 10**6
#: Range forms of a swept value: ``log:START:STOP:N`` (geometric) and ``lin:START:STOP:N``.
RANGE_FORMS = ("log", "lin")
MANIFEST_VERSION = 1
SOLVERS = ("mc", "fp")
#: Quantile levels of the slip durations and sizes in the table (those of the summaries).
QUANTILE_KEYS = ("0.1", "0.25", "0.5", "0.75", "0.9")
_NEEDS = "stickslip sweep needs dask.distributed, pandas and pyarrow: pip install 'stickslip[distributed]'"


# ---------------------------------------------------------------------------------------------
# The plan: which points, validated before any task is sent
# ---------------------------------------------------------------------------------------------


def _expand_range(key: str, text: str) -> list[float]:
    """``log:START:STOP:N`` or ``lin:START:STOP:N`` as N values, both ends included."""
    form, *parts = text.split(":")
    allowed = f"{form}:START:STOP:N with finite numbers and an integer N >= 1"
    if len(parts) != 3:
        raise SceneError(f"{key} = {text!r}: a range must be {allowed}", key)
    try:
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise SceneError(f"{key} = {text!r}: a range must be {allowed}", key) from None
    if not (math.isfinite(start) and math.isfinite(stop)) or n < 1:
        raise SceneError(f"{key} = {text!r}: a range must be {allowed}", key)
    if form == "log" and (start <= 0 or stop <= 0):
        raise SceneError(f"{key} = {text!r}: a log range needs START > 0 and STOP > 0", key)
    if n == 1 and start != stop:
        raise SceneError(f"{key} = {text!r}: N = 1 needs START = STOP", key)
    values = np.geomspace(start, stop, n) if form == "log" else np.linspace(start, stop, n)
    return [float(v) for v in values]


def split_sets(sets: Sequence[str] | Mapping[str, Any] | None) -> tuple[dict[str, Any], dict[str, list]]:
    """Split overrides into fixed values and swept lists.

    Parameters
    ----------
    sets : list of "name=value" strings, or mapping
        As ``--set``: a comma list or a range (``log:1e-4:1e-1:7``, ``lin:0.1:0.9:5``) is swept;
        ``effects`` and ``observe`` are lists without being swept.  Mapping values may be lists
        (swept), strings (parsed as on the command line) or scalars (fixed).

    Returns
    -------
    fixed : dict
        Overrides common to every point (strings are parsed by the scene).
    swept : dict of list
        Swept key -> its values, in the order given.

    Raises
    ------
    SceneError
        A malformed assignment or range, an empty or repeating list, or a list of lists.
    """
    if sets is None:
        items: dict[str, Any] = {}
    elif isinstance(sets, Mapping):
        items = dict(sets)
    else:
        items = parse_assignments(list(sets))
    fixed: dict[str, Any] = {}
    swept: dict[str, list] = {}
    for key, value in items.items():
        if key in LIST_KEYS:
            fixed[key] = value
            continue
        if isinstance(value, str):
            head = value.strip().split(":", 1)[0]
            if ":" in value and head in RANGE_FORMS:
                value = _expand_range(key, value.strip())
            else:
                value = _parse_text_value(key, value)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            fixed[key] = value
            continue
        values = list(value)
        if not values:
            raise SceneError(f"{key} = []: a swept key needs at least one value", key)
        for v in values:
            if isinstance(v, (list, tuple, dict)):
                raise SceneError(f"{key} = {value!r}: swept values must be numbers", key)
        if len({json.dumps(v) for v in values}) != len(values):
            raise SceneError(f"{key} = {value!r}: swept values must not repeat", key)
        swept[key] = values
    return fixed, swept


@dataclass(frozen=True)
class SweepPlan:
    """The validated points of a sweep.

    Attributes
    ----------
    base : Scene
        The scene with the fixed overrides (and each swept key at its first value).
    keys : tuple of str
        Swept keys, in the order given (the last varies fastest).
    values : dict of list
        Each swept key's values.
    solver : str
        ``"mc"`` (Monte Carlo) or ``"fp"`` (stationary Fokker-Planck).
    points : tuple of dict
        ``{"index", "parameters": {key: value}, "scene": Scene}``, by index.
    """

    base: Scene
    keys: tuple[str, ...]
    values: Mapping[str, list]
    solver: str
    points: tuple[dict, ...]

    def manifest(self) -> dict:
        """What ``sweep.json`` holds: a re-run into the same folder must match it."""
        return {"version": MANIFEST_VERSION, "solver": self.solver, "keys": list(self.keys),
                "values": {k: list(v) for k, v in self.values.items()},
                "points": len(self.points), "scene": self.base.to_dict()}

    def payload(self, index: int) -> dict:
        """What a task receives for point ``index`` (plain data: a remote worker has no scene file)."""
        p = self.points[index]
        return {"index": index, "solver": self.solver, "parameters": dict(p["parameters"]),
                "scene": p["scene"].to_dict()}


def _describe(parameters: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in parameters.items()) or "no swept key"


def plan_sweep(scene: str | Path | Mapping[str, Any] | Scene,
               sets: Sequence[str] | Mapping[str, Any] | None = None,
               solver: str = "mc") -> SweepPlan:
    """Expand and validate every point of a sweep, before anything runs.

    Parameters
    ----------
    scene : str, Path, mapping or Scene
        As for :func:`~stickslip.scene.load_scene`.  A scene whose ``V`` is a list sweeps V
        unless ``sets`` gives V.
    sets : list of "name=value" or mapping, optional
        Overrides; see :func:`split_sets`.
    solver : {"mc", "fp"}

    Returns
    -------
    SweepPlan

    Raises
    ------
    SceneError
        For an unknown solver, any invalid key or value, or a point whose combination is
        invalid (the message names the point).
    """
    if solver not in SOLVERS:
        raise SceneError(f"--solver {solver!r}: allowed are {', '.join(SOLVERS)}", "solver")
    if isinstance(scene, Scene):
        scene = scene.to_dict()
    fixed, swept = split_sets(sets)
    first = {k: v[0] for k, v in swept.items()}
    base = load_scene(scene, {**fixed, **first})
    if "V" not in swept and len(base.drives) > 1:
        swept = {"V": list(base.drives), **swept}
    keys = tuple(swept)
    count = math.prod(len(v) for v in swept.values())
    if count > MAX_POINTS:
        raise SceneError(f"the sweep has {count} points: at most {MAX_POINTS} are allowed "
                         "(split it into several sweeps)")
    points = []
    for index, combo in enumerate(itertools.product(*swept.values())):
        parameters = dict(zip(keys, combo))
        try:
            point_scene = base.replace(**parameters) if parameters else base
        except SceneError as exc:
            raise SceneError(f"{exc} (point {index}: {_describe(parameters)})", exc.key) from None
        points.append({"index": index, "parameters": parameters, "scene": point_scene})
    return SweepPlan(base, keys, MappingProxyType(swept), solver, tuple(points))


# ---------------------------------------------------------------------------------------------
# One point: what a task runs
# ---------------------------------------------------------------------------------------------


def _summary_of_point(scene: Scene, solver: str, index: int) -> dict:
    """The summary.json object of ``stickslip run`` / ``stickslip fp`` for one drive."""
    V = scene.drives[0]
    if solver == "mc":
        from .results import SimulationResult
        from .monte_carlo.simulation import simulate_drive

        # spawn key (index,): the streams simulate() gives drive `index` of a scene
        result = simulate_drive(scene, V, index, threads=1)
        return SimulationResult(scene, [result]).to_summary()
    from .fokker_planck import fp_summary

    start = time.perf_counter()
    summary = fp_summary(scene)
    for run in summary["runs"]:
        run.setdefault("wall_time", run.get("solver", {}).get("wall_time",
                                                               time.perf_counter() - start))
    return summary


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def error_record(payload: Mapping[str, Any], exc: BaseException, wall_time: float = float("nan"),
                 where: str | None = None) -> dict:
    """The summary.json of a point that failed: its parameters, the error and its traceback."""
    return {
        "point": {
            "index": payload["index"], "parameters": dict(payload["parameters"]),
            "solver": payload["solver"], "status": "error",
            "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
            "traceback": "".join(traceback.format_exception(exc)),
            "wall_time": wall_time, "worker": where or _worker_name(), "warnings": [],
            "seed": {"entropy": payload["scene"].get("run", {}).get("seed"),
                     "spawn_key": [payload["index"]]},
        },
        "scene": payload["scene"],
        "runs": [],
    }


def run_point(payload: Mapping[str, Any]) -> dict:
    """Run one point of a sweep; never raises for a failure of the point itself.

    Parameters
    ----------
    payload : dict
        From :meth:`SweepPlan.payload`: ``index``, ``solver``, ``parameters`` and the point's
        resolved ``scene`` as plain data.

    Returns
    -------
    dict
        The point's ``summary.json``: ``{"point": {index, parameters, solver, status ("ok" or
        "error"), error, wall_time (s, the whole task), worker, warnings, seed}, "scene",
        "runs": [one drive's summary, as in ``stickslip run`` or ``stickslip fp``]}``.
    """
    start = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught, \
                np.errstate(all="warn", under="ignore"):
            # the same floating-point and warning rules in this process as on any worker
            warnings.simplefilter("always")
            scene = load_scene(payload["scene"])
            summary = _summary_of_point(scene, payload["solver"], payload["index"])
    except Exception as exc:  # a failed point is recorded, the sweep goes on
        return error_record(payload, exc, time.perf_counter() - start)
    messages = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    point = {
        "index": payload["index"], "parameters": dict(payload["parameters"]),
        "solver": payload["solver"], "status": "ok", "error": None,
        "wall_time": time.perf_counter() - start, "worker": _worker_name(),
        "warnings": messages,
        "seed": {"entropy": scene.run["seed"], "spawn_key": [payload["index"]]},
    }
    return to_json_data({"point": point, **summary})


# ---------------------------------------------------------------------------------------------
# Files: every write atomic (a temporary file in the same folder, then os.replace)
# ---------------------------------------------------------------------------------------------


_UMASK = os.umask(0)
os.umask(_UMASK)


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Create or replace ``path`` whole: ``write(tmp)`` fills a temporary file beside it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb+") as fh:  # on disk before the name points at it
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp's 0600 -> what open() would have given
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_json(path: Path, obj: Any) -> None:
    text = json.dumps(to_json_data(obj), indent=1, allow_nan=False) + "\n"
    write_atomic(path, lambda tmp: tmp.write_text(text))


def point_path(out: Path, index: int) -> Path:
    """Where point ``index`` keeps its summary.json."""
    return Path(out) / "points" / str(index) / "summary.json"


def _read_point(out: Path, index: int) -> dict | None:
    try:
        return json.loads(point_path(out, index).read_text())
    except (OSError, ValueError):
        return None


def _prepare_out(out: Path, plan: SweepPlan) -> None:
    """Refuse a folder holding anything but this sweep; write sweep.json in a new one."""
    manifest = to_json_data(plan.manifest())
    mpath = out / "sweep.json"
    if out.exists() and not out.is_dir():
        raise SceneError(f"--out {str(out)!r} is a file: it must be a folder (new or a sweep's)")
    if mpath.exists():
        try:
            old = json.loads(mpath.read_text())
        except (OSError, ValueError) as exc:
            raise SceneError(f"--out {str(out)!r}: its sweep.json cannot be read ({exc})") from None
        if old != manifest:
            what = [k for k in manifest if old.get(k) != manifest[k]]
            raise SceneError(
                f"--out {str(out)!r} holds another sweep (its {', '.join(what)} differ): "
                "give the same scene, --set and --solver to resume it, or a new --out")
        return
    if out.exists() and any(out.iterdir()):
        raise SceneError(f"--out {str(out)!r} is a folder with files and no sweep.json: "
                         "give a new or empty folder")
    _write_json(mpath, manifest)


# ---------------------------------------------------------------------------------------------
# The table and the figure
# ---------------------------------------------------------------------------------------------

TABLE_SCALARS = (
    "stuck_fraction", "mean_velocity", "mean_velocity_over_V", "simulated_time",
    "slip_count", *(f"slip_duration_q{q}" for q in QUANTILE_KEYS),
    *(f"slip_size_q{q}" for q in QUANTILE_KEYS), "solver_unknowns", "solver_residual",
    "solver_wall_time",
)


def _row(record: dict | None, index: int, plan: SweepPlan) -> dict:
    """One table row: the point's parameters, status and scalars (NaN where absent)."""
    params = plan.points[index]["parameters"]
    row: dict[str, Any] = {"index": index, **params}
    if "V" not in params:
        row["V"] = plan.points[index]["scene"].drives[0]
    row.update({"status": "pending", "error": None, "wall_time": math.nan, "worker": None,
                "solver_form": None, "warnings": 0})
    row.update({k: math.nan for k in TABLE_SCALARS})
    if record is None:
        return row
    point = record["point"]
    row.update(status=point["status"], error=point["error"], worker=point.get("worker"),
               wall_time=_num(point.get("wall_time")), warnings=len(point.get("warnings", [])))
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
    return math.nan if x is None else float(x)


def build_table(out: Path, plan: SweepPlan):
    """The tidy table (a pandas DataFrame), one row per point by index, from the points' files."""
    import pandas as pd

    rows = [_row(_read_point(out, i), i, plan) for i in range(len(plan.points))]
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


FIGURE_SCALARS = (("stuck_fraction", "stuck fraction"), ("mean_velocity_over_V", "<v>/V"),
                  ("slip_count", "slips"), ("slip_duration_q0.5", "median slip duration (s)"))


def _label(key: str) -> str:
    """An axis label: the key and its unit (``V (rad/s)``)."""
    from .scene import TABLES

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
            lab = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                            for k, v in zip(others, name))
            group = group.sort_values(xkey)
            ax.plot(group[xkey].astype(float), group[col].astype(float), "o-", ms=3, lw=1,
                    label=lab or None)
        if logx:
            ax.set_xscale("log")
        if col.startswith("slip_duration") and (table[col].astype(float) > 0).any():
            ax.set_yscale("log")
        ax.set_xlabel(_label(xkey))
        ax.set_ylabel(label)
    if others and len(groups) <= 12:
        axs[0, -1].legend(fontsize=7)
    failed = int((table["status"] != "ok").sum())
    fig.suptitle(f"{len(table)} points" + (f", {failed} not ok (gaps)" if failed else ""),
                 fontsize=9)
    fig.tight_layout()
    if path is not None:
        write_atomic(Path(path), lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    return fig


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out : Path
        The output folder.
    table : pandas.DataFrame
        One row per point (see :data:`TABLE_SCALARS`).
    computed, skipped, failed : int
        Points run now, points finished before (not run again), points that failed now.
    interrupted : bool
        True when the sweep stopped early (Ctrl-C); the finished points are kept.
    """

    out: Path
    table: Any
    computed: int
    skipped: int
    failed: int
    interrupted: bool = False


def _require_table_libraries() -> None:
    import importlib

    try:
        for name in ("pandas", "pyarrow"):
            importlib.import_module(name)
    except ImportError:
        raise SceneError(_NEEDS) from None


def _progress_bar(total: int, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="point", disable=None if progress else True, leave=False,
                dynamic_ncols=True, desc="sweep",
                bar_format="{l_bar}{bar}| {n}/{total} points [{elapsed}<{remaining}]{postfix}")


def _connect(scheduler: str | None, workers: int | None, timeout: float):
    """A dask Client (and the LocalCluster it owns, or None)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SceneError(_NEEDS) from None
    if scheduler in (None, "local"):
        n = workers or os.cpu_count() or 1
        # one single-threaded process per core: a point runs on one thread (numbers do not
        # depend on it) and the numba kernels compile once per process
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        return Client(cluster), cluster
    try:
        client = Client(scheduler, timeout=timeout)
    except ValueError as exc:
        raise SceneError(f"--scheduler {scheduler!r}: not an address ({_first_line(exc)}): "
                         "allowed are tcp://HOST:PORT (or another dask address), local and "
                         "sequential", "scheduler") from None
    except (OSError, TimeoutError) as exc:
        raise SceneError(f"--scheduler {scheduler!r}: cannot reach the scheduler within "
                         f"{timeout:g} s ({_first_line(exc)})", "scheduler") from None
    try:
        _check_workers(client, scheduler)
    except BaseException:
        client.close()
        raise
    return client, None


def _first_line(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _stickslip_version() -> str:
    from . import __version__

    return __version__


def _check_workers(client, scheduler: str) -> None:
    """Refuse workers that cannot import stickslip or run another version of it."""
    from . import __version__

    try:
        versions = client.run(_stickslip_version)
    except Exception as exc:
        raise SceneError(f"--scheduler {scheduler!r}: a worker cannot run stickslip "
                         f"({type(exc).__name__}: {_first_line(exc)}); "
                         "install stickslip[distributed] on every worker", "scheduler") from None
    other = {w: v for w, v in versions.items() if v != __version__}
    if other:
        w, v = next(iter(other.items()))
        raise SceneError(f"--scheduler {scheduler!r}: worker {w} runs stickslip {v}, this is "
                         f"{__version__}: install the same version on every worker", "scheduler")


def _dispatch_local(todo, plan, task, on_record):
    for index in todo:
        payload = plan.payload(index)
        try:
            record = task(payload)
        except Exception as exc:
            record = error_record(payload, exc)
        on_record(record)


def _dispatch_dask(todo, plan, task, on_record, client):
    """Submit the points, never more at once than the cluster has threads, and record each.

    A worker then holds only the point it runs, so a worker that dies (a point that kills it,
    memory) takes no other point's retry budget (the scheduler's allowed-failures) with it.
    """
    from distributed import as_completed

    pending = iter(todo)
    running: dict = {}
    done = as_completed()
    token = f"{time.time_ns():x}"
    threads = {"count": 1, "asked": -math.inf}

    def top_up() -> None:
        now = time.monotonic()
        if now - threads["asked"] > 1.0:  # workers may join or leave; a round trip, so 1/s
            threads.update(count=max(1, sum(client.nthreads().values())), asked=now)
        while len(running) < threads["count"]:
            index = next(pending, None)
            if index is None:
                return
            # pure=False: every submission runs; the key names the point on the dashboard
            fut = client.submit(task, plan.payload(index), key=f"stickslip-point-{index}-{token}",
                                pure=False)
            running[fut] = index
            done.add(fut)

    try:
        top_up()
        for fut in done:
            index = running.pop(fut)
            top_up()  # before writing this one: no worker waits for the client's disk
            try:
                record = fut.result()
            except Exception as exc:  # raised outside run_point, or the task's worker died
                # more often than the scheduler's allowed-failures (KilledWorker)
                record = error_record(plan.payload(index), exc, where="scheduler")
            fut.release()
            on_record(record)
    finally:
        for fut in running:
            fut.cancel()


def run_sweep(scene: str | Path | Mapping[str, Any] | Scene,
              grid: Sequence[str] | Mapping[str, Any] | None = None, *,
              solver: str = "mc", scheduler: str | None = None, workers: int | None = None,
              out: str | Path, timeout: float = 10.0, figures: bool = True,
              progress: bool = True, task: Callable[[dict], dict] | None = None) -> SweepOutcome:
    """Run every point of a sweep, one task each, and write the table and figure.

    Parameters
    ----------
    scene : str, Path, mapping or Scene
        The base scene (preset name, TOML path, mapping or Scene).
    grid : list of "name=value" or mapping, optional
        Overrides; list-valued keys and ranges are swept (see :func:`split_sets`).
    solver : {"mc", "fp"}
        Monte Carlo (as ``stickslip run``) or stationary Fokker-Planck (as ``stickslip fp``).
    scheduler : str, optional
        None or ``"local"``: a local cluster of ``workers`` single-threaded processes (default
        one per core), closed at the end.  ``"sequential"``: in this process, in index order,
        without dask.  Otherwise the address of a running dask scheduler (``tcp://HOST:PORT``).
    workers : int, optional
        Processes of the local cluster (>= 1); only with a local cluster.
    out : str or Path
        Output folder: new, empty, or a previous run of the same sweep (resumed).
    timeout : float
        Seconds to wait for a remote scheduler before giving up.
    figures : bool
        Write ``sweep.png``.
    progress : bool
        Show a progress bar with the estimated time left (on a terminal).
    task : callable, optional
        The function run for each point (default :func:`run_point`); a wrapper of it may
        instrument the runs.  It must be importable or picklable by value on the workers.

    Returns
    -------
    SweepOutcome

    Raises
    ------
    SceneError
        Before any task: invalid keys or values, a bad ``workers``, an ``out`` that holds other
        files or another sweep, missing libraries, or an unreachable scheduler.
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise SceneError(f"--workers = {workers!r}: must be an integer >= 1", "workers")
    if workers is not None and scheduler not in (None, "local"):
        raise SceneError("--workers applies to the local cluster only: a remote scheduler's "
                         "workers are started with `dask worker`", "workers")
    if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
        raise SceneError(f"--timeout = {timeout!r}: must be a number of seconds > 0", "timeout")
    plan = plan_sweep(scene, grid, solver)
    _require_table_libraries()
    out = Path(out)
    remote = scheduler not in (None, "local", "sequential")
    connection = _connect(scheduler, None, timeout) if remote else None  # before any file
    try:
        return _run(plan, out, task or run_point, scheduler, workers, timeout, figures, progress,
                    connection)
    finally:
        if connection is not None:
            connection[0].close()


def _run(plan, out, task, scheduler, workers, timeout, figures, progress, connection):
    _prepare_out(out, plan)
    done = [i for i in range(len(plan.points))
            if (_read_point(out, i) or {}).get("point", {}).get("status") == "ok"]
    finished = set(done)
    todo = [i for i in range(len(plan.points)) if i not in finished]
    counts = {"computed": 0, "failed": 0}
    bar = _progress_bar(len(todo), progress and bool(todo))

    def on_record(record: dict) -> None:
        index = record["point"]["index"]
        _write_json(point_path(out, index), record)
        counts["computed"] += 1
        counts["failed"] += record["point"]["status"] != "ok"
        bar.update(1)
        if counts["failed"]:
            bar.set_postfix_str(f"{counts['failed']} failed", refresh=False)

    interrupted, local = False, None
    try:
        if todo and scheduler == "sequential":
            _dispatch_local(todo, plan, task, on_record)
        elif todo:
            if connection is None:  # the local cluster starts only when there is work
                connection = _connect(scheduler, workers, timeout)
                local = connection
            _dispatch_dask(todo, plan, task, on_record, connection[0])
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        if local is not None:
            local[0].close()
            local[1].close()
        table = build_table(out, plan)  # every finished point, also after an interrupt
        write_table(out, table)
        if figures:
            import matplotlib.pyplot as plt

            plt.close(plot_sweep(table, plan.keys, out / "sweep.png"))
    return SweepOutcome(out, table, counts["computed"], len(done), counts["failed"], interrupted)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def add_sweep_parser(sub, scene_args) -> None:
    """Register ``stickslip sweep`` on the CLI's subparsers."""
    p = sub.add_parser("sweep", help="a parameter sweep, one task per point, on dask.distributed")
    scene_args(p)
    p.add_argument("--solver", choices=SOLVERS, default="mc",
                   help="mc: Monte Carlo (as `run`); fp: Fokker-Planck (as `fp`)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a dask scheduler (tcp://HOST:PORT); default a local cluster; "
                        "'sequential' runs in this process")
    p.add_argument("--workers", type=int, help="processes of the local cluster (default: cores)")
    p.add_argument("--timeout", type=float, default=10.0,
                   help="seconds to wait for --scheduler (default 10)")
    p.add_argument("--out", required=True, help="output folder (new, or this sweep's to resume)")
    p.add_argument("--no-figures", action="store_true", help="write no figure")
    p.set_defaults(func=sweep_command)


def sweep_command(args) -> int:
    """``stickslip sweep``: run, print a short report; exit 0, or the CLI's status of the
    signal that interrupted it (130 SIGINT, 143 SIGTERM) once the finished points are kept."""
    import signal
    import sys

    from .cli import INTERRUPT_STATUS

    received: list[int] = []

    def noting(previous):
        def handler(signum, frame):
            received.append(signum)
            return previous(signum, frame)
        return handler

    previous = {s: signal.getsignal(s) for s in INTERRUPT_STATUS}
    for s, handler in previous.items():
        if callable(handler):  # the CLI's handler, which raises KeyboardInterrupt
            signal.signal(s, noting(handler))
    try:
        outcome = run_sweep(args.scene, list(args.set or []), solver=args.solver,
                            scheduler=args.scheduler, workers=args.workers, out=args.out,
                            timeout=args.timeout, figures=not args.no_figures)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    table = outcome.table
    if len(table) <= 40:
        scalars = (["slip_count"] if args.solver == "mc" else
                   ["solver_unknowns", "solver_residual"])
        cols = ["index", *[c for c in table.columns[1:table.columns.get_loc("status")]],
                "status", "stuck_fraction", "mean_velocity_over_V", *scalars, "wall_time"]
        print(table[cols].to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    ok = int((table["status"] == "ok").sum())
    print(f"{len(table)} points: {outcome.computed} run now, {outcome.skipped} finished before, "
          f"{outcome.failed} failed now; {ok} ok in total")
    if outcome.interrupted:
        signum = received[0] if received else signal.SIGINT
        print(f"stickslip: interrupted ({signal.Signals(signum).name}); the finished points "
              f"are kept in {outcome.out}/ (run the same command to resume)", file=sys.stderr)
        return INTERRUPT_STATUS.get(signum, 128 + int(signum))
    print(f"wrote {outcome.out}/")
    return 0

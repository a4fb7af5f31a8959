"""Running a sweep (:func:`run_sweep`): the output folder (``sweep.json``, one
``points/<index>/summary.json`` per point, written atomically), the points not yet finished
dispatched, then the table and figure.  Running the same sweep again skips every point whose
summary.json says ``"status": "ok"``."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ..cli.output import json_text, write_atomic
from ..errors import SceneError
from ..jsondata import to_json_data
from ..scene import Scene
from .dispatch import connect, dispatch_dask, dispatch_local, require_table_libraries
from .plan import SweepPlan, plan_sweep
from .point import run_point
from .table import build_table, plot_sweep, write_table

__all__ = ["SweepOutcome", "run_sweep", "point_path", "read_point"]


def _write_json(path: Path, obj: Any) -> None:
    """``obj`` as JSON at ``path``, replaced whole."""
    text = json_text(obj)
    write_atomic(path, lambda tmp: tmp.write_text(text))


def point_path(out: Path, index: int) -> Path:
    """Where point ``index`` keeps its summary.json."""
    return Path(out) / "points" / str(index) / "summary.json"


def read_point(out: Path, index: int) -> dict | None:
    """Point ``index``'s summary.json as data, None when missing or unreadable."""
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
                "give the same scene, --set and --solver to resume it, or a new --out"
            )
        return
    if out.exists() and any(out.iterdir()):
        raise SceneError(
            f"--out {str(out)!r} is a folder with files and no sweep.json: "
            "give a new or empty folder"
        )
    _write_json(mpath, manifest)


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


def _progress_bar(total: int, progress: bool):
    """A tqdm bar of the points (shown on a terminal when ``progress``)."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        unit="point",
        disable=None if progress else True,
        leave=False,
        dynamic_ncols=True,
        desc="sweep",
        bar_format="{l_bar}{bar}| {n}/{total} points [{elapsed}<{remaining}]{postfix}",
    )


def run_sweep(
    scene: str | Path | Mapping[str, Any] | Scene,
    grid: Sequence[str] | Mapping[str, Any] | None = None,
    *,
    solver: str = "mc",
    scheduler: str | None = None,
    workers: int | None = None,
    out: str | Path,
    timeout: float = 10.0,
    figures: bool = True,
    progress: bool = True,
    task: Callable[[dict], dict] | None = None,
) -> SweepOutcome:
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
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise SceneError(f"--workers = {workers!r}: must be an integer >= 1", "workers")
    if workers is not None and scheduler not in (None, "local"):
        raise SceneError(
            "--workers applies to the local cluster only: a remote scheduler's "
            "workers are started with `dask worker`",
            "workers",
        )
    if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
        raise SceneError(f"--timeout = {timeout!r}: must be a number of seconds > 0", "timeout")
    plan = plan_sweep(scene, grid, solver)
    require_table_libraries()
    out = Path(out)
    remote = scheduler not in (None, "local", "sequential")
    connection = connect(scheduler, None, timeout) if remote else None  # before any file
    try:
        return _run(
            plan, out, task or run_point, scheduler, workers, timeout, figures, progress, connection
        )
    finally:
        if connection is not None:
            connection[0].close()


def _run(plan, out, task, scheduler, workers, timeout, figures, progress, connection):
    """Dispatch the points not yet finished into ``out``, then write the table and figure
    (also after an interrupt: every finished point is kept)."""
    _prepare_out(out, plan)
    done = [
        i
        for i in range(len(plan.points))
        if (read_point(out, i) or {}).get("point", {}).get("status") == "ok"
    ]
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
            dispatch_local(todo, plan, task, on_record)
        elif todo:
            if connection is None:  # the local cluster starts only when there is work
                connection = connect(scheduler, workers, timeout)
                local = connection
            dispatch_dask(todo, plan, task, on_record, connection[0])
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

"""One point of a sweep, what a task runs (:func:`run_point`): a Monte-Carlo run of the
point's single drive, built exactly as ``stickslip run`` builds one (random streams from
``SeedSequence(seed, spawn_key=(point index,))``), or a stationary Fokker-Planck solve as in
``stickslip fp``; a failure is recorded (:func:`error_record`), never raised."""

from __future__ import annotations

import os
import socket
import time
import traceback
import warnings
from typing import Any, Mapping

import numpy as np

from ..jsondata import to_json_data
from ..scene import Scene, load_scene

__all__ = ["run_point", "error_record"]


def _summary_of_point(scene: Scene, solver: str, index: int) -> dict:
    """The summary.json object of ``stickslip run`` / ``stickslip fp`` for one drive."""
    V = scene.drives[0]
    if solver == "mc":
        from ..monte_carlo.simulation import simulate_drive
        from ..results import SimulationResult

        # spawn key (index,): the streams simulate() gives drive `index` of a scene
        result = simulate_drive(scene, V, index, threads=1)
        return SimulationResult(scene, [result]).to_summary()
    from ..cli.fp import fp_run_summary

    return fp_run_summary(scene)


def _worker_name() -> str:
    """This process, as host:pid."""
    return f"{socket.gethostname()}:{os.getpid()}"


def error_record(
    payload: Mapping[str, Any],
    exc: BaseException,
    wall_time: float = float("nan"),
    where: str | None = None,
) -> dict:
    """The summary.json of a point that failed: its parameters, the error and its traceback."""
    return {
        "point": {
            "index": payload["index"],
            "parameters": dict(payload["parameters"]),
            "solver": payload["solver"],
            "status": "error",
            "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
            "traceback": "".join(traceback.format_exception(exc)),
            "wall_time": wall_time,
            "worker": where or _worker_name(),
            "warnings": [],
            "seed": {
                "entropy": payload["scene"].get("run", {}).get("seed"),
                "spawn_key": [payload["index"]],
            },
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
        with (
            warnings.catch_warnings(record=True) as caught,
            np.errstate(all="warn", under="ignore"),
        ):
            # the same floating-point and warning rules in this process as on any worker
            warnings.simplefilter("always")
            scene = load_scene(payload["scene"])
            summary = _summary_of_point(scene, payload["solver"], payload["index"])
    except Exception as exc:  # a failed point is recorded, the sweep goes on
        return error_record(payload, exc, time.perf_counter() - start)
    messages = list(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    point = {
        "index": payload["index"],
        "parameters": dict(payload["parameters"]),
        "solver": payload["solver"],
        "status": "ok",
        "error": None,
        "wall_time": time.perf_counter() - start,
        "worker": _worker_name(),
        "warnings": messages,
        "seed": {"entropy": scene.run["seed"], "spawn_key": [payload["index"]]},
    }
    return to_json_data({"point": point, **summary})

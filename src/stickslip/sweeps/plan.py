"""A sweep's plan: the Cartesian product of every list-valued ``--set`` key (``V=1e-3,1e-2``,
or the ranges ``V=log:1e-4:1e-1:7`` and ``k=lin:0.1:0.9:5``), the last key varying fastest,
every point's scene validated before any task is sent."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import SceneError
from ..scene import Scene, _parse_text_value, load_scene, parse_assignments

__all__ = ["SweepPlan", "plan_sweep", "split_sets", "SOLVERS"]

#: Keys whose value is a list without being a sweep.
LIST_KEYS = ("effects", "observe")
#: Largest number of points one sweep may have (the plan holds every point's scene in memory).
MAX_POINTS = 10**6
#: Range forms of a swept value: ``log:START:STOP:N`` (geometric) and ``lin:START:STOP:N``.
RANGE_FORMS = ("log", "lin")
#: Version of ``sweep.json``'s layout.
MANIFEST_VERSION = 1
#: The solvers a point can run: Monte Carlo and stationary Fokker-Planck.
SOLVERS = ("mc", "fp")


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


def split_sets(
    sets: Sequence[str] | Mapping[str, Any] | None,
) -> tuple[dict[str, Any], dict[str, list]]:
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
        return {
            "version": MANIFEST_VERSION,
            "solver": self.solver,
            "keys": list(self.keys),
            "values": {k: list(v) for k, v in self.values.items()},
            "points": len(self.points),
            "scene": self.base.to_dict(),
        }

    def payload(self, index: int) -> dict:
        """What a task receives for point ``index`` (plain data: a remote worker has no scene file)."""
        p = self.points[index]
        return {
            "index": index,
            "solver": self.solver,
            "parameters": dict(p["parameters"]),
            "scene": p["scene"].to_dict(),
        }


def _describe(parameters: Mapping[str, Any]) -> str:
    """A point's swept values, for messages."""
    return ", ".join(f"{k}={v!r}" for k, v in parameters.items()) or "no swept key"


def plan_sweep(
    scene: str | Path | Mapping[str, Any] | Scene,
    sets: Sequence[str] | Mapping[str, Any] | None = None,
    solver: str = "mc",
) -> SweepPlan:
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
        raise SceneError(
            f"the sweep has {count} points: at most {MAX_POINTS} are allowed "
            "(split it into several sweeps)"
        )
    points = []
    for index, combo in enumerate(itertools.product(*swept.values())):
        parameters = dict(zip(keys, combo))
        try:
            point_scene = base.replace(**parameters) if parameters else base
        except SceneError as exc:
            raise SceneError(f"{exc} (point {index}: {_describe(parameters)})", exc.key) from None
        points.append({"index": index, "parameters": parameters, "scene": point_scene})
    return SweepPlan(base, keys, MappingProxyType(swept), solver, tuple(points))

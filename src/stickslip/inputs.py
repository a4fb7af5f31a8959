"""Checks of the arguments of the public functions, one per kind of argument.

Each public entry (:func:`~stickslip.monte_carlo.simulation.simulate`, :func:`~stickslip.monte_carlo.simulation.simulate_drive`,
:func:`~stickslip.fokker_planck.solve_stationary`, :func:`~stickslip.fokker_planck.evolve`,
:func:`~stickslip.fokker_planck.fp_summary`, :func:`~stickslip.fokker_planck.discretise`) calls
one of the ``*_arguments`` bundles below first.  A bad value raises
:class:`~stickslip.errors.SceneError` (a :class:`ValueError`), a value of the wrong kind
:class:`~stickslip.errors.InputTypeError` (a :class:`SceneError` and a :class:`TypeError`); the
message is one line naming the argument, the value and what is allowed, worded as the command
line's (``V = nan: must be a finite float > 0 (rad/s)``).
"""

from __future__ import annotations

import math
import numbers
import os
from typing import Any, Mapping

import numpy as np

from .errors import InputTypeError, SceneError
from .scene import PARAMETER_SPECS, Scene, _check_number, load_scene, preset_names

#: ``solve_stationary(method=...)``: the linear solver; the names of ``fp.method``.
STATIONARY_METHODS = ("auto", "direct", "krylov")
#: ``solve_stationary(check=...)``: the boundary-mass check.
STATIONARY_CHECKS = ("auto", "warn", "off")
#: ``evolve(method=...)``: the adaptive linearly implicit Euler (default), the generator's own
#: fixed-step implicit Euler, the stiff ``solve_ivp`` methods of py-pde's scipy solver (the
#: generator is their Jacobian), and py-pde's explicit solver.
EVOLVE_METHODS = ("auto", "implicit-euler", "BDF", "Radau", "LSODA", "explicit")
#: ``evolve(initial=...)`` by name (an array of masses or a solution are also accepted).
EVOLVE_STARTS = ("stuck", "uniform")


def show(value: Any, width: int = 60) -> str:
    """A one-line, bounded ``repr`` of a value for an error message."""
    if isinstance(value, np.ndarray):
        text = (
            "array("
            + np.array2string(value, separator=", ", threshold=6, max_line_width=10**6)
            + ")"
        )
    else:
        text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= width else text[: width - 3] + "..."


def check_scene(scene: Any, key: str = "scene") -> Scene:
    """A :class:`Scene`, or one loaded from a preset name, TOML path or mapping.

    Parameters
    ----------
    scene : Scene, str, os.PathLike or Mapping
        A scene, or what :func:`~stickslip.scene.load_scene` takes (a preset name such as
        ``"couette-2006"``, a ``.toml`` path, a mapping with the TOML layout).
    key : str
        The argument's name in messages.

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        An unknown preset or an invalid scene file (from :func:`load_scene`).
    InputTypeError
        Anything else.
    """
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, (str, os.PathLike, Mapping)):
        return load_scene(scene)
    raise InputTypeError(
        f"{key} = {show(scene)}: must be a Scene (stickslip.load_scene), a preset name "
        f"({', '.join(preset_names())}) or a .toml path",
        key,
    )


def check_drive(V: Any, scene: Scene | None = None, key: str = "V") -> float:
    """One drive velocity: a real number, finite and > 0 (rad/s).

    Parameters
    ----------
    V : float, numpy scalar, 0-d array or None
        The drive, rad/s; ``None`` is the scene's first drive (when ``scene`` is given).
    scene : Scene, optional
        The scene whose first drive ``None`` stands for.
    key : str
        The argument's name in messages.

    Returns
    -------
    float

    Raises
    ------
    InputTypeError
        An array of several values, a sequence, a bool or a non-number.
    SceneError
        A value that is not finite or not > 0.
    """
    spec = PARAMETER_SPECS["V"]
    if V is None and scene is not None:
        return float(scene.drives[0])
    if isinstance(V, (np.ndarray, np.generic)) and np.ndim(V) == 0:
        V = V.item()
    if isinstance(V, (np.ndarray, list, tuple)):
        raise InputTypeError(
            f"{key} = {show(V)}: must be one drive velocity, {spec.allowed()}; a sweep is "
            f"the scene's list of drives (load_scene(scene, {{'V': [...]}})), one call per V",
            key,
        )
    if isinstance(V, bool) or not isinstance(V, numbers.Real):
        raise InputTypeError(f"{key} = {show(V)}: must be {spec.allowed()}", key)
    return float(_check_number(key, float(V), spec))


def check_choice(key: str, value: Any, allowed: tuple[str, ...]) -> str:
    """A name from ``allowed`` (exact spelling)."""
    if not isinstance(value, str) or value not in allowed:
        raise SceneError(f"{key} = {show(value)}: must be one of {', '.join(allowed)}", key)
    return value


def check_positive(key: str, value: Any, unit: str = "", optional: bool = False) -> float | None:
    """A real number, finite and > 0 (``None`` passes when ``optional``)."""
    if value is None and optional:
        return None
    if isinstance(value, (np.ndarray, np.generic)) and np.ndim(value) == 0:
        value = value.item()
    allowed = "a finite float > 0" + (f" ({unit})" if unit else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputTypeError(f"{key} = {show(value)}: must be {allowed}", key)
    if not (math.isfinite(value) and value > 0):
        raise SceneError(f"{key} = {show(value)}: must be {allowed}", key)
    return float(value)


def check_count(key: str, value: Any, low: int = 1, optional: bool = False) -> int | None:
    """An integer >= ``low`` (``None`` passes when ``optional``)."""
    if value is None and optional:
        return None
    if isinstance(value, np.integer):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputTypeError(f"{key} = {show(value)}: must be an integer >= {low}", key)
    if value < low:
        raise SceneError(f"{key} = {show(value)}: must be an integer >= {low}", key)
    return value


def check_flag(key: str, value: Any) -> bool:
    """A bool (numpy bools too)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputTypeError(f"{key} = {show(value)}: must be True or False", key)
    return bool(value)


def check_grid(grid: Any, key: str = "grid", spec: bool = False) -> Any:
    """Grid overrides: ``None`` or a mapping with string keys (its values are checked by the
    discretisation); with ``spec``, also a :class:`~stickslip.fokker_planck.grids.GridSpec`
    (kept)."""
    from .fokker_planck.grids import GridSpec

    if grid is None:
        return {}
    if spec and isinstance(grid, GridSpec):
        return grid
    if not isinstance(grid, Mapping) or not all(isinstance(k, str) for k in grid):
        raise InputTypeError(
            f"{key} = {show(grid)}: must be None or a dict of grid keys "
            "(see stickslip.fokker_planck.discretise)",
            key,
        )
    return dict(grid)


def check_time_span(t_range: Any, key: str = "t_range") -> tuple[float, float]:
    """An end time > 0, or (start, end) with finite start < end, s."""
    if isinstance(t_range, (np.ndarray, np.generic)) and np.ndim(t_range) == 0:
        t_range = t_range.item()
    allowed = "an end time > 0 or (start, end) with start < end (s)"
    if isinstance(t_range, numbers.Real) and not isinstance(t_range, bool):
        if not (math.isfinite(t_range) and t_range > 0):
            raise SceneError(f"{key} = {show(t_range)}: must be {allowed}", key)
        return 0.0, float(t_range)
    if (
        isinstance(t_range, (tuple, list, np.ndarray))
        and len(t_range) == 2
        and all(isinstance(t, numbers.Real) and not isinstance(t, bool) for t in t_range)
    ):
        t0, t1 = float(t_range[0]), float(t_range[1])
        if not (math.isfinite(t0) and math.isfinite(t1) and t0 < t1):
            raise SceneError(f"{key} = {show(t_range)}: must be {allowed}", key)
        return t0, t1
    raise InputTypeError(f"{key} = {show(t_range)}: must be {allowed}", key)


def fp_method(scene: Scene, method: Any) -> str:
    """The stationary solver: ``method`` if given, else the scene's ``fp.method``."""
    if method is None:
        return str(scene.fp.get("method", "auto"))
    return check_choice("method", method, STATIONARY_METHODS)


# -- one bundle per public entry: its arguments checked, the defaults resolved --------------


def simulate_arguments(scene, threads, progress) -> tuple[Scene, int | None]:
    """Arguments of :func:`~stickslip.monte_carlo.simulation.simulate`."""
    check_flag("progress", progress)
    return check_scene(scene), check_count("threads", threads, optional=True)


def drive_arguments(scene, V, index, threads) -> tuple[Scene, float, int, int | None]:
    """Arguments of :func:`~stickslip.monte_carlo.simulation.simulate_drive`."""
    scene = check_scene(scene)
    return (
        scene,
        check_drive(V),
        check_count("index", index, low=0),
        check_count("threads", threads, optional=True),
    )


def discretise_arguments(scene, V, grid, spec: bool = True) -> tuple[Scene, float, Any]:
    """Arguments of :func:`~stickslip.fokker_planck.discretise` (``grid`` a mapping or, with
    ``spec``, a :class:`~stickslip.fokker_planck.grids.GridSpec`)."""
    scene = check_scene(scene)
    return scene, check_drive(V, scene), check_grid(grid, spec=spec)


def stationary_arguments(scene, V, grid, method, check):
    """Arguments of :func:`~stickslip.fokker_planck.solve_stationary`: (scene, V, grid,
    method) with V and the method resolved from the scene where not given."""
    scene, V, grid = discretise_arguments(scene, V, grid, spec=False)
    check_choice("check", check, STATIONARY_CHECKS)
    return scene, V, grid, fp_method(scene, method)


def summary_arguments(scene, grid, keep) -> tuple[Scene, dict[str, Any]]:
    """Arguments of :func:`~stickslip.fokker_planck.fp_summary`."""
    check_flag("keep", keep)
    scene = check_scene(scene)
    return scene, check_grid(grid)


def evolve_arguments(
    scene, t_range, V, initial, grid, interval, steady_tol, method, rtol, atol, dt, disc
):
    """Arguments of :func:`~stickslip.fokker_planck.evolve`: (scene, (t0, t1), V, grid) with
    V resolved from the scene (or from ``disc``) where not given."""
    if t_range is None:  # until stationary: no end time
        if check_choice("method", method, EVOLVE_METHODS) != "auto":
            raise SceneError(
                f"t_range = None: runs until stationary only with method 'auto' "
                f"(method = {method!r}); give an end time > 0 (s)",
                "t_range",
            )
        t0, t1 = 0.0, math.inf
    else:
        t0, t1 = check_time_span(t_range)
    if isinstance(initial, str):  # an array or a solution is checked against the grid later
        check_choice("initial", initial, EVOLVE_STARTS)
    check_positive("interval", interval, "s", optional=True)
    check_positive("steady_tol", steady_tol, "mass/s", optional=True)
    check_choice("method", method, EVOLVE_METHODS)
    check_positive("rtol", rtol, optional=True)
    check_positive("atol", atol, "mass")
    if method == "implicit-euler" and dt is None:
        raise SceneError(
            "dt = None: method 'implicit-euler' takes fixed steps; give dt, a finite float > 0 (s)",
            "dt",
        )
    check_positive("dt", dt, "s", optional=True)
    if disc is not None:
        # the discretisation fixes the drive; a V given as well must be the same
        disc_V = float(disc.params["V"])
        if V is not None and check_drive(V) != disc_V:
            raise SceneError(
                f"V = {V!r}: the discretisation given (disc) is at V = {disc_V!r}", "V"
            )
        return check_scene(scene), (t0, t1), disc_V, check_grid(grid)
    scene, V, grid = discretise_arguments(scene, V, grid)
    return scene, (t0, t1), V, grid


def reference_arguments(scene, V, runs, duration, dt_divisor, trajectories, threads) -> float:
    """Arguments of :func:`~stickslip.fokker_planck.monte_carlo_reference`; returns V."""
    if not isinstance(scene, (str, os.PathLike)):
        raise InputTypeError(
            f"scene = {show(scene)}: must be a preset name "
            f"({', '.join(preset_names())}) or a .toml path",
            "scene",
        )
    check_count("runs", runs)
    check_positive("duration", duration, "s")
    if not check_positive("dt_divisor", dt_divisor) >= 1.0:
        raise SceneError(
            f"dt_divisor = {show(dt_divisor)}: must be a finite float >= 1", "dt_divisor"
        )
    check_count("trajectories", trajectories, optional=True)
    check_count("threads", threads)
    return check_drive(V)

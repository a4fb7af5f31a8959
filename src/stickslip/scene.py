"""Declarative scenes: which effects exist, their parameters, the drive, the run and what to observe.

A scene is an immutable :class:`Scene`. It comes from a built-in preset (:func:`preset_names`) or a
TOML file, and any key can be overridden with ``name=value`` strings (:func:`load_scene`).
Validation is strict: an unknown key, a wrong type, a non-finite number, a value out of range, a
parameter of an effect the scene does not include, or an effect without its parameters raises
:class:`~stickslip.errors.SceneError` with a one-line message naming the key and what is allowed.

TOML layout (all tables optional except ``effects``)::

    name = "my-scene"
    effects = ["inertia", "friction", "brownian", "confinement", "stick"]
    observe = ["velocity_pdf", "slips"]
    [parameters]       # SI units, angles in rad
    I = 0.03           # kg m^2
    k = 0.36           # N m / rad
    V = [0.001, 0.01]  # rad/s, a list is a sweep
    ...
    [run]
    duration = 1e4     # simulated seconds, summed over trajectories
    seed = 1
    [sensor]
    rate = 1000.0      # Hz
    [fp]
    nv = 96            # Fokker-Planck grid (see stickslip.fokker_planck)

Flat override names: every parameter and run key by its bare name (``V``, ``duration``), the
lists ``effects`` and ``observe``, and table keys dotted (``sensor.rate``, ``fp.nv``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from . import scene_keys as _scene_keys
from .errors import SceneError
from .scene_keys import (
    DRIVE_PARAMETERS,
    EFFECT_PARAMETERS,
    EFFECT_REQUIRES,
    EFFECTS,
    FP_SPECS,
    MAX_SIGNAL_SAMPLES,
    OBSERVABLE_REQUIRES,
    OBSERVABLES,
    PARAMETER_OWNER,
    PARAMETER_SPECS,
    REQUIRED_EFFECTS,
    RUN_SPECS,
    SENSOR_SPECS,
    SIGNAL_BYTES_PER_SAMPLE,
    TABLES,
    TOP_KEYS,
    KeySpec,
    key_help,
)

# the vocabulary (stickslip.scene_keys) is importable from here too, where it always was
__all__ = [
    "Scene",
    "load_scene",
    "preset_names",
    "parse_assignments",
    "scene_to_toml",
]
__all__ += _scene_keys.__all__

# ---------------------------------------------------------------------------------------------
# The scene object
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """An immutable, validated description of an experiment.

    Attributes
    ----------
    name : str
        Preset name or file stem.
    effects : tuple of str
        Included effects, in the canonical order of :data:`EFFECTS`.
    parameters : Mapping[str, float]
        Physical parameters of the included effects and the spring ``k``, SI units. ``V`` is not
        here: see ``drives``.
    drives : tuple of float
        Drive velocities V (rad/s); one run each.
    run : Mapping[str, Any]
        Run keys (:data:`RUN_SPECS`), with defaults filled in; ``dt``, ``burn_in``,
        ``slip_threshold`` and ``spectrum_dtheta`` may be ``None`` (automatic).
    sensor : Mapping[str, Any] or None
        Sensor settings when the ``sensor`` effect is included.
    observe : tuple of str
        Observables to compute (:data:`OBSERVABLES`).
    fp : Mapping[str, int]
        Fokker-Planck grid settings.
    """

    name: str
    effects: tuple[str, ...]
    parameters: Mapping[str, float]
    drives: tuple[float, ...]
    run: Mapping[str, Any]
    observe: tuple[str, ...]
    sensor: Mapping[str, Any] | None = None
    fp: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    description: str = ""

    # -- queries ---------------------------------------------------------------------------
    def has(self, effect: str) -> bool:
        """Whether the scene includes ``effect``."""
        if effect not in EFFECT_PARAMETERS:
            raise KeyError(effect)
        return effect in self.effects

    def observes(self, observable: str) -> bool:
        """Whether the scene asks for ``observable``."""
        return observable in self.observe

    @property
    def inertial(self) -> bool:
        """True when the plate has inertia (``inertia`` effect)."""
        return "inertia" in self.effects

    @property
    def linear_friction(self) -> bool:
        """True when the mean friction is F0 + gamma v (v0 = 0)."""
        return self.parameters.get("v0", 0.0) == 0.0

    @property
    def confinement(self) -> float:
        """The inverse correlation angle a (0 when unconfined or absent), 1/rad."""
        return self.parameters.get("a", 0.0)

    @property
    def is_abbm(self) -> bool:
        """The domain-wall (ABBM) limit: no inertia, linear friction, a = 0, with noise."""
        return (
            (not self.inertial)
            and self.linear_friction
            and self.confinement == 0.0
            and ("brownian" in self.effects)
        )

    def values(self, V: float) -> dict[str, float]:
        """All physical parameters for one drive V, absent effects as their neutral value.

        The neutral values (I absent -> 0, D absent -> 0, a absent -> 0, v0 absent -> 0) are for
        formulas only; which kernel runs is decided by :attr:`effects`, not by these numbers.
        """
        full = {"I": 0.0, "D": 0.0, "a": 0.0, "v0": 0.0}
        full.update(self.parameters)
        full["V"] = float(V)
        return full

    def with_drive(self, V: float) -> "Scene":
        """The same scene with the single drive V."""
        return dataclasses.replace(self, drives=(float(V),))

    def replace(self, **overrides: str | Any) -> "Scene":
        """A new validated scene with ``name=value`` overrides (strings or values)."""
        return _from_mapping(self.to_dict(), self.name, overrides)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene as plain data (TOML/JSON-ready; automatic keys omitted)."""
        params = dict(self.parameters)
        params["V"] = list(self.drives) if len(self.drives) > 1 else self.drives[0]
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "effects": list(self.effects),
            "observe": list(self.observe),
            "parameters": params,
            "run": {k: v for k, v in self.run.items() if v is not None},
        }
        if self.sensor is not None:
            out["sensor"] = dict(self.sensor)
        if self.fp:
            out["fp"] = {k: v for k, v in self.fp.items() if v is not None}
        return out


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------

_PRESET_PACKAGE = "stickslip.presets"


def preset_names() -> list[str]:
    """Names of the built-in presets, sorted."""
    files = resources.files(_PRESET_PACKAGE).iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".toml"))


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # message carries "(at line N, column M)"
        raise SceneError(f"{source}: TOML syntax error: {exc}") from None


def load_scene(
    scene: str | Path | Mapping[str, Any], overrides: Mapping[str, Any] | list[str] | None = None
) -> Scene:
    """Build a validated scene from a preset name, a TOML path or a mapping.

    Parameters
    ----------
    scene : str, Path or Mapping
        A preset name (see :func:`preset_names`), a path to a ``.toml`` file, or a mapping with
        the TOML layout.
    overrides : mapping or list of "name=value" strings, optional
        Values replacing those of the scene; strings are parsed as TOML values, and a
        comma-separated string is a list (``"V=0.001,0.01"``).

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        For an unknown preset, an unreadable file, a TOML syntax error or any invalid key.
    """
    if isinstance(scene, Mapping):
        data, name = dict(scene), str(scene.get("name", "scene"))
    else:
        text_name = str(scene)
        path = Path(text_name)
        if text_name in preset_names():
            text = resources.files(_PRESET_PACKAGE).joinpath(f"{text_name}.toml").read_text()
            data, name = _read_toml(text, f"preset {text_name!r}"), text_name
        elif path.suffix == ".toml" or path.exists():
            if not path.is_file():
                raise SceneError(f"scene file {text_name!r} does not exist")
            try:
                text = path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise SceneError(f"scene file {text_name!r} cannot be read: {exc}") from None
            data, name = _read_toml(text, text_name), path.stem
        else:
            raise SceneError(
                f"unknown scene {text_name!r}: allowed are a .toml path or one of "
                f"{', '.join(preset_names())}"
            )
    if isinstance(overrides, list):
        overrides = parse_assignments(overrides)
    return _from_mapping(data, name, overrides or {})


def parse_assignments(items: list[str]) -> dict[str, Any]:
    """Parse ``["name=value", ...]`` into a dict; values stay strings until validation.

    A key given twice (also under two spellings, ``duration`` and ``run.duration``) is an
    error: which one was meant is not knowable.
    """
    out: dict[str, Any] = {}
    given: dict[tuple[str, str | None], str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise SceneError(f"--set {item!r}: expected name=value, e.g. V=0.01")
        where = _resolve_override_key(name)
        if where in given:
            raise SceneError(
                f"--set {item!r}: {name!r} is already set by --set "
                f"{given[where]!r}; give each key once (a sweep is one comma "
                f"list, e.g. V=0.001,0.01)",
                name,
            )
        given[where] = item
        out[name] = value.strip()
    return out


def _parse_text_value(key: str, text: str) -> Any:
    """A command-line value: a TOML scalar, or a comma-separated list of them."""
    if "," in text and not text.lstrip().startswith("["):
        parts = text.split(",")
        if any(not part.strip() for part in parts):
            raise SceneError(
                f"{key} = {text!r}: an empty item in the comma list; write the "
                f"values between single commas, e.g. {key}=0.001,0.01",
                key,
            )
        return [_parse_text_value(key, part) for part in parts]
    lowered = text.strip().lower()
    if lowered in {"nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity"}:
        return float(lowered.replace("infinity", "inf"))
    try:
        return tomllib.loads(f"x = {text}")["x"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: kept as a string (effect names, or an error later)


def _resolve_override_key(key: str) -> tuple[str, str | None]:
    """Map a flat override name to (table, key); table may be a top-level key."""
    if key in ("effects", "observe", "name", "description"):
        return key, None
    if "." in key:
        table, _, sub = key.partition(".")
        if table in TABLES:
            return table, sub
        raise SceneError(f"unknown key {key!r}: tables are {', '.join(TABLES)}", key)
    if key in PARAMETER_SPECS:
        return "parameters", key
    if key in RUN_SPECS:
        return "run", key
    raise SceneError(
        f"unknown key {key!r}: allowed are {', '.join(PARAMETER_SPECS)}, "
        f"{', '.join(RUN_SPECS)}, effects, observe, or sensor.KEY / fp.KEY",
        key,
    )


def _apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    data = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()}
    if "effects" in overrides:
        # an override that removes an effect removes the base scene's values for it too; values
        # given in the same overrides are still checked (and refused if their effect is absent)
        new = overrides["effects"]
        new = _parse_text_value("effects", new) if isinstance(new, str) else new
        new = [new] if isinstance(new, str) else list(new or [])
        removed = [e for e in (data.get("effects") or []) if e not in new]
        params = data.get("parameters")
        for eff in removed:
            if isinstance(params, dict):
                for p in EFFECT_PARAMETERS.get(eff, ()):
                    params.pop(p, None)
            if eff == "sensor":
                data.pop("sensor", None)
        if "observe" not in overrides and isinstance(data.get("observe"), list):
            data["observe"] = [
                o for o in data["observe"] if OBSERVABLE_REQUIRES.get(o) not in removed
            ]
    for key, value in overrides.items():
        if isinstance(value, str):
            value = _parse_text_value(key, value)
        table, sub = _resolve_override_key(key)
        if sub is None:
            if table in ("effects", "observe") and isinstance(value, str):
                value = [value] if value else []
            data[table] = value
        else:
            data.setdefault(table, {})
            if not isinstance(data[table], dict):
                raise SceneError(f"{table!r} must be a table")
            data[table][sub] = value
    return data


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


def _check_number(key: str, value: Any, spec: KeySpec) -> float | int | str:
    if spec.kind == "name":  # canonical: the name (an integer alias is replaced by it)
        if isinstance(value, int) and not isinstance(value, bool) and value in spec.aliases:
            return spec.aliases[value]
        if isinstance(value, str) and value in spec.choices:
            return value
        raise SceneError(f"{key} = {value!r}: must be {spec.allowed()}", key)
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise SceneError(f"{key} = {value!r}: must be {spec.allowed()}", key)
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"{key} = {value!r}: must be {spec.allowed()}", key)
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(f"{key} = {value!r}: must be {spec.allowed()}", key)
    if spec.low is not None and (value <= spec.low if spec.low_open else value < spec.low):
        raise SceneError(f"{key} = {value!r}: must be {spec.allowed()}", key)
    if spec.high is not None and value > spec.high:
        raise SceneError(f"{key} = {value!r}: must be {spec.allowed()}", key)
    return value


def _check_names(key: str, value: Any, allowed: tuple[str, ...]) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise SceneError(
            f"{key} = {value!r}: must be a list of names from {', '.join(allowed)}", key
        )
    for v in value:
        if v not in allowed:
            raise SceneError(f"{key}: unknown name {v!r}; allowed are {', '.join(allowed)}", key)
    if len(set(value)) != len(value):
        raise SceneError(f"{key} = {value!r}: names must not repeat", key)
    return tuple(name for name in allowed if name in value)  # canonical order


def _check_table(
    table: str, given: Any, specs: Mapping[str, KeySpec], present: bool
) -> dict[str, Any]:
    if given is None:
        given = {}
    if not isinstance(given, Mapping):
        raise SceneError(f"{table!r} must be a table of keys, got {given!r}", table)
    for key in given:
        if key not in specs:
            raise SceneError(
                f"unknown key {table}.{key}: allowed are {', '.join(specs)}", f"{table}.{key}"
            )
    out: dict[str, Any] = {}
    for key, spec in specs.items():
        if key in given:
            out[key] = _check_number(
                f"{table}.{key}" if table not in ("run",) else key, given[key], spec
            )
        else:
            out[key] = spec.default
    return out


def _from_mapping(data: Mapping[str, Any], name: str, overrides: Mapping[str, Any]) -> Scene:
    """The validated scene of TOML-layout ``data`` with ``overrides`` applied (``name``: its
    name when ``data`` has none)."""
    data = _apply_overrides(dict(data), overrides)
    for key in data:
        if key not in TOP_KEYS:
            raise SceneError(
                f"unknown key {key!r}: allowed top-level keys are {', '.join(TOP_KEYS)}", key
            )
    effects, observe = _check_effects(data)
    params, drives = _check_parameters(data.get("parameters", {}) or {}, effects)
    run = _check_table("run", data.get("run"), RUN_SPECS, True)
    if "duration" not in (data.get("run") or {}):
        raise SceneError("missing run key 'duration': must be > 0 (simulated seconds)", "duration")
    if run["v_max"] <= run["v_min"]:
        raise SceneError(f"v_max = {run['v_max']!r}: must be > v_min = {run['v_min']!r}", "v_max")
    sensor = _check_sensor(data.get("sensor"), effects, run)
    fp = _check_table("fp", data.get("fp"), FP_SPECS, True)
    _check_overdamped(effects, params, run, observe)
    return Scene(
        name=str(data.get("name", name)),
        description=str(data.get("description", "")),
        effects=effects,
        parameters=MappingProxyType(params),
        drives=drives,
        run=MappingProxyType(run),
        observe=observe,
        sensor=None if sensor is None else MappingProxyType(sensor),
        fp=MappingProxyType(fp),
    )


def _check_effects(data: Mapping[str, Any]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The effects and observables, in canonical order, with what each needs."""
    if "effects" not in data:
        raise SceneError(f"missing key 'effects': a list from {', '.join(EFFECTS)}", "effects")
    effects = _check_names("effects", data["effects"], EFFECTS)
    for eff in REQUIRED_EFFECTS:
        if eff not in effects:
            raise SceneError(f"effects: {eff!r} is required in every scene", "effects")
    for eff, needs in EFFECT_REQUIRES.items():
        if eff in effects and needs not in effects:
            raise SceneError(f"effects: {eff!r} needs {needs!r}", "effects")
    observe = _check_names("observe", data.get("observe", ["velocity_pdf", "slips"]), OBSERVABLES)
    for obs, needs in OBSERVABLE_REQUIRES.items():
        if obs in observe and needs not in effects:
            raise SceneError(f"observe: {obs!r} needs the effect {needs!r}", "observe")
    return effects, observe


def _check_parameters(
    given: Any, effects: tuple[str, ...]
) -> tuple[dict[str, float], tuple[float, ...]]:
    """The physical parameters (SI) and the drives V (rad/s) of ``[parameters]``."""
    # parameters: each must belong to an included effect (or the drive), each included effect
    # must have its non-optional parameters
    if not isinstance(given, Mapping):
        raise SceneError("'parameters' must be a table", "parameters")
    params: dict[str, float] = {}
    drives: tuple[float, ...] = ()
    for key, value in given.items():
        if key not in PARAMETER_SPECS:
            raise SceneError(
                f"unknown parameter {key!r}: allowed are {', '.join(PARAMETER_SPECS)}", key
            )
        owner = PARAMETER_OWNER[key]
        if owner != "drive" and owner not in effects:
            raise SceneError(
                f"parameter {key!r} belongs to the effect {owner!r}, which this scene does not "
                f"include (effects = {list(effects)})",
                key,
            )
        if key == "V":
            values = value if isinstance(value, (list, tuple)) else [value]
            if not values:
                raise SceneError("V = []: must be a positive number or a non-empty list", "V")
            drives = tuple(float(_check_number("V", v, PARAMETER_SPECS["V"])) for v in values)
        else:
            if isinstance(value, (list, tuple)):
                raise SceneError(f"{key} = {value!r}: only V may be a list (a sweep)", key)
            params[key] = float(_check_number(key, value, PARAMETER_SPECS[key]))
    required = [p for p in DRIVE_PARAMETERS] + [
        p for eff in effects for p in EFFECT_PARAMETERS[eff]
    ]
    for key in required:
        spec = PARAMETER_SPECS[key]
        if key == "V":
            if not drives:
                raise SceneError("missing parameter 'V' (drive velocity): must be > 0 (rad/s)", "V")
            continue
        if key not in params:
            if spec.optional:
                params[key] = spec.default
            else:
                owner = PARAMETER_OWNER[key]
                raise SceneError(
                    f"missing parameter {key!r} of {owner!r}: must be {spec.allowed()}", key
                )
    return params, drives


def _check_sensor(
    sensor_given: Any, effects: tuple[str, ...], run: Mapping[str, Any]
) -> dict[str, Any] | None:
    """The ``[sensor]`` table (None without the ``sensor`` effect), its thresholds, the kept
    signal's length and the velocity window checked against the run."""
    if sensor_given is not None and "sensor" not in effects:
        raise SceneError("table [sensor] given but the effect 'sensor' is not included", "sensor")
    sensor = None
    if "sensor" in effects:
        sensor = _check_table("sensor", sensor_given, SENSOR_SPECS, True)
        low = sensor["velocity_threshold_low"]
        if low is None:
            low = sensor["velocity_threshold_low"] = sensor["velocity_threshold"] / 2
        if low > sensor["velocity_threshold"]:
            raise SceneError(
                f"sensor.velocity_threshold_low = {low!r}: must be <= sensor.velocity_threshold "
                f"= {sensor['velocity_threshold']!r}",
                "sensor.velocity_threshold_low",
            )
        span = sensor["window"] / sensor["rate"]
        per_traj = run["duration"] / run["trajectories"]
        kept = min(sensor["record"], per_traj) * sensor["rate"]
        if kept > MAX_SIGNAL_SAMPLES:
            most = MAX_SIGNAL_SAMPLES / sensor["rate"]
            raise SceneError(
                f"sensor.record = {sensor['record']!r}: the signal kept would be {kept:.3g} "
                f"samples ({kept / sensor['rate']:g} s at {sensor['rate']:g} Hz, "
                f"~{kept * SIGNAL_BYTES_PER_SAMPLE / 1e6:.0f} MB of sensor_V*.csv); at most "
                f"{MAX_SIGNAL_SAMPLES:.0e} samples (~"
                f"{MAX_SIGNAL_SAMPLES * SIGNAL_BYTES_PER_SAMPLE / 1e6:.0f} MB): "
                f"sensor.record <= {most:g} s",
                "sensor.record",
            )
        if span >= per_traj:
            raise SceneError(
                f"sensor.window = {sensor['window']}: the window ({span:g} s) must be shorter "
                f"than one trajectory ({per_traj:g} s)",
                "sensor.window",
            )
    return sensor


def _check_overdamped(effects, params, run, observe) -> None:
    """Refuse what is ill-posed or undefined without inertia."""
    if "inertia" not in effects:
        if params.get("v0", 0.0) > 0.0:
            raise SceneError(
                "v0 > 0 without inertia: velocity weakening is ill-posed in the overdamped limit; "
                "set v0 = 0 or include the effect 'inertia'",
                "v0",
            )
        thr = run["slip_threshold"]
        if thr is not None and thr == 0.0 and "slips" in observe:
            raise SceneError(
                "slip_threshold = 0 without inertia: the overdamped velocity touches 0 on a "
                "fractal set; use a threshold > 0 (rad/s)",
                "slip_threshold",
            )


def scene_to_toml(scene: Scene, comments: bool = False) -> str:
    """Render a scene as TOML text (used by ``stickslip show``).

    Parameters
    ----------
    scene : Scene
    comments : bool
        Follow every table key by a comment saying what it means, its unit and range.
    """
    d = scene.to_dict()

    def fmt(v: Any) -> str:
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, float):
            return repr(v)
        return str(v)

    lines = [f"{k} = {fmt(d[k])}" for k in ("name", "description", "effects", "observe")]
    for table in ("parameters", "run", "sensor", "fp"):
        if table in d:
            lines.append(f"\n[{table}]")
            for k, v in d[table].items():
                line = f"{k} = {fmt(v)}"
                spec = TABLES[table].get(k)
                if comments and spec is not None:
                    line = f"{line:<28} # {key_help(spec)}"
                lines.append(line)
            if comments and table == "fp":
                # unset keys too, commented out: every key of the table is explained
                for k, spec in TABLES[table].items():
                    if k not in d[table]:
                        lines.append(f"{'# ' + k + ' = (not set)':<28} # {key_help(spec)}")
    return "\n".join(lines) + "\n"

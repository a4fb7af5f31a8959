"""The vocabulary of a scene: the effects and what they need, the observables, and every key
of the scene's tables (``parameters``, ``run``, ``sensor``, ``fp``) with its type, range, unit,
default and meaning (:class:`KeySpec`).  :mod:`stickslip.scene` validates scenes against it;
``stickslip show`` and ``--help`` explain the keys from it (:func:`key_help`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

__all__ = [
    "EFFECT_PARAMETERS",
    "EFFECTS",
    "REQUIRED_EFFECTS",
    "EFFECT_REQUIRES",
    "OBSERVABLES",
    "OBSERVABLE_REQUIRES",
    "KeySpec",
    "PARAMETER_SPECS",
    "DRIVE_PARAMETERS",
    "PARAMETER_OWNER",
    "RUN_SPECS",
    "MAX_SIGNAL_SAMPLES",
    "SIGNAL_BYTES_PER_SAMPLE",
    "SENSOR_SPECS",
    "FP_SPECS",
    "key_help",
    "TABLES",
    "TOP_KEYS",
]


#: Effects in canonical order, with the parameters each one owns.
EFFECT_PARAMETERS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "inertia": ("I",),
        "friction": ("F0", "gamma", "v0"),
        "brownian": ("D",),
        "confinement": ("a",),
        "stick": (),
        "sensor": (),  # its keys live in the [sensor] table
    }
)
EFFECTS = tuple(EFFECT_PARAMETERS)
#: Effects every scene must include: the model has no meaning without them.
REQUIRED_EFFECTS = ("friction", "stick")
#: Effects that need another effect.
EFFECT_REQUIRES = MappingProxyType({"confinement": "brownian"})

OBSERVABLES = ("velocity_pdf", "slips", "friction_curve", "spectrum")
OBSERVABLE_REQUIRES = MappingProxyType({"spectrum": "brownian"})


@dataclass(frozen=True)
class KeySpec:
    """Type, range, unit and meaning of one scene key."""

    kind: str  # "float", "int", "name" (one of ``choices``)
    low: float | None = None
    low_open: bool = False  # True: value must be > low, False: >= low
    high: float | None = None
    unit: str = ""
    doc: str = ""
    optional: bool = False  # may be absent even when its owner is present
    default: Any = None
    choices: tuple[str, ...] = ()  # the names a "name" key takes
    aliases: Mapping[int, str] = field(default_factory=dict)  # integers standing for names

    def allowed(self) -> str:
        if self.kind == "name":
            alias = f" (or {', '.join(str(i) for i in self.aliases)})" if self.aliases else ""
            return f"one of {', '.join(self.choices)}{alias}"
        if self.low is None and self.high is None:
            return f"a finite {self.kind}"
        lo = "" if self.low is None else f"{'>' if self.low_open else '>='} {self.low:g}"
        hi = "" if self.high is None else f"<= {self.high:g}"
        both = " and ".join(s for s in (lo, hi) if s)
        return f"a finite {self.kind} {both}" + (f" ({self.unit})" if self.unit else "")


PARAMETER_SPECS: Mapping[str, KeySpec] = MappingProxyType(
    {
        "I": KeySpec("float", 0.0, True, unit="kg m^2", doc="moment of inertia"),
        "k": KeySpec("float", 0.0, True, unit="N m/rad", doc="spring stiffness"),
        "V": KeySpec("float", 0.0, True, unit="rad/s", doc="drive velocity"),
        "F0": KeySpec("float", 0.0, False, unit="N m", doc="mean static friction torque"),
        "gamma": KeySpec("float", 0.0, True, unit="N m s/rad", doc="high-velocity damping"),
        "v0": KeySpec(
            "float",
            0.0,
            False,
            unit="rad/s",
            doc="velocity of the friction minimum; 0 = linear",
            optional=True,
            default=0.0,
        ),
        "D": KeySpec("float", 0.0, True, unit="N^2 m^2/rad", doc="noise strength"),
        "a": KeySpec(
            "float", 0.0, False, unit="1/rad", doc="inverse correlation angle; 0 = unconfined"
        ),
    }
)
DRIVE_PARAMETERS = ("k", "V")
PARAMETER_OWNER = MappingProxyType(
    {p: eff for eff, ps in EFFECT_PARAMETERS.items() for p in ps}
    | {p: "drive" for p in DRIVE_PARAMETERS}
)

RUN_SPECS: Mapping[str, KeySpec] = MappingProxyType(
    {
        "duration": KeySpec("float", 0.0, True, unit="s", doc="simulated time, all trajectories"),
        "seed": KeySpec("int", 0, False, high=2**63 - 1, doc="root of the SeedSequence"),
        "dt": KeySpec(
            "float", 0.0, True, unit="s", doc="base time step; absent = automatic", optional=True
        ),
        "trajectories": KeySpec(
            "int", 1, False, high=4096, doc="independent trajectories", optional=True, default=2
        ),
        "burn_in": KeySpec(
            "float",
            0.0,
            False,
            unit="s",
            doc="discarded start of each trajectory; absent = automatic",
            optional=True,
        ),
        "v_min": KeySpec(
            "float",
            0.0,
            True,
            unit="rad/s",
            doc="lowest velocity-histogram edge",
            optional=True,
            default=1e-6,
        ),
        "v_max": KeySpec(
            "float",
            0.0,
            True,
            unit="rad/s",
            doc="highest velocity-histogram edge",
            optional=True,
            default=100.0,
        ),
        "bins_per_decade": KeySpec(
            "int", 1, False, high=1000, doc="logarithmic histogram bins", optional=True, default=10
        ),
        "slip_threshold": KeySpec(
            "float",
            0.0,
            False,
            unit="rad/s",
            doc="a slip is an interval with v above this (0 = v > 0 exactly; overdamped "
            "scenes need > 0; absent = 0 with inertia, 1e-4 D/(2 k gamma) without)",
            optional=True,
        ),
        "slip_merge_time": KeySpec(
            "float",
            0.0,
            False,
            unit="s",
            doc="re-sticks shorter than this inside a slip are merged into it (absent = 0.1 "
            "with inertia, 0 without)",
            optional=True,
        ),
        "slip_min_size": KeySpec(
            "float",
            0.0,
            False,
            unit="rad",
            doc="slips smaller than this are micro-slips, counted apart (absent = 1e-3 with "
            "inertia, 0 without)",
            optional=True,
        ),
        "spectrum_points": KeySpec(
            "int",
            64,
            False,
            high=2**26,
            doc="F_f samples on the uniform angle grid per trajectory",
            optional=True,
            default=2**16,
        ),
        "spectrum_dtheta": KeySpec(
            "float",
            0.0,
            True,
            unit="rad",
            doc="angle step of the F_f samples; absent = 0.05/a",
            optional=True,
        ),
    }
)

#: Most samples of the sensor's signal a run keeps (``sensor.record`` x ``sensor.rate``, cut at
#: one trajectory): ~92 MB of ``sensor_V*.csv`` at ~46 bytes a line, 48 MB of memory per
#: trajectory; a scene asking for more is refused.
MAX_SIGNAL_SAMPLES = 2_000_000

#: Bytes per line of ``sensor_V*.csv`` (measured on couette-2006's signal), for the size that
#: the refusal of a too long ``sensor.record`` quotes.
SIGNAL_BYTES_PER_SAMPLE = 46

SENSOR_SPECS: Mapping[str, KeySpec] = MappingProxyType(
    {
        "rate": KeySpec(
            "float",
            0.0,
            True,
            high=1e7,
            unit="Hz",
            doc="sampling rate",
            optional=True,
            default=1000.0,
        ),
        "angle_noise": KeySpec(
            "float",
            0.0,
            False,
            high=1.0,
            unit="rad",
            doc="standard deviation of the angle error",
            optional=True,
            default=1e-4,
        ),
        "velocity_threshold": KeySpec(
            "float",
            0.0,
            True,
            unit="rad/s",
            doc="a detected slip reaches this measured velocity (the high threshold)",
            optional=True,
            default=0.01,
        ),
        "velocity_threshold_low": KeySpec(
            "float",
            0.0,
            True,
            unit="rad/s",
            doc="a detected slip lasts while the measured velocity stays at or above this "
            "(<= velocity_threshold; absent = velocity_threshold / 2)",
            optional=True,
        ),
        "min_duration": KeySpec(
            "float",
            0.0,
            False,
            unit="s",
            doc="detected slips shorter than this are rejected",
            optional=True,
            default=0.05,
        ),
        "window": KeySpec(
            "int",
            1,
            False,
            high=10**6,
            doc="samples spanned by the finite-difference velocity",
            optional=True,
            default=100,
        ),
        "record": KeySpec(
            "float",
            0.0,
            False,
            unit="s",
            doc="seconds of the sampled signal kept for the figure and "
            "sensor_V*.csv: the start of the first trajectory, after its "
            "burn-in (>= duration / trajectories: that whole trajectory); "
            "at most 2e6 samples",
            optional=True,
            default=60.0,
        ),
    }
)

#: Fokker-Planck grid keys; 0 means automatic. Interpreted by stickslip.fokker_planck.
FP_SPECS: Mapping[str, KeySpec] = MappingProxyType(
    {
        "nv": KeySpec(
            "int", 0, False, high=100000, doc="cells in v (0 = auto)", optional=True, default=0
        ),
        "nf": KeySpec(
            "int",
            0,
            False,
            high=100000,
            doc="cells in F_f: no form discretises F_f now (kept so that old scene "
            "files load; a non-zero value is refused)",
            optional=True,
            default=0,
        ),
        "nx": KeySpec(
            "int",
            0,
            False,
            high=100000,
            doc="cells in x of the 3-D (v, x, u) form, the only form with an x axis "
            "(0 = auto; refused by the others)",
            optional=True,
            default=0,
        ),
        "nu": KeySpec(
            "int",
            0,
            False,
            high=100000,
            doc="cells in u in every form with u (2-D (v, u), the Hermite form's "
            "(v, u) blocks, 3-D (v, x, u)): the cells of the uniform u spacing "
            "over the u range; the graded cells at the release line come on "
            "top, so the u axis has more (0 = auto)",
            optional=True,
            default=0,
        ),
        "refine": KeySpec(
            "float",
            0.25,
            False,
            high=8.0,
            doc="grid refinement: every cell count (automatic or given) times "
            "this, the growth of the graded u cells to its root (1 = the "
            "automatic grid; 2 ~ 8x the unknowns; the Hermite form keeps "
            "fp.nu and fp.modes: 2 ~ 3x)",
            optional=True,
            default=1.0,
        ),
        "method": KeySpec(
            "name",
            doc="linear solver of the stationary solve: auto (SuperLU on "
            "small grids, GMRES + ILU on large ones, SuperLU if GMRES fails), "
            "direct (SuperLU), krylov (GMRES + ILU); 0, 1, 2 stand for these",
            optional=True,
            default="auto",
            choices=("auto", "direct", "krylov"),
            aliases=MappingProxyType({0: "auto", 1: "direct", 2: "krylov"}),
        ),
        "form": KeySpec(
            "name",
            doc="form of the full model (a > 0): auto (hermite, and xu where "
            "the Hermite density stays negative; stats['form_answered'] says "
            "which), hermite (Hermite modes in f on 2-D (v, u) blocks, kept "
            "even where negative, with a warning), xu (the (v, x, u) finite "
            "volumes); 0, 1, 2 stand for these",
            optional=True,
            default="auto",
            choices=("auto", "hermite", "xu"),
            aliases=MappingProxyType({0: "auto", 1: "hermite", 2: "xu"}),
        ),
        "modes": KeySpec(
            "int",
            0,
            False,
            high=64,
            doc="highest Hermite mode in f of the Hermite form (absent = auto)",
            optional=True,
        ),
        "x_order": KeySpec(
            "int",
            0,
            False,
            high=2,
            doc="x flux of the 3-D (v, x, u) form: 0 auto (= 2), 1 first-order "
            "upwind (exact discrete <v> = V), 2 limited second order "
            "(less smearing of f)",
            optional=True,
            default=0,
        ),
    }
)


def key_help(spec: KeySpec) -> str:
    """One line saying what a key means and what it takes (``stickslip show`` and ``--help``)."""
    text = spec.doc
    if spec.kind != "name":
        text += f"; {spec.allowed()}"
    return text


TABLES = {"parameters": PARAMETER_SPECS, "run": RUN_SPECS, "sensor": SENSOR_SPECS, "fp": FP_SPECS}
TOP_KEYS = ("name", "description", "effects", "observe", *TABLES)

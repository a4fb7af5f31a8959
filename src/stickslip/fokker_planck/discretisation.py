"""Finite-volume discretisation of the Fokker-Planck equation as a sparse Markov generator.

Unknowns are cell *masses* (probability in a cell, dimensionless), so the generator ``G`` of
``dm/dt = G m`` is the rate matrix of a continuous-time Markov chain on the cells: every flux is a
transition ``a -> b`` with a rate ``r >= 0`` (1/s) per unit mass of ``a``.  Off-diagonals are the
rates, the diagonal is minus the total rate out of each cell, so columns sum to zero (mass is
conserved to round-off) and ``exp(tG)`` maps non-negative masses to non-negative masses.

The form follows the scene (recorded as ``dimension``; one module each under
:mod:`stickslip.fokker_planck.forms`, dispatched through its ``FORMS`` table):

* **1-D (v)**, overdamped with linear friction and a = 0: the CIR equation
  (:mod:`~stickslip.fokker_planck.forms.cir`).
* **2-D (v, u = k x - f)**, inertial with a = 0 (:mod:`~stickslip.fokker_planck.forms.vu`).
* **Hermite-in-f**, the full model as Hermite modes in f of 2-D (v, u) blocks (default for
  a > 0: ``fp.form = auto`` or ``hermite``, ``grid["coords"] = "hermite"``;
  :mod:`~stickslip.fokker_planck.forms.hermite`).
* **3-D (v, x, u = k x - f)**, the full model's finite volumes (``fp.form = xu``; the
  automatic form's fallback where the Hermite density stays negative;
  :mod:`~stickslip.fokker_planck.forms.xu`).

They share the axes (:mod:`.grids`), the flux primitives and the generator's assembly
(:mod:`.fluxes`) and the automatic bounds (:mod:`.bounds`).  The (v, f, u) and (v, f, x) forms
and the uniform-u 2-D grid were removed (nothing used them; their measurements are in
docs/fokker_planck_forms.md).

The stuck state: on the v = 0 face the acceleration is ``A0 = (k x - f - F0)/I``.  Where
``A0 < 0`` the outflow ``|A0| p / w_v0`` of the first v cell enters ``q`` of the same (f, x)
cell.  ``q`` is carried in x (or u) at speed V (k V) with an upwind flux; a transfer into a
cell outside the stuck region (the release line ``k x - f = F0`` crossed) goes into the first v
cell instead.  With uniform x (u) cells and first-order upwind x fluxes, the stationary solution
satisfies ``sum_cells v_i m_i = V`` exactly, up to the mass in the outermost x (u) cells (see
:func:`mean_velocity_identity_defect`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ResolutionError, SceneError
from ..inputs import discretise_arguments
from ..scene import FP_SPECS
from .grids import GRID_KEYS, Axis, GridSpec

__all__ = [
    "Discretisation",
    "GridSpec",
    "choose_dimension",
    "discretise",
    "full_model_form",
    "grid_spec",
    "mean_velocity_identity_defect",
]


@dataclass
class Discretisation:
    """The discrete generator and the layout of its unknowns.

    Attributes
    ----------
    dimension : int
        1, 2 or 3 (the form used, see the module docstring).
    coords : tuple of str
        Axis names of the moving density, e.g. ``("v", "f", "x")``.
    axes : dict
        ``name -> Axis``.
    shape : tuple of int
        Shape of the moving-density block (cells per axis).
    stuck_mask : ndarray of bool or None
        Which transverse cells (shape ``shape[1:]``) carry a stuck unknown.
    generator : scipy.sparse.csc_matrix
        ``G`` with ``dm/dt = G m``, 1/s.
    n_moving, n_stuck : int
        Number of moving and stuck unknowns; stuck unknowns follow the moving ones.
    v_mean : ndarray
        Velocity assigned to each moving v cell for means (rad/s).
    pin : int
        Index of the unknown fixed in the pinned solve (a recurrent cell).
    boundary : dict
        ``side -> index array`` of unknowns in the outermost cells (for the boundary-mass check).
    params : dict
        The physical parameters used.
    """

    dimension: int
    coords: tuple[str, ...]
    axes: dict[str, Axis]
    shape: tuple[int, ...]
    stuck_mask: np.ndarray | None
    generator: sp.csc_matrix
    n_moving: int
    n_stuck: int
    v_mean: np.ndarray
    pin: int
    boundary: dict[str, np.ndarray]
    params: dict[str, float]
    info: dict[str, Any] = field(default_factory=dict)
    leak: np.ndarray | None = None
    #: optional sparse map from the stuck unknowns to the cells of ``stuck_mask`` (the (v, x, u)
    #: form keeps its stuck density on a separate (f, u) grid)
    stuck_map: sp.spmatrix | None = None
    #: optional indices of the unknowns that can carry mass; the others are transient (no
    #: transition leads into them from these) and the stationary solve leaves them out
    active: np.ndarray | None = None

    @property
    def n_unknowns(self) -> int:
        return self.n_moving + self.n_stuck

    def split(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Moving masses (array of ``shape``) and stuck masses (array of ``shape[1:]``, 0
        outside the stuck region; ``None`` in 1-D)."""
        p = m[: self.n_moving].reshape(self.shape)
        if self.stuck_mask is None:
            return p, None
        if self.stuck_map is not None:
            return p, np.asarray(self.stuck_map @ m[self.n_moving :]).reshape(self.stuck_mask.shape)
        q = np.zeros(self.stuck_mask.shape)
        q[self.stuck_mask] = m[self.n_moving :]
        return p, q


#: Allowed grid refinement factors: the bounds of the scene key fp.refine (the one knob that
#: trades cost for accuracy; its convergence is measured in docs/fokker_planck_forms.md).
REFINE_RANGE = (FP_SPECS["refine"].low, FP_SPECS["refine"].high)


def choose_dimension(scene) -> int:
    """1, 2 or 3: the smallest Fokker-Planck form the scene's effects allow.

    Raises
    ------
    ResolutionError
        For an overdamped scene with confinement (a > 0), whose velocity is not a 1-D Markov
        process (the (v, f) form is not implemented).
    """
    if not scene.inertial:
        if "brownian" not in scene.effects:
            raise ResolutionError(
                "Fokker-Planck: an overdamped scene without the 'brownian' effect is "
                "deterministic steady sliding v = V; there is no density to solve for"
            )
        if scene.confinement > 0.0:
            raise ResolutionError(
                "Fokker-Planck: overdamped scenes with confinement a > 0 are not 1-D in v "
                "(the state is (v, f)); this form is not implemented. Set a = 0 (drop the "
                "'confinement' effect) or include 'inertia' for the full model's solver"
            )
        return 1
    if scene.confinement > 0.0:
        return 3
    return 2


#: The scene's fp grid keys (each form reads some of them, :data:`.forms.FORMS`; the rest
#: would be ignored, so they are refused).
_FP_GRID_KEYS = ("nv", "nf", "nx", "nu", "x_order", "modes")
#: The full model's forms by their ``grid["coords"]`` name.
FULL_MODEL_FORMS = ("xu", "hermite")
#: The full model's forms by the scene key fp.form. Automatic is the Hermite form (the more
#: accurate one); where its density stays negative, solve_stationary answers with the (v, x, u)
#: finite volumes instead (see :func:`~.stationary.solve_stationary`).
_FORM_BY_KEY = {"auto": "hermite", "hermite": "hermite", "xu": "xu"}


def full_model_form(scene, grid: dict[str, Any] | None = None) -> str:
    """The form of a full-model (3-D) scene: ``grid["coords"]`` if given (one of
    :data:`FULL_MODEL_FORMS`), else by ``scene.fp["form"]`` (``"auto"`` or ``"hermite"``:
    ``"hermite"``; ``"xu"``).

    Raises
    ------
    SceneError
        For another ``grid["coords"]`` (the removed (v, f, u) and (v, f, x) forms included).
    """
    if grid and grid.get("coords"):
        form = str(grid["coords"])
        if form not in FULL_MODEL_FORMS:
            raise SceneError(
                f"grid coords = {grid['coords']!r}: the full model's forms are "
                + ", ".join(repr(f) for f in FULL_MODEL_FORMS),
                key="coords",
            )
        return form
    return _FORM_BY_KEY[scene.fp.get("form") or "auto"]


def _value(key: str, value: Any):
    """A grid mapping's value as its :class:`GridSpec` field takes it (one-line SceneError)."""
    kind = GRID_KEYS[key]
    try:
        if kind == "count":
            if isinstance(value, bool) or not float(value).is_integer() or value < 0:
                raise ValueError
            return int(value)
        if kind == "flag":
            return bool(value)
        if kind == "range":
            lo, hi = (float(x) for x in value)
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError
            return lo, hi
        if kind == "name":
            return str(value)
        x = float(value)
        if isinstance(value, bool) or not math.isfinite(x):
            raise ValueError
        return x
    except (TypeError, ValueError):
        raise SceneError(
            f"grid {key} = {value!r}: must be {_KIND_ALLOWED[kind]}", key=key
        ) from None


#: What each kind of grid value takes (the errors of :func:`grid_spec`).
_KIND_ALLOWED = {
    "count": "an integer >= 0",
    "flag": "True or False",
    "range": "a pair (low, high) of finite floats",
    "name": "a string",
    "float": "a finite float",
}


def _unused_key(form, dim: int, key: str, value, prefix: str) -> SceneError:
    """The error for a cell-count key ``key`` (scene ``fp.*`` or grid) the form does not read."""
    from .forms import FORMS

    used = FORMS[form].scene_keys
    name = f"{prefix}{key}"
    hint = " (fp.form = xu takes fp.nx and fp.x_order)" if form == "hermite" and dim == 3 else ""
    if key == "nx" and "nu" in used:  # x cells: only the (v, x, u) form has an x axis
        return SceneError(
            f"{name} = {value} sets the x cells of the (v, x, u) form; the {FORMS[form].name} "
            f"form has no x axis: its u cells are {prefix}nu{hint}",
            key=name,
        )
    return SceneError(
        f"{name} = {value} is not used by the {FORMS[form].name} form of this scene; its "
        "grid keys are " + ", ".join(f"{prefix}{k}" for k in used) + hint,
        key=name,
    )


def grid_spec(scene, grid: Mapping[str, Any] | GridSpec | None = None) -> GridSpec:
    """The grid of a scene's discretisation: its ``fp`` cell counts with the overrides of
    ``grid`` (keys :data:`~.grids.GRID_KEYS`, None values ignored), checked and resolved.

    A :class:`~.grids.GridSpec` is returned as it is.

    Raises
    ------
    SceneError
        For an unknown grid key, a value of the wrong kind, ``refine`` outside
        :data:`REFINE_RANGE`, another ``coords`` than the scene's forms, or a cell count
        (scene or grid) the chosen form does not read.
    ResolutionError
        If the scene has no Fokker-Planck form (:func:`choose_dimension`).
    """
    if isinstance(grid, GridSpec):
        return grid
    given = {k: v for k, v in (grid or {}).items() if v is not None}
    for key in given:
        if key not in GRID_KEYS:
            raise SceneError(
                f"grid key {key!r} is unknown; the grid keys are " + ", ".join(GRID_KEYS), key=key
            )
    dim = choose_dimension(scene)
    g = {k: scene.fp.get(k, 0) for k in ("nv", "nf", "nx", "nu")}
    if scene.fp.get("modes") is not None:
        g["modes"] = int(scene.fp["modes"])
    if int(scene.fp.get("x_order", 0) or 0):
        g["order_x"] = int(scene.fp["x_order"]) == 2
    g.update({k: _value(k, v) for k, v in given.items()})
    s = float(g.pop("refine", None) or scene.fp.get("refine") or 1.0)
    if not REFINE_RANGE[0] <= s <= REFINE_RANGE[1]:
        raise SceneError(
            f"fp.refine = {s:g}: must be {FP_SPECS['refine'].allowed()}", key="fp.refine"
        )
    if dim == 3:
        form = full_model_form(scene, g)
    else:  # the a = 0 model as the Hermite form's mode 0 (a check of that form), on request
        form = "hermite" if dim == 2 and g.get("coords") == "hermite" else dim
    g.pop("coords", None)
    from .forms import FORMS

    used = FORMS[form].scene_keys
    for key in _FP_GRID_KEYS:
        if scene.fp.get(key) and key not in used:  # a key the chosen form would ignore
            raise _unused_key(form, dim, key, scene.fp[key], "fp.")
    for key in ("nv", "nf", "nx", "nu", "modes"):
        if given.get(key) and key not in used:
            raise _unused_key(form, dim, key, given[key], "grid ")
    return GridSpec(form=form, dimension=dim, refine=s, **g)


def discretise(
    scene, V: float | None = None, grid: Mapping[str, Any] | GridSpec | None = None
) -> Discretisation:
    """Build the discrete generator for one drive of a scene.

    Parameters
    ----------
    scene : stickslip.scene.Scene
        The scene.
    V : float, optional
        Drive velocity (rad/s); default the scene's first drive.
    grid : dict or GridSpec, optional
        Overrides of the scene's ``fp`` keys (:data:`~.grids.GRID_KEYS`; None values ignored;
        a :class:`~.grids.GridSpec` is used as it is).  Cells (0 = automatic): ``nv``,
        ``nu`` (u cells of the uniform u spacing over the u range, the graded cells at
        u = F0 on top: the 2-D, Hermite and (v, x, u) forms) and ``nx`` (x cells: the (v, x, u)
        form only).  Domain bounds: ``v_max`` (rad/s), ``v_lo`` (upper edge of the first v
        cell, rad/s), ``f_max`` (N m), ``u_range`` (N m), ``x_range`` (rad, (v, x, u)).  The
        graded u cells: ``u_fine`` (smallest u cell at F0, N m) and ``u_growth`` (cell
        growth; ``u_growth_below`` on the stuck side u < F0).  3-D: ``coords`` ``"hermite"``
        (default, see ``scene.fp["form"]``; ``nv``, ``nu``, ``modes``, ``coupling``;
        ``u_growth`` default 1.09, ``u_growth_below`` default 1.25) or ``"xu"`` (graded
        (v, x, u) form: ``nv``, ``nx``, ``nu``, ``u_fine``, ``u_growth``, ``f_max``,
        ``u_range``, ``x_range``, ``q_ratio``, ``order``, ``order_x``).  Every form:
        ``refine`` (> 0; default ``scene.fp["refine"]``, 1): the cell counts, automatic or
        given, times it and the u-cell growths to its root (see :data:`REFINE_RANGE`), the
        one knob that trades cost for accuracy; the Hermite form keeps ``nu``, the uniform u
        spacing, which does not limit its P(v).  Defaults come from ``scene.fp``.

    Returns
    -------
    Discretisation

    Raises
    ------
    SceneError
        For a bad grid key or value (see :func:`grid_spec`), e.g. ``nx`` on a scene whose form
        has no x axis.
    """
    scene, V, grid = discretise_arguments(scene, V, grid)
    p = scene.values(V)
    spec = grid_spec(scene, grid)
    from .forms import FORMS

    v_min_obs = float(scene.run.get("v_min", 1e-6))
    disc = FORMS[spec.form].build(p, spec, v_min_obs)
    disc.info["refine"] = spec.refine
    return disc


def mean_velocity_identity_defect(disc: Discretisation, m: np.ndarray) -> float:
    """The boundary term of the discrete identity ``V - <v> = leak . m`` (rad/s).

    For the stationary masses of the 2-D and 3-D generators ``V - <v>`` equals this term to
    round-off: it is the x (u) flux that the closed outer cells would have passed on.  0 in
    1-D: the chain's velocities are those its drift moves the spring with (:func:`~.forms.cir._build_cir`)
    and both v ends are closed, so ``<v> = V`` holds with no boundary term.  NaN for a form
    without the identity.
    """
    if disc.dimension == 1:
        return 0.0
    if disc.leak is None:
        return float("nan")
    return float(disc.leak @ m)

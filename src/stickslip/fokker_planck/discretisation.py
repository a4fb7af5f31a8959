"""Finite-volume discretisation of the Fokker-Planck equation as a sparse Markov generator.

Unknowns are cell *masses* (probability in a cell, dimensionless), so the generator ``G`` of
``dm/dt = G m`` is the rate matrix of a continuous-time Markov chain on the cells: every flux is a
transition ``a -> b`` with a rate ``r >= 0`` (1/s) per unit mass of ``a``.  Off-diagonals are the
rates, the diagonal is minus the total rate out of each cell, so columns sum to zero (mass is
conserved to round-off) and ``exp(tG)`` maps non-negative masses to non-negative masses.

Forms (chosen by the scene, recorded as ``dimension``):

* **1-D (v)**, overdamped with linear friction and a = 0: the CIR equation
  ``dt P = -dv[(k/gamma)(V - v) P] + dv^2[(D v / (2 gamma^2)) P]``.  Scharfetter-Gummel
  (exponentially fitted) fluxes on a geometric v grid; the first cell ``[0, v_lo]`` uses the
  local power law ``P ~ v^(c-1)`` of the degenerate boundary to relate its mass to its nodal
  density.
* **2-D (v, u = k x - f)**, inertial with a = 0 (default, see :func:`_build_vu`): u cells graded
  geometrically towards the release line ``u = F0`` (an edge; finest cells ``grid["u_fine"]``,
  default 1e-7 N m, growing by ``grid["u_growth"]``), so the post-release ridge
  ``u - F0 ~ sqrt(2 I k V v)`` is resolved at small v; upwind transport in v (with a limited
  second-order correction, ``grid["order"]``, default 2), a fitted
  Scharfetter-Gummel chain in u (drift ``k (V - v)``, diffusion ``D v / 2``) with exact node
  drift, stuck density ``q(u)`` on ``u < F0``.
* **3-D (v, x, u = k x - f)**, inertial with a > 0 (``fp.form = xu``, see :func:`_build_xu`; the
  automatic form's fallback where the Hermite density stays negative): the
  random friction changes u at fixed x, so the noise acts along u only and the graded u grid of
  the 2-D form is used (fitted SG chain in u with drift ``k (V - v) + a f v``); upwind in v and
  x, with limited second-order corrections in v and in x (``grid["order"]``, default 2, and
  ``grid["order_x"]``, default True; solved by defect correction); the band
  ``|k x - u| <= f_max`` is kept, cells outside it are transient; stuck density on its own
  (f, u) grid, moving along u at k V and released at u = F0 (split linearly between the two x
  cells at ``x = (f + F0)/k``).  The leading error is the x transport: moving at fixed f means
  moving along (x, u) together, and the x flux smears f with a numerical diffusion (first-order
  upwind: ``k^2 |V - v| h_x / 2``, against the physical ``D v / 2``), which widens f's law and
  the tails of P(v).  The limited x correction cuts that error (f's
  variance per slip 5 % too large instead of 19 % at V = 0.1 on the default grid; P(v) at
  0.3-0.45 rad/s off by 1.5x instead of 4x; order ~1.7 in h_x).  With ``order_x = False``
  the x drift is exact, so ``V - <v> = leak . m`` (a discrete identity); the limited x flux
  gives that up for a discretisation error in <v> (-6e-4 V at V = 0.01 on the default grid;
  falling slowly with h_x).
* **Hermite-in-f**, the full model as Hermite modes in f of 2-D (v, u) blocks (default for
  a > 0: ``fp.form = auto`` or ``hermite``, ``grid["coords"] = "hermite"``; see
  :mod:`~stickslip.fokker_planck.hermite`).

The (v, f, u) and (v, f, x) forms and the uniform-u 2-D grid were removed (nothing used them;
their measurements are in docs/fokker_planck_forms.md).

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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import ResolutionError, SceneError
from ..inputs import discretise_arguments
from ..model import deterministic_slip, mean_friction, mean_friction_slope, sigma_f
from ..scene import FP_SPECS

__all__ = ["Axis", "Discretisation", "bernoulli", "discretise"]


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def bernoulli(z: np.ndarray) -> np.ndarray:
    """The Bernoulli function ``B(z) = z / (exp(z) - 1)``, stable for all z (B(0) = 1).

    Uses the exact asymptotes beyond |z| = 700 (``B(z) = -z`` for z -> -inf, ``0`` for
    z -> +inf to double precision), so ``B(-z) - B(z) = z`` holds to round-off for all z: the
    identity the discrete mean-drift (and the <v> = V check) relies on.
    """
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    small = np.abs(z) < 1e-6
    big_neg = z <= -700.0
    big_pos = z >= 700.0
    mid = ~(small | big_neg | big_pos)
    zs = z[small]
    out[small] = 1.0 - zs / 2.0 + zs * zs / 12.0
    out[big_neg] = -z[big_neg]
    out[big_pos] = 0.0
    zm = z[mid]
    out[mid] = zm / np.expm1(zm)
    return out


def sg_coefficients(b: np.ndarray, d: np.ndarray, h: np.ndarray | float):
    """Scharfetter-Gummel face coefficients.

    The flux from node j to node j+1 is ``J = fwd * P_j - bwd * P_{j+1}`` (P densities), with
    drift ``b`` (units/s) and diffusion ``d`` (units^2/s) at the face and node spacing ``h``.
    Both coefficients are >= 0; for ``d = 0`` they reduce to the upwind flux.
    """
    b, d = np.broadcast_arrays(np.asarray(b, float), np.asarray(d, float))
    h = np.broadcast_to(np.asarray(h, float), b.shape)
    fwd = np.maximum(b, 0.0).copy()
    bwd = np.maximum(-b, 0.0).copy()
    pos = d > 0.0
    if np.any(pos):
        pe = b[pos] * h[pos] / d[pos]
        g = d[pos] / h[pos]
        fwd[pos] = g * bernoulli(-pe)
        bwd[pos] = g * bernoulli(pe)
    return fwd, bwd


@dataclass(frozen=True)
class Axis:
    """A 1-D finite-volume axis: cell edges (ascending) in the axis unit."""

    name: str
    edges: np.ndarray
    unit: str = ""

    @property
    def n(self) -> int:
        return self.edges.size - 1

    @property
    def centers(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    @property
    def widths(self) -> np.ndarray:
        return np.diff(self.edges)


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
            return p, np.asarray(self.stuck_map @ m[self.n_moving :]).reshape(
                self.stuck_mask.shape)
        q = np.zeros(self.stuck_mask.shape)
        q[self.stuck_mask] = m[self.n_moving :]
        return p, q


class _Transitions:
    """Collects transitions (src, dst, rate) and assembles the generator."""

    def __init__(self, n: int):
        self.n = n
        self.src: list[np.ndarray] = []
        self.dst: list[np.ndarray] = []
        self.rate: list[np.ndarray] = []

    def add(self, src, dst, rate) -> None:
        src, dst, rate = (np.ravel(np.asarray(a)) for a in np.broadcast_arrays(src, dst, rate))
        keep = rate > 0.0
        if np.any(rate < 0.0) or not np.all(np.isfinite(rate)):
            raise AssertionError("negative or non-finite transition rate")  # a bug, not input
        self.src.append(src[keep].astype(np.int64))
        self.dst.append(dst[keep].astype(np.int64))
        self.rate.append(rate[keep].astype(float))

    def matrix(self) -> sp.csc_matrix:
        src = np.concatenate(self.src) if self.src else np.zeros(0, np.int64)
        dst = np.concatenate(self.dst) if self.dst else np.zeros(0, np.int64)
        rate = np.concatenate(self.rate) if self.rate else np.zeros(0)
        out = np.bincount(src, weights=rate, minlength=self.n)
        rows = np.concatenate([dst, np.arange(self.n)])
        cols = np.concatenate([src, np.arange(self.n)])
        vals = np.concatenate([rate, -out])
        G = sp.csc_matrix((vals, (rows, cols)), shape=(self.n, self.n))
        G.sum_duplicates()
        # re-impose exact zero column sums after duplicate summation (round-off only)
        G = G.tocsc()
        diag = G.diagonal()
        colsum = np.asarray(G.sum(axis=0)).ravel()
        G.setdiag(diag - colsum)
        return G


# ---------------------------------------------------------------------------------------------
# grids
# ---------------------------------------------------------------------------------------------


def mapped_v_edges(n: int, v_lo: float, v_hi: float, linear_share: float = 0.4) -> np.ndarray:
    """Velocity edges: ``0``, then cells uniform in ``s(v) = asinh(v/(2 v_lo)) + beta v/v_hi``,
    i.e. geometric from ~v_lo up and uniform near v_hi (rad/s)."""
    s_log = math.asinh(v_hi / (2.0 * v_lo))
    beta = linear_share / (1.0 - linear_share) * s_log
    s = lambda v: np.arcsinh(v / (2.0 * v_lo)) + beta * v / v_hi  # noqa: E731
    # invert on a fine table (s is smooth and increasing)
    table_v = np.concatenate([[0.0], np.geomspace(v_lo * 1e-3, v_hi, 20000)])
    table_s = s(table_v)
    targets = np.linspace(0.0, table_s[-1], n + 1)
    lv = np.interp(targets, table_s[1:], np.log(table_v[1:]))
    edges = np.exp(lv)
    edges[0] = 0.0
    edges[-1] = v_hi
    return edges


def _deterministic_cycle(p: dict[str, float]):
    """The noise-free slip from release at the parameters ``p`` (:func:`~stickslip.model.deterministic_slip`)."""
    return deterministic_slip(p["I"], p["k"], p["V"], p["F0"], p["gamma"], p["v0"])


# ---------------------------------------------------------------------------------------------
# building
# ---------------------------------------------------------------------------------------------

#: Automatic grid sizes per dimension: (nv, nx) (the full model's forms have their own:
#: DEFAULT_XU, hermite.DEFAULT_HERMITE).
DEFAULT_GRID = {1: (400, 1), 2: (160, 160)}
#: Allowed grid refinement factors: the bounds of the scene key fp.refine.  The refined grids
#: of couette-2006 at V = 0.01 (x 1, 1.26, 1.59, 2: 1.1e5 .. 8.1e5 unknowns) converge towards
#: the dt/16 Monte Carlo, the largest P(v) error over the 99 % range falling 9.4 -> 2.6 %.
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


#: The scene's fp grid keys, and those each form uses (the rest would be ignored, so they are
#: refused).
_FP_GRID_KEYS = ("nv", "nf", "nx", "nu", "x_order", "modes")
_FP_KEYS_USED = {1: ("nv",), 2: ("nv", "nx"), "xu": ("nv", "nx", "nu", "x_order"),
                 "hermite": ("nv", "nu", "modes")}
_FORM_NAMES = {1: "1-D (v)", 2: "2-D (v, u)", "xu": "3-D (v, x, u)",
               "hermite": "Hermite-in-f (v, u)"}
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
            raise SceneError(f"grid coords = {grid['coords']!r}: the full model's forms are "
                             + ", ".join(repr(f) for f in FULL_MODEL_FORMS), key="coords")
        return form
    return _FORM_BY_KEY[scene.fp.get("form") or "auto"]


def discretise(scene, V: float | None = None, grid: dict[str, Any] | None = None) -> Discretisation:
    """Build the discrete generator for one drive of a scene.

    Parameters
    ----------
    scene : stickslip.scene.Scene
        The scene.
    V : float, optional
        Drive velocity (rad/s); default the scene's first drive.
    grid : dict, optional
        Overrides: ``nv``, ``nx`` (cells; 0 = automatic) and domain bounds ``v_max``
        (rad/s), ``v_lo`` (upper edge of the first v cell, rad/s), ``f_max`` (N m),
        ``x_range`` (rad, 3-D) / ``u_range`` (N m, 2-D).  2-D only: ``u_fine`` (smallest u cell at
        F0, N m; 0 = uniform legacy grid) and ``u_growth`` (cell growth factor), with ``nx`` the
        number of cells of the uniform spacing over ``u_range``.  3-D: ``coords`` ``"hermite"``
        (default, see ``scene.fp["form"]``; ``nv``, ``nu``, ``modes``, ``coupling``;
        ``u_growth`` on the release side u > F0, default 1.09, ``u_growth_below`` on the stuck
        side, default 1.25) or ``"xu"`` (graded (v, x, u) form: ``nv``, ``nx``, ``nu``,
        ``u_fine``, ``u_growth``, ``f_max``, ``u_range``, ``x_range``, ``q_ratio``, ``order``,
        ``order_x``).  Every form: ``refine`` (> 0; default ``scene.fp["refine"]``, 1): the cell
        counts, automatic or given, times it and the u-cell growths to its root (see
        :data:`REFINE_RANGE`), the one knob that trades cost for accuracy; the Hermite form
        keeps ``nu``, the uniform u spacing, which does not limit its P(v).
        Defaults come from ``scene.fp``.

    Returns
    -------
    Discretisation
    """
    scene, V, grid = discretise_arguments(scene, V, grid)
    p = scene.values(V)
    dim = choose_dimension(scene)
    g = {k: scene.fp.get(k, 0) for k in ("nv", "nf", "nx", "nu")}
    if scene.fp.get("modes") is not None:
        g["modes"] = int(scene.fp["modes"])
    if int(scene.fp.get("x_order", 0) or 0):
        g["order_x"] = int(scene.fp["x_order"]) == 2
    g.update({k: v for k, v in (grid or {}).items() if v is not None})
    s = float(g.get("refine") or scene.fp.get("refine") or 1.0)
    if not REFINE_RANGE[0] <= s <= REFINE_RANGE[1]:
        raise SceneError(f"fp.refine = {s:g}: must be {FP_SPECS['refine'].allowed()}",
                         key="fp.refine")
    g["_refine"] = s

    def scaled(n):  # a cell count after refinement (0 stays automatic)
        return int(round(int(n) * s)) if n else 0

    if dim == 3:
        form = full_model_form(scene, g)
    else:  # the a = 0 model as the Hermite form's mode 0 (a check of that form), on request
        form = "hermite" if dim == 2 and g.get("coords") == "hermite" else dim
    g["coords"] = form if isinstance(form, str) else None
    used = _FP_KEYS_USED.get(form, _FP_GRID_KEYS)  # an unknown form: its builder decides
    for key in _FP_GRID_KEYS:
        if scene.fp.get(key) and key not in used:  # a key the chosen form would ignore
            raise SceneError(
                f"fp.{key} = {scene.fp[key]} is not used by the {_FORM_NAMES.get(form, form)} "
                f"form of this scene; its grid keys are "
                + ", ".join(f"fp.{k}" for k in used)
                + (" (fp.form = xu takes fp.nx and fp.x_order)" if form == "hermite" and dim == 3
                   else ""), key=f"fp.{key}")
    v_min_obs = float(scene.run.get("v_min", 1e-6))
    disc = _build_form(dim, p, g, scaled, v_min_obs)
    disc.info["refine"] = s
    return disc


def _build_form(dim, p, g, scaled, v_min_obs) -> Discretisation:
    if dim == 1:
        return _build_cir(p, scaled(g.get("nv") or DEFAULT_GRID[1][0]), g, v_min_obs)
    if g.get("coords") == "hermite":
        from .hermite import DEFAULT_HERMITE, build_hermite

        from .hermite import auto_modes

        cycle = _deterministic_cycle(p)  # once: the mode count and both bounds use it
        modes = g.get("modes")
        rule = None
        if modes is None and dim == 3:  # the mode count follows the scene (hermite.auto_modes)
            modes, rule = auto_modes(p, cycle)
        elif modes is None:
            modes = 0
        # fp.refine: the v cells and the graded u cells (their growth's root), not the
        # uniform u spacing, which does not limit P(v) (docs/fokker_planck_hermite.md)
        nv_, nu_ = scaled(g.get("nv") or DEFAULT_HERMITE[0]), int(g.get("nu") or DEFAULT_HERMITE[1])
        disc = build_hermite(p, nv_, nu_, modes, g, v_min_obs, cycle=cycle)
        disc.info["modes_rule"] = rule or f"fp.modes = {modes} (given)"
        disc.info["modes_auto"] = rule is not None
        disc.info["build"] = (p, nv_, nu_, g, v_min_obs)  # a rebuild with more modes
        return disc
    if dim == 3:  # the (v, x, u) finite volumes
        nu_ = scaled(g.get("nu") or DEFAULT_XU[2])
        nx_ = scaled(g.get("nx") or 0)  # 0: from the resolution of f (see _build_xu)
        nv_ = scaled(g.get("nv") or DEFAULT_XU[0])
        return _build_xu(p, nv_, nx_, nu_, g, v_min_obs)
    if not float(g.get("u_fine", U_FINE)) > 0.0:
        raise SceneError(f"grid u_fine = {g['u_fine']!r}: must be a finite float > 0 (N m; the "
                         "uniform u grid of u_fine = 0 was removed)", key="u_fine")
    return _build_vu(p, scaled(g.get("nv") or DEFAULT_GRID[2][0]),
                     scaled(g.get("nx") or DEFAULT_GRID[2][1]), g, v_min_obs)


def _build_cir(p, nv, g, v_min_obs) -> Discretisation:
    k, V, gam, D = p["k"], p["V"], p["gamma"], p["D"]
    c = 2.0 * gam * k * V / D
    vstar = D / (2.0 * k * gam)
    if nv < 8:
        raise ResolutionError(f"fp.nv = {nv}: the 1-D solver needs at least 8 cells")
    v_lo = float(g.get("v_lo") or min(1e-10, v_min_obs * 1e-4))
    v_hi = float(g.get("v_max") or vstar * (c + 40.0 + 10.0 * math.sqrt(c)))
    edges = np.concatenate([[0.0], np.geomspace(v_lo, v_hi, nv)])
    ax = Axis("v", edges, "rad/s")
    # nodes: geometric centres; node 0 continues the geometric progression below v_lo
    nodes = np.empty(nv)
    nodes[1:] = np.sqrt(edges[1:-1] * edges[2:])
    r = edges[2] / edges[1]
    nodes[0] = nodes[1] / r
    widths = ax.widths.copy()
    # effective width of cell 0 under the local power law P ~ v^(c-1): m0 = P(node0) * w_eff
    w_eff = widths.copy()
    w_eff[0] = edges[1] * (edges[1] / nodes[0]) ** (c - 1.0) / c
    # flux J = btil P - d P' with btil = b - d', b = (k/gamma)(V - v), d = D v / (2 gamma^2)
    e = edges[1:-1]  # faces between node i and i+1
    btil = (k / gam) * (V - e) - D / (2.0 * gam * gam)
    dif = D * e / (2.0 * gam * gam)
    h = np.diff(nodes)
    fwd, bwd = sg_coefficients(btil, dif, h)
    T = _Transitions(nv)
    i = np.arange(nv - 1)
    T.add(i, i + 1, fwd / w_eff[:-1])
    T.add(i + 1, i, bwd / w_eff[1:])
    G = T.matrix()
    # the velocity of each cell for means: the one the chain drifts the spring with.  Overdamped,
    # gamma v = u - F0 with u = k x - f moving at k (V - v); the chain moves the node coordinate
    # of cell i at drift_i = sum_j G_ji (node_j - node_i), so u = gamma v moves at k (V - v_i)
    # with v_i = V - (gamma/k) drift_i, and G m = 0 gives sum_i v_i m_i = V exactly (as the u
    # drift k (V - v_i) of the 2-D form does).  v_i = node_i + O(h^2) (V - node_i).
    drift = np.zeros(nv)
    drift[:-1] += fwd / w_eff[:-1] * h
    drift[1:] -= bwd / w_eff[1:] * h
    v_mean = V - (gam / k) * drift
    pin = int(np.argmin(np.abs(nodes - V)))
    return Discretisation(
        dimension=1, coords=("v",), axes={"v": ax}, shape=(nv,), stuck_mask=None, generator=G,
        n_moving=nv, n_stuck=0, v_mean=v_mean, pin=pin,
        boundary={"v_max": np.array([nv - 1])}, params=dict(p),
        info={"form": "CIR (v)", "c": c, "v_star": vstar, "nodes": nodes, "w_eff": w_eff},
    )


def _auto_bounds(p, cycle=None) -> dict[str, float]:
    """Automatic domain bounds of the 2-D (v, u) form (a = 0) from one deterministic slip
    (``cycle``, computed if not given) and the noise amplitude over it."""
    k, V, D, gam = p["k"], p["V"], p["D"], p["gamma"]
    cyc = _deterministic_cycle(p) if cycle is None else cycle
    span = max(cyc["x_max"] - cyc["x_min"], 1e-6)  # rad
    sig_f = math.sqrt(D * max(span, V * math.sqrt(p["I"] / k)))  # noise over one slip
    out = {"f_max": 0.0}
    lo = cyc["x_min"] - 0.15 * span - 8.0 * sig_f / k
    hi = cyc["x_max"] + 0.05 * span + 5.0 * sig_f / k
    hi += 0.02 * (hi - lo)
    out["u_range"] = (k * lo, k * hi)
    out["v_max"] = 1.4 * max(cyc["v_max"], V) + 4.0 * sig_f / gam
    if D == 0.0:  # deterministic: only the upwind scheme's numerical diffusion spreads the cycle
        out["v_max"] = 2.5 * max(cyc["v_max"], V)
        lo, hi = cyc["x_min"] - 0.5 * span, cyc["x_max"] + 0.3 * span
        out["u_range"] = (k * lo, k * hi)
    out["cycle"] = cyc
    return out


def mean_velocity_identity_defect(disc: Discretisation, m: np.ndarray) -> float:
    """The boundary term of the discrete identity ``V - <v> = leak . m`` (rad/s).

    For the stationary masses of the 2-D and 3-D generators ``V - <v>`` equals this term to
    round-off: it is the x (u) flux that the closed outer cells would have passed on.  0 in
    1-D: the chain's velocities are those its drift moves the spring with (:func:`_build_cir`)
    and both v ends are closed, so ``<v> = V`` holds with no boundary term.  NaN for a form
    without the identity.
    """
    if disc.dimension == 1:
        return 0.0
    if disc.leak is None:
        return float("nan")
    return float(disc.leak @ m)


# ---------------------------------------------------------------------------------------------
# the full model's automatic bounds (the (v, x, u) and Hermite forms)
# ---------------------------------------------------------------------------------------------


def _auto_bounds_fu(p, cycle=None) -> dict[str, float]:
    """Automatic bounds of the full model (a > 0) in f and u = k x - f: f within 6 stationary
    standard deviations, u from below the largest stress drop (of the deterministic slip
    ``cycle``, computed if not given) up to a little above the release line u = F0 (the name
    is that of the (v, f, u) form they were made for)."""
    k, D, a, gam, F0 = p["k"], p["D"], p["a"], p["gamma"], p["F0"]
    cyc = _deterministic_cycle(p) if cycle is None else cycle
    span = max(cyc["x_max"] - cyc["x_min"], 1e-6)  # rad slipped in one deterministic slip
    sig_f = sigma_f(D, a)
    # noise on u over one slip, plus the confinement drift a f dtheta at 3 sigma_f
    drop = k * span + 3.0 * a * sig_f * span
    # measured (couette-2006, V = 1e-3 .. 0.1): the u marginal has 1e-6 tails at F0 - 0.10 and
    # F0 + 0.09 N m (about 5.5 sigma_f); P(v) puts 4e-7 of its mass in the last two v cells
    # at V = 0.1 with 6 sigma_f / gamma (1e-5 with 5, which made the boundary check widen and
    # re-solve; a wider v range is also less accurate: stuck fraction +0.0015 at 1.3x v_max)
    u_range = (F0 - 1.5 * drop - 6.5 * sig_f, F0 + drop + 5.5 * sig_f)
    V, v0 = p["V"], p["v0"]
    slope = mean_friction_slope(V, gam, v0)  # dF/dv at V
    if not cyc["stops"] and slope > 0.0 and V > 8.0 * sig_f / slope:
        # steady sliding that the noise cannot stop (velocity fluctuations ~ sigma_f / F'(V)):
        # u = k x - f stays near the friction at V, and the deterministic transient from the
        # release point would set a u range 4x too wide (V = 1); the release line F0 stays
        # inside, with the stuck region below it
        u_star = float(mean_friction(p["V"], F0, gam, p["v0"]))
        u_range = (min(F0, u_star) - 6.5 * sig_f, max(F0, u_star) + 6.5 * sig_f)
    out = {
        "f_max": 6.0 * sig_f,
        "u_range": u_range,
        "v_max": 1.4 * max(cyc["v_max"], p["V"]) + 6.0 * sig_f / gam,
        "cycle": cyc,
    }
    return out


def _high_order_faces(idx, A, wv, c, hu, max_ratio: float = 1.5) -> dict[str, np.ndarray]:
    """Upwind-oriented face lists for the limited second-order transport correction.

    For each interior face with a far-upstream neighbour: cells ``uu, up, dn`` (flow from
    ``up`` to ``dn``), the first-order coefficient ``c1`` (flux ``c1 * m_up``) and the
    high-order one ``c2`` (flux ``c2 * (m_up + psi(r)/2 (m_dn - m_up))``), 1/s.
    v faces use the mapped (nearly geometric) grid in index space with the face width
    ``sqrt(w_up w_dn)``; faces whose neighbouring widths differ by more than 50 % stay first
    order.  The stuck transport, the sticking/release and the random-friction chain are not
    corrected.
    """
    uu, up, dn, c1, c2 = [], [], [], [], []
    nv = idx.shape[0]
    # v faces e_1 .. e_{nv-1}: face i+1/2 between cells i and i+1 (A has shape (nv-1, nf, nu))
    for sgn in (1, -1):
        for i in range(nv - 1):
            a_f = A[i]
            if sgn > 0:
                iu, iuu, idn = i, i - 1, i + 1
                mask = a_f > 0.0
            else:
                iu, iuu, idn = i + 1, i + 2, i
                mask = a_f < 0.0
            if iuu < 0 or iuu >= nv or not np.any(mask):
                continue
            wu, wd, wuu = wv[iu], wv[idn], wv[iuu]
            if max(wu, wd, wuu) > max_ratio * min(wu, wd, wuu):
                continue
            wf = math.sqrt(wu * wd)
            sp_ = np.abs(a_f[mask])
            uu.append(idx[iuu][mask]); up.append(idx[iu][mask]); dn.append(idx[idn][mask])
            c1.append(sp_ / wu); c2.append(sp_ / wf)
    # u faces j+1/2 between j and j+1, speed c (nv, nf, nu-1)
    nu = idx.shape[2]
    pos = c > 0.0
    neg = c < 0.0
    j = np.arange(nu - 1)[None, None, :] * np.ones(c.shape, np.int64)
    base = idx[:, :, :1] * np.ones(c.shape, np.int64)  # index of (v, f, 0)
    m1 = pos & (j >= 1)
    uu.append((base + j - 1)[m1]); up.append((base + j)[m1]); dn.append((base + j + 1)[m1])
    c1.append(c[m1] / hu); c2.append(c[m1] / hu)
    m2 = neg & (j + 2 <= nu - 1)
    uu.append((base + j + 2)[m2]); up.append((base + j + 1)[m2]); dn.append((base + j)[m2])
    c1.append(-c[m2] / hu); c2.append(-c[m2] / hu)
    cat = lambda xs, t: np.concatenate([np.ravel(x) for x in xs]).astype(t)  # noqa: E731
    return {"uu": cat(uu, np.int64), "up": cat(up, np.int64), "dn": cat(dn, np.int64),
            "c1": cat(c1, float), "c2": cat(c2, float)}


def limited_slope(du: np.ndarray, dd: np.ndarray) -> np.ndarray:
    """van Albada limited slope ``psi(r) dd`` with ``r = du/dd``, ``psi(r) = (r^2 + r)/(r^2 + 1)``
    for r > 0, else 0 (smooth, so the defect-correction iteration settles; second order where
    the solution is smooth).  Written as ``du dd (du + dd)/(du^2 + dd^2)`` so no ratio is
    formed: r overflows when dd underflows, and psi(inf) would be inf/inf."""
    du, dd = np.asarray(du, float), np.asarray(dd, float)
    same = du * dd > 0.0
    den = np.where(same, du * du + dd * dd, 1.0)
    return np.where(same, du * dd * (du + dd) / den, 0.0)


def high_order_defect(ho: dict[str, np.ndarray], m: np.ndarray) -> np.ndarray:
    """``(G2(m) - G1) m``: divergence of the limited second-order flux corrections (sums to
    zero: it only moves mass across faces)."""
    mu, md, muu = m[ho["up"]], m[ho["dn"]], m[ho["uu"]]
    dd = md - mu
    du = mu - muu
    corr = ho["c2"] * (mu + 0.5 * limited_slope(du, dd)) - ho["c1"] * mu
    n = m.size
    return (np.bincount(ho["dn"], weights=corr, minlength=n)
            - np.bincount(ho["up"], weights=corr, minlength=n))


def high_order_jacobian(ho: dict[str, np.ndarray], m: np.ndarray) -> sp.csr_matrix:
    """Exact Jacobian ``d C / d m`` of :func:`high_order_defect` at ``m`` (1/s, sparse).

    With ``s(du, dd)`` the limited slope, ``corr = c2 (m_u + s/2) - c1 m_u`` depends on the
    three masses of its stencil; each face adds ``(e_dn - e_up) grad(corr)``.  Lets an
    implicit time stepper's Newton iteration see the correction instead of treating it as a
    perturbation of the first-order generator (which made BDF crawl).
    """
    mu, md, muu = m[ho["up"]], m[ho["dn"]], m[ho["uu"]]
    dd = md - mu
    du = mu - muu
    same = du * dd > 0.0
    # the partial derivatives of s = du dd (du + dd)/(du^2 + dd^2) are homogeneous of degree
    # 0: evaluate them on (du, dd) scaled to O(1) so nothing underflows; zero where s = 0
    sc = np.where(same, np.maximum(np.abs(du), np.abs(dd)), 1.0)
    a, b = np.where(same, du / sc, 0.0), np.where(same, dd / sc, 0.0)
    q2 = np.where(same, (a * a + b * b) ** 2, 1.0)
    s_du = b * (b * b * (2.0 * a + b) - a * a * b) / q2
    s_dd = a * (a * a * (2.0 * b + a) - b * b * a) / q2
    c1, c2 = ho["c1"], ho["c2"]
    g_up = c2 * (1.0 + 0.5 * (s_du - s_dd)) - c1
    g_dn = 0.5 * c2 * s_dd
    g_uu = -0.5 * c2 * s_du
    cols = np.concatenate([ho["up"], ho["dn"], ho["uu"]])
    grads = np.concatenate([g_up, g_dn, g_uu])
    rows_dn = np.concatenate([ho["dn"]] * 3)
    rows_up = np.concatenate([ho["up"]] * 3)
    n = m.size
    return sp.csr_matrix((np.concatenate([grads, -grads]),
                          (np.concatenate([rows_dn, rows_up]), np.concatenate([cols, cols]))),
                         shape=(n, n))


def _release_path_u(p, v_faces: np.ndarray) -> np.ndarray:
    """u = k x - f on the deterministic path from release (v = 0, u = F0, frozen f) at the
    velocities ``v_faces`` of its accelerating branch; ``+inf`` beyond the branch."""
    from scipy.integrate import solve_ivp

    I, k, V, F0, g, v0 = p["I"], p["k"], p["V"], p["F0"], p["gamma"], p["v0"]

    def rhs(t, y):
        v, th = y
        return [(F0 + k * (V * t - th) - float(mean_friction(max(v, 0.0), F0, g, v0))) / I, v]

    def top(t, y):
        return rhs(t, y)[0]

    top.terminal = True
    top.direction = -1
    t0 = 1e-6 * math.sqrt(I / k)
    y0 = [0.5 * k * V / I * t0 * t0, k * V / (6.0 * I) * t0 ** 3]
    t_end = 50.0 * (I / g + math.sqrt(I / k)) + 10.0 * math.sqrt(2.0 * I * v_faces.max() / (k * V))
    sol = solve_ivp(rhs, (t0, t_end), y0, events=top, rtol=1e-10, atol=1e-16, dense_output=True,
                    method="LSODA")
    tt = np.geomspace(t0, sol.t[-1], 4000)
    v, th = sol.sol(tt)
    u = F0 + k * (V * tt - th)
    mono = np.concatenate([[True], np.diff(v) > 0])
    keep = np.cumprod(mono).astype(bool)
    v, u = v[keep], u[keep]
    out = np.full(v_faces.shape, np.inf)
    ok = v_faces <= v[-1]
    lo = v_faces < v[0]
    out[ok] = np.interp(np.log(v_faces[ok]), np.log(v), u)
    out[lo] = F0 + k * V * np.sqrt(2.0 * I * v_faces[lo] / (k * V))  # u - F0 = k V t, v = kV t^2/2I
    return out


# ---------------------------------------------------------------------------------------------
# 2-D in (v, u = k x - f) on a u grid graded towards the release line u = F0
# ---------------------------------------------------------------------------------------------

#: Smallest u cell (N m) on each side of the release line u = F0 in the graded 2-D form, and
#: the growth factor of the cell widths away from it.
U_FINE = 1e-7
U_GROWTH = 1.25


def graded_u_edges(u_lo: float, u_hi: float, F0: float, h: float, h_min: float,
                   growth: float, growth_below: float | None = None) -> np.ndarray:
    """u edges with F0 an edge: geometric widths ``h_min, h_min g, ...`` on both sides of F0
    up to the uniform spacing ``h``, then uniform ``h`` out to (at least) ``[u_lo, u_hi]``;
    ``growth_below`` (default ``growth``) is the growth on the stuck side u < F0."""
    if not (u_lo < F0 < u_hi) or h <= 0.0:
        raise ResolutionError(f"Fokker-Planck: u range ({u_lo}, {u_hi}) must contain F0 = {F0}")

    def widths(gr):
        w = []
        if 0.0 < h_min < h:
            s = h_min
            while s < h / gr:
                w.append(s)
                s *= gr
        return np.asarray(w, float)

    sides = []
    for span, gr in ((F0 - u_lo, growth_below or growth), (u_hi - F0, growth)):
        w = widths(gr)
        fine = w[np.cumsum(w) < 0.5 * span] if w.size else w
        rest = max(span - fine.sum(), 0.0)
        n_uni = max(2, int(math.ceil(rest / h - 1e-9)))
        sides.append(np.concatenate([[0.0], np.cumsum(np.concatenate([fine, np.full(n_uni, h)]))]))
    below, above = sides
    return np.concatenate([F0 - below[::-1], F0 + above[1:]])


def _fitted_sg_u(b: np.ndarray, d: np.ndarray, xi: np.ndarray):
    """Exponentially fitted (Scharfetter-Gummel) chain in u on a non-uniform grid.

    ``b`` (nv,), ``d`` (nv,) drift and diffusion per v row; ``xi`` (nu,) the u nodes.  Returns
    rates ``up`` (nv, nu-1) for j -> j+1 and ``dn`` (nv, nu-1) for j+1 -> j, 1/s.  The face flux
    is the SG flux ``(d/D_j)[B(-pe_j) P_j - B(pe_j) P_{j+1}]`` (D_j = xi_{j+1} - xi_j,
    pe_j = b D_j / d); the density of an interior cell is ``P_j = m_j / w_j`` with the fitted
    control width ``w_j = d [B(-pe_j) - B(pe_{j-1})] / b`` (between D_{j-1} and D_j: their mean
    for |pe| -> 0, the upwind spacing for |pe| -> inf), which makes the drift of the node
    coordinate exact, ``up_j D_j - dn_{j-1} D_{j-1} = b``: on a uniform grid ``w_j = h`` and this
    is the standard scheme.  The two end cells use ``w = D`` of their only face.
    """
    nv, nu = b.size, xi.size
    Dj = np.diff(xi)  # (nu-1,)
    bb = b[:, None] * np.ones((1, nu - 1))
    dd = d[:, None] * np.ones((1, nu - 1))
    fwd, bwd = sg_coefficients(bb, dd, Dj[None, :] * np.ones((nv, 1)))  # N m / s
    # fitted widths of the interior cells 1 .. nu-2 (faces j-1 = 0..nu-3, j = 1..nu-2)
    Dl, Dr = Dj[:-1][None, :], Dj[1:][None, :]
    bI = bb[:, 1:]
    dI = dd[:, 1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        direct = (fwd[:, 1:] * Dr - bwd[:, :-1] * Dl) / bI
        pr = bI * Dr / dI
        pl = bI * Dl / dI
    small = (dI > 0.0) & (np.abs(pr) < 1e-3) & (np.abs(pl) < 1e-3)
    pr, pl = np.where(small, pr, 0.0), np.where(small, pl, 0.0)
    s = pr + pl
    # divided difference of B on [pl, pr] to O(pe^5): B(z) = 1 - z/2 + z^2/12 - z^4/720 + ...
    series = Dr - (Dr - Dl) * (0.5 - s / 12.0 + s * (pr * pr + pl * pl) / 720.0)
    wfit = np.where(small, series, direct)
    zero = (bI == 0.0)
    wfit = np.where(zero & (dI > 0.0), 0.5 * (Dl + Dr), wfit)
    wfit = np.where(zero & (dI <= 0.0), Dr, wfit)  # no transport: any width
    wfit = np.where((dI <= 0.0) & (bI > 0.0), Dr, wfit)
    wfit = np.where((dI <= 0.0) & (bI < 0.0), Dl, wfit)
    if not np.all(np.isfinite(wfit)) or np.any(wfit <= 0.0):
        raise AssertionError("non-positive fitted u width")  # a bug, not input
    wcell = np.empty((nv, nu))
    wcell[:, 1:-1] = wfit
    wcell[:, 0] = Dj[0]
    wcell[:, -1] = Dj[-1]
    return fwd / wcell[:, :-1], bwd / wcell[:, 1:], wcell


def _graded_u_axis(g: dict, auto: dict, F0: float, nu: int, default_growth: float = U_GROWTH,
                   default_below: float | None = None):
    """The u axis graded towards the release line F0 (a cell edge) of the 2-D and (v, x, u)
    forms: ``nu`` cells at the uniform spacing h = (u_hi - u_lo)/nu, widths shrinking by
    ``u_growth`` towards F0 down to ``u_fine`` (N m); on the stuck side u < F0 by
    ``u_growth_below`` (default ``default_below``, else ``u_growth``).  ``fp.refine`` = s takes
    both growths to their s-th root.  Returns (axis, u_lo, u_hi, h, u_fine, u_growth)."""
    ur = g.get("u_range") or auto["u_range"]
    u_lo, u_hi = float(ur[0]), float(ur[1])
    h = (u_hi - u_lo) / nu
    h_min = float(g.get("u_fine", U_FINE))
    growth = float(g.get("u_growth") or default_growth)
    below = float(g.get("u_growth_below") or default_below or growth)
    for key, val in (("u_growth", growth), ("u_growth_below", below)):
        if not val > 1.0:
            raise ResolutionError(f"Fokker-Planck: {key} = {val} must exceed 1")
    root = 1.0 / float(g.get("_refine", 1.0))  # refinement: as many more graded cells
    growth, below = growth ** root, below ** root
    uax = Axis("u", graded_u_edges(u_lo, u_hi, F0, h, h_min, growth, below), "N m")
    return uax, u_lo, u_hi, h, h_min, growth


def _build_vu(p, nv, nu, g, v_min_obs, cycle=None) -> Discretisation:
    """2-D generator in (v, u = k x - f), a = 0, on a u grid graded towards u = F0.

    * u edges: F0 is an edge; geometric widths from ``grid["u_fine"]`` (default
      :data:`U_FINE`) growing by ``grid["u_growth"]`` up to the uniform spacing
      ``h = (u_hi - u_lo) / nu``, so that the release ridge ``u - F0 ~ sqrt(2 I k V v)`` is
      resolved down to small v.  The u nodes ``xi`` are the cell centres.
    * v: upwind at ``(xi_j - F(v))/I``, plus (``order``, default 2) a limited second-order
      correction solved by defect correction; v = 0 face: sticking below F0 into q.
    * u: fitted Scharfetter-Gummel chain (drift ``k (V - v)``, diffusion ``D v / 2``), see
      :func:`_fitted_sg_u`; exact node drift, so ``sum v m = V`` holds up to the closed u ends.
    * q: upwind chain at ``k V`` on the nodes (rate ``k V / (xi_{j+1} - xi_j)``), released from
      the last cell below F0 into the first v cell just above F0.
    """
    I, k, V, F0, gam, v0, D = (p[s] for s in ("I", "k", "V", "F0", "gamma", "v0", "D"))
    if nv < 8 or nu < 8:
        raise ResolutionError(
            f"Fokker-Planck grid nv={nv}, nx={nu} too coarse: need nv >= 8, nx >= 8")
    auto = _auto_bounds(p, cycle)
    v_hi = float(g.get("v_max") or auto["v_max"])
    v_lo = float(g.get("v_lo") or min(1e-8, v_min_obs * 1e-2))
    vax = Axis("v", mapped_v_edges(nv, v_lo, v_hi), "rad/s")
    vc, wv = vax.centers, vax.widths
    uax, u_lo, u_hi, h, h_min, growth = _graded_u_axis(
        g, auto, F0, nu, g.get("_u_growth_default", U_GROWTH), g.get("_u_growth_below_default"))
    nu = uax.n
    xi = uax.centers
    n_below = int(np.searchsorted(uax.edges, F0))  # F0 = edges[n_below]
    n_mov = nv * nu
    idx = np.arange(n_mov).reshape(nv, nu)
    stuck = np.zeros(nu, bool)
    stuck[:n_below] = True
    n_st = n_below
    qidx = np.full(nu, -1, np.int64)
    qidx[:n_below] = n_mov + np.arange(n_st)
    T = _Transitions(n_mov + n_st)
    # --- v transport (upwind) on interior v faces
    Fb = mean_friction(vax.edges[1:-1], F0, gam, v0)
    A = (xi[None, :] - Fb[:, None]) / I  # (nv-1, nu)
    T.add(idx[:-1], idx[1:], np.maximum(A, 0.0) / wv[:-1, None])
    T.add(idx[1:], idx[:-1], np.maximum(-A, 0.0) / wv[1:, None])
    # --- sticking through v = 0 below F0
    T.add(idx[0, :n_below], qidx[:n_below], (F0 - xi[:n_below]) / I / wv[0])
    # --- u: fitted SG chain
    bu = k * (V - vc)
    up, dn, wcell = _fitted_sg_u(bu, D * vc / 2.0, xi)
    T.add(idx[:, :-1], idx[:, 1:], up)
    T.add(idx[:, 1:], idx[:, :-1], dn)
    # --- stuck transport on the nodes and release into the first v cell above F0
    Dj = np.diff(xi)
    T.add(qidx[: n_below - 1], qidx[1:n_below], k * V / Dj[: n_below - 1])
    T.add(qidx[n_below - 1], idx[0, n_below], k * V / Dj[n_below - 1])
    G = T.matrix()
    # limited second-order v transport (defect correction) in the mapped v coordinate; the
    # u drift stays exact, so the identity below is kept.  The default: against dt/16 Monte
    # Carlo references it cuts the stuck fraction error from +0.0022 .. +0.0074 to
    # -0.0007 .. +0.0001 and the largest P(v) error over the 99 % range from 4.6-10.3 % to
    # 2.4-7.4 % in the five couette cases (compare.PDF_GRID_TOL_2D).  It had been opt-in on a
    # comparison with the automatic-dt Monte Carlo, whose own P(v) there is 8-10 % low.
    ho = None
    if int(g.get("order", 2)) >= 2:
        ho = _high_order_faces(idx[:, None, :], A[:, None, :], wv, np.zeros((nv, 1, nu - 1)),
                               1.0, max_ratio=math.inf)
    # boundary leakage: (b - drift of xi)/k in the two end columns, exactly V - <v> = leak . m
    leak = np.zeros(n_mov + n_st)
    leak[idx[:, 0]] = (bu - up[:, 0] * Dj[0]) / k
    leak[idx[:, -1]] = (bu + dn[:, -1] * Dj[-1]) / k
    pin = int(qidx[n_below - 1])
    bnd = {
        "v_max": idx[-2:].ravel(),
        "u_min": np.concatenate([idx[:, :2].ravel(), qidx[:2]]),
        "u_max": idx[:, -2:].ravel(),
    }
    info = {
        "form": "inertial, a = 0 (v, u = k x - f), u graded at F0",
        "auto_bounds": {kk: vv for kk, vv in auto.items() if kk != "cycle"},
        "cycle": auto["cycle"], "h_u": h, "u_fine": h_min, "u_growth": growth,
        "u_growth_below": float(uax.widths[n_below - 2] / uax.widths[n_below - 1]),
        "n_below": n_below, "trapped_stuck_rows": 0, "u_fitted_width": wcell,
        "order": 2 if ho is not None else 1,
    }
    if ho is not None:
        info["high_order"] = ho
    return Discretisation(
        dimension=2, coords=("v", "u"), axes={"v": vax, "u": uax}, shape=(nv, nu),
        stuck_mask=stuck, generator=G, n_moving=n_mov, n_stuck=n_st, v_mean=vc.copy(),
        pin=pin, boundary=bnd, params=dict(p), info=info, leak=leak,
    )


# ---------------------------------------------------------------------------------------------
# 3-D in (v, x, u = k x - f) on a u grid graded towards the release line u = F0
# ---------------------------------------------------------------------------------------------

#: Automatic 3-D (v, x, u) grid: (nv, nx, nu), nu the cells of the uniform u spacing over the
#: u range (the graded cells at F0 come on top).
DEFAULT_XU = (48, 64, 24)
#: The automatic nx of the (v, x, u) form is DEFAULT_XU[1] or more, so that the x cells resolve
#: f's per-slip law N(0, D/2a) along the band: k h_x <= sigma_f / X_CELLS_PER_SIGMA_F.  2.2 is
#: the resolution of the couette-2006 cases at nx = 64 (2.2-2.6), where the errors of the
#: README's table were measured; the band holds ~26 x cells per u row whatever sigma_f, so the
#: active unknowns stay ~1e5 while nx grows (a = 1e3: nx = 355).
X_CELLS_PER_SIGMA_F = 2.2
#: Active unknowns of the (v, x, u) form up to which the automatic method is the direct solve
#: (SuperLU, nested dissection); above it, GMRES with an incomplete LU.  Break-even measured on
#: couette-2006: 4.1e4 / 6.0e4 unknowns 2.1 / 6.9 s both ways; 1.07e5 11-14 s direct, 6.4 s
#: iterative; 9.7e5 ~2 min iterative (direct: ~15 min and ~15 GB, extrapolated).
XU_DIRECT_LIMIT = 60_000
#: Upper bound of the automatic nx (the full (x, u) grid is built before the band is cut out).
NX_AUTO_MAX = 2000
#: Default growth factor of the graded u cells of the (v, x, u) form.
U_GROWTH_XU = 1.5


def _fitted_widths(b: np.ndarray, d: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Fitted control widths ``w_j = d [B(-b D_j/d) - B(b D_{j-1}/d)] / b`` of the u nodes.

    ``b`` (..., nu) the node drift, ``d`` broadcastable to it (diffusion), ``xi`` (nu,) the
    nodes.  The width of the 2-D form (:func:`_fitted_sg_u`) with the drift of each node:
    between the two neighbouring spacings, their mean for |pe| -> 0, the upwind one for
    |pe| -> inf, always positive.  The end nodes get the spacing of their only face.
    """
    Dj = np.diff(xi)
    Dl, Dr = Dj[:-1], Dj[1:]
    bI = b[..., 1:-1]
    dI = np.broadcast_to(d, b.shape)[..., 1:-1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        pr = np.where(dI > 0.0, bI * Dr / np.where(dI > 0.0, dI, 1.0), np.inf * np.sign(bI))
        pl = np.where(dI > 0.0, bI * Dl / np.where(dI > 0.0, dI, 1.0), np.inf * np.sign(bI))
        small = (np.abs(pr) < 1e-3) & (np.abs(pl) < 1e-3)
        prs, pls = np.where(small, pr, 0.0), np.where(small, pl, 0.0)
        s = prs + pls
        series = Dr - (Dr - Dl) * (0.5 - s / 12.0 + s * (prs * prs + pls * pls) / 720.0)
        bsafe = np.where(small | (bI == 0.0), 1.0, bI)
        prf = np.where(np.isfinite(pr), pr, 0.0)
        plf = np.where(np.isfinite(pl), pl, 0.0)
        direct = dI * (bernoulli(-prf) - bernoulli(plf)) / bsafe
    w = np.where(small, series, direct)
    w = np.where(~np.isfinite(pr) & (bI > 0.0), Dr, w)
    w = np.where(~np.isfinite(pr) & (bI < 0.0), Dl, w)
    w = np.where(bI == 0.0, 0.5 * (Dl + Dr), w)
    if not np.all(np.isfinite(w)) or np.any(w <= 0.0):
        raise AssertionError("non-positive fitted u width")  # a bug, not input
    out = np.empty(b.shape)
    out[..., 1:-1] = w
    out[..., 0] = Dj[0]
    out[..., -1] = Dj[-1]
    return out


def _build_xu(p, nv, nx, nu, g, v_min_obs) -> Discretisation:
    """3-D generator in (v, x, u = k x - f), a > 0, u graded towards u = F0.

    In these coordinates the random friction changes u at fixed x (``du = -df``), so the noise
    acts along u only and the graded-u machinery of the 2-D form carries over:

    * u edges: :func:`graded_u_edges` (F0 an edge; finest ``grid["u_fine"]``, growth
      ``grid["u_growth"]``, uniform spacing ``(u_hi - u_lo) / nu``); x edges uniform, ``nx``
      cells over ``[(u_lo - f_max)/k, (u_hi + f_max)/k]`` (``grid["x_range"]`` overrides);
      ``nx = 0``: automatic, at least :data:`X_CELLS_PER_SIGMA_F` cells per sigma_f along f.
    * the band ``|f| = |k x - u| <= f_max``: cells whose centre lies outside are *masked*: no
      transition leads into them (reflecting band edge) and each sends its (zero) mass on
      towards the band in x, so they are transient and hold no stationary mass.
    * v: upwind at ``(u - F(v))/I``; v = 0 face: sticking where ``u < F0`` into q(x, u).
    * x: upwind at ``V - v`` on the uniform x grid, plus (``order_x``, default) a limited
      second-order correction solved by defect correction.
    * u: Scharfetter-Gummel chain with face drift ``k (V - v) + a f v`` (f = k x - u at the
      face) and diffusion ``D v / 2``, rates divided by the fitted node widths
      (:func:`_fitted_widths`) so the u drift of a node is ``k (V - v) + a f v`` up to the
      variation of ``a f v`` over the cell.
    * q(x, u), u < F0: while stuck f is frozen and (x, u) move along (V, k V); split into an
      upwind x chain (rate ``V / h_x``) and a node chain in u (rate ``k V / (xi_{j+1} -
      xi_j)``), each with the exact mean speed; release from the last u cell below F0 into the
      first v cell of the cell just above F0 at the same x.

    With first-order x fluxes (``order_x = False``) the x drift of every cell is exactly
    ``V - v`` (moving) or ``V`` (stuck) except at the x ends and the band edges, so
    ``V - <v> = leak . m`` with ``leak`` the drift deficit there.
    """
    I, k, V, F0, gam, v0, D, a = (p[s] for s in ("I", "k", "V", "F0", "gamma", "v0", "D", "a"))
    if nv < 8 or nu < 8 or 0 < nx < 8:
        raise ResolutionError(
            f"Fokker-Planck grid nv={nv}, nx={nx}, nu={nu} too coarse: need nv, nx, nu >= 8")
    if D <= 0.0:
        raise ResolutionError("Fokker-Planck: the (v, x, u) form needs D > 0")
    auto = _auto_bounds_fu(p)
    v_hi = float(g.get("v_max") or auto["v_max"])
    v_lo = float(g.get("v_lo") or min(1e-8, v_min_obs * 1e-2))
    vax = Axis("v", mapped_v_edges(nv, v_lo, v_hi, float(g.get("linear_share", 0.25))),
               "rad/s")
    vc, wv = vax.centers, vax.widths
    fm = float(g.get("f_max") or auto["f_max"])
    uax, u_lo, u_hi, h, h_min, growth = _graded_u_axis(g, auto, F0, nu, U_GROWTH_XU)
    nu = uax.n
    xi = uax.centers
    n_below = int(np.searchsorted(uax.edges, F0))  # F0 = edges[n_below]
    xr = g.get("x_range") or ((uax.edges[0] - fm) / k, (uax.edges[-1] + fm) / k)
    span = float(xr[1]) - float(xr[0])
    span0 = (u_hi - u_lo + 2.0 * float(auto["f_max"])) / k  # x range at the automatic f band
    widened = bool(g.get("_auto_f") or g.get("_auto_x"))
    ranged = widened or g.get("x_range") is not None  # not the automatic range

    def keep_spacing(n):  # the x spacing of n cells over span0, over the actual range
        return max(n, int(math.ceil(n * span / span0 - 1e-9))) if ranged else n

    if nx <= 0:
        # automatic: the spacing of DEFAULT_XU[1] cells over span0 (whatever the range:
        # widened or given), or finer where that would not resolve f's law along the band
        # (X_CELLS_PER_SIGMA_F)
        s = float(g.get("_refine", 1.0))
        resolve = int(math.ceil(s * X_CELLS_PER_SIGMA_F * k * span / sigma_f(D, a)))
        nx = min(NX_AUTO_MAX, max(keep_spacing(int(round(DEFAULT_XU[1] * s))), resolve))
    elif widened:  # a given nx is the count over the automatic range; widening keeps spacing
        nx = keep_spacing(nx)
    xax = Axis("x", np.linspace(float(xr[0]), float(xr[1]), nx + 1), "rad")
    xc = xax.centers
    hx = xax.widths[0]
    fc = k * xc[:, None] - xi[None, :]  # f at the (x, u) cell centres, (nx, nu)
    band = np.abs(fc) <= fm
    n_mov = nv * nx * nu
    idx = np.arange(n_mov).reshape(nv, nx, nu)
    stuck = band.copy()
    stuck[:, n_below:] = False  # where the stuck density can be (x, u cells)
    # stuck unknowns on their own (f, u) grid: f is frozen while stuck, so q moves along u only
    q_ratio = float(g.get("q_ratio") or 2.0)
    nq = max(4, int(math.ceil(2.0 * fm / (k * hx / q_ratio))))
    fq = np.linspace(-fm, fm, nq + 1)  # stuck f nodes
    hq = fq[1] - fq[0]
    nq = fq.size
    n_st = nq * n_below
    qidx = n_mov + np.arange(n_st).reshape(nq, n_below)
    T = _Transitions(n_mov + n_st)
    inb = band[None, :, :]

    def add(src, dst, rate, ok):
        ok = np.broadcast_to(ok, np.shape(rate))
        T.add(np.broadcast_to(src, ok.shape)[ok], np.broadcast_to(dst, ok.shape)[ok],
              np.asarray(rate)[ok])

    # --- v transport (upwind), independent of x
    Fb = mean_friction(vax.edges[1:-1], F0, gam, v0)
    A = ((xi[None, :] - Fb[:, None]) / I)[:, None, :] * np.ones((1, nx, 1))  # (nv-1, nx, nu)
    okv = np.broadcast_to(inb, A.shape)
    add(idx[:-1], idx[1:], np.maximum(A, 0.0) / wv[:-1, None, None], okv)
    add(idx[1:], idx[:-1], np.maximum(-A, 0.0) / wv[1:, None, None], okv)
    # --- sticking through v = 0 where u < F0, into the two stuck f nodes around f (mean kept)
    r0 = np.broadcast_to(((F0 - xi) / I / wv[0])[None, :], (nx, nu))
    ii, jj = np.nonzero(stuck)
    tpos = np.clip((fc[ii, jj] - fq[0]) / hq, 0.0, nq - 1.0)
    lo = np.minimum(np.floor(tpos).astype(np.int64), nq - 2)
    wt = tpos - lo
    T.add(idx[0][ii, jj], qidx[lo, jj], r0[ii, jj] * (1.0 - wt))
    T.add(idx[0][ii, jj], qidx[lo + 1, jj], r0[ii, jj] * wt)
    # --- x transport (upwind) at V - v
    cx = (V - vc)[:, None, None] * np.ones((1, nx - 1, nu))
    okx = np.broadcast_to(band[None, :-1, :] & band[None, 1:, :], cx.shape)
    add(idx[:, :-1], idx[:, 1:], np.maximum(cx, 0.0) / hx, okx)
    add(idx[:, 1:], idx[:, :-1], np.maximum(-cx, 0.0) / hx, okx)
    # --- u: SG chain with face drift k (V - v) + a f v, fitted node widths
    Dj = np.diff(xi)
    ue = uax.edges[1:-1]
    d3 = (D * vc / 2.0)[:, None, None]
    bface = (k * (V - vc))[:, None, None] + a * (k * xc[None, :, None] - ue[None, None, :]) \
        * vc[:, None, None]  # (nv, nx, nu-1)
    bnode = (k * (V - vc))[:, None, None] + a * fc[None, :, :] * vc[:, None, None]
    wcell = _fitted_widths(bnode, d3, xi)
    fwd, bwd = sg_coefficients(bface, np.broadcast_to(d3, bface.shape),
                               np.broadcast_to(Dj, bface.shape))
    oku = np.broadcast_to(band[None, :, :-1] & band[None, :, 1:], bface.shape)
    add(idx[:, :, :-1], idx[:, :, 1:], fwd / wcell[:, :, :-1], oku)
    add(idx[:, :, 1:], idx[:, :, :-1], bwd / wcell[:, :, 1:], oku)
    # --- masked (out-of-band) cells: transient, sent towards the band in x
    out_hi = (~band) & (fc > 0.0)  # f too large: x too large -> move to x - 1
    out_lo = (~band) & (fc < 0.0)
    rmask = V / hx
    sel = out_hi[None, 1:, :] * np.ones((nv, 1, 1), bool)
    T.add(idx[:, 1:][sel], idx[:, :-1][sel], np.full(int(sel.sum()), rmask))
    sel = out_lo[None, :-1, :] * np.ones((nv, 1, 1), bool)
    T.add(idx[:, :-1][sel], idx[:, 1:][sel], np.full(int(sel.sum()), rmask))
    # --- stuck: along u at k V on the nodes (f frozen); release at u = F0 into the first v
    # cell just above F0 at x = (f + xi_{n_below}) / k, split between the two x cells around it
    ru = np.broadcast_to(k * V / Dj[: n_below - 1], (nq, n_below - 1))
    T.add(qidx[:, :-1], qidx[:, 1:], ru)
    xs = (fq + xi[n_below]) / k
    tx = np.clip((xs - xc[0]) / hx, 0.0, nx - 1.0)
    il = np.minimum(np.floor(tx).astype(np.int64), nx - 2)
    wx = tx - il
    okl, okr = band[il, n_below], band[il + 1, n_below]
    wx = np.where(okl & ~okr, 0.0, np.where(okr & ~okl, 1.0, wx))
    if np.any(~okl & ~okr):
        raise ResolutionError("Fokker-Planck: (v, x, u) release outside the f band")
    rr = k * V / Dj[n_below - 1]
    T.add(qidx[:, -1], idx[0][il, n_below], rr * (1.0 - wx))
    T.add(qidx[:, -1], idx[0][il + 1, n_below], rr * wx)
    G = T.matrix()
    # limited second-order v transport (defect correction), in-band faces only; in the
    # mapped coordinate of the v grid (reconstruction of the cell masses in index space), so
    # on every face.  Also in x (order_x, default): it cuts f's smearing (the leading error)
    # 4x on the default grid at the cost of the exact x drift (<v>/V - 1 ~ 1e-3 instead of 0)
    ho = None
    order_x = bool(g.get("order_x", True))
    if int(g.get("order", 2)) >= 2:
        ho = _high_order_faces(idx, np.where(okv, A, 0.0), wv,
                               np.zeros((nv, nx, nu - 1)), 1.0, max_ratio=math.inf)
    if ho is not None and order_x:
        # x faces (uniform h_x, speed V - v), all three cells of the stencil in the band
        hx_uu, hx_up, hx_dn, hx_c = [], [], [], []
        for i in range(nx - 1):
            for sgn, iu, iuu, idn in ((1, i, i - 1, i + 1), (-1, i + 1, i + 2, i)):
                if iuu < 0 or iuu >= nx:
                    continue
                vsel = (sgn * (V - vc)) > 0.0
                usel = band[iu] & band[iuu] & band[idn]
                sel = vsel[:, None] & usel[None, :]
                if not np.any(sel):
                    continue
                hx_uu.append(idx[:, iuu][sel]); hx_up.append(idx[:, iu][sel])
                hx_dn.append(idx[:, idn][sel])
                hx_c.append((np.abs(V - vc)[:, None] * np.ones((1, nu)))[sel] / hx)
        if hx_c:
            cc = np.concatenate(hx_c)
            ho = {"uu": np.concatenate([ho["uu"], *hx_uu]),
                  "up": np.concatenate([ho["up"], *hx_up]),
                  "dn": np.concatenate([ho["dn"], *hx_dn]),
                  "c1": np.concatenate([ho["c1"], cc]), "c2": np.concatenate([ho["c2"], cc])}
    # masked cells without a neighbour towards the band (user x range): send them to the pin
    pin = int(qidx[nq // 2, n_below - 1])
    dead = np.nonzero(G.diagonal()[:n_mov] == 0.0)[0]
    if dead.size:
        if np.any(np.broadcast_to(inb, (nv, nx, nu)).ravel()[dead]):
            raise AssertionError("in-band cell without transitions")  # a bug, not input
        T.add(dead, np.full(dead.size, pin), np.full(dead.size, rmask))
        G = T.matrix()
    # a stuck cell with no way out would trap mass
    out_rate = -G.diagonal()[n_mov:]
    if np.any(out_rate <= 0.0):
        raise ResolutionError("Fokker-Planck: (v, x, u) grid has trapped stuck cells; widen "
                              "x_range / f_max")
    # leak: intended x drift minus the generator's x drift (nonzero only at x ends, band edges)
    xq = (fq[:, None] + xi[None, :n_below]) / k  # x of the stuck nodes
    xnode = np.concatenate([np.broadcast_to(xc[None, :, None], (nv, nx, nu)).ravel(),
                            xq.ravel()])
    Gc = G.tocoo()
    off = Gc.row != Gc.col
    drift = np.bincount(Gc.col[off], minlength=n_mov + n_st,
                        weights=Gc.data[off] * (xnode[Gc.row[off]] - xnode[Gc.col[off]]))
    want = np.concatenate([np.broadcast_to((V - vc)[:, None, None], (nv, nx, nu)).ravel(),
                           np.full(n_st, V)])
    leak = want - drift
    leak[:n_mov][~np.broadcast_to(inb, (nv, nx, nu)).ravel()] = 0.0  # transient: no mass
    hb = 2.0 * max(k * hx, h)
    fb = np.broadcast_to(band & (fc > fm - hb), (nv, nx, nu))
    fa = np.broadcast_to(band & (fc < -fm + hb), (nv, nx, nu))
    bnd = {
        "v_max": idx[-2:].ravel(),
        "x_min": idx[:, :2].ravel(),
        "x_max": idx[:, -2:].ravel(),
        "u_min": np.concatenate([idx[:, :, :2].ravel(), qidx[:, :2].ravel()]),
        "u_max": idx[:, :, -2:].ravel(),
        "f_min": np.concatenate([idx[fa], qidx[fq < -fm + hb].ravel()]),
        "f_max": np.concatenate([idx[fb], qidx[fq > fm - hb].ravel()]),
    }
    # stuck (f, u) nodes -> (x, u) cells for the reported stuck density (linear in x)
    tq = np.clip((xq - xc[0]) / hx, 0.0, nx - 1.0)
    lq = np.minimum(np.floor(tq).astype(np.int64), nx - 2)
    wq = tq - lq
    jq = np.broadcast_to(np.arange(n_below)[None, :], xq.shape)
    col = np.arange(n_st).reshape(nq, n_below)
    smap = sp.csr_matrix((np.concatenate([(1.0 - wq).ravel(), wq.ravel()]),
                          (np.concatenate([(lq * nu + jq).ravel(), ((lq + 1) * nu + jq).ravel()]),
                           np.concatenate([col.ravel(), col.ravel()]))), shape=(nx * nu, n_st))
    region = np.zeros((nx, nu), bool)
    region[:, :n_below] = True
    info = {
        "form": "inertial (v, x, u = k x - f), u graded at F0",
        "auto_bounds": {kk: vv for kk, vv in auto.items() if kk != "cycle"},
        "cycle": auto["cycle"], "h_u": h, "h_x": hx, "u_fine": h_min, "u_growth": growth,
        "n_below": n_below, "f_max": fm, "stuck_f": fq, "band": band, "band_cells": int(band.sum()),
        "trapped_stuck_rows": 0, "direct_limit": XU_DIRECT_LIMIT, "order": 2 if ho is not None else 1,
        "order_x": 2 if (ho is not None and order_x) else 1,
    }
    if ho is not None:
        info["high_order"] = ho
    return Discretisation(
        dimension=3, coords=("v", "x", "u"), axes={"v": vax, "x": xax, "u": uax},
        shape=(nv, nx, nu), stuck_mask=region, generator=G, n_moving=n_mov, n_stuck=n_st,
        v_mean=vc.copy(), pin=pin, boundary=bnd, params=dict(p), info=info, leak=leak,
        stuck_map=smap, active=np.concatenate([
            np.flatnonzero(np.broadcast_to(inb, (nv, nx, nu)).ravel()),
            np.arange(n_mov, n_mov + n_st)]),
    )

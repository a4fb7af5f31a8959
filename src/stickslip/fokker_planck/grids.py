"""Finite-volume axes of the Fokker-Planck forms: the v grid and the u grid graded at release.

An :class:`Axis` holds ascending cell edges.  :func:`mapped_v_edges` gives the velocity cells
(geometric from the first cell up, uniform near ``v_max``); :func:`graded_u_edges` the cells of
u = k x - f, with the release line u = F0 an edge and widths growing geometrically away from it
up to a uniform spacing, so the post-release ridge ``u - F0 ~ sqrt(2 I k V v)`` is resolved at
small v; :func:`_graded_u_axis` reads that axis from the grid keys of the 2-D, (v, x, u) and
Hermite forms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ResolutionError

__all__ = ["Axis", "U_FINE", "U_GROWTH", "graded_u_edges", "mapped_v_edges"]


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


#: Smallest u cell (N m) on each side of the release line u = F0 in the graded 2-D form, and
#: the growth factor of the cell widths away from it.
U_FINE = 1e-7
U_GROWTH = 1.25


def graded_u_edges(
    u_lo: float,
    u_hi: float,
    F0: float,
    h: float,
    h_min: float,
    growth: float,
    growth_below: float | None = None,
) -> np.ndarray:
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


def _graded_u_axis(
    g: GridSpec,
    auto: dict,
    F0: float,
    nu: int,
    default_growth: float = U_GROWTH,
    default_below: float | None = None,
):
    """The u axis graded towards the release line F0 (a cell edge) of the 2-D and (v, x, u)
    forms: ``nu`` cells at the uniform spacing h = (u_hi - u_lo)/nu, widths shrinking by
    ``u_growth`` towards F0 down to ``u_fine`` (N m); on the stuck side u < F0 by
    ``u_growth_below`` (default ``default_below``, else ``u_growth``).  ``fp.refine`` = s takes
    both growths to their s-th root.  Returns (axis, u_lo, u_hi, h, u_fine, u_growth)."""
    ur = g.u_range or auto["u_range"]
    u_lo, u_hi = float(ur[0]), float(ur[1])
    h = (u_hi - u_lo) / nu
    h_min = float(g.u_fine)
    growth = float(g.u_growth or default_growth)
    below = float(g.u_growth_below or default_below or growth)
    for key, val in (("u_growth", growth), ("u_growth_below", below)):
        if not val > 1.0:
            raise ResolutionError(f"Fokker-Planck: {key} = {val} must exceed 1")
    root = 1.0 / g.refine  # refinement: as many more graded cells
    growth, below = growth**root, below**root
    uax = Axis("u", graded_u_edges(u_lo, u_hi, F0, h, h_min, growth, below), "N m")
    return uax, u_lo, u_hi, h, h_min, growth


#: The keys of a grid mapping (``discretise(..., grid=...)``, ``solve_stationary(...,
#: grid=...)``) and the kind of value each takes.
GRID_KEYS = {
    "nv": "count",
    "nx": "count",
    "nu": "count",
    "nf": "count",
    "modes": "count",
    "order": "count",
    "order_x": "flag",
    "refine": "float",
    "v_max": "float",
    "v_lo": "float",
    "f_max": "float",
    "u_fine": "float",
    "u_growth": "float",
    "u_growth_below": "float",
    "linear_share": "float",
    "q_ratio": "float",
    "u_range": "range",
    "x_range": "range",
    "coupling": "name",
    "coords": "name",
}
#: The bounds the boundary check of the stationary solve may widen (``GridSpec.widened``).
WIDENABLE = ("v_max", "f_max", "x_range", "u_range")


@dataclass(frozen=True)
class GridSpec:
    """The grid of one discretisation: the scene's ``fp`` cell counts with the overrides of a
    grid mapping, resolved once by :func:`~.discretisation.grid_spec`.

    ``None`` (a bound, a growth) or 0 (a cell count) means automatic: the form's own default.

    Attributes
    ----------
    form : int or str
        The form's key in :data:`~.forms.FORMS`: 1, 2, ``"xu"`` or ``"hermite"``.
    dimension : int
        The scene's dimension (1, 2 or 3, :func:`~.discretisation.choose_dimension`).
    refine : float
        Refinement factor (fp.refine, grid ``refine``): cell counts times it, the growths of
        the graded u cells to its root.
    nv : int
        v cells before refinement (0 = automatic).
    nu : int
        u cells: the cells of the uniform u spacing over the u range, the graded cells at the
        release line u = F0 on top (0 = automatic; 2-D, Hermite and (v, x, u) forms).
    nx : int
        x cells of the (v, x, u) form (0 = automatic).
    nf : int
        Cells in f (no form reads it; a non-zero value is refused).
    modes : int or None
        Highest Hermite mode in f (None = automatic).
    order : int
        1: first-order upwind v (and x) fluxes; 2: with limited second-order corrections.
    order_x : bool
        The (v, x, u) form's limited second-order x flux (fp.x_order = 2; False: first order).
    v_max : float or None
        Upper end of the v axis, rad/s.
    v_lo : float or None
        Upper edge of the first v cell, rad/s.
    f_max : float or None
        Half-width of the (v, x, u) form's f band, N m.
    u_range : tuple of float or None
        (u_lo, u_hi) of the u axis, N m.
    x_range : tuple of float or None
        (x_lo, x_hi) of the (v, x, u) form's x axis, rad.
    u_fine : float
        Smallest u cell at the release line, N m (0: no graded cells, (v, x, u) form only).
    u_growth, u_growth_below : float or None
        Growth factors (> 1) of the graded u cells on the release side u > F0 and on the
        stuck side u < F0 (None: the form's default; below: ``u_growth``'s).
    linear_share : float or None
        Share of the (v, x, u) form's v cells spaced uniformly near v_max (None: 0.25).
    q_ratio : float or None
        x cells per stuck f node of the (v, x, u) form (None: 2).
    coupling : str
        The Hermite form's mode coupling: ``"auto"``, ``"central"`` or ``"paired"``.
    widened : frozenset of str
        The bounds (of :data:`WIDENABLE`) the stationary solve's boundary check has set: they
        stay automatic (widened again if needed); the others, if not None, are the user's.
    """

    form: int | str
    dimension: int
    refine: float = 1.0
    nv: int = 0
    nu: int = 0
    nx: int = 0
    nf: int = 0
    modes: int | None = None
    order: int = 2
    order_x: bool = True
    v_max: float | None = None
    v_lo: float | None = None
    f_max: float | None = None
    u_range: tuple[float, float] | None = None
    x_range: tuple[float, float] | None = None
    u_fine: float = U_FINE
    u_growth: float | None = None
    u_growth_below: float | None = None
    linear_share: float | None = None
    q_ratio: float | None = None
    coupling: str = "auto"
    widened: frozenset[str] = frozenset()

    def scaled(self, n: int) -> int:
        """A cell count after refinement (0 stays automatic)."""
        return int(round(int(n) * self.refine)) if n else 0

    def automatic(self, bound: str) -> bool:
        """Whether ``bound`` (one of :data:`WIDENABLE`) is automatic: not given, or set by the
        boundary check's widening."""
        return getattr(self, bound) is None or bound in self.widened

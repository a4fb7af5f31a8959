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

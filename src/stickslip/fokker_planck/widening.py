"""The domain widening policy of the checked stationary solve: the mass at the boundaries, the
leaks of the closed sides, the smearing of f, and the wider grid they call for."""

from __future__ import annotations

from typing import Any

import numpy as np

from .discretisation import Discretisation
from .grids import GridSpec
from .solution import FokkerPlanckSolution


#: Largest mass allowed in the outermost two cells of any side before the domain is widened
#: (automatic bounds) or a warning is issued (bounds given): the truncation error it measures.
BOUNDARY_MASS_TOL = 1e-5


def _smearing(sol: FokkerPlanckSolution) -> tuple[str, str]:
    """Which grid direction smears f in the (v, x, u) form, from first-order estimates of the
    numerical diffusion along f at the slip-weighted velocity v_s = <v^2>/<v>: the upwind x
    flux, ``k^2 |V - v_s| h_x / 2``, and the Scharfetter-Gummel u chain at Peclet number
    ``Pe = b h_u / d`` (drift ``b = k |V - v_s| + a sigma_f v_s``, diffusion ``d = D v_s / 2``),
    ``d (Pe/2 coth(Pe/2) - 1)``.  Returns (a description, the scene key(s) to raise:
    ``fp.nx`` and/or ``fp.nu``; ``fp.nu`` for the other forms)."""
    d = sol.disc
    if d.coords[1:] != ("x", "u"):
        return "the grid", "fp.nu"
    p = d.params
    k, V, D, a = p["k"], p["V"], p["D"], p["a"]
    w = sol.moving.reshape(d.shape[0], -1).sum(axis=1)
    vc = d.axes["v"].centers
    vs = float((vc * vc * w).sum() / max((vc * w).sum(), 1e-300))
    # (first-order estimate: the default limited x flux removes part of it, so x is named
    # only where it dominates by 2x or more)
    diff_x = k * k * abs(V - vs) * d.info["h_x"] / 2.0
    b = k * abs(V - vs) + a * np.sqrt(D / (2.0 * a)) * vs
    dd = D * vs / 2.0
    pe = b * d.info["h_u"] / max(dd, 1e-300)
    diff_u = dd * (0.5 * pe / np.tanh(0.5 * pe) - 1.0) if pe > 1e-6 else 0.0
    if diff_u > 2.0 * diff_x:
        return "the u grid (numerical diffusion of the u chain)", "fp.nu"
    if diff_x > 2.0 * diff_u:
        return "the x grid (numerical diffusion of the x flux)", "fp.nx"
    return "the x and u grids (numerical diffusion)", "fp.nx and fp.nu"


#: Largest mass in the band-edge cells ``|f| > f_max - 2 max(k h_x, h_u)`` of the (v, x, u) form
#: before a warning.  Not truncation: f_max is 6 standard deviations of the exact law of f per
#: unit slip, N(0, D / 2a), so that law puts ~1e-6 there; the excess is f smeared by the
#: x grid, and at 1e-3 it moved the stuck fraction by < 0.003 in the couette-2006 cases.
F_EDGE_TOL = 1e-3


#: Largest relative excess of the velocity-weighted variance of f over its exact value D/2a
#: (:meth:`FokkerPlanckSolution.sliding_f_moments`) before a warning: up to 1 (twice the
#: variance) the couette-2006 stuck fractions stayed within 0.004 of the Monte Carlo's (V = 1e-3
#: at nx = 48: 0.69); V = 1e-5 on a 24 x 48 grid gave 1.0-3.3 and a 1.7-15 % <v> defect.
F_VARIANCE_TOL = 1.0


#: Relative variance excess of f (as F_VARIANCE_TOL) of the first solve above which the f band
#: is not widened: the law of f is then mostly the grid's numerical diffusion, so the mass at
#: the band edges is smearing, not truncation, and widening only costs.  Measured: k = 100,
#: I = 3e-7 on the stability grid starts at 9.5; four widenings took 2 s -> 44 s and left the
#: stuck fraction and <v> as they were (0.8231 -> 0.8230, 0.9997 -> 1.0000) while the variance
#: error grew to 48.  Below it widening pays: the small 3-D test grid starts at 2.0 and its
#: widenings bring |<v>/V - 1| from 4.6 % to < 6e-4.
F_WIDEN_FUTILE = 4.0


#: Factor by which one widening of the f band (1.3x) must cut the excess (boundary mass or
#: leak) of a widened f side for the next: a law truncated near 6 sigma loses ~1e-5 of its tail
#: mass per 1.3x.  Measured: D = 1 on the stability grid cut its f_min leak 1.7x per widening
#: (4.0 % -> 0.55 % of V in four, 2.6 s -> 34 s) and V = 1e-5 raised it (3.3 % -> 5.8 %): f
#: smeared by the grid onto the band edge, which a wider band only follows.
F_WIDEN_GAIN = 10.0


def _edge_excess(sol: FokkerPlanckSolution) -> dict[str, float]:
    """The sides to widen: truncated (boundary mass) and leaky (held-back x drift) ones."""
    bad, _ = _boundary_excess(sol)
    bad.update(_leaky_sides(sol))
    return bad


def _f_sum(excess: dict[str, float]) -> float:
    """Total excess of the f band's sides."""
    return sum(m for s, m in excess.items() if s.startswith("f_"))


def _boundary_excess(sol: FokkerPlanckSolution) -> tuple[dict[str, float], dict[str, float]]:
    """Sides whose boundary mass exceeds its tolerance: (truncated sides, smeared f edges).

    The f band edges of the (v, x, u) form are not widened (see :data:`F_EDGE_TOL`)."""
    xu = sol.disc.coords == ("v", "x", "u")
    bad, smeared = {}, {}
    for side, m in sol.boundary_mass().items():
        if xu and side.startswith("f_"):
            if m > F_EDGE_TOL:
                smeared[side] = m
        elif m > BOUNDARY_MASS_TOL:
            bad[side] = m
    return bad, smeared


#: Largest relative mean-velocity defect |V - <v>| / V due to the closed x (u) boundary.
LEAK_TOL = 1e-4


def _leaky_sides(sol: FokkerPlanckSolution) -> dict[str, float]:
    disc = sol.disc
    if disc.leak is None:
        return {}
    out = {}
    sides = (
        [s for s in disc.boundary if s != "v_max"]
        if disc.coords == ("v", "x", "u")
        else (f"{disc.coords[-1]}_min", f"{disc.coords[-1]}_max")
    )
    for side in sides:
        ix = disc.boundary[side]
        d = abs(float(disc.leak[ix] @ sol.masses[ix])) / sol.V
        if d > LEAK_TOL:
            out[side] = d
    return out


def _widen(disc: Discretisation, grid: GridSpec, bad: dict[str, float]) -> GridSpec | None:
    """``grid`` with its automatic bounds widened on the offending sides ``bad`` (a bound the
    user gave stays); None if there is none to widen."""
    import dataclasses

    new: dict[str, Any] = {}
    for side in bad:
        if side == "v_max":
            if grid.automatic("v_max"):
                new["v_max"] = 1.5 * disc.axes["v"].edges[-1]
        elif side.startswith("f_"):
            if grid.automatic("f_max"):
                fm = disc.axes["f"].edges[-1] if "f" in disc.axes else disc.info["f_max"]
                new["f_max"] = 1.3 * fm
        else:
            key = "x_range" if side.startswith("x_") else "u_range"
            if not grid.automatic(key):
                continue
            lo, hi = _axis_range(disc, side)
            span = hi - lo
            if side.endswith("_min"):
                lo -= 0.3 * span
            else:
                hi += 0.3 * span
            new[key] = (lo, hi)
    if not new:
        return None
    return dataclasses.replace(grid, widened=grid.widened | set(new), **new)


def _axis_range(disc: Discretisation, side: str) -> tuple[float, float]:
    """The (low, high) edges of the axis of a boundary side (``"u_min"`` -> the u axis)."""
    e = disc.axes[side[0] if side[0] in disc.axes else disc.coords[-1]].edges
    return float(e[0]), float(e[-1])

"""The 2-D (v, u = k x - f) form: inertial, a = 0, u graded towards the release line u = F0.

u cells graded geometrically towards the release line ``u = F0`` (an edge; finest cells
``grid["u_fine"]``, default :data:`~stickslip.fokker_planck.grids.U_FINE`, growing by
``grid["u_growth"]``), so the post-release ridge ``u - F0 ~ sqrt(2 I k V v)`` is resolved at
small v; upwind transport in v (with a limited second-order correction, ``grid["order"]``,
default 2), a fitted Scharfetter-Gummel chain in u (drift ``k (V - v)``, diffusion ``D v / 2``)
with exact node drift, stuck density ``q(u)`` on ``u < F0``.  Grid keys: ``nv`` and ``nu``
(the u cells of the uniform spacing; the graded cells come on top).  The Hermite form's blocks
are this form.
"""

from __future__ import annotations

import math

import numpy as np

from ...errors import ResolutionError, SceneError
from ...model import mean_friction
from ..bounds import _auto_bounds
from ..discretisation import Discretisation
from ..fluxes import _fitted_sg_u, _high_order_faces, _Transitions
from ..grids import U_GROWTH, Axis, GridSpec, _graded_u_axis, mapped_v_edges

#: Automatic grid: (nv, nu), nu the cells of the uniform u spacing over the u range.
DEFAULT_VU = (160, 160)


def build(p, g: GridSpec, v_min_obs) -> Discretisation:
    """The form's build (see :mod:`stickslip.fokker_planck.forms`): ``nv`` and ``nu`` cells;
    a ``u_fine`` that is not > 0 is refused."""
    if not g.u_fine > 0.0:
        raise SceneError(
            f"grid u_fine = {g.u_fine!r}: must be a finite float > 0 (N m; the "
            "uniform u grid of u_fine = 0 was removed)",
            key="u_fine",
        )
    return _build_vu(
        p, g.scaled(g.nv or DEFAULT_VU[0]), g.scaled(g.nu or DEFAULT_VU[1]), g, v_min_obs
    )


def _vu_transitions(T: _Transitions, p, vax: Axis, xi, idx, qidx, n_below: int):
    """Add the moving and stuck transitions of the 2-D form to ``T``; returns the v
    accelerations at the interior v faces ``A`` (nv-1, nu), the u drift ``bu`` of each v row
    and the fitted u chain ``(up, dn, wcell)``."""
    I, k, V, F0, gam, v0, D = (p[s] for s in ("I", "k", "V", "F0", "gamma", "v0", "D"))
    vc, wv = vax.centers, vax.widths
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
    return A, bu, (up, dn, wcell)


def _vu_axes(p, nv, nu, g: GridSpec, v_min_obs, cycle, u_growth, u_growth_below):
    """The automatic bounds, the v axis (rad/s) and the graded u axis (N m) with its
    spacings (:func:`~..grids._graded_u_axis`) of the 2-D (v, u) form."""
    auto = _auto_bounds(p, cycle)
    v_hi = float(g.v_max or auto["v_max"])
    v_lo = float(g.v_lo or min(1e-8, v_min_obs * 1e-2))
    vax = Axis("v", mapped_v_edges(nv, v_lo, v_hi), "rad/s")
    return auto, vax, _graded_u_axis(g, auto, p["F0"], nu, u_growth, u_growth_below)


def _vu_ends(xi, idx, qidx, bu, up, dn, k, n):
    """The leak vector of the u ends (``V - <v> = leak . m``, rad/s) and the boundary cells."""
    Dj = np.diff(xi)
    leak = np.zeros(n)
    leak[idx[:, 0]] = (bu - up[:, 0] * Dj[0]) / k
    leak[idx[:, -1]] = (bu + dn[:, -1] * Dj[-1]) / k
    bnd = {
        "v_max": idx[-2:].ravel(),
        "u_min": np.concatenate([idx[:, :2].ravel(), qidx[:2]]),
        "u_max": idx[:, -2:].ravel(),
    }
    return leak, bnd


def _vu_high_order(idx, A, wv) -> dict:
    """The limited second-order v faces of the (nv, nu) cells ``idx`` at v drifts ``A`` (rad/s^2)
    on v widths ``wv`` (rad/s), see :func:`~..fluxes._high_order_faces`."""
    nv, nu = idx.shape
    return _high_order_faces(
        idx[:, None, :], A[:, None, :], wv, np.zeros((nv, 1, nu - 1)), 1.0, max_ratio=math.inf
    )


def _build_vu(
    p, nv, nu, g: GridSpec, v_min_obs, cycle=None, u_growth=U_GROWTH, u_growth_below=None
) -> Discretisation:
    """2-D generator in (v, u = k x - f), a = 0, on a u grid graded towards u = F0.

    * u edges: F0 is an edge; geometric widths from ``grid["u_fine"]`` (default
      :data:`U_FINE`) growing by ``grid["u_growth"]`` up to the uniform spacing
      ``h = (u_hi - u_lo) / nu``, so that the release ridge ``u - F0 ~ sqrt(2 I k V v)`` is
      resolved down to small v.  The u nodes ``xi`` are the cell centres.
    * v: upwind at ``(xi_j - F(v))/I``, plus (``order``, default 2) a limited second-order
      correction solved by defect correction; v = 0 face: sticking below F0 into q.
    * u: fitted Scharfetter-Gummel chain (drift ``k (V - v)``, diffusion ``D v / 2``), see
      :func:`~stickslip.fokker_planck.fluxes._fitted_sg_u`; exact node drift, so
      ``sum v m = V`` holds up to the closed u ends.
    * q: upwind chain at ``k V`` on the nodes (rate ``k V / (xi_{j+1} - xi_j)``), released from
      the last cell below F0 into the first v cell just above F0.

    ``cycle``: the deterministic slip the automatic bounds start from (computed if not given);
    ``u_growth``, ``u_growth_below``: the growths where ``g`` leaves them automatic (the
    Hermite form's own).
    """
    k, F0 = p["k"], p["F0"]
    if nv < 8 or nu < 8:
        raise ResolutionError(
            f"Fokker-Planck grid nv={nv}, nu={nu} too coarse: need nv >= 8, nu >= 8"
        )
    auto, vax, (uax, u_lo, u_hi, h, h_min, growth) = _vu_axes(
        p, nv, nu, g, v_min_obs, cycle, u_growth, u_growth_below
    )
    vc, wv = vax.centers, vax.widths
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
    A, bu, (up, dn, wcell) = _vu_transitions(T, p, vax, xi, idx, qidx, n_below)
    G = T.matrix()
    # limited second-order v transport (defect correction) in the mapped v coordinate; the
    # u drift stays exact, so the identity below is kept (measured: docs/fokker_planck_forms.md)
    ho = _vu_high_order(idx, A, wv) if g.order >= 2 else None
    # boundary leakage: (b - drift of xi)/k in the two end columns, exactly V - <v> = leak . m
    leak, bnd = _vu_ends(xi, idx, qidx, bu, up, dn, k, n_mov + n_st)
    pin = int(qidx[n_below - 1])
    info = {
        "form": "inertial, a = 0 (v, u = k x - f), u graded at F0",
        "auto_bounds": {kk: vv for kk, vv in auto.items() if kk != "cycle"},
        "cycle": auto["cycle"],
        "h_u": h,
        "u_fine": h_min,
        "u_growth": growth,
        "u_growth_below": float(uax.widths[n_below - 2] / uax.widths[n_below - 1]),
        "n_below": n_below,
        "trapped_stuck_rows": 0,
        "u_fitted_width": wcell,
        "order": 2 if ho is not None else 1,
    }
    if ho is not None:
        info["high_order"] = ho
    return Discretisation(
        dimension=2,
        coords=("v", "u"),
        axes={"v": vax, "u": uax},
        shape=(nv, nu),
        stuck_mask=stuck,
        generator=G,
        n_moving=n_mov,
        n_stuck=n_st,
        v_mean=vc.copy(),
        pin=pin,
        boundary=bnd,
        params=dict(p),
        info=info,
        leak=leak,
    )

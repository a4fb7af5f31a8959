"""The 3-D (v, x, u = k x - f) form of the full model (a > 0), u graded towards u = F0.

``fp.form = xu``, and the automatic form's fallback where the Hermite density stays negative.
The random friction changes u at fixed x, so the noise acts along u only and the graded u grid
of the 2-D form is used (fitted SG chain in u with drift ``k (V - v) + a f v``); upwind in v and
x, with limited second-order corrections in v and in x (``grid["order"]``, default 2, and
``grid["order_x"]``, default True; solved by defect correction); the band
``|k x - u| <= f_max`` is kept, cells outside it are transient; stuck density on its own
(f, u) grid, moving along u at k V and released at u = F0 (split linearly between the two x
cells at ``x = (f + F0)/k``).  The leading error is the x transport: moving at fixed f means
moving along (x, u) together, and the x flux smears f with a numerical diffusion (first-order
upwind: ``k^2 |V - v| h_x / 2``, against the physical ``D v / 2``), which widens f's law and the
tails of P(v); the limited x correction cuts that error (docs/fokker_planck_forms.md).  With
``order_x = False`` the x drift is exact, so ``V - <v> = leak . m`` (a discrete identity); the
limited x flux gives that up for a discretisation error in <v>.  Grid keys: ``nv``, ``nx``,
``nu``, ``x_order``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ...errors import ResolutionError
from ...model import mean_friction, sigma_f
from ..bounds import _auto_bounds_fu
from ..discretisation import Discretisation
from ..fluxes import _fitted_widths, _high_order_faces, _Transitions, sg_coefficients
from ..grids import Axis, GridSpec, _graded_u_axis, mapped_v_edges

#: Automatic 3-D (v, x, u) grid: (nv, nx, nu), nu the cells of the uniform u spacing over the
#: u range (the graded cells at F0 come on top).
DEFAULT_XU = (48, 64, 24)
#: The automatic nx resolves f's per-slip law N(0, D/2a) along the band with at least this
#: many x cells per sigma_f (k h_x <= sigma_f / X_CELLS_PER_SIGMA_F): the resolution of the
#: couette-2006 cases at nx = 64, where the form's errors were measured.
X_CELLS_PER_SIGMA_F = 2.2
#: Active unknowns up to which the automatic method is the direct solve (SuperLU, nested
#: dissection); above it GMRES with an incomplete LU (the break-even measured on couette-2006).
XU_DIRECT_LIMIT = 60_000
#: Upper bound of the automatic nx (the full (x, u) grid is built before the band is cut out).
NX_AUTO_MAX = 2000
#: Default growth factor of the graded u cells of the (v, x, u) form.
U_GROWTH_XU = 1.5


def build(p, g: GridSpec, v_min_obs) -> Discretisation:
    """The form's build (see :mod:`stickslip.fokker_planck.forms`): ``nv``, ``nx`` (0: from
    the resolution of f, see :func:`_x_cells`) and ``nu`` cells."""
    nu_ = g.scaled(g.nu or DEFAULT_XU[2])
    nx_ = g.scaled(g.nx)
    nv_ = g.scaled(g.nv or DEFAULT_XU[0])
    return _build_xu(p, nv_, nx_, nu_, g, v_min_obs)


@dataclass
class _XuGrid:
    """The cells of one (v, x, u) build: axes, the f band, the stuck (f, u) nodes, indices."""

    auto: dict
    vax: Axis
    xax: Axis
    uax: Axis
    h: float  # uniform u spacing (N m)
    h_min: float  # finest u cell at F0 (N m)
    growth: float  # u cell growth (after refinement)
    n_below: int  # u cells below F0 (F0 = uax.edges[n_below])
    fm: float  # half-width of the f band (N m)
    fc: np.ndarray  # f at the (x, u) cell centres, (nx, nu)
    band: np.ndarray  # (x, u) cells inside the band |f| <= fm
    stuck: np.ndarray  # (x, u) cells where the stuck density can be
    idx: np.ndarray  # moving unknowns, (nv, nx, nu)
    fq: np.ndarray  # stuck f nodes (N m)
    hq: float  # their spacing
    qidx: np.ndarray  # stuck unknowns, (nq, n_below)

    @property
    def shape(self):
        return self.idx.shape

    @property
    def n_mov(self) -> int:
        return self.idx.size

    @property
    def n_st(self) -> int:
        return self.qidx.size


def _x_cells(g: GridSpec, auto, p, nx, span, u_lo, u_hi) -> int:
    """The number of x cells: ``nx`` as given, kept at its spacing over the automatic range
    when the bounds were widened; ``nx = 0``: the spacing of DEFAULT_XU[1] cells over the
    automatic range, or finer where that would not resolve f's law along the band
    (:data:`X_CELLS_PER_SIGMA_F`), at most :data:`NX_AUTO_MAX`."""
    k, D, a = p["k"], p["D"], p["a"]
    span0 = (u_hi - u_lo + 2.0 * float(auto["f_max"])) / k  # x range at the automatic f band
    widened = bool(g.widened & {"f_max", "x_range", "u_range"})
    ranged = widened or g.x_range is not None  # not the automatic range

    def keep_spacing(n):  # the x spacing of n cells over span0, over the actual range
        return max(n, int(math.ceil(n * span / span0 - 1e-9))) if ranged else n

    if nx <= 0:
        s = g.refine
        resolve = int(math.ceil(s * X_CELLS_PER_SIGMA_F * k * span / sigma_f(D, a)))
        nx = min(NX_AUTO_MAX, max(keep_spacing(int(round(DEFAULT_XU[1] * s))), resolve))
    elif widened:  # a given nx is the count over the automatic range; widening keeps spacing
        nx = keep_spacing(nx)
    return nx


def _xu_grid(p, nv, nx, nu, g: GridSpec, v_min_obs) -> _XuGrid:
    """The axes (automatic bounds unless given), the f band and the stuck (f, u) nodes."""
    k, F0, D = p["k"], p["F0"], p["D"]
    if nv < 8 or nu < 8 or 0 < nx < 8:
        raise ResolutionError(
            f"Fokker-Planck grid nv={nv}, nx={nx}, nu={nu} too coarse: need nv, nx, nu >= 8"
        )
    if D <= 0.0:
        raise ResolutionError("Fokker-Planck: the (v, x, u) form needs D > 0")
    auto = _auto_bounds_fu(p)
    v_hi = float(g.v_max or auto["v_max"])
    v_lo = float(g.v_lo or min(1e-8, v_min_obs * 1e-2))
    share = 0.25 if g.linear_share is None else g.linear_share
    vax = Axis("v", mapped_v_edges(nv, v_lo, v_hi, float(share)), "rad/s")
    fm = float(g.f_max or auto["f_max"])
    uax, u_lo, u_hi, h, h_min, growth = _graded_u_axis(g, auto, F0, nu, U_GROWTH_XU)
    nu = uax.n
    xi = uax.centers
    n_below = int(np.searchsorted(uax.edges, F0))  # F0 = edges[n_below]
    xr = g.x_range or ((uax.edges[0] - fm) / k, (uax.edges[-1] + fm) / k)
    span = float(xr[1]) - float(xr[0])
    nx = _x_cells(g, auto, p, nx, span, u_lo, u_hi)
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
    q_ratio = float(g.q_ratio or 2.0)
    nq = max(4, int(math.ceil(2.0 * fm / (k * hx / q_ratio))))
    fq = np.linspace(-fm, fm, nq + 1)  # stuck f nodes
    hq = fq[1] - fq[0]
    nq = fq.size
    n_st = nq * n_below
    qidx = n_mov + np.arange(n_st).reshape(nq, n_below)
    return _XuGrid(
        auto=auto,
        vax=vax,
        xax=xax,
        uax=uax,
        h=h,
        h_min=h_min,
        growth=growth,
        n_below=n_below,
        fm=fm,
        fc=fc,
        band=band,
        stuck=stuck,
        idx=idx,
        fq=fq,
        hq=hq,
        qidx=qidx,
    )


def _add_where(T: _Transitions, src, dst, rate, ok) -> None:
    """``T.add`` of the transitions where ``ok`` (broadcast to the rates' shape)."""
    ok = np.broadcast_to(ok, np.shape(rate))
    T.add(
        np.broadcast_to(src, ok.shape)[ok], np.broadcast_to(dst, ok.shape)[ok], np.asarray(rate)[ok]
    )


def _moving_transitions(T: _Transitions, gr: _XuGrid, p):
    """v transport, sticking, x transport, the u chain and the masked cells' exits; returns
    the v accelerations ``A`` (nv-1, nx, nu) and which v faces are in the band ``okv``."""
    I, k, V, F0, gam, v0, D, a = (p[s] for s in ("I", "k", "V", "F0", "gamma", "v0", "D", "a"))
    vax, idx, band, fc, qidx, fq, hq = gr.vax, gr.idx, gr.band, gr.fc, gr.qidx, gr.fq, gr.hq
    vc, wv = vax.centers, vax.widths
    xi, xc, hx = gr.uax.centers, gr.xax.centers, gr.xax.widths[0]
    nv, nx, nu = gr.shape
    nq = fq.size
    inb = band[None, :, :]
    # --- v transport (upwind), independent of x
    Fb = mean_friction(vax.edges[1:-1], F0, gam, v0)
    A = ((xi[None, :] - Fb[:, None]) / I)[:, None, :] * np.ones((1, nx, 1))  # (nv-1, nx, nu)
    okv = np.broadcast_to(inb, A.shape)
    _add_where(T, idx[:-1], idx[1:], np.maximum(A, 0.0) / wv[:-1, None, None], okv)
    _add_where(T, idx[1:], idx[:-1], np.maximum(-A, 0.0) / wv[1:, None, None], okv)
    # --- sticking through v = 0 where u < F0, into the two stuck f nodes around f (mean kept)
    r0 = np.broadcast_to(((F0 - xi) / I / wv[0])[None, :], (nx, nu))
    ii, jj = np.nonzero(gr.stuck)
    tpos = np.clip((fc[ii, jj] - fq[0]) / hq, 0.0, nq - 1.0)
    lo = np.minimum(np.floor(tpos).astype(np.int64), nq - 2)
    wt = tpos - lo
    T.add(idx[0][ii, jj], qidx[lo, jj], r0[ii, jj] * (1.0 - wt))
    T.add(idx[0][ii, jj], qidx[lo + 1, jj], r0[ii, jj] * wt)
    # --- x transport (upwind) at V - v
    cx = (V - vc)[:, None, None] * np.ones((1, nx - 1, nu))
    okx = np.broadcast_to(band[None, :-1, :] & band[None, 1:, :], cx.shape)
    _add_where(T, idx[:, :-1], idx[:, 1:], np.maximum(cx, 0.0) / hx, okx)
    _add_where(T, idx[:, 1:], idx[:, :-1], np.maximum(-cx, 0.0) / hx, okx)
    # --- u: SG chain with face drift k (V - v) + a f v, fitted node widths
    Dj = np.diff(xi)
    ue = gr.uax.edges[1:-1]
    d3 = (D * vc / 2.0)[:, None, None]
    bface = (k * (V - vc))[:, None, None] + a * (k * xc[None, :, None] - ue[None, None, :]) * vc[
        :, None, None
    ]  # (nv, nx, nu-1)
    bnode = (k * (V - vc))[:, None, None] + a * fc[None, :, :] * vc[:, None, None]
    wcell = _fitted_widths(bnode, d3, xi)
    fwd, bwd = sg_coefficients(
        bface, np.broadcast_to(d3, bface.shape), np.broadcast_to(Dj, bface.shape)
    )
    oku = np.broadcast_to(band[None, :, :-1] & band[None, :, 1:], bface.shape)
    _add_where(T, idx[:, :, :-1], idx[:, :, 1:], fwd / wcell[:, :, :-1], oku)
    _add_where(T, idx[:, :, 1:], idx[:, :, :-1], bwd / wcell[:, :, 1:], oku)
    # --- masked (out-of-band) cells: transient, sent towards the band in x
    out_hi = (~band) & (fc > 0.0)  # f too large: x too large -> move to x - 1
    out_lo = (~band) & (fc < 0.0)
    rmask = V / hx
    sel = out_hi[None, 1:, :] * np.ones((nv, 1, 1), bool)
    T.add(idx[:, 1:][sel], idx[:, :-1][sel], np.full(int(sel.sum()), rmask))
    sel = out_lo[None, :-1, :] * np.ones((nv, 1, 1), bool)
    T.add(idx[:, :-1][sel], idx[:, 1:][sel], np.full(int(sel.sum()), rmask))
    return A, okv


def _stuck_transitions(T: _Transitions, gr: _XuGrid, p) -> None:
    """The stuck density moves along u at k V on the nodes (f frozen) and is released at
    u = F0 into the first v cell just above F0 at x = (f + xi_{n_below}) / k, split between
    the two x cells around it."""
    k, V = p["k"], p["V"]
    idx, band, qidx, fq, n_below = gr.idx, gr.band, gr.qidx, gr.fq, gr.n_below
    xi, xc, hx = gr.uax.centers, gr.xax.centers, gr.xax.widths[0]
    nx = xc.size
    Dj = np.diff(xi)
    ru = np.broadcast_to(k * V / Dj[: n_below - 1], (fq.size, n_below - 1))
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


def _xu_high_order(gr: _XuGrid, A, okv, p, g: GridSpec):
    """Limited second-order faces: v (in-band faces, in the mapped coordinate of the v grid,
    so on every face) and, with ``order_x`` (default), x (uniform h_x, speed V - v, all three
    cells of the stencil in the band); None for ``order`` 1."""
    V = p["V"]
    idx, band = gr.idx, gr.band
    nv, nx, nu = gr.shape
    vc, wv = gr.vax.centers, gr.vax.widths
    hx = gr.xax.widths[0]
    if g.order < 2:
        return None
    ho = _high_order_faces(
        idx, np.where(okv, A, 0.0), wv, np.zeros((nv, nx, nu - 1)), 1.0, max_ratio=math.inf
    )
    if not g.order_x:
        return ho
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
            hx_uu.append(idx[:, iuu][sel])
            hx_up.append(idx[:, iu][sel])
            hx_dn.append(idx[:, idn][sel])
            hx_c.append((np.abs(V - vc)[:, None] * np.ones((1, nu)))[sel] / hx)
    if hx_c:
        cc = np.concatenate(hx_c)
        ho = {
            "uu": np.concatenate([ho["uu"], *hx_uu]),
            "up": np.concatenate([ho["up"], *hx_up]),
            "dn": np.concatenate([ho["dn"], *hx_dn]),
            "c1": np.concatenate([ho["c1"], cc]),
            "c2": np.concatenate([ho["c2"], cc]),
        }
    return ho


def _xu_leak(G, gr: _XuGrid, p) -> np.ndarray:
    """Intended x drift minus the generator's x drift per unknown (nonzero only at the x ends
    and the band edges; 0 on the transient cells): ``V - <v> = leak . m`` with first-order x."""
    k, V = p["k"], p["V"]
    nv, nx, nu = gr.shape
    n_mov, n_st = gr.n_mov, gr.n_st
    vc, xc, xi = gr.vax.centers, gr.xax.centers, gr.uax.centers
    xq = (gr.fq[:, None] + xi[None, : gr.n_below]) / k  # x of the stuck nodes
    xnode = np.concatenate([np.broadcast_to(xc[None, :, None], (nv, nx, nu)).ravel(), xq.ravel()])
    Gc = G.tocoo()
    off = Gc.row != Gc.col
    drift = np.bincount(
        Gc.col[off],
        minlength=n_mov + n_st,
        weights=Gc.data[off] * (xnode[Gc.row[off]] - xnode[Gc.col[off]]),
    )
    want = np.concatenate(
        [np.broadcast_to((V - vc)[:, None, None], (nv, nx, nu)).ravel(), np.full(n_st, V)]
    )
    leak = want - drift
    leak[:n_mov][~np.broadcast_to(gr.band[None, :, :], (nv, nx, nu)).ravel()] = 0.0
    return leak


def _xu_boundary(gr: _XuGrid, p) -> dict[str, np.ndarray]:
    """The unknowns of the outermost cells per side (the boundary-mass check)."""
    idx, qidx, band, fc, fq, fm = gr.idx, gr.qidx, gr.band, gr.fc, gr.fq, gr.fm
    nv, nx, nu = gr.shape
    hb = 2.0 * max(p["k"] * gr.xax.widths[0], gr.h)
    fb = np.broadcast_to(band & (fc > fm - hb), (nv, nx, nu))
    fa = np.broadcast_to(band & (fc < -fm + hb), (nv, nx, nu))
    return {
        "v_max": idx[-2:].ravel(),
        "x_min": idx[:, :2].ravel(),
        "x_max": idx[:, -2:].ravel(),
        "u_min": np.concatenate([idx[:, :, :2].ravel(), qidx[:, :2].ravel()]),
        "u_max": idx[:, :, -2:].ravel(),
        "f_min": np.concatenate([idx[fa], qidx[fq < -fm + hb].ravel()]),
        "f_max": np.concatenate([idx[fb], qidx[fq > fm - hb].ravel()]),
    }


def _xu_stuck_map(gr: _XuGrid, p) -> sp.csr_matrix:
    """Stuck (f, u) nodes -> (x, u) cells for the reported stuck density (linear in x)."""
    nv, nx, nu = gr.shape
    n_below, n_st = gr.n_below, gr.n_st
    xc, hx, xi = gr.xax.centers, gr.xax.widths[0], gr.uax.centers
    nq = gr.fq.size
    xq = (gr.fq[:, None] + xi[None, :n_below]) / p["k"]  # x of the stuck nodes
    tq = np.clip((xq - xc[0]) / hx, 0.0, nx - 1.0)
    lq = np.minimum(np.floor(tq).astype(np.int64), nx - 2)
    wq = tq - lq
    jq = np.broadcast_to(np.arange(n_below)[None, :], xq.shape)
    col = np.arange(n_st).reshape(nq, n_below)
    return sp.csr_matrix(
        (
            np.concatenate([(1.0 - wq).ravel(), wq.ravel()]),
            (
                np.concatenate([(lq * nu + jq).ravel(), ((lq + 1) * nu + jq).ravel()]),
                np.concatenate([col.ravel(), col.ravel()]),
            ),
        ),
        shape=(nx * nu, n_st),
    )


def _xu_close(T: _Transitions, G, gr, p, inband, pin: int):
    """The generator with masked cells that have no neighbour towards the band sent to the
    ``pin`` (a user x range), checked for stuck cells with no way out (they would trap mass)."""
    n_mov = gr.n_mov
    dead = np.nonzero(G.diagonal()[:n_mov] == 0.0)[0]
    if dead.size:
        if np.any(inband[dead]):
            raise AssertionError("in-band cell without transitions")  # a bug, not input
        T.add(dead, np.full(dead.size, pin), np.full(dead.size, p["V"] / gr.xax.widths[0]))
        G = T.matrix()
    # a stuck cell with no way out would trap mass
    if np.any(-G.diagonal()[n_mov:] <= 0.0):
        raise ResolutionError(
            "Fokker-Planck: (v, x, u) grid has trapped stuck cells; widen x_range / f_max"
        )
    return G


def _xu_info(gr, ho, band, order_x) -> dict:
    """The ``info`` of the (v, x, u) discretisation: its grid, band and transport order."""
    info = {
        "form": "inertial (v, x, u = k x - f), u graded at F0",
        "auto_bounds": {kk: vv for kk, vv in gr.auto.items() if kk != "cycle"},
        "cycle": gr.auto["cycle"],
        "h_u": gr.h,
        "h_x": gr.xax.widths[0],
        "u_fine": gr.h_min,
        "u_growth": gr.growth,
        "n_below": gr.n_below,
        "f_max": gr.fm,
        "stuck_f": gr.fq,
        "band": band,
        "band_cells": int(band.sum()),
        "trapped_stuck_rows": 0,
        "direct_limit": XU_DIRECT_LIMIT,
        "order": 2 if ho is not None else 1,
        "order_x": 2 if (ho is not None and order_x) else 1,
    }
    if ho is not None:
        info["high_order"] = ho
    return info


def _build_xu(p, nv, nx, nu, g: GridSpec, v_min_obs) -> Discretisation:
    """3-D generator in (v, x, u = k x - f), a > 0, u graded towards u = F0.

    In these coordinates the random friction changes u at fixed x (``du = -df``), so the noise
    acts along u only and the graded-u machinery of the 2-D form carries over:

    * u edges: :func:`~stickslip.fokker_planck.grids.graded_u_edges` (F0 an edge; finest
      ``grid["u_fine"]``, growth ``grid["u_growth"]``, uniform spacing ``(u_hi - u_lo) / nu``);
      x edges uniform, ``nx`` cells over ``[(u_lo - f_max)/k, (u_hi + f_max)/k]``
      (``grid["x_range"]`` overrides); ``nx = 0``: automatic, at least
      :data:`X_CELLS_PER_SIGMA_F` cells per sigma_f along f.
    * the band ``|f| = |k x - u| <= f_max``: cells whose centre lies outside are *masked*: no
      transition leads into them (reflecting band edge) and each sends its (zero) mass on
      towards the band in x, so they are transient and hold no stationary mass.
    * v: upwind at ``(u - F(v))/I``; v = 0 face: sticking where ``u < F0`` into q(x, u).
    * x: upwind at ``V - v`` on the uniform x grid, plus (``order_x``, default) a limited
      second-order correction solved by defect correction.
    * u: Scharfetter-Gummel chain with face drift ``k (V - v) + a f v`` (f = k x - u at the
      face) and diffusion ``D v / 2``, rates divided by the fitted node widths
      (:func:`~stickslip.fokker_planck.fluxes._fitted_widths`) so the u drift of a node is
      ``k (V - v) + a f v`` up to the variation of ``a f v`` over the cell.
    * q(x, u), u < F0: while stuck f is frozen and (x, u) move along (V, k V); split into an
      upwind x chain (rate ``V / h_x``) and a node chain in u (rate ``k V / (xi_{j+1} -
      xi_j)``), each with the exact mean speed; release from the last u cell below F0 into the
      first v cell of the cell just above F0 at the same x.

    With first-order x fluxes (``order_x = False``) the x drift of every cell is exactly
    ``V - v`` (moving) or ``V`` (stuck) except at the x ends and the band edges, so
    ``V - <v> = leak . m`` with ``leak`` the drift deficit there.
    """
    gr = _xu_grid(p, nv, nx, nu, g, v_min_obs)
    nv, nx, nu = gr.shape
    n_mov, n_st, qidx, band = gr.n_mov, gr.n_st, gr.qidx, gr.band
    T = _Transitions(n_mov + n_st)
    A, okv = _moving_transitions(T, gr, p)
    _stuck_transitions(T, gr, p)
    G = T.matrix()
    ho = _xu_high_order(gr, A, okv, p, g)
    order_x = g.order_x
    inband = np.broadcast_to(band[None, :, :], (nv, nx, nu)).ravel()
    # masked cells without a neighbour towards the band (user x range): send them to the pin
    pin = int(qidx[gr.fq.size // 2, gr.n_below - 1])
    G = _xu_close(T, G, gr, p, inband, pin)
    region = np.zeros((nx, nu), bool)
    region[:, : gr.n_below] = True
    info = _xu_info(gr, ho, band, order_x)
    return Discretisation(
        dimension=3,
        coords=("v", "x", "u"),
        axes={"v": gr.vax, "x": gr.xax, "u": gr.uax},
        shape=(nv, nx, nu),
        stuck_mask=region,
        generator=G,
        n_moving=n_mov,
        n_stuck=n_st,
        v_mean=gr.vax.centers.copy(),
        pin=pin,
        boundary=_xu_boundary(gr, p),
        params=dict(p),
        info=info,
        leak=_xu_leak(G, gr, p),
        stuck_map=_xu_stuck_map(gr, p),
        active=np.concatenate([np.flatnonzero(inband), np.arange(n_mov, n_mov + n_st)]),
    )

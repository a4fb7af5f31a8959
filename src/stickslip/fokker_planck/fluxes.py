"""Flux primitives of the finite volumes, and the generator's assembly from transitions.

* Scharfetter-Gummel (exponentially fitted) face coefficients (:func:`sg_coefficients`, on
  :func:`bernoulli`), and the fitted control widths of the u chain on a non-uniform grid
  (:func:`_fitted_sg_u` for one drift per v row, :func:`_fitted_widths` for a drift per node),
  which make the drift of the node coordinate exact.
* The limited second-order transport correction: its upwind face lists
  (:func:`_high_order_faces`), the van Albada slope (:func:`limited_slope`), its divergence
  (:func:`high_order_defect`, solved by defect correction) and the exact Jacobian
  (:func:`high_order_jacobian`, for implicit time steps).
* :class:`_Transitions`: transitions ``a -> b`` with rates ``r >= 0`` (1/s) into the rate matrix
  of a continuous-time Markov chain (columns summing to zero).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

__all__ = [
    "bernoulli",
    "high_order_defect",
    "high_order_jacobian",
    "limited_slope",
    "sg_coefficients",
]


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
    zero = bI == 0.0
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
            uu.append(idx[iuu][mask])
            up.append(idx[iu][mask])
            dn.append(idx[idn][mask])
            c1.append(sp_ / wu)
            c2.append(sp_ / wf)
    # u faces j+1/2 between j and j+1, speed c (nv, nf, nu-1)
    nu = idx.shape[2]
    pos = c > 0.0
    neg = c < 0.0
    j = np.arange(nu - 1)[None, None, :] * np.ones(c.shape, np.int64)
    base = idx[:, :, :1] * np.ones(c.shape, np.int64)  # index of (v, f, 0)
    m1 = pos & (j >= 1)
    uu.append((base + j - 1)[m1])
    up.append((base + j)[m1])
    dn.append((base + j + 1)[m1])
    c1.append(c[m1] / hu)
    c2.append(c[m1] / hu)
    m2 = neg & (j + 2 <= nu - 1)
    uu.append((base + j + 2)[m2])
    up.append((base + j + 1)[m2])
    dn.append((base + j)[m2])
    c1.append(-c[m2] / hu)
    c2.append(-c[m2] / hu)
    cat = lambda xs, t: np.concatenate([np.ravel(x) for x in xs]).astype(t)  # noqa: E731
    return {
        "uu": cat(uu, np.int64),
        "up": cat(up, np.int64),
        "dn": cat(dn, np.int64),
        "c1": cat(c1, float),
        "c2": cat(c2, float),
    }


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
    return np.bincount(ho["dn"], weights=corr, minlength=n) - np.bincount(
        ho["up"], weights=corr, minlength=n
    )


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
    return sp.csr_matrix(
        (
            np.concatenate([grads, -grads]),
            (np.concatenate([rows_dn, rows_up]), np.concatenate([cols, cols])),
        ),
        shape=(n, n),
    )

"""The full model (confinement a > 0) as a Hermite (spectral) expansion in the random friction.

In the coordinates (v, u = k x - f, f) the f-only part of the generator is ``v`` times the
Ornstein-Uhlenbeck operator ``d_f(a f .) + (D/2) d_f^2`` (f per unit slip is an OU process),
whose eigenfunctions are the Hermite functions ``phi_n(f) = He_n(f/sigma) N(f; 0, sigma^2)``,
``sigma^2 = D / (2a)``, with eigenvalues ``-n a``.  The stick rule, the release line u = F0 and
the stuck transport do not depend on f.  Writing the moving and the stuck densities as
``sum_n p_n(v, u) phi_n(f)`` turns the stationary equation into a block-tridiagonal system of
2-D (v, u) problems, one per mode n = 0 .. N:

    A_0 p_m - m a v p_m - c T p_{m-1} + c (m + 1) T p_{m+1} = 0,      c = a sigma,

where ``A_0`` is the generator of the a = 0 form (:func:`~.vu._build_vu`: v
transport, u drift k (V - v), u diffusion D v / 2, sticking and release, with its limited
second-order v correction applied to every block), and ``T = -d_u(v .)`` (``v d_u p = -T p``)
carries the restoring drift ``a f v`` in u and the f-u cross-diffusion of the shared noise.
``T`` is the central difference on the u nodes with the node control widths
``(xi_{j+1} - xi_{j-1}) / 2``, conservative and with the exact node drift ``v``.  Where that
density has negative parts (coarse v cells, fast f: V = 1, a = 1000), the solve is repeated
with the paired coupling of :func:`paired_coupling` (``grid["coupling"]``: ``"auto"``,
``"central"`` or ``"paired"``), whose gradient and divergence multiply to the block's own u
diffusion, as the exact operator's factors do.  With the central coupling

* the mode-0 masses are the (v, u) marginal of the density, the total mass is theirs
  (``int phi_n df = delta_n0``), and the stuck fraction is the mode-0 stuck mass;
* ``sum v m_n = 0`` for every n >= 1 (the mode's mass balance), so the velocity-weighted law
  of f is exactly N(0, sigma^2) and ``V - <v>`` is the closed u ends' leak only (discrete
  identity, ``stats["mean_velocity_defect"]``);
* f is never discretised, so no transport smears it.

The unknowns are interleaved, cell-major with the mode innermost (index ``cell (N + 1) + n``):
in that order an incomplete LU without pivoting keeps the coupled modes of a cell together and
preconditions GMRES well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import special as scipy_special
import scipy.sparse as sp

from ...errors import ResolutionError
from ..grids import GridSpec
from ..solution import FokkerPlanckSolution

__all__ = [
    "HermiteDiscretisation",
    "HermiteSolution",
    "build_hermite",
    "hermite_functions",
    "DEFAULT_HERMITE",
]

#: Automatic grid of the Hermite form: (nv, nu, modes N); the blocks are the 2-D (v, u) grid
#: of the a = 0 form at (nv, nu), the f expansion has modes 0 .. N.
DEFAULT_HERMITE = (160, 160, 6)
#: Growth of the graded u cells on the release side u > F0 (grid ``u_growth``): the sharp
#: post-release ridge u - F0 = sqrt(2 I k V v) there sets the small-v P(v) error.
HERMITE_U_GROWTH = 1.09
#: Growth on the stuck side u < F0 (grid ``u_growth_below``): it moves the stuck fraction only
#: (by ~1e-4), not P(v), so it stays at the 2-D form's U_GROWTH.
HERMITE_U_GROWTH_BELOW = 1.25
#: Largest mode count accepted (fp.modes).
MAX_MODES = 64
#: Active unknowns up to which the automatic method is SuperLU; above it, GMRES with an
#: incomplete LU. Up to here the LU costs seconds and under ~0.6 GB, and unlike GMRES it does
#: not depend on how well the incomplete LU preconditions a hard corner (e.g. D = 1).
HERMITE_DIRECT_LIMIT = 100_000
#: f nodes per standard deviation (over +-6 sigma) on which the reconstructed joint density
#: is checked for negative values (``stats["joint_density_min"]``).
F_CHECK_POINTS = 97
#: Largest negative mode-0 mass (summed) of an accepted Hermite solution: the truncated
#: expansion is not non-negative by construction; above it the automatic coupling re-solves
#: with the paired one, and the automatic form answers with the (v, x, u) finite volumes.
NEGATIVE_MASS_TOL = 1e-4


#: Automatic mode count: modes per unit of ``a`` times the deterministic slip (how far f
#: decorrelates during one slip, ``a dtheta``); measured, the far tail (last 1 % of the moving
#: time) is within ~1 % of N = 16 at N = 6 for a dtheta 0.15-0.39 and needs N = 10 at 0.60
#: (k = 0.12), so N = 16 a dtheta rounded, within MIN_AUTO_MODES .. MAX_AUTO_MODES.
MODES_PER_DECORRELATION = 16.0
#: Fewest automatic modes: the stuck fraction and the 99 % range converge by N = 6 in the five
#: couette cases (docs/fokker_planck_hermite.md).
MIN_AUTO_MODES = 6
#: Most automatic modes (the a-posteriori check stops raising N there).
MAX_AUTO_MODES = 16
#: Largest ``a dtheta`` the a-priori rule is used at (it was measured up to 0.6); beyond it f
#: relaxes within a slip, its law at a (v, u) nears the stationary one, and N starts at
#: MIN_AUTO_MODES, the a-posteriori check alone raising it.
PRIOR_MAX_DECORRELATION = 1.0
#: Largest far-tail amplitude of the last mode (:func:`tail_mode_amplitude`) of an automatic
#: mode count; above it the solve is repeated with MODES_STEP more modes.  Measured on 80 x 80
#: blocks: 0.04-0.11 where the far tail is within 2.2 % of N = 16, 0.15 / 0.32 at 6 / 18 %.
TAIL_MODE_TOL = 0.12
#: Modes added by one a-posteriori rerun.
MODES_STEP = 4
#: Share of the moving time in the top v rows over which the last mode is measured.
TAIL_SHARE = 0.01


def auto_modes(p: dict, cycle=None) -> tuple[int, str]:
    """The automatic highest mode N of the Hermite form for the parameters ``p``:
    :data:`MODES_PER_DECORRELATION` times ``a dtheta`` (``dtheta`` the slip of one
    deterministic slip from release, rad), rounded, within :data:`MIN_AUTO_MODES` ..
    :data:`MAX_AUTO_MODES`; ``cycle`` that slip (:func:`~stickslip.model.deterministic_slip`),
    computed if not given.  Returns (N, the rule as a sentence for ``stats["modes_rule"]``)."""
    from ..bounds import _deterministic_cycle

    cyc = _deterministic_cycle(p) if cycle is None else cycle
    ad = p["a"] * max(cyc["x_max"] - cyc["x_min"], 0.0)
    if ad > PRIOR_MAX_DECORRELATION:
        return MIN_AUTO_MODES, (
            f"automatic: a x the deterministic slip = {ad:.3g} > "
            f"{PRIOR_MAX_DECORRELATION:g} (f relaxes within a slip): "
            f"N = {MIN_AUTO_MODES}"
        )
    N = int(min(MAX_AUTO_MODES, max(MIN_AUTO_MODES, round(MODES_PER_DECORRELATION * ad))))
    return N, (
        f"automatic: a x the deterministic slip = {ad:.3g}, N = "
        f"{MODES_PER_DECORRELATION:g} x that within {MIN_AUTO_MODES} .. "
        f"{MAX_AUTO_MODES}: {N}"
    )


def tail_mode_amplitude(
    modes: np.ndarray, shape: tuple[int, int], share: float = TAIL_SHARE
) -> float:
    """How much the last Hermite mode carries where the far tail is: ``sqrt(N!) sum |p_N|``
    over the v rows holding the top ``share`` of the moving time, relative to ``sum |p_0|``
    there (``sqrt(n!)`` is the size of ``phi_n`` against ``phi_0``); 0 for N = 0.

    Parameters
    ----------
    modes : ndarray, shape (N + 1, n_block)
        Mode masses (moving cells first, v-major on ``shape``).
    shape : (nv, nu)
        The block's moving cells.
    """
    N = modes.shape[0] - 1
    if N == 0:
        return 0.0
    nm = shape[0] * shape[1]
    rows0 = modes[0, :nm].reshape(shape)
    pv = rows0.sum(axis=1)
    above = np.cumsum(pv[::-1])[::-1]
    tail = above <= share * max(pv.sum(), 1e-300)
    tail[-1] = True
    last = np.abs(modes[N, :nm].reshape(shape)[tail]).sum()
    return float(math.sqrt(math.factorial(N)) * last / max(np.abs(rows0[tail]).sum(), 1e-300))


def hermite_functions(f: np.ndarray, sigma: float, N: int) -> np.ndarray:
    """``phi_n(f) = He_n(f / sigma) N(f; 0, sigma^2)`` for n = 0 .. N (1/(N m)).

    Probabilists' Hermite polynomials by their recurrence ``He_{n+1} = x He_n - n He_{n-1}``.

    Returns
    -------
    ndarray, shape (N + 1, f.size)
    """
    x = np.asarray(f, float) / sigma
    g = np.exp(-0.5 * x * x) / (sigma * math.sqrt(2.0 * math.pi))
    out = np.empty((N + 1, x.size))
    he_prev, he = np.zeros_like(x), np.ones_like(x)
    for n in range(N + 1):
        out[n] = he * g
        he_prev, he = he, x * he - n * he_prev
    return out


def node_coupling(base) -> tuple[sp.csr_matrix, np.ndarray]:
    """``T = -d_u(v .)`` on the masses of the 2-D block ``base`` (1/s, moving cells only).

    The flux through the face between u nodes j and j+1 of v row i is
    ``v_i (m_j / W_j + m_{j+1} / W_{j+1}) / 2`` with the node control widths
    ``W_j = (xi_{j+1} - xi_{j-1}) / 2`` (the end cells: their own width), zero through the u
    ends.  Columns sum to zero and the drift of the node coordinate is ``sum_i xi_i T_ij = v``
    except in the two end cells; returns (T, that drift's deficit per unknown).
    """
    nv, nu = base.shape
    n = base.n_unknowns
    vc = base.axes["v"].centers
    xi = base.axes["u"].centers
    Dj = np.diff(xi)
    W = base.axes["u"].widths.copy()
    W[1:-1] = 0.5 * (Dj[:-1] + Dj[1:])
    idx = np.arange(nv * nu).reshape(nv, nu)
    lo, hi = idx[:, :-1].ravel(), idx[:, 1:].ravel()
    v = np.repeat(vc, nu - 1)
    a_lo = v / (2.0 * np.tile(W[:-1], nv))  # flux per unit mass of the left cell
    a_hi = v / (2.0 * np.tile(W[1:], nv))  # ... of the right cell
    rows = np.concatenate([hi, lo, hi, lo])
    cols = np.concatenate([lo, lo, hi, hi])
    vals = np.concatenate([a_lo, -a_lo, a_hi, -a_hi])
    T = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    xnode = np.concatenate([np.tile(xi, nv), np.zeros(base.n_stuck)])
    drift = np.asarray(T.T @ xnode).ravel()
    want = np.concatenate([np.repeat(vc, nu), np.zeros(base.n_stuck)])
    return T, want - drift


def paired_coupling(base) -> tuple[sp.csr_matrix, sp.csr_matrix, np.ndarray]:
    """The one-sided pair ``(R, L)`` of ``v d_u`` on the masses of the 2-D block ``base``
    (1/s, moving cells only) whose product is the block's own u diffusion.

    With the block densities ``P_j = m_j / w_j`` (``w`` the SG fitted control widths of the
    block, :func:`~..fluxes._fitted_sg_u`) and the node gaps ``D_j = xi_{j+1} - xi_j``,
    ``R`` is the forward gradient ``v w_j (P_{j+1} - P_j) / D_j`` (zero in the last u cell) and
    ``L`` the backward divergence ``v (q_j / w_j - q_{j-1} / w_{j-1})`` over the faces that
    exist.  ``L R / v`` is then exactly the physical-diffusion part ``(P_{j+1} - P_j) / D_j -
    (P_j - P_{j-1}) / D_{j-1}`` of the block's SG chain, so the u-f operator of the moving
    phase keeps the factored form ``-a v (Raise + sigma L)(Lower - sigma R)`` of the exact one
    (the u diffusion ``D v / 2`` is cancelled by the coupling wherever f is fast, as for the
    exact density, whose u = k x - f then has no diffusion of its own); central ``T`` breaks
    that cancellation and leaves an oscillating remainder (negative densities at large a or
    where v is coarse).  Returns (R, L, the u-end drift deficit of ``-L`` per unknown).
    """
    nv, nu = base.shape
    n = base.n_unknowns
    vc = base.axes["v"].centers
    xi = base.axes["u"].centers
    Dj = np.diff(xi)
    w = base.info["u_fitted_width"]  # (nv, nu)
    idx = np.arange(nv * nu).reshape(nv, nu)
    vr = vc[:, None] * np.ones((1, nu - 1))
    lo, hi = idx[:, :-1].ravel(), idx[:, 1:].ravel()
    # R: row lo (face j+1/2 stored in cell j), columns lo and hi
    r_hi = (vr / w[:, 1:]).ravel()
    r_lo = (vr / w[:, :-1]).ravel()
    R = sp.csr_matrix(
        (np.concatenate([r_hi, -r_lo]), (np.concatenate([lo, lo]), np.concatenate([hi, lo]))),
        shape=(n, n),
    )
    # L: the face of cell j (j < nu - 1) adds to cell j, removes from cell j + 1
    l_v = (vr / Dj[None, :]).ravel()
    L = sp.csr_matrix(
        (np.concatenate([l_v, -l_v]), (np.concatenate([lo, hi]), np.concatenate([lo, lo]))),
        shape=(n, n),
    )
    xnode = np.concatenate([np.tile(xi, nv), np.zeros(base.n_stuck)])
    want = np.concatenate([np.repeat(vc, nu), np.zeros(base.n_stuck)])
    return R, L, want - np.asarray((-L).T @ xnode).ravel()


@dataclass
class HermiteDiscretisation:
    """The Hermite form: the 2-D block, the coupled operator and the layout of its unknowns.

    Attributes
    ----------
    base : Discretisation
        The 2-D (v, u) block of the a = 0 form (axes, stuck layout, v correction); the
        mode-0 masses are laid out as its unknowns.
    modes : int
        Highest Hermite mode N (N + 1 modes).
    generator : scipy.sparse.csc_matrix
        The coupled stationary operator on the interleaved unknowns (1/s).
    sigma : float
        Standard deviation of f's stationary law, ``sqrt(D / 2a)`` (N m).
    c : float
        Coupling ``a sigma`` (N m / rad).
    pin : int
        Pinned unknown (mode 0 of the block's pinned cell).
    high_order : dict or None
        Limited second-order v faces of every block, in the interleaved numbering.
    leak_modes : ndarray
        Per interleaved unknown: ``V - <v> = leak_modes . m`` for a stationary m of unit
        mode-0 mass (rad/s per unit mass): the block's u-end leak on mode 0 and the coupling's
        u-end drift deficit on mode 1.
    """

    base: Any
    modes: int
    generator: sp.csc_matrix
    sigma: float
    c: float
    pin: int
    high_order: dict | None
    leak_modes: np.ndarray
    info: dict

    # the attributes of a Discretisation that the rest of the solver reads, from the block
    dimension = 3
    coords = ("v", "u")

    @property
    def axes(self):
        return self.base.axes

    @property
    def shape(self):
        return self.base.shape

    @property
    def params(self):
        return self.base.params

    @property
    def boundary(self):
        return self.base.boundary

    @property
    def stuck_mask(self):
        return self.base.stuck_mask

    @property
    def v_mean(self):
        return self.base.v_mean

    @property
    def n_moving(self) -> int:
        return self.base.n_moving

    @property
    def n_stuck(self) -> int:
        return self.base.n_stuck

    @property
    def n_block(self) -> int:
        """Unknowns per mode."""
        return self.base.n_unknowns

    @property
    def n_unknowns(self) -> int:
        """Unknowns of the coupled system, (N + 1) per block unknown."""
        return self.n_block * (self.modes + 1)

    @property
    def leak(self):
        """The block's u-end leak on the mode-0 masses (the per-side check of the solver)."""
        return self.base.leak

    @property
    def stuck_map(self):
        return None

    @property
    def active(self):
        return None

    def split(self, m: np.ndarray):
        """Moving and stuck masses of the mode-0 masses ``m`` (as the block's split)."""
        return self.base.split(m)

    def mode_masses(self, x: np.ndarray) -> np.ndarray:
        """The interleaved unknowns ``x`` as an (N + 1, n_block) array of mode masses."""
        return np.asarray(x).reshape(self.n_block, self.modes + 1).T


def _checked_modes(a: float, D: float, modes) -> int:
    """``fp.modes`` as an int, checked against the noise ``D`` and confinement ``a`` of f."""
    if D <= 0.0:
        raise ResolutionError("Fokker-Planck: the Hermite form needs D > 0")
    if int(modes) != modes or not 0 <= modes <= MAX_MODES:
        raise ResolutionError(
            f"Fokker-Planck: fp.modes = {modes}: need an integer 0 .. {MAX_MODES}"
        )
    modes = int(modes)
    if a <= 0.0 and modes > 0:  # f is a Brownian motion in theta: no stationary law to expand
        raise ResolutionError(
            f"Fokker-Planck: fp.modes = {modes} needs confinement a > 0; "
            "with a = 0 only modes = 0 (the 2-D (v, u) form) exists"
        )
    return modes


def _hermite_block(p: dict, nv: int, nu: int, g: GridSpec, v_min_obs: float, cycle):
    """The 2-D (v, u) block of the Hermite form, on the full model's automatic ranges if a > 0."""
    from ..bounds import _auto_bounds_fu
    from .vu import _build_vu

    gb = g
    if p["a"] > 0.0:  # else the a = 0 bounds of the 2-D block
        auto = _auto_bounds_fu(p, cycle)
        gb = replace(g, u_range=g.u_range or auto["u_range"], v_max=g.v_max or auto["v_max"])
    return _build_vu(
        p,
        nv,
        nu,
        gb,
        v_min_obs,
        cycle=cycle,
        u_growth=HERMITE_U_GROWTH,
        u_growth_below=HERMITE_U_GROWTH_BELOW,
    )


def _mode_coupling(base, asked: str):
    """The coupling of neighbouring modes for the grid's ``coupling`` ``asked``: (the coupling
    used, R, L, the u-end deficit of the transport), see :func:`node_coupling`."""
    coupling = "central" if asked == "auto" else asked
    if coupling == "central":
        T, t_deficit = node_coupling(base)
        R = L = -T
    elif coupling == "paired":
        R, L, t_deficit = paired_coupling(base)
    else:
        raise ResolutionError(
            f"Fokker-Planck: grid coupling = {asked!r}: need 'auto', 'central' or 'paired'"
        )
    return coupling, R, L, t_deficit


def _mode_generator(base, a: float, c: float, R, L, modes: int) -> sp.csc_matrix:
    """The generator (1/s) of the interleaved mode masses from the block's and the couplings."""
    M = modes + 1
    vdiag = np.concatenate(
        [np.repeat(base.axes["v"].centers, base.shape[1]), np.zeros(base.n_stuck)]
    )
    lower = sp.diags([np.ones(modes)], [-1], shape=(M, M))  # (m, m-1): + c R
    upper = sp.diags([np.arange(1.0, M)], [1], shape=(M, M))  # (m, m+1): - c (m+1) L
    # interleaved order: kron(cell operator, mode operator), index cell * M + mode; mode m
    # gets A_0 p_m - m a v p_m + c R p_{m-1} - c (m+1) L p_{m+1}
    G = (
        sp.kron(base.generator, sp.identity(M))
        - a * sp.kron(sp.diags(vdiag), sp.diags(np.arange(M, dtype=float)))
        + c * sp.kron(R, lower)
        - c * sp.kron(L, upper)
    ).tocsc()
    G.eliminate_zeros()
    return G


def _mode_high_order(bho: dict | None, M: int) -> dict | None:
    """The block's limited second-order face lists repeated for each of the ``M`` modes."""
    if bho is None:
        return None
    ho = {key: np.concatenate([bho[key] * M + m for m in range(M)]) for key in ("uu", "up", "dn")}
    ho.update({key: np.tile(bho[key], M) for key in ("c1", "c2")})
    return ho


def _mode_leak(base, a: float, c: float, k: float, R, t_deficit, modes: int):
    """The leak vector of the mode masses (for the mean-velocity identity) and 1.R per block
    unknown (0 for the central coupling)."""
    M = modes + 1
    r_end = np.asarray(R.sum(axis=0)).ravel()  # 1.R per block unknown (0 for central T)
    leak = np.zeros(base.n_unknowns * M)
    leak[0::M] = base.leak
    if modes >= 1:
        leak[1::M] = c / k * t_deficit
        # the paired R is not conservative at the u ends: a sum v m_1 = c 1.R m_0 there
        # (mode 1's mass balance; central T: 0), and V - <v> holds -c/k sum v m_1 of it
        leak[0::M] -= c * c / (a * k) * r_end
    return leak, r_end


def build_hermite(
    p: dict, nv: int, nu: int, modes: int, g: GridSpec, v_min_obs: float, cycle=None
) -> HermiteDiscretisation:
    """The Hermite form of the full model on (nv, nu) blocks with modes 0 .. ``modes``.

    ``g`` the grid (:class:`~..grids.GridSpec`): as for the 2-D form (``v_max``, ``v_lo``,
    ``u_range``, ``u_fine``, ``u_growth``, ``order``) and ``coupling`` (``"auto"``: central,
    then paired where that density is negative, see :func:`solve_hermite_robust`;
    ``"central"``; ``"paired"``); the automatic v and u ranges are those of the full model (the
    (v, x, u) form's
    :func:`~..bounds._auto_bounds_fu`), which hold f's spread, not the a = 0 ones;
    ``cycle`` the deterministic slip they start from (computed if not given).
    """
    a, D, k = p["a"], p["D"], p["k"]
    modes = _checked_modes(a, D, modes)
    base = _hermite_block(p, nv, nu, g, v_min_obs, cycle)
    sigma = math.sqrt(D / (2.0 * a)) if a > 0.0 else math.inf
    c = math.sqrt(a * D / 2.0)  # a sigma
    M = modes + 1
    asked = g.coupling or "auto"
    coupling, R, L, t_deficit = _mode_coupling(base, asked)
    G = _mode_generator(base, a, c, R, L, modes)
    ho = _mode_high_order(base.info.get("high_order"), M)
    leak, r_end = _mode_leak(base, a, c, k, R, t_deficit, modes)
    info = {
        "form": "full model, Hermite modes in f x 2-D (v, u = k x - f) blocks, u graded at F0",
        "modes": modes,
        "block": base.info,
        "sigma_f": sigma,
        "coupling": c,
        "order": base.info.get("order", 1),
        "direct_limit": HERMITE_DIRECT_LIMIT,
    }
    info["coupling"] = coupling
    info["coupling_end"] = r_end
    # "auto": central, re-solved with the paired coupling if its density is negative
    info["rebuild"] = (
        None if asked != "auto" else (p, nv, nu, modes, replace(g, coupling="paired"), v_min_obs)
    )
    return HermiteDiscretisation(
        base=base,
        modes=modes,
        generator=G,
        sigma=sigma,
        c=c,
        pin=int(base.pin * M),
        high_order=ho,
        leak_modes=leak,
        info=info,
    )


@dataclass
class HermiteSolution(FokkerPlanckSolution):
    """Stationary solution of the Hermite form.

    ``masses`` are the mode-0 masses (the (v, u) marginal, on the 2-D block's layout), so
    every observable of :class:`~.solution.FokkerPlanckSolution` reads as for a 2-D
    solution; ``modes`` holds all (N + 1, n_block) mode masses (mode-0 mass 1), and
    :meth:`joint_density_f` and :meth:`marginal` ("f") reconstruct the dependence on f.
    """

    modes: np.ndarray | None = None

    def joint_density_f(self, f: np.ndarray) -> np.ndarray:
        """Moving density ``p(v, u, f)`` on the block cells at the f values ``f`` (N m),
        1/((rad/s) (N m) (N m)), shape (nv, nu, f.size)."""
        d = self.disc
        phi = hermite_functions(np.asarray(f, float), d.sigma, d.modes)
        wv, wu = d.axes["v"].widths, d.axes["u"].widths
        rho = self.modes[:, : d.n_moving].reshape(d.modes + 1, *d.shape)
        rho = rho / (wv[:, None] * wu[None, :])
        return np.tensordot(rho, phi, axes=(0, 0))

    def marginal(self, name: str):
        """As :meth:`FokkerPlanckSolution.marginal`, and ``"f"`` and ``"x"`` (moving plus
        stuck, 240 cells: f on +-6 sigma, the mode masses' Hermite series; the spring extension
        x = (u + f)/k on the u range widened by 6 sigma, each u cell's modes integrated exactly
        over the cell)."""
        if name not in ("f", "x"):
            return super().marginal(name)
        d = self.disc
        if name == "f":
            e = np.linspace(-6.0 * d.sigma, 6.0 * d.sigma, 241)
            fc = 0.5 * (e[1:] + e[:-1])
            return e, self.modes.sum(axis=1) @ hermite_functions(fc, d.sigma, d.modes)
        k = d.params["k"]
        ue = d.axes["u"].edges
        # each mode's mass per u cell, moving (summed over v) plus stuck
        per_cell = np.empty((d.modes + 1, ue.size - 1))
        for n in range(d.modes + 1):
            moving, stuck = d.base.split(self.modes[n])
            per_cell[n] = moving.sum(axis=0) + (0.0 if stuck is None else stuck)
        e = np.linspace((ue[0] - 6.0 * d.sigma) / k, (ue[-1] + 6.0 * d.sigma) / k, 241)
        xc = 0.5 * (e[1:] + e[:-1])
        # int_{u_a}^{u_b} phi_n(k x - u) du / (u_b - u_a) = (G_n(k x - u_a) - G_n(k x - u_b)) / w
        # with G_0 the normal law's CDF and G_n = -sigma phi_(n-1) (d phi_(n-1)/df = -phi_n/sigma)
        f_lo = (k * xc[:, None] - ue[None, :]).ravel()
        phi = hermite_functions(f_lo, d.sigma, d.modes).reshape(d.modes + 1, xc.size, ue.size)
        G = np.empty_like(phi)
        G[0] = 0.5 * scipy_special.erfc(
            -f_lo.reshape(xc.size, ue.size) / (d.sigma * math.sqrt(2.0))
        )
        G[1:] = -d.sigma * phi[:-1]
        box = (G[:, :, :-1] - G[:, :, 1:]) / np.diff(ue)[None, None, :]
        return e, k * np.einsum("nj,nij->i", per_cell, box)

    @property
    def coords_f(self) -> tuple[str, ...]:
        """Coordinates of the reconstructed joint density."""
        return ("v", "u", "f")


def joint_density_minimum(sol, points: int = F_CHECK_POINTS) -> tuple[float, float]:
    """Most negative value of the reconstructed moving density p(v, u, f) over the block
    cells and ``points`` f values on +-6 sigma: (value, value / the largest one)."""
    d = sol.disc
    f = np.linspace(-6.0 * d.sigma, 6.0 * d.sigma, points)
    lo, hi = np.inf, 0.0
    for part in np.array_split(np.arange(d.shape[0]), max(1, d.shape[0] // 32)):
        phi = hermite_functions(f, d.sigma, d.modes)
        wv, wu = d.axes["v"].widths[part], d.axes["u"].widths
        rho = sol.modes[:, : d.n_moving].reshape(d.modes + 1, *d.shape)[:, part]
        dens = np.tensordot(rho / (wv[:, None] * wu[None, :]), phi, axes=(0, 0))
        lo, hi = min(lo, float(dens.min())), max(hi, float(dens.max()))
    return lo, lo / hi if hi > 0.0 else float("nan")

"""The Fokker-Planck equation as a py-pde PDE: the generator on a field in cell-index coordinates.

The state is one :class:`pde.ScalarField` on a :class:`pde.CartesianGrid` in *cell-index*
coordinates (py-pde grids are uniform; the physical v grid is graded, so the grid carries the
layout and the physics lives in the generator).  Its data are cell masses with the layout

* 1-D: ``(nv,)`` — the moving cells;
* 2-D: ``(nv + 1, nu)`` — plane 0 is the stuck density q(u) (zero where u >= F0), planes
  1..nv the moving cells;
* 3-D (v, x, u): ``(nv + n_q, nx, nu)``, the stuck unknowns of its (f, u) grid packed flat
  into the first ``n_q`` planes;
* the Hermite form of the full model: ``(N + 1, nv + 1, nu)`` — plane n is the masses of
  Hermite mode n in the 2-D (v, u) layout above (plane 0 the (v, u) marginal).

The evolution rate is the same sparse generator as the stationary solve, applied by a numba
CSR mat-vec in :meth:`FokkerPlanckPDE.make_evolution_rate` (the py-pde 0.59 hook).  The
steppers that integrate it are in :mod:`.steppers`, the driver :func:`~.evolution.evolve` in
:mod:`.evolution`.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from .discretisation import Discretisation
from .forms.hermite import HermiteDiscretisation

__all__ = ["FokkerPlanckPDE", "field_layout"]


def field_layout(disc: Discretisation) -> tuple[tuple[int, ...], np.ndarray]:
    """Field shape and, for each unknown, its flat index in the field data."""
    if isinstance(disc, HermiteDiscretisation):
        # unknown cell * (N + 1) + n (interleaved) -> plane n of the block's own layout
        bshape, bpos = field_layout(disc.base)
        M = disc.modes + 1
        pos = (np.arange(M)[None, :] * int(np.prod(bshape)) + bpos[:, None]).ravel()
        return (M, *bshape), pos
    if disc.dimension == 1:
        return disc.shape, np.arange(disc.n_unknowns)
    plane = int(np.prod(disc.shape[1:]))
    if disc.stuck_map is not None:
        # the (v, x, u) form keeps its stuck density on its own (f, u) grid: packed flat into
        # as many leading planes as it needs
        n_planes = -(-disc.n_stuck // plane)
        shape = (disc.shape[0] + n_planes, *disc.shape[1:])
        pos = np.empty(disc.n_unknowns, np.int64)
        pos[: disc.n_moving] = n_planes * plane + np.arange(disc.n_moving)
        pos[disc.n_moving :] = np.arange(disc.n_stuck)
        return shape, pos
    shape = (disc.shape[0] + 1, *disc.shape[1:])
    pos = np.empty(disc.n_unknowns, np.int64)
    pos[: disc.n_moving] = plane + np.arange(disc.n_moving)
    pos[disc.n_moving :] = np.flatnonzero(disc.stuck_mask.ravel())
    return shape, pos


def _embed(disc: Discretisation) -> tuple[tuple[int, ...], np.ndarray, sp.csr_matrix]:
    shape, pos = field_layout(disc)
    n = int(np.prod(shape))
    P = sp.csr_matrix((np.ones(pos.size), (pos, np.arange(pos.size))), shape=(n, pos.size))
    G = (P @ disc.generator @ P.T).tocsr()
    G.sort_indices()
    return shape, pos, G


def _make_csr_matvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, shape):
    """A numba-compiled ``y = G x`` on field data of ``shape`` (arrays frozen in the closure)."""
    n = indptr.size - 1

    @numba.njit(cache=False)
    def rate(state_data, t):
        x = state_data.ravel()
        out = np.empty(n)
        for r in range(n):
            s = 0.0
            for k in range(indptr[r], indptr[r + 1]):
                s += data[k] * x[indices[k]]
            out[r] = s
        return out.reshape(shape)

    return rate


def _make_defect(ho: dict[str, np.ndarray], n: int):
    """numba twin of :func:`~stickslip.fokker_planck.fluxes.high_order_defect` on
    vectors of length ``n`` (the face lists index them): the limited second-order flux
    corrections, van Albada limiter."""
    up, dn, uu = ho["up"], ho["dn"], ho["uu"]
    c1, c2 = ho["c1"].astype(float), ho["c2"].astype(float)
    nf = up.size

    @numba.njit(cache=False)
    def defect(x):
        out = np.zeros(n)
        for i in range(nf):
            mu, md, muu = x[up[i]], x[dn[i]], x[uu[i]]
            dd = md - mu
            du = mu - muu
            slope = du * dd * (du + dd) / (du * du + dd * dd) if du * dd > 0.0 else 0.0
            corr = c2[i] * (mu + 0.5 * slope) - c1[i] * mu
            out[dn[i]] += corr
            out[up[i]] -= corr
        return out

    return defect


def _high_order(disc) -> dict | None:
    """The limited second-order faces of a discretisation (None: first order only)."""
    if isinstance(disc, HermiteDiscretisation):
        return disc.high_order
    return disc.info.get("high_order")


try:
    from pde import PDEBase as _PDEBase
except ImportError:  # pragma: no cover - py-pde is a dependency
    _PDEBase = object


class FokkerPlanckPDE(_PDEBase):
    """py-pde equation ``dm/dt = G m + C(m)`` for the discrete Fokker-Planck generator.

    ``G`` is the first-order (monotone) generator and ``C`` the limited second-order transport
    correction of the discretisation, when it has one (``disc.info["high_order"]``): the same
    fluxes whose stationary point :func:`~stickslip.fokker_planck.solve_stationary` finds.

    Parameters
    ----------
    disc : Discretisation
        The discretisation (see :func:`~stickslip.fokker_planck.discretisation.discretise`).
    """

    check_implementation = True  # py-pde compares the numba rate with evolution_rate once

    def __init__(self, disc: Discretisation):
        super().__init__()
        self.disc = disc
        self.field_shape, self.positions, self.G = _embed(disc)
        ho = _high_order(disc)
        self._ho = (
            None
            if ho is None
            else {
                **{k: self.positions[ho[k]] for k in ("up", "dn", "uu")},
                "c1": ho["c1"],
                "c2": ho["c2"],
            }
        )

    @property
    def jacobian(self):
        """Jacobian of the rate in the field layout, 1/s: the generator (a constant sparse
        matrix) for the first-order rate; with the limited correction, a callable
        ``jac(t, y) = G + dC/dm(y)`` (exact, :func:`~.fluxes.high_order_jacobian`)."""
        if self._ho is None:
            return self.G.tocsc()
        from .fluxes import high_order_jacobian

        G, ho = self.G, self._ho

        def jac(t, y):
            return (G + high_order_jacobian(ho, np.ravel(y))).tocsc()

        return jac

    def rate_data(self, data: np.ndarray) -> np.ndarray:
        """numpy rate ``G m + C(m)`` on flat field data."""
        from .fluxes import high_order_defect

        x = np.ravel(data)
        y = self.G @ x
        if self._ho is not None:
            y = y + high_order_defect(self._ho, x)
        return y.reshape(np.shape(data))

    def evolution_rate(self, state, t: float = 0):
        """numpy evolution rate (used by py-pde's consistency check)."""
        out = state.copy()
        out.data[...] = self.rate_data(state.data)
        return out

    def make_evolution_rate(self, state, backend):
        """numba rate for py-pde's numba backend: a CSR mat-vec with the generator, plus the
        limited correction when the discretisation has one."""
        matvec = _make_csr_matvec(
            self.G.indptr.astype(np.int64),
            self.G.indices.astype(np.int64),
            self.G.data.astype(float),
            self.field_shape,
        )
        if self._ho is None:
            return matvec
        defect = _make_defect(self._ho, self.G.shape[0])  # faces already in field positions
        shape = self.field_shape

        @numba.njit(cache=False)
        def rate(state_data, t):
            return matvec(state_data, t) + defect(state_data.ravel()).reshape(shape)

        return rate

    @property
    def mass_positions(self) -> np.ndarray:
        """Field indices whose masses sum to the total mass: mode 0's plane for the Hermite
        form (the other modes integrate to zero over f), every unknown's otherwise."""
        stride = self.disc.modes + 1 if isinstance(self.disc, HermiteDiscretisation) else 1
        return self.positions[0::stride]

    # --- conversions ----------------------------------------------------------------------
    def make_grid(self):
        """A CartesianGrid in cell-index coordinates with the field shape."""
        import pde

        return pde.CartesianGrid(
            [(0.0, float(n)) for n in self.field_shape], list(self.field_shape)
        )

    def to_field(self, masses: np.ndarray):
        """ScalarField holding the unknowns ``masses`` in the field layout."""
        import pde

        data = np.zeros(int(np.prod(self.field_shape)))
        data[self.positions] = masses
        return pde.ScalarField(self.make_grid(), data.reshape(self.field_shape), label="mass")

    def from_field(self, fld) -> np.ndarray:
        """Unknown vector from a field (masses)."""
        return np.asarray(fld.data).ravel()[self.positions].copy()

"""The stationary solve of the Hermite form: GMRES with an incomplete LU in the interleaved
order of the modes, Newton on the limited v correction, the mode-count rerun and the
paired-coupling rebuild (:func:`solve_hermite`, :func:`solve_hermite_robust`); the form
itself is :mod:`.hermite`."""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from ...errors import ResolutionError, ResolutionWarning
from ..krylov import rate_scaled_residual
from .hermite import (
    HERMITE_DIRECT_LIMIT,
    HermiteDiscretisation,
    HermiteSolution,
    MAX_AUTO_MODES,
    MODES_STEP,
    NEGATIVE_MASS_TOL,
    TAIL_MODE_TOL,
    build_hermite,
    joint_density_minimum,
    tail_mode_amplitude,
)


#: The incomplete LU of the Hermite system in single precision (see
#: :func:`~.linear.incomplete_lu`); measured on the default grid: same GMRES steps.
ILU_SINGLE = True
#: The incomplete LU applied by compiled triangular solves (:class:`~..linear.CompiledFactor`) instead of SuperLU's own: faster, and one copy of the factor.
ILU_COMPILED = True
#: Order of the unknowns the incomplete LU is made in (:func:`ilu_order`): "u-major" or
#: "built".
ILU_ORDER = "u-major"
#: Flexible GMRES cycles stopped on their true rate-scaled residual inside the cycle
#: (:func:`~.krylov.gmres_cycle`): the single-precision ILU's rounding then no longer
#: floors a cycle, so no restart rebuilds the Krylov space (docs/fokker_planck_hermite.md).
KRYLOV_FLEXIBLE = True


def ilu_order(disc: HermiteDiscretisation) -> np.ndarray | None:
    """The order of the unknowns the incomplete LU is made in (:data:`ILU_ORDER`): "u-major"
    the moving cells u-major (v innermost), then the stuck cells, the modes of a cell
    together (innermost); "built": None (the interleaved order as built, v-major).  u-major
    halves the factor's time for the same GMRES steps (docs/fokker_planck_hermite.md)."""
    if ILU_ORDER == "built":
        return None
    nv, nu = disc.shape
    M = disc.modes + 1
    cells = np.concatenate(
        [np.arange(nv * nu).reshape(nv, nu).T.ravel(), np.arange(nv * nu, disc.n_block)]
    )
    return (cells[:, None] * M + np.arange(M)[None, :]).ravel()


#: Drop tolerance of the Hermite system's incomplete LU from MANY_MODES modes up, on systems
#: of at most MANY_MODES_MAX_UNKNOWNS: the fill between the modes of a cell grows with their
#: number, and at N = 10 on the default grid the factor at 2e-3 (1.3e7 entries against 2.1e7)
#: is cheaper to make than its extra GMRES steps cost; on the refine-2 grid it is not.
HERMITE_DROP_TOL_MANY = 2e-3
MANY_MODES = 8
MANY_MODES_MAX_UNKNOWNS = 1_000_000


def hermite_drop_tol(modes: int, n: int = 0) -> float:
    """The first drop tolerance of the incomplete LU at ``modes`` (N) on ``n`` unknowns:
    KRYLOV_DROP_TOL, or :data:`HERMITE_DROP_TOL_MANY` from :data:`MANY_MODES` modes up on at
    most :data:`MANY_MODES_MAX_UNKNOWNS` unknowns."""
    from ..linear import KRYLOV_DROP_TOL

    if modes >= MANY_MODES and n <= MANY_MODES_MAX_UNKNOWNS:
        return HERMITE_DROP_TOL_MANY
    return KRYLOV_DROP_TOL


def _krylov(G: sp.spmatrix, pin: int, order: np.ndarray | None = None, modes: int = 0):
    """The Krylov solver of the pinned Hermite system: the incomplete LU of
    :func:`~.linear.incomplete_lu` (no pivoting, in the order ``order`` of the unknowns,
    default as built; drop tolerance :func:`hermite_drop_tol` of the highest mode ``modes``,
    cut tenfold while singular; applied by compiled solves with :data:`ILU_COMPILED`; single
    precision with :data:`ILU_SINGLE`) preconditioning
    :func:`~.krylov.gmres_rate_scaled`, up to 4 KRYLOV_MAX_CYCLES cycles: with
    :data:`KRYLOV_FLEXIBLE` flexible cycles, each running to the solve's accept (checked in
    the cycle) or its restart; else plain ones, the first aiming at a relative residual of
    1e-3 and each further one 100x lower.  Returns (solve(b, x0, accept), info) as
    ``_factorise``; ``solve.precond`` is the preconditioner."""
    from ..krylov import krylov_solver
    from ..linear import _pinned_system, incomplete_lu

    A, _ = _pinned_system(G.tocsc(), pin)
    info: dict[str, Any] = {"method": "krylov", "iterations": 0}
    t0 = time.perf_counter()
    Ap = A if order is None else A[order][:, order].tocsc()
    ilu, drop = incomplete_lu(
        Ap,
        "the incomplete LU of the Hermite system",
        ILU_SINGLE,
        compiled=ILU_COMPILED,
        drop_tol=hermite_drop_tol(modes, A.shape[0]),
    )
    del Ap
    nnz = ilu.nnz if ILU_COMPILED else ilu.L.nnz + ilu.U.nnz
    info.update(
        factor_time=time.perf_counter() - t0,
        ilu_nnz=int(nnz),
        ilu_drop_tol=drop,
        ilu_precision="single" if ILU_SINGLE else "double",
        ordering="as built (v-major, mode innermost)"
        if order is None
        else "u-major, mode innermost",
    )
    if order is None or ILU_COMPILED:
        precond = ilu.solve if order is None else (lambda y: ilu.solve(y, order))
    else:

        def precond(y):
            out = np.empty_like(y)
            out[order] = ilu.solve(y[order])
            return out

    if KRYLOV_FLEXIBLE:  # a cycle runs to its accept (checked in the cycle) or its restart
        solve = krylov_solver(
            A,
            info,
            precond,
            rtol=1e-14,
            tighten=1.0,
            cycles=4,
            what="the Hermite system",
            advice="use fp.method = direct",
            flexible=np.float32 if ILU_SINGLE else np.float64,
            restart=hermite_restart(A.shape[0]),
        )
    else:
        solve = krylov_solver(
            A,
            info,
            precond,
            rtol=1e-3,
            tighten=1e-2,
            cycles=4,
            what="the Hermite system",
            advice="use fp.method = direct",
        )
    solve.precond = precond  # the incomplete LU, for other systems near this one (Newton)
    return solve, info


#: Memory of the flexible GMRES basis (bytes: a double and a single vector a step) above
#: which the restart is shortened below KRYLOV_RESTART on systems of at most
#: KRYLOV_BASIS_LARGE unknowns, so that the default grid at N = 10 stays within 1 GB (the
#: full KRYLOV_RESTART up to 4.2e5 unknowns).
KRYLOV_BASIS_BYTES = 3e8
#: Above this many unknowns (the refine-2 grids, 3 GB target) the basis cap is
#: KRYLOV_BASIS_BYTES_LARGE: at k = 0.12, N 10 (1.6e6 unknowns) the first solve stalled at
#: restart 40 and passes at 42.
KRYLOV_BASIS_LARGE = 1_000_000
KRYLOV_BASIS_BYTES_LARGE = 8e8
#: Shortest restart the basis cap gives: shorter cycles restart the plateau too often.
KRYLOV_MIN_RESTART = 40


def hermite_restart(n: int) -> int:
    """GMRES restart of the Hermite system of ``n`` unknowns: KRYLOV_RESTART, or fewer steps
    where their basis would exceed :data:`KRYLOV_BASIS_BYTES` (above
    :data:`KRYLOV_BASIS_LARGE` unknowns :data:`KRYLOV_BASIS_BYTES_LARGE`), at least
    :data:`KRYLOV_MIN_RESTART`."""
    from ..krylov import KRYLOV_RESTART

    cap = KRYLOV_BASIS_BYTES if n <= KRYLOV_BASIS_LARGE else KRYLOV_BASIS_BYTES_LARGE
    return int(max(min(KRYLOV_MIN_RESTART, KRYLOV_RESTART), min(KRYLOV_RESTART, cap // (12 * n))))


#: How the Krylov solve finds the limited second-order solution (``G m + C(m) = 0``):
#: "newton" (:func:`_newton`) or "defect-correction" (Anderson-mixed sweeps ``G m' = -C(m)``,
#: as the direct solve does).
HERMITE_NONLINEAR = "newton"
#: Rate-scaled residual of ``G m + C(m)`` at which Newton stops: the rates of the slow
#: stuck-phase cells count little in it, so it must be this small for the modes to agree with
#: the direct solve to its own 1e-9 in l1.
NEWTON_TOL = 1e-13
#: Floor of a Newton step's linear accept (below KRYLOV_ACCEPT, which the other solves keep).
NEWTON_ACCEPT_MIN = 1e-14
#: Each Newton step's linear solve is accepted at this fraction of the current residual
#: (inexact Newton), floored at the Krylov accept.
NEWTON_FORCING = 1e-3
#: Rate-scaled residual of the first-order solve that starts Newton: its steps refine it.
FIRST_ACCEPT = 1e-8
#: Most Newton steps before the defect correction takes over from the last iterate (a limiter
#: switching at a few faces can stall the iteration).
NEWTON_MAXITER = 12


def _newton(
    G: sp.spmatrix, ho: dict, pin: int, M: int, m: np.ndarray, solve, info: dict[str, Any]
) -> tuple[np.ndarray, int, float]:
    """The limited second-order stationary masses by Newton's method from ``m``.

    The limited correction ``C`` is homogeneous of degree one in the masses (van Albada's
    slope is), so ``C(m) = J(m) m`` with ``J`` its exact Jacobian
    (:func:`~..fluxes.high_order_jacobian`), and the Newton step from ``m_k`` is the
    null vector of ``G + J(m_k)``: the pinned system of that matrix, by flexible GMRES from
    ``m_k`` preconditioned by the incomplete LU of ``G`` (reused; ``solve.precond``), to the
    accept ``NEWTON_FORCING`` times the current residual.  Returns (m with unit mode-0 mass,
    steps, final rate-scaled residual of ``G m + C(m)``)."""
    from ..fluxes import high_order_defect, high_order_jacobian
    from ..linear import pinned_matrix
    from ..krylov import KRYLOV_MAX_CYCLES, gmres_rate_scaled

    G = G.tocsr()
    diag = G.diagonal()
    b = np.zeros(G.shape[0])
    b[pin] = 1.0
    flexible = np.float32 if ILU_SINGLE else np.float64

    def residual(y):
        return rate_scaled_residual(G @ y + high_order_defect(ho, y), diag, y)

    r = residual(m)
    it = 0
    for it in range(1, NEWTON_MAXITER + 1):
        # pinned in place: no copy of a large Newton matrix
        Ak = pinned_matrix((G + high_order_jacobian(ho, m)).tocsr(), pin, in_place=True)
        x, steps, _ = gmres_rate_scaled(
            Ak,
            b,
            m / m[pin],
            solve.precond,
            max(NEWTON_ACCEPT_MIN, NEWTON_FORCING * r),
            rtol=1e-14,
            tighten=1.0,
            max_cycles=4 * KRYLOV_MAX_CYCLES,
            flexible=flexible,
            restart=hermite_restart(G.shape[0]),
            what="a Newton step of the Hermite system",
            advice="use fp.method = direct",
        )
        info["iterations"] += steps
        info["solves"] = info.get("solves", 0) + 1
        m = x / float(x[0::M].sum())
        r = residual(m)
        if r <= NEWTON_TOL:
            break
    return m, it, r


def solve_hermite(
    disc: HermiteDiscretisation,
    method: str = "auto",
    x0: np.ndarray | None = None,
    warn: bool = True,
):
    """Stationary solution of the Hermite form: the null vector of the coupled operator
    (mode-0 mass 1), then the limited v correction of every block, by Newton's method
    (:func:`_newton`) with the Krylov method, by defect correction with the direct one.

    Parameters
    ----------
    disc : HermiteDiscretisation
    method : {"auto", "direct", "krylov"}
        SuperLU (nested dissection) or GMRES preconditioned by an incomplete LU without
        pivoting in the interleaved order, stopped on the rate-scaled residual (the solver of
        :func:`~.linear._factorise`); ``"auto"``: direct up to
        :data:`HERMITE_DIRECT_LIMIT` unknowns.
    x0 : ndarray, optional
        Start of the first Krylov solve (interleaved unknowns, e.g. a coarser grid's or
        fewer modes' solution); default zero.
    warn : bool
        Warn (:class:`~stickslip.errors.ResolutionWarning`) when the density's negative mode-0
        mass exceeds :data:`NEGATIVE_MASS_TOL`.

    Returns
    -------
    HermiteSolution
    """
    from ..fluxes import high_order_defect
    from ..linear import _factorise

    G = disc.generator
    n = G.shape[0]
    M = disc.modes + 1
    if method == "auto":
        method = "direct" if n <= HERMITE_DIRECT_LIMIT else "krylov"
    t0 = time.perf_counter()
    solve, info = (
        _krylov(G, disc.pin, ilu_order(disc), disc.modes)
        if method == "krylov"
        else _factorise(G, disc.pin, method)
    )
    b = np.zeros(n)
    b[disc.pin] = 1.0
    newton = disc.high_order is not None and method == "krylov" and HERMITE_NONLINEAR == "newton"
    x = solve(b, x0, FIRST_ACCEPT) if newton else solve(b, x0)
    if not np.all(np.isfinite(x)):
        raise ResolutionError("Fokker-Planck: the pinned Hermite system is singular")
    mass0 = lambda y: float(y[0::M].sum())  # noqa: E731  (total mass: mode 0's)
    m0 = x / mass0(x)
    m = m0
    ho = disc.high_order
    sweeps = ho is not None
    if newton:
        m, info["dc_iterations"], info["newton_residual"] = _newton(
            G, ho, disc.pin, M, m0, solve, info
        )
        info["nonlinear"] = "newton"
        sweeps = info["newton_residual"] > NEWTON_TOL  # stalled: sweeps from where it got
        if sweeps:
            info["nonlinear"] = "newton, then defect correction"
    if sweeps:
        m = _defect_correction_sweeps(disc, solve, m, m0, info)
    wall = time.perf_counter() - t0
    Gm = G @ m
    if ho is not None:
        Gm = Gm + high_order_defect(ho, m)
    resid = rate_scaled_residual(Gm, G.diagonal(), m)
    sol, negative = _hermite_solution(disc, m, method, wall, resid, info)
    if warn and negative > NEGATIVE_MASS_TOL:
        warnings.warn(
            f"Fokker-Planck: the Hermite form's density has negative parts of mass "
            f"{negative:.2g} (limit {NEGATIVE_MASS_TOL:g}): this grid does not resolve "
            f"the scene; raise fp.nv and fp.nu, or use "
            f"fp.form = xu",
            ResolutionWarning,
            stacklevel=5,
        )
    return sol


def _defect_correction_sweeps(
    disc: HermiteDiscretisation, solve, m: np.ndarray, m0: np.ndarray, info: dict
) -> np.ndarray:
    """The limited v correction by defect correction (Anderson-accelerated) from ``m``: the
    direct method's way, and the Krylov method's where Newton stalled.  ``m0`` is the
    first-order null vector (unit mode-0 mass); records its counts in ``info``."""
    from ..stationary import DC_TOL, _defect_correction

    M = disc.modes + 1
    info.setdefault("nonlinear", "defect correction")
    m, info["dc_iterations"], info["dc_change"] = _defect_correction(
        solve,
        disc.high_order,
        m0,
        disc.pin,
        DC_TOL,
        200,
        start=m,
        mass=lambda y: float(y[0::M].sum()),  # total mass: mode 0's
    )
    if info["dc_change"] > 1e3 * DC_TOL:
        warnings.warn(
            f"Fokker-Planck: defect correction stopped at a change "
            f"{info['dc_change']:.2g} after {info['dc_iterations']} iterations",
            RuntimeWarning,
            stacklevel=4,
        )
    return m


def _hermite_solution(
    disc: HermiteDiscretisation, m: np.ndarray, method: str, wall: float, resid: float, info: dict
) -> tuple[HermiteSolution, float]:
    """The solution object of the interleaved unknowns ``m`` with its ``stats`` (the solve's
    counters ``info``, wall time s, rate-scaled residual) and its negative mode-0 mass."""
    G = disc.generator
    n = G.shape[0]
    M = disc.modes + 1
    modes = disc.mode_masses(m).copy()
    modes /= modes[0].sum()
    m_phys = modes[0].copy()
    sol = HermiteSolution(disc, m_phys, modes=modes)
    negative = float(-m_phys[m_phys < 0.0].sum())
    vc = disc.axes["v"].centers
    nm = disc.n_moving
    vrow = np.repeat(vc, disc.shape[1])
    vw = modes[:, :nm] @ vrow  # sum v m_n per mode: 0 for n >= 1 (f's law per slip exact)
    pv = m_phys[:nm].reshape(disc.shape).sum(axis=1)
    jmin, jrel = (
        joint_density_minimum(sol) if math.isfinite(disc.sigma) else (float("nan"), float("nan"))
    )
    sol.stats = {
        "dimension": 3,
        "form": disc.info["form"],
        "grid": {"v": disc.shape[0], "u": disc.shape[1], "modes": disc.modes},
        "refine": float(disc.info.get("refine", 1.0)),
        "unknowns": int(n),
        "active_unknowns": int(n),
        "moving_unknowns": int(nm * M),
        "stuck_unknowns": int(disc.n_stuck * M),
        "nnz": int(G.nnz),
        "method": method,
        "wall_time": wall,
        "residual": resid,
        "mass_error": float(abs(m_phys.sum() - 1.0)),
        "min_density": float(m_phys.min()),
        "negative_mass": negative,
        "velocity_pdf_min": float(pv.min()),
        "joint_density_min": jmin,
        "joint_density_min_relative": jrel,
        "boundary_mass": sol.boundary_mass(),
        "mean_velocity_defect": float(disc.leak_modes @ m / m[0::M].sum()),
        "f_variance_error": float(2.0 * vw[2] / vw[0]) if disc.modes >= 2 else 0.0,
        "mode_velocity_moments": (vw[1:] / vw[0]).tolist(),
        "mode_masses": modes.sum(axis=1).tolist(),
        "tail_mode_amplitude": tail_mode_amplitude(modes, disc.shape),
        "modes": disc.modes,
        "modes_rule": disc.info.get("modes_rule", f"fp.modes = {disc.modes}"),
        **{key: v for key, v in info.items() if key != "method"},
    }
    return sol, negative


def solve_hermite_robust(
    disc: HermiteDiscretisation, method: str = "auto", x0: np.ndarray | None = None
) -> HermiteSolution:
    """:func:`solve_hermite` with the automatic coupling and, where the mode count is the
    automatic one (:func:`auto_modes`), its a-posteriori check.

    The coupling: the central one (the more accurate at the paper's parameters), and where its
    density has negative parts above :data:`NEGATIVE_MASS_TOL` (coarse v cells or a = 1000 at
    V = 1, where the central coupling no longer cancels the u diffusion) the paired one
    (:func:`paired_coupling`), which keeps that cancellation.  Warns if the answer is still
    negative (``stats["central_negative_mass"]`` records the first solve); the automatic form
    of :func:`~.stationary.solve_stationary` then answers with the (v, x, u) finite volumes.

    The modes: while the last mode's far-tail amplitude (:func:`tail_mode_amplitude`) is above
    :data:`TAIL_MODE_TOL` (and the density non-negative within :data:`NEGATIVE_MASS_TOL`), the
    scene is solved again with :data:`MODES_STEP` more modes (up to :data:`MAX_AUTO_MODES`),
    started from the last solution; ``stats["modes_rule"]`` says why
    the answer has the modes it has.
    """
    sol = _solve_coupling(disc, method, x0)
    info = disc.info
    tried = []
    # (a density negative beyond NEGATIVE_MASS_TOL is not the truncation: the grid, see the
    # coupling above; more modes do not cure it, measured at a = 1000, V = 1)
    while (
        info.get("modes_auto")
        and sol.disc.modes < MAX_AUTO_MODES
        and sol.stats["tail_mode_amplitude"] > TAIL_MODE_TOL
        and sol.stats["negative_mass"] <= NEGATIVE_MASS_TOL
    ):
        tried.append((sol.disc.modes, sol.stats["tail_mode_amplitude"]))
        p, nv, nu, g, v_min_obs = info["build"]
        N = min(MAX_AUTO_MODES, sol.disc.modes + MODES_STEP)
        new = build_hermite(p, nv, nu, N, g, v_min_obs)
        _carry_build_info(new, info)
        start = np.zeros((new.n_block, N + 1))
        start[:, : sol.disc.modes + 1] = sol.modes.T
        start = start.ravel()
        sol = _solve_coupling(new, method, start / start[new.pin])
        info = new.info
    if tried:
        sol.stats["modes_rule"] = (
            info["modes_rule"] + "; raised to " + str(sol.disc.modes) + " as the last mode's "
            "far-tail amplitude was "
            + ", ".join(f"{a:.2g} at N = {n}" for n, a in tried)
            + f" (> {TAIL_MODE_TOL:g})"
        )
    elif info.get("modes_auto"):
        sol.stats["modes_rule"] = (
            info["modes_rule"] + "; the last mode's far-tail amplitude "
            f"{sol.stats['tail_mode_amplitude']:.2g}"
            + (
                f" <= {TAIL_MODE_TOL:g}"
                if sol.stats["tail_mode_amplitude"] <= TAIL_MODE_TOL
                else f" (> {TAIL_MODE_TOL:g}, at the most modes)"
            )
        )
    return sol


#: What a rebuilt Hermite discretisation (more modes, or the paired coupling) keeps of the
#: one it replaces: how its modes were chosen and how to build it again.
_BUILD_INFO_KEYS = ("modes_rule", "modes_auto", "build", "refine")


def _carry_build_info(new: HermiteDiscretisation, info: dict) -> None:
    """Copy :data:`_BUILD_INFO_KEYS` of ``info`` into the rebuilt ``new.info``."""
    new.info.update({key: info[key] for key in _BUILD_INFO_KEYS if key in info})


def _solve_coupling(disc: HermiteDiscretisation, method: str, x0=None) -> HermiteSolution:
    """:func:`solve_hermite` with the automatic coupling (see :func:`solve_hermite_robust`)."""
    rebuild = disc.info.get("rebuild")
    sol = solve_hermite(disc, method, x0=x0, warn=rebuild is None)
    if rebuild is None or sol.stats["negative_mass"] <= NEGATIVE_MASS_TOL:
        return sol
    first = sol.stats["negative_mass"]
    paired = build_hermite(*rebuild)
    _carry_build_info(paired, disc.info)
    sol = solve_hermite(paired, method)
    sol.stats["central_negative_mass"] = first
    return sol

"""Stationary solve: the null vector of the discrete generator, and the observables from it."""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..blas import single_blas_thread
from ..errors import ResolutionError, ResolutionWarning
from ..inputs import stationary_arguments
from .discretisation import Discretisation, discretise, grid_spec, mean_velocity_identity_defect
from .linear import _factorise
from .krylov import KRYLOV_ACCEPT, rate_scaled_residual
from .solution import FokkerPlanckSolution, _has_sliding_f_law
from .widening import (
    BOUNDARY_MASS_TOL,
    F_EDGE_TOL,
    F_VARIANCE_TOL,
    F_WIDEN_FUTILE,
    F_WIDEN_GAIN,
    LEAK_TOL,
    _boundary_excess,
    _edge_excess,
    _f_sum,
    _leaky_sides,
    _smearing,
    _widen,
)


__all__ = ["solve_stationary", "stationary_masses"]


#: Above this many unknowns the automatic method is Krylov (GMRES + ILU) instead of SuperLU, for
#: a 3-D form that sets no limit of its own (``disc.info["direct_limit"]``, as (v, x, u) does).
DIRECT_LIMIT = 30_000


#: The same for the 1-D and 2-D forms, whose sparse LU stays cheap (band-like fill) while the
#: graded u grid of the 2-D form makes ILU-GMRES slow.
DIRECT_LIMIT_2D = 400_000


#: The defect correction's stopping change |Phi(m) - m|_1 (masses summing to one): the
#: accuracy a limited second-order stationary solution is converged to.
DC_TOL = 1e-9


def _restrict(G: sp.spmatrix, pin: int, high_order: dict | None, active: np.ndarray):
    """The closed sub-generator on ``active``, with the pinned unknown and the high-order face
    lists renumbered into it (all three cells of every face stencil are active)."""
    n = G.shape[0]
    sub = G.tocsc()[:, active]
    inside = np.zeros(n, bool)
    inside[active] = True
    outflow = sub[~inside]
    if outflow.nnz and np.abs(outflow.data).max() > 0.0:
        raise AssertionError("active set is not closed")  # a bug, not input
    where = np.full(n, -1, np.int64)
    where[active] = np.arange(active.size)
    if where[pin] < 0:
        raise AssertionError("pinned unknown is not active")
    ho = None
    if high_order is not None:
        ho = dict(high_order)
        for key in ("uu", "up", "dn"):
            ho[key] = where[high_order[key]]
            if ho[key].size and ho[key].min() < 0:
                raise AssertionError("high-order stencil leaves the active set")
    return sub[active].tocsc(), int(where[pin]), ho


@single_blas_thread
def stationary_masses(
    G: sp.spmatrix,
    pin: int,
    method: str = "direct",
    tol: float = 1e-12,
    high_order: dict | None = None,
    dc_tol: float = DC_TOL,
    dc_maxiter: int = 200,
    active: np.ndarray | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Null vector of the generator, normalised to unit mass.

    Parameters
    ----------
    G : sparse matrix
        Generator (columns summing to zero).
    pin : int
        Unknown fixed to 1 in place of its equation (must be recurrent, i.e. carry mass).
    method : {"direct", "krylov"}
        SuperLU (``splu``, nested-dissection order) or GMRES preconditioned by an incomplete
        LU in the layout's order (drop tolerance :data:`KRYLOV_DROP_TOL`).
    tol : float
        Smallest relative residual a GMRES cycle aims at; a Krylov solve stops once its
        rate-scaled residual is below :data:`KRYLOV_ACCEPT` (or, inside the defect
        correction, :data:`DC_FORCING` times the last change).
    high_order : dict, optional
        Face lists of the limited second-order transport correction (see
        :func:`~stickslip.fokker_planck.discretisation.high_order_defect`).  Then the
        nonlinear stationary equation ``G m + C(m) = 0`` is solved by defect correction
        ``G m_{k+1} = -C(m_k)`` from the first-order null vector, with the factorisation of
        ``G`` reused and Anderson acceleration, until ``|m_{k+1} - m_k|_1 <= dc_tol``.
    active : ndarray of int, optional
        The unknowns that can carry mass (the rest are transient: no transition leads from
        these into them); the solve is restricted to them and the rest get zero mass.

    Returns
    -------
    m : ndarray
        Masses summing to one (before clipping of round-off negatives).
    info : dict
        ``method``, ``iterations`` (Krylov), ``dc_iterations``, ``dc_change``, ``min_raw``.
    """
    n = G.shape[0]
    if active is not None and active.size < n:
        # solve (factorisation, defect correction, Anderson history) on the active cells only
        active = np.asarray(active, np.int64)
        Ga, pin_a, ho_a = _restrict(G, pin, high_order, active)
        m_a, info = _null_vector(Ga, pin_a, method, tol, ho_a, dc_tol, dc_maxiter)
        m = np.zeros(n)
        m[active] = m_a
        return m, info
    return _null_vector(G, pin, method, tol, high_order, dc_tol, dc_maxiter)


def _null_vector(G, pin, method, tol, high_order, dc_tol, dc_maxiter):
    n = G.shape[0]
    solve, info = _factorise(G, pin, method, tol)
    b = np.zeros(n)
    b[pin] = 1.0
    m = solve(b)
    if not np.all(np.isfinite(m)):
        raise ResolutionError(
            "Fokker-Planck: the pinned system is singular (no recurrent "
            "pinned cell); try a different grid"
        )
    m0 = m / m.sum()
    m = m0
    if high_order is not None:
        m, info["dc_iterations"], info["dc_change"] = _defect_correction(
            solve, high_order, m0, pin, dc_tol, dc_maxiter
        )
        if info["dc_change"] > 1e3 * dc_tol:
            warnings.warn(
                f"Fokker-Planck: defect correction stopped at a change "
                f"{info['dc_change']:.2g} after {info['dc_iterations']} iterations",
                RuntimeWarning,
                stacklevel=4,
            )
    info["min_raw"] = float(m.min())
    return m, info


def clip_negative_masses(m: np.ndarray, limited: bool) -> tuple[np.ndarray, float]:
    """The masses of a stationary solve with their negative entries set to zero, or an error.

    Parameters
    ----------
    m : ndarray
        Raw masses (summing to one).
    limited : bool
        Whether ``m`` is the fixed point of the limited second-order scheme (defect
        correction) rather than the null vector of the first-order generator.

    Returns
    -------
    m : ndarray
        The masses with negatives clipped (not renormalised).
    negative_mass : float
        The total clipped, i.e. the sum of the negative entries' magnitudes.

    Raises
    ------
    ResolutionError
        First order: an entry below -1e-10 times the largest mass (the generator's null vector
        is non-negative exactly, so only round-off of the linear solve may be negative).
        Limited: a clipped total above :data:`DC_TOL`.  That fixed point need not be
        non-negative exactly and is converged only to DC_TOL in l1, so negatives within that
        accuracy are the method's, not a failed solve (measured: -2.6e-13 in one cell against
        a largest mass of 6.8e-4, k = 0.9 on a 3-D grid of 1.9e7 cells, which the per-entry
        first-order bound rejected after 91 min of solving).
    """
    negative_mass = float(-m[m < 0.0].sum())
    if limited:
        if negative_mass > DC_TOL:
            raise ResolutionError(
                f"Fokker-Planck: the limited (second-order) stationary solution has a negative "
                f"mass {negative_mass:.3g} in total, above its convergence tolerance {DC_TOL:.0e} "
                f"(the first-order grid, grid['order'] = 1, is non-negative exactly)"
            )
    elif m.min() < -1e-10 * m.max():
        raise ResolutionError(
            f"Fokker-Planck: stationary solve gave a negative mass {m.min():.3g} (max "
            f"{m.max():.3g}); the linear solve is inaccurate (try fp.method = direct)"
        )
    return np.maximum(m, 0.0), negative_mass


#: Depth of the Anderson acceleration of the defect correction (previous iterates kept).
ANDERSON_DEPTH = 8


#: Accuracy of an iterative inner solve of the defect correction, as a rate-scaled residual
#: per unit of the last change |Phi(m) - m|_1 (floored at KRYLOV_ACCEPT): early sweeps, whose
#: change is far above the target, need no 1e-12 solves.
DC_FORCING = 1e-4


def _defect_correction(
    solve, ho: dict, m0: np.ndarray, pin: int, tol: float, maxiter: int, *, start=None, mass=np.sum
):
    """Solve ``G m + C(m) = 0``, sum m = 1, by the fixed point ``m = Phi(m)``,
    ``G Phi(m) = -C(m)`` (factorisation of G reused), with Anderson acceleration
    (:func:`anderson_fixed_point`).  The limited correction ``C`` makes the plain iteration a
    slow contraction (80-200 iterations on the 3-D grids); Anderson mixing cuts that to a few
    tens.  ``start``: the first iterate (default ``m0``); ``mass``: the total mass of a vector
    (the Hermite form's is its mode 0's).  Returns (m, iterations, last change |Phi(m) - m|_1).
    """
    from .fluxes import high_order_defect

    last = [None]

    def phi(m, accept):
        rhs = -high_order_defect(ho, m)
        rhs[pin] = 0.0
        # for an iterative solve: the previous sweep's solution as the start (consecutive
        # right-hand sides differ little) and an accuracy that follows the iteration's change
        # (a direct solve ignores both)
        x = last[0] = solve(rhs, last[0], accept)
        return x + (1.0 - mass(x)) * m0  # the null direction fixed by unit mass

    m_start = m0 if start is None else start
    return anderson_fixed_point(phi, m_start, tol, maxiter, getattr(solve, "iterative", False))


def anderson_fixed_point(phi, m0: np.ndarray, tol: float, maxiter: int, iterative: bool = False):
    """Fixed point ``m = phi(m)`` by Anderson mixing (Walker & Ni 2011, type II) of the last
    :data:`ANDERSON_DEPTH` iterates, stopped at ``|phi(m) - m|_1 <= tol``.

    ``phi(m, accept)`` evaluates the map; ``accept`` is the accuracy an iterative inner solve
    may stop at (:data:`DC_FORCING` times the last change, floored at
    :data:`KRYLOV_ACCEPT`; ``iterative = True`` re-judges the stop on a full-accuracy
    evaluation).  A mixed step whose change grows by more than 2x is dropped for the plain
    one and the history restarted, so the iteration never does worse than the plain fixed
    point.  Returns (m, iterations, last change).
    """
    m = m0
    n = m0.size
    # history of differences in ring buffers (rows), with their Gram matrix kept up to date:
    # each step costs O(depth n) instead of an O(depth^2 n) least-squares solve of n x depth
    dF = np.zeros((ANDERSON_DEPTH, n))
    dG = np.zeros((ANDERSON_DEPTH, n))
    gram = np.zeros((ANDERSON_DEPTH, ANDERSON_DEPTH))
    stored = head = 0
    f_old = g_old = None
    change = np.inf
    best = np.inf
    it = 0
    for it in range(1, maxiter + 1):
        accept = max(DC_FORCING * min(change, 1.0), KRYLOV_ACCEPT)
        g = phi(m, accept)
        f = g - m
        change = float(np.abs(f).sum())
        if change <= tol and iterative and accept > KRYLOV_ACCEPT:
            # the stop is judged on a solve at full accuracy (Anderson can cut the change
            # 100-fold in one sweep, so the last solve's looser tolerance may not do)
            g = phi(m, KRYLOV_ACCEPT)
            f = g - m
            change = float(np.abs(f).sum())
        if change <= tol:
            m = g
            break
        if f_old is not None:
            np.subtract(f, f_old, out=dF[head])
            np.subtract(g, g_old, out=dG[head])
            gram[head, :] = gram[:, head] = dF @ dF[head]
            head = (head + 1) % ANDERSON_DEPTH
            stored = min(stored + 1, ANDERSON_DEPTH)
        f_old, g_old = f, g
        if change > 2.0 * best:  # mixing diverging: plain step, fresh history
            stored = head = 0
            m = g
            continue
        best = min(best, change)
        if stored:
            # min |f - dF^T gam|: normal equations, solved by least squares so that nearly
            # dependent history columns (late iterations) do not blow up gam; rcond 1e-12 on
            # the Gram matrix drops directions below 1e-6 of dF's largest singular value
            gam, *_ = np.linalg.lstsq(gram[:stored, :stored], dF[:stored] @ f, rcond=1e-12)
            m = g - gam @ dG[:stored]
        else:
            m = g
    return m, it, change


def _run(disc: Discretisation, method: str) -> FokkerPlanckSolution:
    from .forms.hermite import HermiteDiscretisation
    from .forms.hermite_solve import solve_hermite_robust

    if isinstance(disc, HermiteDiscretisation):
        return solve_hermite_robust(disc, method)
    G = disc.generator
    n = G.shape[0]
    auto = method == "auto"
    if auto:
        limit = disc.info.get("direct_limit")
        if limit is None:
            limit = DIRECT_LIMIT_2D if disc.dimension <= 2 else DIRECT_LIMIT
        n_solved = n if disc.active is None else len(disc.active)
        method = "direct" if n_solved <= limit else "krylov"
    t0 = time.perf_counter()
    ho = disc.info.get("high_order")
    failure = None

    def masses():
        nonlocal method, failure
        try:
            return stationary_masses(G, disc.pin, method, high_order=ho, active=disc.active)
        except ResolutionError as exc:
            if not (auto and method == "krylov"):
                raise
            # the automatic choice falls back on the direct solve, which cannot fail this way
            # (but needs far more memory on large grids, hence the warning)
            method, failure = "direct", str(exc)
            warnings.warn(
                f"{exc}; solving directly instead (SuperLU)", RuntimeWarning, stacklevel=5
            )
            return stationary_masses(G, disc.pin, method, high_order=ho, active=disc.active)

    m, info = masses()
    # a pinned cell with almost no mass makes the system ill-conditioned: re-pin at the maximum
    if m[disc.pin] < 1e-8 * m.max():
        disc.pin = int(np.argmax(m))
        m, info = masses()
        info["repinned"] = True
    if failure is not None:
        info["krylov_failure"] = failure
    wall = time.perf_counter() - t0
    Gm = G @ m
    if ho is not None:
        from .fluxes import high_order_defect

        Gm = Gm + high_order_defect(ho, m)
    resid = rate_scaled_residual(Gm, G.diagonal(), m)
    min_raw = info.pop("min_raw")
    m, negative_mass = clip_negative_masses(m, limited=ho is not None)
    m /= m.sum()
    sol = FokkerPlanckSolution(disc, m)
    grid = {name: ax.n for name, ax in disc.axes.items()}
    sol.stats = {
        "dimension": disc.dimension,
        "form": disc.info.get("form"),
        "grid": grid,
        "refine": float(disc.info.get("refine", 1.0)),
        "unknowns": int(n),
        # cells that can carry stationary mass (the (v, x, u) band; all cells otherwise)
        "active_unknowns": int(n if disc.active is None else len(disc.active)),
        "moving_unknowns": int(disc.n_moving),
        "stuck_unknowns": int(disc.n_stuck),
        "nnz": int(G.nnz),
        "method": method,
        "wall_time": wall,
        "residual": resid,
        "mass_error": float(abs(m.sum() - 1.0)),
        "min_density": min_raw,
        "negative_mass": negative_mass,
        "boundary_mass": sol.boundary_mass(),
        "mean_velocity_defect": mean_velocity_identity_defect(disc, m),
        **{k: v for k, v in info.items() if k != "method"},
    }
    if _has_sliding_f_law(disc):
        # exact-law check of f per unit slip: the grid's smearing of f (see sliding_f_moments)
        sol.stats["f_variance_error"] = sol.sliding_f_moments()[2]
    return sol


@single_blas_thread
def solve_stationary(
    scene,
    V: float | None = None,
    grid: dict[str, Any] | None = None,
    method: str | None = None,
    check: str = "auto",
) -> FokkerPlanckSolution:
    """Stationary Fokker-Planck density of a scene at one drive.

    Parameters
    ----------
    scene : stickslip.scene.Scene, str or Path
        The scene (or a preset name / TOML path, loaded with :func:`~stickslip.load_scene`);
        its effects choose the form (1-D CIR, 2-D (v, u), 3-D (v, x, u)) and ``scene.fp`` the
        grid (0 = automatic).
    V : float, optional
        Drive velocity in rad/s, finite and > 0 (default: the scene's first drive).
    grid : dict, optional
        Grid overrides, see :func:`~stickslip.fokker_planck.discretisation.discretise`.
    method : {"auto", "direct", "krylov"}, optional
        Linear solver; default the scene's ``fp.method``.
    check : {"auto", "warn", "off"}
        Boundary-mass check.  ``"auto"``: with automatic bounds, widen any side holding more
        than :data:`BOUNDARY_MASS_TOL` of the mass or holding back more than
        :data:`LEAK_TOL` of V (up to 4 times), then warn; with given bounds, warn.  The f
        band of the (v, x, u) form is not widened when f is smeared from the start
        (:data:`F_WIDEN_FUTILE`) or once a widening failed to cut an f side's excess
        :data:`F_WIDEN_GAIN`-fold (smearing, not truncation); its edges warn above
        :data:`F_EDGE_TOL` and name the grid to refine.

    Returns
    -------
    FokkerPlanckSolution
        ``stats["form_answered"]`` names the form whose solution this is (``"cir"``,
        ``"vu"``, ``"hermite"`` or ``"xu"``) and ``stats["form_reason"]`` why.  The full
        model's automatic form (``fp.form = auto``) is the Hermite form; where its density's
        negative mode-0 mass stays above :data:`~.hermite.NEGATIVE_MASS_TOL` after its paired
        coupling, the scene is solved again with the (v, x, u) finite volumes on their
        automatic grid (``fp.nv`` and ``fp.refine`` kept), which are non-negative by
        construction, and ``stats["hermite_attempt"]`` records the discarded Hermite solve
        (its negative mass, couplings and time).

    Raises
    ------
    SceneError
        A bad argument (:class:`~stickslip.errors.InputTypeError` for one of the wrong kind),
        see :mod:`stickslip.inputs`.
    ResolutionError
        If the scene has no Fokker-Planck form here, or the grid is unusable.
    """
    from .discretisation import choose_dimension

    scene, V, grid, method = stationary_arguments(scene, V, grid, method, check)
    t0 = time.perf_counter()
    auto_form = (
        choose_dimension(scene) == 3
        and not (grid or {}).get("coords")
        and (scene.fp.get("form") or "auto") == "auto"
    )
    if not auto_form:
        sol = _solve_checked(scene, V, grid, method, check)
        sol.stats.setdefault(
            "form_reason",
            "the form asked for (fp.form, grid coords) or the only form of the scene's effects",
        )
    else:
        sol = _solve_auto_full_model(scene, V, grid, method, check)
    sol.stats["total_time"] = time.perf_counter() - t0
    return sol


#: Grid keys of the Hermite form that the (v, x, u) fallback of the automatic form drops
#: (their meaning differs there, or they do not exist).
_HERMITE_ONLY_KEYS = ("nu", "modes", "coupling")


#: Appended to the warnings of the automatic form's (v, x, u) fallback, whose keys they name.
FALLBACK_NOTE = (
    " (in the (v, x, u) finite volumes that answered for the automatic form, "
    "whose Hermite density was negative; set fp.form = xu to use their keys)"
)


def _solve_auto_full_model(scene, V, grid, method, check) -> FokkerPlanckSolution:
    """The automatic full-model form: the Hermite form, and the (v, x, u) finite volumes where
    the Hermite density stays negative beyond NEGATIVE_MASS_TOL or its solve fails (a
    :class:`ResolutionError`, e.g. GMRES not converging at a hard corner; its warnings are
    then dropped)."""
    import dataclasses
    from types import MappingProxyType

    from .forms.hermite import NEGATIVE_MASS_TOL

    c0, w0 = time.process_time(), time.perf_counter()
    asked = dict(grid or {})
    failure = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            sol = _solve_checked(scene, V, grid, method, check)
        except ResolutionError as exc:
            failure = " ".join(str(exc).split())
    negative = None if failure else sol.stats["negative_mass"]
    if failure is None and negative <= NEGATIVE_MASS_TOL:
        for w in caught:  # the Hermite answer stands: its warnings are the user's
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        first = sol.stats.get("central_negative_mass")
        sol.stats["form_reason"] = (
            "automatic: the Hermite form, its negative mode-0 mass "
            f"{negative:.2g} within {NEGATIVE_MASS_TOL:g}"
            + (f" (paired coupling; the central one gave {first:.2g})" if first is not None else "")
        )
        return sol
    if failure is None:
        attempt = {
            "negative_mass": negative,
            "central_negative_mass": sol.stats.get("central_negative_mass"),
            "coupling": sol.disc.info.get("coupling"),
            "joint_density_min_relative": sol.stats.get("joint_density_min_relative"),
            "unknowns": sol.stats["unknowns"],
            "grid": sol.stats["grid"],
        }
        why = (
            f"the Hermite form's density stayed negative (mode-0 mass {negative:.2g} > "
            f"{NEGATIVE_MASS_TOL:g}, {attempt['coupling']} coupling)"
        )
    else:
        attempt = {"error": failure}
        why = f"the Hermite solve failed ({failure})"
    attempt.update(wall_time=time.perf_counter() - w0, cpu_time=time.process_time() - c0)
    fp = {k: v for k, v in scene.fp.items() if k not in _HERMITE_ONLY_KEYS}
    fp["form"] = "xu"
    scene_xu = dataclasses.replace(scene, fp=MappingProxyType(fp))
    grid_xu = {k: v for k, v in asked.items() if k not in _HERMITE_ONLY_KEYS}
    grid_xu["coords"] = "xu"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = _solve_checked(scene_xu, V, grid_xu, method, check)
    for w in caught:  # the fallback's own warnings name the (v, x, u) keys: say whose they are
        warnings.warn_explicit(f"{w.message}{FALLBACK_NOTE}", w.category, w.filename, w.lineno)
    sol.stats["hermite_attempt"] = attempt
    sol.stats["form_reason"] = (
        f"automatic: {why}, so the (v, x, u) finite volumes answered (non-negative by construction)"
    )
    return sol


def _widened(scene, V, grid, method, check, disc, sol) -> FokkerPlanckSolution:
    """The solve after up to 4 widenings of the bounds its density reaches (``check="auto"``;
    ``"warn"``: ``sol`` itself)."""
    # the f band of the (v, x, u) form: not widened for an f law smeared from the start
    # (F_WIDEN_FUTILE), nor once a widening of it did not cut the f sides' excess
    # F_WIDEN_GAIN-fold (smearing, not truncation); a widening of it that raised that
    # excess is undone (V = 1e-5 on the stability grid: f_min leak 3.3 % -> 5.8 % of V)
    band = disc.coords == ("v", "x", "u")
    fvar0 = sol.stats.get("f_variance_error")
    keep_f = band and fvar0 is not None and fvar0 > F_WIDEN_FUTILE
    f_widened = 0.0  # the f excess before a widening of the f band (0: none)
    before = None
    for attempt in range(4):
        bad = _edge_excess(sol)
        f_now = _f_sum(bad)
        if band and f_widened > 0.0 and f_now > f_widened / F_WIDEN_GAIN:
            keep_f = True
            if f_now > f_widened:  # worse: back to the solve before that widening
                disc, sol, grid = before
                bad = _edge_excess(sol)
        if keep_f:
            bad = {s: m for s, m in bad.items() if not s.startswith("f_")}
        if not bad:
            break
        f_widened = _f_sum(bad)
        before = (disc, sol, grid)
        wider = _widen(disc, grid, bad) if check == "auto" else None
        if wider is None:
            break
        grid = wider
        disc = discretise(scene, V, grid)
        sol = _run(disc, method)
    return sol


def _warn_unresolved(sol) -> None:
    """The :class:`ResolutionWarning` of a solve's mass at the domain boundary, its leaks of the
    mean velocity and its smeared f."""
    bad, smeared = _boundary_excess(sol)
    if bad:
        warnings.warn(
            "Fokker-Planck: mass near the domain boundary exceeds "
            f"{BOUNDARY_MASS_TOL:g}: "
            + ", ".join(f"{s} {m:.2g}" for s, m in bad.items())
            + "; widen the domain (grid v_max / f_max / x_range / u_range)",
            ResolutionWarning,
            stacklevel=5,
        )
    leaky = _leaky_sides(sol)
    fvar = sol.stats.get("f_variance_error")
    unresolved = fvar is not None and fvar > F_VARIANCE_TOL
    f_leak = any(s.startswith("f_") for s in leaky)
    if unresolved or smeared or f_leak:
        by, knob = _smearing(sol)
    if leaky:
        warnings.warn(
            f"Fokker-Planck: the closed domain edges hold back more than {LEAK_TOL:g} of "
            "the mean velocity V: "
            + ", ".join(f"{s} {m:.2g}" for s, m in leaky.items())
            + ("; f is smeared by " + by + " onto its band edge: raise " + knob if f_leak else "")
            + (
                "; widen the domain (grid x_range / u_range)"
                if any(not s.startswith("f_") for s in leaky)
                else ""
            ),
            ResolutionWarning,
            stacklevel=5,
        )
    if unresolved:
        warnings.warn(
            f"Fokker-Planck: the random friction per unit slip has {1.0 + fvar:.3g} times "
            f"its exact variance D/2a (limit {1.0 + F_VARIANCE_TOL:g}): f is smeared by "
            f"{by}; this grid cannot resolve the scene: raise {knob}",
            ResolutionWarning,
            stacklevel=5,
        )
    if smeared:
        warnings.warn(
            "Fokker-Planck: mass at the f band edge exceeds "
            f"{F_EDGE_TOL:g}: "
            + ", ".join(f"{s} {m:.2g}" for s, m in smeared.items())
            + f"; f is smeared by {by}: raise {knob}",
            ResolutionWarning,
            stacklevel=5,
        )


def _solve_checked(scene, V, grid, method, check) -> FokkerPlanckSolution:
    """One form's stationary solve with the boundary checks of :func:`solve_stationary`."""
    grid = grid_spec(scene, grid)  # the checked grid, which the widening replaces
    disc = discretise(scene, V, grid)
    sol = _run(disc, method)
    if check != "off":
        sol = _widened(scene, V, grid, method, check, disc, sol)
        _warn_unresolved(sol)
    sol.stats["form_answered"] = _form_name(sol.disc)
    return sol


def _form_name(disc) -> str:
    """Short name of a solution's form: "cir", "vu", "xu" or "hermite"."""
    from .forms.hermite import HermiteDiscretisation

    if isinstance(disc, HermiteDiscretisation):
        return "hermite"
    return {1: "cir", 2: "vu"}.get(disc.dimension, "xu")

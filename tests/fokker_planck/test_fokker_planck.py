"""Tests of the Fokker-Planck solver (stickslip.fokker_planck)."""

from __future__ import annotations

import functools
import json
import warnings

import numpy as np
import pytest
from scipy.special import gammainc

from stickslip.errors import ResolutionError, ResolutionWarning, SceneError
from stickslip.fokker_planck import (
    discretise,
    evolve,
    fp_summary,
    log_edges,
    monte_carlo_reference,
    plot_fp,
    solve_stationary,
)
from stickslip.fokker_planck.compare import MC_DT_DIVISOR, MC_DT_DIVISOR_STRICT, MonteCarloReference
from stickslip.scene import load_scene
from validation.tolerances import PDF_GRID_TOL, PDF_GRID_TOL_REFINED


@pytest.fixture(autouse=True)
def _fp_errors():
    # numpy floating-point errors are failures (underflow to 0 is the intended behaviour)
    with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
        yield


def _abbm():
    return load_scene("abbm")


def _two_d(**over):
    return load_scene(
        "couette-2006", {"effects": ["inertia", "friction", "brownian", "stick"], **over}
    )


def _three_d(**over):
    # the (v, x, u) finite-volume form (fp.form = "xu"), which these tests check; the Hermite
    # form (fp.form = "hermite") has its own tests (tests/fokker_planck/test_hermite.py)
    return load_scene("couette-2006", {"fp.form": "xu", **over})


SMALL = {1: {"nv": 200}, 2: {"nv": 40, "nu": 40}, 3: {"nv": 16, "nx": 16, "nu": 12}}
SCENES = {1: _abbm, 2: _two_d, 3: _three_d}
#: the tiny 3-D test grid smears f (nx = 16): those warnings are expected there,
#: these tests check the solver's invariants
SMEARED_F_OK = pytest.mark.filterwarnings(
    "ignore:.*f is smeared by:stickslip.errors.ResolutionWarning"
)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_generator_is_a_rate_matrix(dim):
    disc = discretise(SCENES[dim](), grid=SMALL[dim])
    assert disc.dimension == dim
    G = disc.generator.tocoo()
    off = G.row != G.col
    assert np.all(G.data[off] >= 0.0)
    colsum = np.asarray(disc.generator.sum(axis=0)).ravel()
    scale = np.abs(disc.generator.diagonal()).max()
    # column sums vanish to round-off of the largest rate (exact mass conservation)
    assert np.abs(colsum).max() <= 1e-14 * scale


def test_negative_masses_are_clipped_within_the_solve_accuracy_only():
    """The first-order null vector may carry round-off negatives (1e-10 of the largest mass);
    the limited fixed point, converged to DC_TOL in l1, negatives up to that total.  The
    measured case the first-order bound wrongly rejected: one cell at -2.6e-13 against a
    largest mass of 6.8e-4 (k = 0.9, a 3-D grid of 1.9e7 cells)."""
    from stickslip.fokker_planck.stationary import DC_TOL, clip_negative_masses

    m = np.full(1000, 1e-3)
    m[0], m[1] = 6.8e-4, -2.6e-13
    clipped, negative = clip_negative_masses(m, limited=True)
    assert clipped.min() == 0.0 and negative == 2.6e-13
    assert np.array_equal(clipped[2:], m[2:])  # nothing else touched
    with pytest.raises(ResolutionError, match="negative mass"):
        clip_negative_masses(m, limited=False)  # -2.6e-13 < -1e-10 x 1e-3
    m[1:4] = -0.5 * DC_TOL  # 1.5 DC_TOL in total: beyond what the solve promises
    with pytest.raises(ResolutionError, match=r"1\.5e-09 in total, above .* 1e-09"):
        clip_negative_masses(m, limited=True)
    m[1:4] = -1e-14  # round-off of a linear solve: accepted at first order too
    assert clip_negative_masses(m, limited=False)[1] == pytest.approx(3e-14, rel=1e-12)


@pytest.mark.parametrize("dim", [1, 2, 3])
@SMEARED_F_OK
def test_stationary_solution_is_a_probability(dim):
    sol = solve_stationary(SCENES[dim](), grid=SMALL[dim])
    st = sol.stats
    assert st["dimension"] == dim
    assert st["mass_error"] <= 1e-12  # normalised once: only summation round-off remains
    assert np.all(sol.masses >= 0.0)
    assert st["min_density"] >= -1e-12  # raw solve: round-off negatives only
    assert st["residual"] <= 1e-10  # direct / GMRES(1e-12) solve of the pinned system
    assert 0.0 <= sol.stuck_fraction <= 1.0
    edges = log_edges(1e-12, sol.edges("v")[-1], 10)
    total = np.sum(sol.velocity_pdf(edges) * np.diff(edges)) + sol.stuck_fraction
    # mass below 1e-12 rad/s (the CIR's v^(c-1) singularity holds ~2% there) is left out
    below = sol.velocity_cdf_moving(1e-12)
    assert total + below == pytest.approx(1.0, abs=1e-12)  # partition of the unit mass
    for name in sol.coords[1:]:
        e, d = sol.marginal(name)
        assert np.sum(d * np.diff(e)) == pytest.approx(1.0, abs=1e-12)  # moving + stuck


@pytest.mark.parametrize("dim", [2, 3])
@SMEARED_F_OK
def test_mean_velocity_identity(dim):
    # 3-D: with first-order x fluxes (the limited x correction gives the identity up, see
    # test_3d_limited_x_flux_trades_the_identity_for_less_f_smearing)
    from stickslip.fokker_planck.widening import LEAK_TOL, _leaky_sides

    grid = {**SMALL[dim], "order_x": False} if dim == 3 else SMALL[dim]
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        sol = solve_stationary(SCENES[dim](), grid=grid)
    V = sol.V
    # discrete identity V - <v> = boundary leakage, exact up to the solve's round-off
    assert V - sol.mean_velocity == pytest.approx(sol.stats["mean_velocity_defect"], abs=1e-11 * V)
    # the automatic domain keeps the leakage below LEAK_TOL = 1e-4 per leaking side (2-D:
    # u_min, u_max; (v, x, u): x, u and f band ends), or says which sides hold back more: the
    # tiny 3-D grid smears f onto its band edge (variance error 1.6 -> 2.8), which widening
    # the band does not cure (measured <v>/V - 1 over the widenings: 0.019, 8e-4, 0.052)
    sides = 2 if dim == 2 else 6
    leaky = _leaky_sides(sol)
    told = [str(w.message) for w in record if "hold back more than" in str(w.message)]
    assert bool(leaky) == bool(told), told
    assert all(side in told[0] for side in leaky)
    if dim == 2:
        assert not leaky
    assert abs(sol.mean_velocity / V - 1.0) <= sum(leaky.values()) + sides * LEAK_TOL


def test_cir_matches_gamma_law_with_second_order():
    scene = _abbm()
    errs, hs = [], []
    for nv in (100, 200, 400):
        sol = solve_stationary(scene, grid={"nv": nv, "v_max": 3.0})
        c, vs = sol.disc.info["c"], sol.disc.info["v_star"]
        assert c == pytest.approx(2 * 0.2 * 0.36 * 0.01 / 0.01)
        e = sol.edges("v")
        exact = np.diff(gammainc(c, e / vs))  # exact Gamma cell masses
        errs.append(np.abs(exact - sol.moving).sum())
        hs.append(np.log(e[2] / e[1]))
        # <v> = V: a discrete identity (tests/fokker_planck/test_fokker_planck_cir_mean_velocity.py), up to
        # the solve's residual
        assert abs(sol.mean_velocity / sol.V - 1.0) <= 1e-7
        assert sol.stuck_fraction == 0.0
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 1.8 <= order <= 2.2  # measured 2.01 (SG fluxes + geometric cells, O(h^2))
    assert errs[-1] <= 1e-3  # L1 error at 400 cells (measured 6.0e-4)
    # the velocity pdf on logarithmic bins against the exact law
    sol = solve_stationary(scene, grid={"nv": 800, "v_max": 3.0})
    edges = log_edges(1e-6, 1.0, 10)
    exact = np.diff(gammainc(c, edges / vs)) / np.diff(edges)
    # 1e-2: piecewise-uniform reconstruction in cells 0.43 v* wide at v = 1 rad/s (max 7.4e-3)
    assert np.allclose(sol.velocity_pdf(edges), exact, rtol=1e-2, atol=0.0)


def test_overdamped_confined_is_refused():
    scene = load_scene(
        "abbm", {"effects": ["friction", "brownian", "confinement", "stick"], "a": 15.0}
    )
    with pytest.raises(ResolutionError, match="not 1-D"):
        solve_stationary(scene)


@pytest.mark.parametrize("order", [1, 2])
def test_evolution_reaches_the_stationary_density(order):
    """The default evolution (adaptive implicit Euler, stationarity stop) from all mass stuck
    ends on the null vector: L1 distance <= 1e-7 (its stop at an estimated 1e-9, optimistic
    by up to ~10x, plus the stationary defect correction's own error; measured 2.4e-8 at
    order 2 with the stop at 1e-8, 0.9 s CPU)."""
    scene = _two_d()
    sol = solve_stationary(scene, grid={**SMALL[2], "order": order})
    res = evolve(scene, 1e5, disc=sol.disc, initial="stuck", interval=1e4)
    fin = res.final
    assert fin.stats["stationary"] and fin.stats["t_stationary"] < 1e5
    assert fin.stats["mass_error"] <= 1e-12  # each step keeps the mass it started with
    assert np.all(fin.masses >= -1e-12)  # the limited correction: round-off negatives only
    assert np.abs(fin.masses - sol.masses).sum() <= 1e-7
    assert res.stuck_fraction[0] == 1.0
    assert res.stuck_fraction[-1] == pytest.approx(sol.stuck_fraction, abs=1e-7)
    assert res.times[-1] == pytest.approx(1e5)
    assert fin.stats["steps"] == res.info["solver"]["steps"] > 0


def test_implicit_euler_evolution_is_first_order_and_keeps_mass_and_sign():
    """GeneratorEulerSolver (py-pde solver, fixed dt, one factorisation of I - dt G): the
    successive differences of the final density over dt = 0.04 .. 0.0025 s fall at order 1
    (fitted slope in [0.9, 1.1]; measured 0.997 against a BDF rtol 1e-11 reference); every
    density is non-negative (I - dt G is an M-matrix) and keeps its mass to 1e-10 (G's
    column sums are zero to rounding of its largest rates; measured <= 1.4e-11)."""
    scene = _two_d()
    sol = solve_stationary(scene, grid={**SMALL[2], "order": 1})
    dts = [0.04, 0.02, 0.01, 0.005, 0.0025]
    runs = [
        evolve(scene, 2.0, disc=sol.disc, method="implicit-euler", dt=dt, interval=2.0)
        for dt in dts
    ]
    for r in runs:
        assert r.final.masses.min() >= 0.0
        assert r.final.stats["mass_error"] <= 1e-10
        assert r.times[-1] == pytest.approx(2.0)
    diffs = [np.abs(a.final.masses - b.final.masses).sum() for a, b in zip(runs, runs[1:])]
    slope = np.polyfit(np.log(dts[:-1]), np.log(diffs), 1)[0]
    assert 0.9 <= slope <= 1.1, (slope, diffs)


@SMEARED_F_OK
def test_implicit_euler_evolution_reaches_the_stationary_3d_density():
    """3-D (v, x, u), first-order grid, from all mass stuck at the release line: after
    200 s (~90 slip cycles, 400 steps of 0.5 s) the density is the stationary null vector
    (measured L1 1.3e-9 on 5.4e4 unknowns, 2 s; BDF through scipy needed > 2 min for 0.01 s
    on this grid, refactorising with COLAMD as its step changed)."""
    scene = _three_d(V=0.01)
    sol = solve_stationary(scene, grid={"nv": 24, "nx": 32, "nu": 12, "order": 1}, check="off")
    res = evolve(scene, 200.0, disc=sol.disc, method="implicit-euler", dt=0.5, interval=20.0)
    fin = res.final
    assert fin.masses.min() >= 0.0 and fin.stats["mass_error"] <= 1e-9
    assert np.abs(fin.masses - sol.masses).sum() <= 1e-6
    assert res.stuck_fraction[0] == 1.0
    assert res.stuck_fraction[-1] == pytest.approx(sol.stuck_fraction, abs=1e-8)
    assert res.info["solver"]["steps"] == 400


def test_implicit_euler_refuses_what_it_cannot_do():
    scene = _two_d()
    with pytest.raises(ValueError, match="dt = None"):
        evolve(scene, 1.0, grid={**SMALL[2], "order": 1}, method="implicit-euler")


def test_implicit_euler_with_the_limited_correction_is_first_order_and_keeps_mass():
    """Order-2 grid (limited correction): each step is a fixed point on the one
    factorisation; the successive differences over dt = 0.04 .. 0.005 s still fall at order
    1 (slope in [0.9, 1.1]: implicit Euler in time whatever the space discretisation;
    measured 0.93, pre-asymptotic: 0.94 with dt down to 0.0025 s at twice the cost); mass
    kept to 1e-10 (C only moves mass across faces); negative masses at most round-off
    (1e-14 of the unit mass: the limited correction is not an M-matrix term)."""
    scene = _two_d()
    sol = solve_stationary(scene, grid={**SMALL[2], "order": 2})
    assert sol.disc.info.get("high_order") is not None
    dts = [0.04, 0.02, 0.01, 0.005]
    runs = [
        evolve(scene, 2.0, disc=sol.disc, method="implicit-euler", dt=dt, interval=2.0)
        for dt in dts
    ]
    for r in runs:
        assert r.final.masses.min() >= -1e-14
        assert r.final.stats["mass_error"] <= 1e-10
        assert r.info["solver"]["dc_sweeps"] >= r.info["solver"]["steps"]
    diffs = [np.abs(a.final.masses - b.final.masses).sum() for a, b in zip(runs, runs[1:])]
    slope = np.polyfit(np.log(dts[:-1]), np.log(diffs), 1)[0]
    assert 0.9 <= slope <= 1.1, (slope, diffs)


@SMEARED_F_OK
def test_implicit_euler_keeps_the_second_order_3d_stationary_density():
    """3-D (v, x, u) at the default order 2: the stationary density (defect correction to a
    change of 1e-9) is a fixed point of the implicit-Euler step with the correction: 20 steps
    of 0.5 s move it by at most 1e-8 in L1 (the two fixed-point tolerances; measured 6.5e-10)."""
    scene = _three_d(V=0.01)
    sol = solve_stationary(scene, grid=SMALL[3], check="off")
    assert sol.disc.info["order"] == 2
    res = evolve(
        scene, 10.0, disc=sol.disc, initial=sol, method="implicit-euler", dt=0.5, interval=10.0
    )
    assert np.abs(res.final.masses - sol.masses).sum() <= 1e-8
    assert res.final.stats["mass_error"] <= 1e-10 and res.final.masses.min() >= -1e-14


@pytest.mark.slow
def test_implicit_euler_reaches_the_second_order_3d_stationary_density():
    """As the first-order test above, on the default order-2 grid: from all mass stuck, 200 s
    (400 steps of 0.5 s, 73 s on a busy 2-core machine) end on the stationary density of
    the defect correction (measured L1 2.2e-9 on 2.4e4 unknowns)."""
    scene = _three_d(V=0.01)
    sol = solve_stationary(scene, grid={"nv": 24, "nx": 32, "nu": 12}, check="off")
    assert sol.disc.info["order"] == 2
    res = evolve(scene, 200.0, disc=sol.disc, method="implicit-euler", dt=0.5, interval=20.0)
    fin = res.final
    assert fin.masses.min() >= -1e-14 and fin.stats["mass_error"] <= 1e-9
    assert np.abs(fin.masses - sol.masses).sum() <= 1e-6
    assert res.stuck_fraction[-1] == pytest.approx(sol.stuck_fraction, abs=1e-8)


def test_evolution_1d_cir():
    scene = _abbm()
    sol = solve_stationary(scene, grid={"nv": 60})
    res = evolve(scene, 10.0, disc=sol.disc, initial="uniform", interval=5.0, method="BDF")
    # relaxation time gamma/k = 0.56 s: after 18 of them the transient is below BDF tolerance
    assert np.abs(res.final.masses - sol.masses).sum() <= 1e-4


@SMEARED_F_OK
@pytest.mark.parametrize("grid", [SMALL[3]], ids=["xu"])
def test_direct_and_krylov_agree(grid):
    """GMRES (incomplete LU in the layout's order, warm-started defect correction) and
    SuperLU give the same stationary density: the last Krylov solves run to a relative
    residual of 1e-12 and the defect correction stops at a change of 1e-9 (measured L1 3e-11
    on 4e4 and 7e-11 on 6e4 (v, x, u) unknowns)."""
    scene = _three_d()
    a = solve_stationary(scene, grid=grid, method="direct", check="off")
    b = solve_stationary(scene, grid=grid, method="krylov", check="off")
    assert b.stats["method"] == "krylov" and b.stats["iterations"] > 0
    assert np.abs(a.masses - b.masses).sum() <= 1e-9
    assert b.stats["residual"] <= 1e-10


@SMEARED_F_OK
@pytest.mark.parametrize("method", ["direct", "krylov"])
def test_stationary_solve_is_the_same_for_any_blas_thread_count(method):
    """Same scene, same numbers, to the last bit, with 1 or 2 BLAS threads: OpenBLAS splits
    dot products, matrix-vector products and SuperLU's supernode kernels by thread count, so
    the whole solve (factorisation, defect correction, Anderson's least squares) runs on one
    BLAS thread (:func:`stickslip.blas.single_blas_thread`)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    if not any(p["user_api"] == "blas" for p in threadpool_info()):
        pytest.skip("no BLAS library that threadpoolctl can limit")
    scene = _three_d(V=0.01)
    grid = {"nv": 32, "nx": 48, "nu": 20}
    runs = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            runs.append(solve_stationary(scene, grid=grid, method=method, check="off"))
    assert np.array_equal(runs[0].masses, runs[1].masses)


@SMEARED_F_OK
def test_automatic_method_falls_back_on_the_direct_solve(monkeypatch):
    """Above the direct limit the automatic method is GMRES; if that fails, the automatic
    choice solves directly and records why, while an explicit Krylov request raises."""
    from stickslip.fokker_planck import krylov
    from stickslip.fokker_planck.forms import xu

    scene = _three_d()
    monkeypatch.setattr(xu, "XU_DIRECT_LIMIT", 0)  # every grid is "large"
    ok = solve_stationary(scene, grid=SMALL[3], check="off")
    assert ok.stats["method"] == "krylov" and "krylov_failure" not in ok.stats
    monkeypatch.setattr(krylov, "KRYLOV_MAX_CYCLES", 0)  # GMRES can no longer converge
    with pytest.warns(RuntimeWarning, match="solving directly instead"):
        sol = solve_stationary(scene, grid=SMALL[3], check="off")
    assert sol.stats["method"] == "direct"
    assert "GMRES did not converge" in sol.stats["krylov_failure"]
    assert np.abs(sol.masses - ok.masses).sum() <= 1e-9
    with pytest.raises(ResolutionError, match="fp.method = direct"):
        solve_stationary(scene, grid=SMALL[3], method="krylov", check="off")


@SMEARED_F_OK
def test_singular_incomplete_factor_keeps_more_fill(monkeypatch):
    """A zero pivot of the incomplete LU (SuperLU: "Factor is exactly singular") is retried
    with a 10x smaller drop tolerance; the answer is the direct solve's."""
    import scipy.sparse.linalg as spla

    from stickslip.fokker_planck import linear

    real, calls = spla.spilu, []

    def spilu_once_singular(A, **kw):
        calls.append(kw["drop_tol"])
        if len(calls) == 1:
            raise RuntimeError("Factor is exactly singular")
        return real(A, **kw)

    monkeypatch.setattr(linear.spla, "spilu", spilu_once_singular)
    scene = _three_d()
    b = solve_stationary(scene, grid=SMALL[3], method="krylov", check="off")
    assert calls[:2] == [linear.KRYLOV_DROP_TOL, linear.KRYLOV_DROP_TOL * 0.1]
    assert b.stats["ilu_drop_tol"] == calls[1]
    a = solve_stationary(scene, grid=SMALL[3], method="direct", check="off")
    assert np.abs(a.masses - b.masses).sum() <= 1e-9


def test_fp_summary_and_plot(tmp_path):
    scene = _two_d(V=[0.01, 0.1], **{"fp.nv": 40, "fp.nu": 40})
    out = fp_summary(scene)
    json.dumps(out)
    assert [r["V"] for r in out["runs"]] == [0.01, 0.1]
    edges = np.asarray(out["runs"][0]["velocity_pdf"]["edges"])
    assert edges[0] == pytest.approx(scene.run["v_min"]) and edges[-1] == pytest.approx(
        scene.run["v_max"]
    )
    assert len(edges) - 1 == 80  # 8 decades x 10 bins per decade
    for r in out["runs"]:
        assert 0.0 <= r["stuck_fraction"] <= 1.0
        assert r["solver"]["dimension"] == 2
    fig = plot_fp(out, tmp_path / "pv.png")
    assert (tmp_path / "pv.png").exists()
    sol = solve_stationary(scene, grid=SMALL[2])
    plot_fp(sol, tmp_path / "joint.png")
    import matplotlib.pyplot as plt

    plt.close("all")
    del fig


def test_deterministic_scene_is_handled_as_2d():
    scene = load_scene("deterministic", {"fp.nv": 40, "fp.nu": 40})
    sol = solve_stationary(scene)
    assert sol.dimension == 2
    assert 0.0 < sol.stuck_fraction < 1.0
    assert sol.V - sol.mean_velocity == pytest.approx(
        sol.stats["mean_velocity_defect"], abs=1e-11 * sol.V
    )  # exact identity


def test_2d_graded_u_grid_and_exact_node_drift():
    disc = discretise(_two_d(), grid=SMALL[2])
    p = disc.params
    e = disc.axes["u"].edges
    nb = disc.info["n_below"]
    assert e[nb] == pytest.approx(p["F0"], abs=1e-15)  # the release line is a u edge
    w = np.diff(e)
    assert w[nb] == pytest.approx(disc.info["u_fine"], rel=1e-6)  # finest cells at F0
    assert w[nb - 1] == pytest.approx(disc.info["u_fine"], rel=1e-6)
    assert w.max() <= 1.0 + 1e-9 and w.max() == pytest.approx(disc.info["h_u"], rel=1e-9)
    # G^T xi = k (V - v) on every interior moving cell and k V on every stuck cell: the
    # generator drifts the node coordinate exactly (the <v> = V identity on a graded grid)
    nv, nu = disc.shape
    xi = np.concatenate([np.tile(disc.axes["u"].centers, nv), disc.axes["u"].centers[:nb]])
    G = disc.generator.tocoo()
    off = G.row != G.col  # drift of cell c: sum over its transitions of rate * (xi_dst - xi_c)
    drift = np.bincount(
        G.col[off], weights=G.data[off] * (xi[G.row[off]] - xi[G.col[off]]), minlength=xi.size
    )
    want = np.concatenate(
        [np.repeat(p["k"] * (p["V"] - disc.v_mean), nu), np.full(nb, p["k"] * p["V"])]
    )
    inner = np.ones((nv, nu), bool)
    inner[:, [0, -1]] = False
    ok = np.concatenate([inner.ravel(), np.ones(nb, bool)])
    # (u spacings of 1e-7 N m at u ~ 0.55 N m carry relative round-off ~1e-9)
    assert np.abs(drift - want)[ok].max() <= 1e-7 * p["k"] * p["V"]


def test_2d_graded_release_layer_against_monte_carlo():
    # a = 0 couette-2006 at V = 0.01; Monte Carlo (duration 2e5, 4 trajectories): stuck fraction
    # 0.7670, P(v) = 635 / 225 (rad/s)^-1 at v = 1.1e-6 / 1.1e-5 (the ridge u - F0 ~ sqrt(2 I k V v)
    # after a release gives P ~ v^-1/2).  A uniform u grid gave 0.816 and P(1e-6) 60x too low.
    sol = solve_stationary(_two_d(V=0.01), check="off")
    assert abs(sol.stuck_fraction - 0.7670) < 0.01
    edges = log_edges(1e-6, 1e-4, 10)
    pdf = sol.velocity_pdf(edges)
    assert pdf[0] == pytest.approx(635.0, rel=0.15)
    assert pdf[10] == pytest.approx(225.0, rel=0.15)


@SMEARED_F_OK
@pytest.mark.parametrize("form", [1, 2, "xu", "hermite"])
def test_each_form_builds_what_its_registry_entry_declares(form):
    """forms.FORMS is the contract: the form's discretisation has the coordinates its entry
    declares, and the solution gives the marginals it lists."""
    from stickslip.fokker_planck.forms import FORMS

    scenes = {
        1: (_abbm(), SMALL[1]),
        2: (_two_d(), SMALL[2]),
        "xu": (_three_d(), SMALL[3]),
        "hermite": (
            load_scene("couette-2006", {"fp.form": "hermite", "V": 0.01}),
            {"nv": 16, "nu": 16},
        ),
    }
    scene, grid = scenes[form]
    disc = discretise(scene, grid=grid)
    assert getattr(disc, "base", disc).coords == FORMS[form].coords
    sol = solve_stationary(scene, grid=grid, check="off")
    for name in FORMS[form].marginals:
        edges, density = sol.marginal(name)
        assert edges.size == density.size + 1 and np.all(np.isfinite(density))
    with pytest.raises(KeyError):
        sol.marginal("w")  # a coordinate no form has


def test_3d_default_form_is_v_x_u_second_order_in_v():
    disc = discretise(_three_d(), grid=SMALL[3])
    assert disc.coords == ("v", "x", "u")
    assert disc.info["order"] == 2 and disc.info["order_x"] == 2


@pytest.mark.parametrize("grid", [SMALL[3]], ids=["xu"])
def test_3d_second_order_defect_correction(grid):
    scene = _full()
    s1 = solve_stationary(scene, grid={**grid, "order": 1}, check="off")
    s2 = solve_stationary(scene, grid=grid, check="off")
    assert s1.stats.get("dc_iterations", 0) == 0
    assert s2.stats["dc_iterations"] >= 1
    assert s2.stats["dc_change"] <= 1e-9  # defect correction converged
    assert s2.stats["mass_error"] <= 1e-12
    assert s2.stats["residual"] <= 1e-8  # of the nonlinear (limited) equation
    assert s2.stats["min_density"] >= -1e-10
    assert 0.0 < s2.stuck_fraction < 1.0
    # the limited correction changes the first-order answer by less than its own error
    assert abs(s2.stuck_fraction - s1.stuck_fraction) < 0.1


def test_numba_defect_matches_numpy_reference():
    from stickslip.fokker_planck.fluxes import high_order_defect
    from stickslip.fokker_planck.equation import _make_defect

    disc = discretise(_full(), grid=SMALL[3])
    ho = disc.info["high_order"]
    n = disc.n_unknowns
    rng = np.random.default_rng(7)
    defect = _make_defect(ho, n)
    for m in (rng.random(n), rng.random(n) ** 8, np.where(rng.random(n) < 0.5, 0.0, 1e-200)):
        want = high_order_defect(ho, m)
        got = defect(m)
        # the same arithmetic, summed in a different order
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max() + 1e-300
        assert abs(got.sum()) <= 1e-12 * np.abs(got).max() + 1e-300  # moves mass only


@pytest.mark.slow
def test_3d_default_grid():
    sol = solve_stationary(_three_d())
    assert sol.stats["unknowns"] > 9e4
    assert 0.5 < sol.stuck_fraction < 1.0
    # the limited x flux's O(h_x^1.5) error in <v> (measured -6.2e-4 at V = 0.01 here)
    assert abs(sol.mean_velocity / sol.V - 1.0) <= 2e-3


# --- Fokker-Planck against the Monte Carlo ---------------------------------------------------

_MC_EFFECTS = "inertia,friction,brownian,confinement,stick"


def test_fp_against_monte_carlo_quick():
    """The issue's stuck-fraction target in CI: couette-2006 full model at V = 0.1, the 3-D
    (v, x, u) form at the automatic grid (48 x 64 x 24, ~1e5 unknowns, ~8 s) against 4
    Monte-Carlo runs of 5e3 s (4 trajectories each, ~5 s).

    Stuck fraction within the target 0.01 plus the Student-t (3 dof) multiple of the MC's
    standard error for a false-alarm rate of 1e-3 (sem measured 1.2e-3; FP - MC measured
    -3e-6 here, +0.0018 against a 4 x 4e4 s dt/16 reference).  P(v) in its bulk (bins above
    a tenth of the maximum, MC relative standard error <= 0.7 %) within 15 %: the FP grid
    error there, measured at most 11 % here (and <= 12.6 % over the range holding 99 % of the
    moving time against the dt/16 reference, see the slow test below).
    """
    mc = monte_carlo_reference("couette-2006", 0.1, runs=4, duration=5e3, effects=_MC_EFFECTS)
    sol = solve_stationary(
        load_scene("couette-2006", {"V": 0.1, "effects": _MC_EFFECTS, "fp.form": "xu"})
    )
    assert sol.stats["grid"]["v"] == 48 and sol.stats["active_unknowns"] > 9e4
    assert sol.stats["method"] == "krylov"  # the automatic choice at this size
    bias = sol.stuck_fraction - mc.stuck_fraction
    assert abs(bias) <= 0.01 + _tq(mc) * mc.stuck_fraction_sem  # the target
    # regression detector: 4 of the measured standard errors (1.2e-3) around the measured
    # -3e-6 (first-order x fluxes gave +0.0105 here, the coarse grid of before +0.0185)
    assert abs(bias) <= 0.005
    pdf, pdf_mc = sol.velocity_pdf(mc.edges), mc.velocity_pdf
    bulk = pdf_mc > 0.1 * pdf_mc.max()  # bins holding the bulk of the moving time
    assert np.all(np.abs(pdf[bulk] / pdf_mc[bulk] - 1.0) <= 0.15)


SLOW_CASES = [
    ("couette-2006", 1e-3, 1.5e6),
    ("couette-2006", 1e-2, 2e5),
    ("couette-2006", 1e-1, 4e4),
    ("couette-2006-k0.12", 1e-2, 2e5),
    ("couette-2006-k0.9", 1e-2, 2e5),
]
#: false-alarm rate of each statistical bound of the Monte-Carlo comparisons (Student-t, 3 dof;
#: the slow tests' Monte Carlo runs at dt / MC_DT_DIVISOR, 16, see compare.py)
SLOW_ALPHA = 1e-3


def _slow_reference(mc_reference, preset, V, duration):
    """4 runs x 4 trajectories at dt/16, shared by the slow tests (3-8 min per case)."""
    return mc_reference(
        preset, V, runs=4, duration=duration, effects=_MC_EFFECTS, dt_divisor=MC_DT_DIVISOR
    )


@functools.lru_cache(maxsize=None)
def _slow_solution(preset, V):
    return solve_stationary(load_scene(preset, {"V": V, "effects": _MC_EFFECTS, "fp.form": "xu"}))


def _tq(mc):
    return mc.t_bound(SLOW_ALPHA)


@pytest.mark.slow
@pytest.mark.parametrize("preset,V,duration", SLOW_CASES)
def test_fp_stuck_fraction_against_monte_carlo(preset, V, duration, mc_reference):
    """The issue's target at the automatic grid: stuck fraction within 0.01 of the Monte
    Carlo's, plus the Student-t multiple of its standard error (false alarm 1e-3).  Measured
    FP - MC: within 0.0018 (docs/fokker_planck.md)."""
    mc = _slow_reference(mc_reference, preset, V, duration)
    sol = _slow_solution(preset, V)
    assert abs(sol.stuck_fraction - mc.stuck_fraction) <= 0.01 + _tq(mc) * mc.stuck_fraction_sem


PDF_TOL = PDF_GRID_TOL  # the FP grid error at the automatic grid (measured, see there)


@pytest.mark.slow
@pytest.mark.parametrize(
    "preset,V,duration",
    [
        pytest.param(
            *c,
            marks=pytest.mark.xfail(
                reason="k = 0.12: +25.5 % in the last bin of the 99 % range (0.32-0.40 rad/s), from f "
                "smeared by the x grid (f_variance_error 0.057 at nx = 66; nx = 128 gives "
                "+13 %); it passes only through the Student-t multiple (12.9) of that bin's "
                "0.9 % MC standard error, at 0.95 of its allowance (re-measured at nx = 66)",
                strict=False,
            ),
        )
        if c[0].endswith("k0.12")
        else c
        for c in SLOW_CASES
    ],
)
def test_fp_velocity_pdf_against_monte_carlo(preset, V, duration, mc_reference):
    """P(v) against the dt/16 Monte Carlo on the bins from 1e-6 rad/s up to the velocity below
    which 99 % of the moving time lies: within PDF_TOL plus the Student-t multiple of the MC's
    standard error (false alarm 1e-3 per bin; relative standard errors there ~0.2 %)."""
    mc = _slow_reference(mc_reference, preset, V, duration)
    pdf = _slow_solution(preset, V).velocity_pdf(mc.edges)
    ok = mc.bulk(0.99)
    m, s = mc.velocity_pdf[ok], mc.velocity_pdf_sem[ok]
    assert ok.sum() >= 40  # 1e-6 rad/s to the cut-off at 10 bins per decade
    assert np.all(np.abs(pdf[ok] - m) <= PDF_TOL * m + _tq(mc) * s)


@functools.lru_cache(maxsize=None)
def _refined_solution(preset, V):
    return solve_stationary(
        load_scene(preset, {"V": V, "effects": _MC_EFFECTS, "fp.refine": 2.0, "fp.form": "xu"})
    )


@pytest.mark.slow
@pytest.mark.parametrize("preset,V,duration", SLOW_CASES)
def test_fp_velocity_pdf_converges_to_monte_carlo_under_refinement(
    preset, V, duration, mc_reference
):
    """At ``fp.refine = 2`` (8x the unknowns, 1.5-3 min a case) P(v) over the same range is
    within PDF_GRID_TOL_REFINED (8 %) plus the Student-t multiple of the MC's standard error
    (false alarm 1e-3 per bin), and its largest error is below half the automatic grid's:
    the FP converges towards the Monte Carlo, not to something else (measured: the largest
    error falls 2.4-4.5-fold, docs/fokker_planck.md)."""
    mc = _slow_reference(mc_reference, preset, V, duration)
    ok = mc.bulk(0.99)
    m, s = mc.velocity_pdf[ok], mc.velocity_pdf_sem[ok]
    fine = _refined_solution(preset, V)
    assert fine.stats["refine"] == 2.0
    pdf = fine.velocity_pdf(mc.edges)[ok]
    assert np.all(np.abs(pdf - m) <= PDF_GRID_TOL_REFINED * m + _tq(mc) * s)
    coarse = _slow_solution(preset, V).velocity_pdf(mc.edges)[ok]
    assert np.abs(pdf / m - 1.0).max() <= 0.5 * np.abs(coarse / m - 1.0).max()
    # the stuck fraction converges too: within 0.002 (measured <= 0.0006; the automatic grid
    # is within 0.0009-0.0018) plus the Student-t multiple of its standard error
    assert abs(fine.stuck_fraction - mc.stuck_fraction) <= 0.002 + _tq(mc) * mc.stuck_fraction_sem


#: the 2-D (a = 0) versions of the five cases: no allowance for the FP grid at all
_MC_EFFECTS_2D = "inertia,friction,brownian,stick"
#: the strict references: 16 independent runs (15 degrees of freedom for the t law, so the
#: Bonferroni bound over ~55 bins is ~6.2 standard errors instead of ~60 with 4 runs), each an
#: eighth of SLOW_CASES' duration (half their total time), at dt/64 (MC_DT_DIVISOR_STRICT)
STRICT_RUNS = 16
#: the FP grids at which all five 2-D cases are within the Monte Carlo's statistical error:
#: ``fp.refine = 4``, and only what carries that error refined as much (nv x 4, the graded u
#: cells' growth 1.25^(1/4)), ~9x faster; measured: docs/fokker_planck.md, (2-D) section
STRICT_GRIDS = {
    "refine4": {"refine": 4.0},
    "nv640_growth": {"nv": 640, "u_growth": round(1.25**0.25, 4)},
}


def _strict_reference(mc_reference, preset, V, duration, effects=_MC_EFFECTS_2D):
    return mc_reference(
        preset,
        V,
        runs=STRICT_RUNS,
        duration=duration / 8.0,
        effects=effects,
        dt_divisor=MC_DT_DIVISOR_STRICT,
    )


def _strict_agreement(mc, sol):
    """The strict comparison of the FP solution ``sol`` (P(v) on the reference's bins and the
    stuck fraction) with the strict reference ``mc``: its ``statistical_agreement`` dict."""
    return mc.statistical_agreement(sol.velocity_pdf(mc.edges), sol.stuck_fraction)


def _assert_strict_pass(mc, sol):
    """P(v) on every bin from 1e-6 rad/s to the 99 % point and the stuck fraction of ``sol``
    within the strict reference ``mc``'s statistical error (its Student-t Bonferroni bound)."""
    res = _strict_agreement(mc, sol)
    assert res["bins"] >= 40  # 1e-6 rad/s to the cut-off at 10 bins per decade
    assert res["passed"], {k: v for k, v in res.items() if k != "z"}


@pytest.mark.slow
@pytest.mark.parametrize("grid", sorted(STRICT_GRIDS))
@pytest.mark.parametrize("preset,V,duration", SLOW_CASES)
def test_fp_2d_within_the_monte_carlo_statistical_error(preset, V, duration, grid, mc_reference):
    """The issue's target in the 2-D form (the five cases without confinement, a = 0): on
    either of STRICT_GRIDS P(v) on every bin from 1e-6 rad/s to the 99 % point, and the stuck
    fraction, agree with 16 dt/64 Monte-Carlo runs within their statistical error alone
    (Student-t bound, Bonferroni over the bins, false alarm 1e-3 per test; relative standard
    errors 0.2-0.7 % per bin).  1-8 min of Monte Carlo a case (shared), 0.2-4 min of FP."""
    mc = _strict_reference(mc_reference, preset, V, duration)
    sol = solve_stationary(
        load_scene(preset, {"V": V, "effects": _MC_EFFECTS_2D}), grid=STRICT_GRIDS[grid]
    )
    assert sol.dimension == 2
    _assert_strict_pass(mc, sol)


@pytest.mark.slow
def test_fp_2d_statistical_agreement_rejects_first_order(mc_reference):
    """Negative control of the test above: the first-order 2-D grid (the former default,
    P(v) off by 6.5 % and the stuck fraction by 20 standard errors at V = 1e-2, measured)
    must fail the same criterion against the same reference."""
    preset, V, duration = SLOW_CASES[1]
    mc = _strict_reference(mc_reference, preset, V, duration)
    sol = solve_stationary(
        load_scene(preset, {"V": V, "effects": _MC_EFFECTS_2D}), grid={"order": 1}
    )
    res = _strict_agreement(mc, sol)
    assert not res["passed"]
    assert res["max_z"] > 2.0 * res["critical"]  # by far, not by a hair (measured 24 vs 6.2)


#: the 3-D (full-model) cases with the grid on which each reaches the strict target, the
#: cheapest found (its measurements and the grids that failed: docs/fokker_planck.md,
#: "Within the Monte Carlo's statistical error (3-D)" and "Which cells to add first (3-D)")
STRICT_GRIDS_3D = {
    ("couette-2006", 1e-3): {"refine": 2.5},
    ("couette-2006", 1e-2): {"refine": 3.2},
    ("couette-2006", 1e-1): {"nv": 320, "u_growth": 1.0746, "nx": 96},
    ("couette-2006-k0.12", 1e-2): {"nv": 320, "u_growth": 1.0746, "nx": 128},
    ("couette-2006-k0.9", 1e-2): {"nv": 384, "u_growth": 1.0574, "nx": 128},
}


@pytest.mark.slow
@pytest.mark.huge  # 17-89 min and 2.4-12.9 GB a case
@pytest.mark.parametrize(
    "preset,V,duration", [c for c in SLOW_CASES if (c[0], c[1]) in STRICT_GRIDS_3D]
)
def test_fp_3d_within_the_monte_carlo_statistical_error(preset, V, duration, mc_reference):
    """The issue's target in the full model (3-D (v, x, u) form): on the grid of
    STRICT_GRIDS_3D, P(v) on every bin from 1e-6 rad/s to the 99 % point and the stuck fraction
    agree with 16 dt/64 Monte-Carlo runs within their statistical error alone (Student-t bound,
    Bonferroni over the bins, false alarm 1e-3 per test).  The automatic grid must fail the
    same test by far (the negative control: the test can tell).  The fine solves take 17-89
    min and 2.4-12.9 GB a case (huge: the k = 0.9 case needs ~13 GB and should run alone);
    the measured |z| of each case: docs/fokker_planck.md."""
    mc = _strict_reference(mc_reference, preset, V, duration, _MC_EFFECTS)
    coarse = _slow_solution(preset, V)  # the automatic grid, shared with the other slow tests
    res = _strict_agreement(mc, coarse)
    assert res["max_z"] > 2.0 * res["critical"]  # measured 2.7-17x the bound (~6.2)
    sol = solve_stationary(
        load_scene(preset, {"V": V, "effects": _MC_EFFECTS, "fp.form": "xu"}),
        grid=STRICT_GRIDS_3D[(preset, V)],
    )
    assert sol.dimension == 3
    _assert_strict_pass(mc, sol)


def test_statistical_agreement_has_its_false_alarm_rate_and_power():
    """The strict comparison on synthetic references with a known mean: a density equal to
    it fails at the stated rate, one shifted by 5 % (10 standard errors) always fails.

    2000 references of 16 runs x 50 bins with independent Gaussian run-to-run scatter (2 % per
    run, so 0.5 % standard errors), alpha = 0.05.  With independent bins the Bonferroni bound
    is nearly exact (rate 1 - (1 - alpha/n)^n = 0.049), so both tests (bins, stuck fraction)
    must fail 2000 x ~0.05 times: within the binomial 1e-4 quantiles on each side (this test's
    own false alarm <= 4e-4).  Measured: 102 and 111.  A bound that were too loose (e.g. the
    4-run t quantile) would fail the lower limit, one too tight the upper.
    """
    from scipy import stats

    rng = np.random.default_rng(20261215)
    edges = log_edges(1e-6, 1e-1, 10)
    mu = np.full(edges.size - 1, 0.5) / (edges[-1] - edges[0])  # flat, moving share 0.5
    n, alpha = 2000, 0.05
    bins_failed = stuck_failed = 0
    for _ in range(n):
        dens = mu * (1.0 + 0.02 * rng.standard_normal((16, mu.size)))
        sf = 0.5 + 0.01 * rng.standard_normal(16)
        ref = MonteCarloReference(
            V=0.01, dt=1e-3, duration=1.0, stuck_fractions=sf, densities=dens, edges=edges
        )
        res = ref.statistical_agreement(mu, 0.5, alpha=alpha, moving_share=1.0)
        assert res["bins"] == mu.size
        assert res["passed"] == (
            res["max_z"] <= res["critical"] and abs(res["stuck_z"]) <= res["stuck_critical"]
        )
        bins_failed += res["max_z"] > res["critical"]
        stuck_failed += abs(res["stuck_z"]) > res["stuck_critical"]
        shifted = ref.statistical_agreement(1.05 * mu, 0.5, alpha=alpha, moving_share=1.0)
        assert not shifted["passed"]
    lo, hi = stats.binom.ppf(1e-4, n, alpha), stats.binom.ppf(1.0 - 1e-4, n, alpha)
    assert lo <= bins_failed <= hi and lo <= stuck_failed <= hi, (bins_failed, stuck_failed)
    with pytest.raises(ValueError, match="runs"):
        MonteCarloReference(
            V=0.01, dt=1e-3, duration=1.0, stuck_fractions=sf[:3], densities=dens[:3], edges=edges
        ).statistical_agreement(mu, 0.5)
    with pytest.raises(ValueError, match="alpha"):
        ref.statistical_agreement(mu, 0.5, alpha=0.0)


@pytest.mark.slow
@pytest.mark.xfail(
    reason="the far tail of P(v) (the last 1 % of the moving time, 0.3-0.5 rad/s) "
    "is 1.5-7x the Monte Carlo's: f's law is widened by the x grid, and "
    "a Gaussian tail amplifies that (see f_variance_error)",
    strict=True,
    raises=AssertionError,
)
def test_fp_velocity_pdf_tail_against_monte_carlo(mc_reference):
    preset, V, duration = SLOW_CASES[1]
    mc = _slow_reference(mc_reference, preset, V, duration)
    pdf = _slow_solution(preset, V).velocity_pdf(mc.edges)
    tail = mc.resolved(0.3) & ~mc.bulk(0.99) & (mc.edges[:-1] > 1e-2)
    if tail.sum() < 2:  # a broken precondition must not pass as the expected failure
        pytest.fail(f"only {tail.sum()} resolved tail bins")
    m, s = mc.velocity_pdf[tail], mc.velocity_pdf_sem[tail]
    assert np.all(np.abs(pdf[tail] - m) <= PDF_TOL * m + _tq(mc) * s)


# --- 3-D in (v, x, u = k x - f), graded u (grid={"coords": "xu"}) ------------------------------

XU_SMALL = {"coords": "xu", "nv": 16, "nx": 16, "nu": 12, "u_growth": 1.5}


def _full(**over):
    return load_scene("couette-2006", {"effects": _MC_EFFECTS, "fp.form": "xu", **over})


def test_xu_generator_is_a_rate_matrix_with_exact_x_drift():
    disc = discretise(_full(), grid=XU_SMALL)
    assert disc.dimension == 3 and disc.coords == ("v", "x", "u")
    G = disc.generator.tocoo()
    off = G.row != G.col
    assert np.all(G.data[off] >= 0.0)
    colsum = np.asarray(disc.generator.sum(axis=0)).ravel()
    assert np.abs(colsum).max() <= 1e-14 * np.abs(disc.generator.diagonal()).max()
    e = disc.axes["u"].edges
    nb = disc.info["n_below"]
    assert e[nb] == pytest.approx(disc.params["F0"], abs=1e-15)  # release line is a u edge
    assert np.diff(e)[nb] == pytest.approx(disc.info["u_fine"], rel=1e-6)
    # the x drift is exactly V - v (moving) / V (stuck) away from the x ends and band edges:
    # leak = intended - generator drift, nonzero only in the boundary cells
    bset = np.zeros(disc.n_unknowns, bool)
    for side in ("x_min", "x_max", "f_min", "f_max"):
        bset[disc.boundary[side]] = True
    # (round-off: sticking rates ~1e8 /s times x ~ 1.5 rad, differenced)
    tol = 1e-15 * np.abs(disc.generator.diagonal()).max() * np.abs(disc.axes["x"].edges).max()
    assert np.abs(disc.leak[~bset]).max() <= tol
    assert np.abs(disc.leak[~bset]).max() <= 1e-5 * disc.params["V"]  # measured 1.8e-6 V
    # out-of-band (masked) cells are transient: no transition leads into them
    band = np.broadcast_to(disc.info["band"], disc.shape).ravel()
    masked = np.flatnonzero(~band)
    into = np.isin(G.row[off], masked)
    assert not np.any(into & ~np.isin(G.col[off], masked))


def test_xu_stationary_solution_and_mean_velocity_identity():
    sol = solve_stationary(_full(), grid={**XU_SMALL, "order_x": False}, check="off")
    st = sol.stats
    assert st["mass_error"] <= 1e-12
    assert np.all(sol.masses >= 0.0) and st["min_density"] >= -1e-12
    assert st["residual"] <= 1e-10
    band = np.broadcast_to(sol.disc.info["band"], sol.disc.shape)
    assert sol.moving[~band].sum() == 0.0  # masked cells hold no stationary mass
    assert 0.0 < sol.stuck_fraction < 1.0
    for name in ("x", "u"):
        e, d = sol.marginal(name)
        assert np.sum(d * np.diff(e)) == pytest.approx(1.0, abs=1e-12)
    V = sol.V
    assert V - sol.mean_velocity == pytest.approx(st["mean_velocity_defect"], abs=1e-11 * V)


def test_xu_evolution_layout_and_invariants():
    from stickslip.fokker_planck import FokkerPlanckPDE

    sol = solve_stationary(_full(), grid={**XU_SMALL, "order": 1}, check="off")
    eq = FokkerPlanckPDE(sol.disc)
    # the stuck (f, u) unknowns are packed into leading planes: the layout is a bijection
    assert np.array_equal(eq.from_field(eq.to_field(sol.masses)), sol.masses)
    assert np.unique(eq.positions).size == sol.disc.n_unknowns
    # the stationary density is a fixed point of the py-pde rate (same generator)
    rate = eq.rate_data(eq.to_field(sol.masses).data)
    assert np.abs(rate).sum() <= 1e-9 * np.abs(sol.disc.generator.diagonal() @ sol.masses)
    res = evolve(_full(), 2.0, disc=sol.disc, initial="stuck", interval=1.0)
    fin = res.final
    assert fin.stats["mass_error"] <= 1e-12  # each step keeps the mass it started with
    assert np.all(fin.masses >= -1e-12)  # order 1: I - dt G is an M-matrix
    assert 0.0 < res.stuck_fraction[-1] <= 1.0


def test_sliding_f_law_is_exact_up_to_first_order_x_smearing():
    """Per unit slip f is an OU process, N(0, D/2a) exactly; the (v, x, u) form's upwind x flux
    smears it at first order in h_x.  Measured variance errors (V = 0.1, nv = 32, nu = 16):
    0.388, 0.255, 0.191 at nx = 32, 48, 64 (orders 1.04, 1.00)."""
    scene = _full(V=0.1)
    nxs = np.array([32, 48, 64])
    err = np.array(
        [
            solve_stationary(
                scene, grid={"nv": 32, "nx": int(n), "nu": 16, "order_x": False}, check="off"
            ).stats["f_variance_error"]
            for n in nxs
        ]
    )
    assert np.all(err > 0.0)  # numerical diffusion only adds variance
    order = np.polyfit(np.log(1.0 / nxs), np.log(err), 1)[0]  # slope of log err vs log h_x
    assert 0.8 <= order <= 1.2  # first-order upwind in x


def test_3d_limited_x_flux_trades_the_identity_for_less_f_smearing():
    """The default limited x correction: f's variance error falls at order ~1.7 in h_x
    (measured 0.170, 0.085, 0.052 at nx = 32, 48, 64; V = 0.1, nv = 32, nu = 16; orders 1.7,
    1.7), 2-4x below first order's, and <v> = V is no longer a discrete identity: its error
    is a discretisation error that falls with h_x, slowly on these coarse grids (measured
    -1.86e-3, -1.85e-3, -1.31e-3; -6.7e-4 at nx = 96)."""
    scene = _full(V=0.1)
    nxs = np.array([32, 48, 64])
    sols = [
        solve_stationary(scene, grid={"nv": 32, "nx": int(n), "nu": 16}, check="off") for n in nxs
    ]
    assert all(s.disc.info["order_x"] == 2 for s in sols)
    err = np.array([s.stats["f_variance_error"] for s in sols])
    assert np.all(err > 0.0)
    order = np.polyfit(np.log(1.0 / nxs), np.log(err), 1)[0]
    assert 1.3 <= order <= 2.1  # limited second order: between 1 (clipped) and 2
    dv = np.array([abs(s.mean_velocity / s.V - 1.0) for s in sols])
    assert dv[-1] < 0.8 * dv[0] <= 3e-3  # the <v> error shrinks with h_x (measured 0.70x)


def test_automatic_nx_resolves_f_whatever_its_width():
    """a = 1e3: sigma_f = 2.2e-3 N m, 8x narrower than couette-2006's.  The automatic nx keeps
    2.2 x cells per sigma_f along the band (nx = 355), and the band keeps the active unknowns
    at ~1e5; f's law per slip is then right (measured variance error -0.0015; at nx = 64 the
    band would hold 0.4 cells per sigma_f)."""
    sol = solve_stationary(_full(a=1e3), check="off")
    assert sol.stats["grid"]["x"] >= 300
    assert sol.stats["active_unknowns"] <= 1.2e5
    assert abs(sol.stats["f_variance_error"]) <= 0.05


@pytest.mark.parametrize("coords", ["fu", "fx", "vfu"])
def test_removed_full_model_forms_are_refused_by_name(coords):
    """The (v, f, u) and (v, f, x) forms were removed: the error names the key and the forms
    there are."""
    with pytest.raises(
        SceneError,
        match=r"grid coords = '\w+': the full model's forms are "
        r"'xu', 'hermite'",
    ) as exc:
        discretise(_three_d(), grid={"coords": coords, "nv": 16, "nx": 24})
    assert exc.value.key == "coords" and "\n" not in str(exc.value)


def test_uniform_u_grid_is_refused():
    """The 2-D form's uniform u grid (u_fine = 0) was removed: u_fine must be > 0."""
    with pytest.raises(SceneError, match="u_fine = 0.0: must be a finite float > 0"):
        discretise(_two_d(), grid={**SMALL[2], "u_fine": 0.0})
    with pytest.raises(SceneError, match="u_fine"):
        discretise(_two_d(), grid={**SMALL[2], "u_fine": -1e-7})


def test_given_x_range_keeps_the_automatic_x_spacing():
    """A given x range with automatic nx gets the automatic spacing (twice the range: about
    twice the cells); a given nx stays the count it says."""
    sc = _full()
    auto = discretise(sc, grid={})
    e = auto.axes["x"].edges
    span = e[-1] - e[0]
    wide = discretise(sc, grid={"x_range": (e[0] - span / 2, e[-1] + span / 2)})
    assert wide.info["h_x"] == pytest.approx(auto.info["h_x"], rel=0.05)
    assert wide.shape[1] >= 2 * auto.shape[1]
    literal = discretise(sc, grid={"x_range": (e[0] - span / 2, e[-1] + span / 2), "nx": 64})
    assert literal.shape[1] == 64


def test_unresolved_u_grid_is_named():
    """a = 1e3 at V = 1 on a coarse grid: f is smeared by the u chain (drift a f v ~ 2 N m/s
    at Peclet number ~3), not by the x flux, and the warning says to raise fp.nu (nu = 96 at
    the automatic nx gives a variance error of 1e-4)."""
    sc = _full(a=1e3, V=1.0)
    with pytest.warns(ResolutionWarning) as record:
        solve_stationary(sc, grid={"nv": 24, "nx": 48}, check="warn")
    messages = [str(w.message) for w in record]
    assert any("cannot resolve the scene: raise fp.nu" in m for m in messages), messages


def test_unresolvable_scene_warns_what_to_change():
    # V = 1e-5 on a coarse (v, x, u) grid: f per unit slip has 3.4x its exact variance
    # (measured 2.35) and <v>/V - 1 = 0.46, where nx = 48 gives 0.98 and 0.017
    scene = _full(V=1e-5)
    with pytest.warns(ResolutionWarning) as record:
        sol = solve_stationary(scene, grid={"nv": 24, "nx": 32, "nu": 16}, check="warn")
    messages = [str(w.message) for w in record]
    assert any("cannot resolve the scene: raise fp.nx" in m for m in messages), messages
    assert sol.stats["f_variance_error"] > 1.0


def test_f_smeared_from_the_start_is_not_widened_and_is_reported():
    """k = 100, I = 3e-7 on the stability grid: f's variance error is ~9.5 at the first solve
    (above F_WIDEN_FUTILE = 4), so the mass at the f band edges is smearing, not truncation.
    The band is not widened (four widenings cost 22x and changed the stuck fraction by 1e-4),
    and the warnings say that the grid cannot resolve the scene, including the mean-velocity
    defect the band edges leave (measured 2.9 % and 2.8 % of V)."""
    from stickslip.fokker_planck.widening import F_WIDEN_FUTILE

    sc = _full(k=100.0, I=3e-7)
    with pytest.warns(ResolutionWarning) as record:
        sol = solve_stationary(sc, grid={"nv": 24, "nu": 12, "nx": 48})
    messages = [str(w.message) for w in record]
    assert sol.stats["f_variance_error"] > F_WIDEN_FUTILE
    assert sol.disc.info["f_max"] == sol.disc.info["auto_bounds"]["f_max"]  # not widened
    assert any("cannot resolve the scene: raise fp.nx" in m for m in messages), messages
    leak = [m for m in messages if "hold back more than" in m]
    assert leak and "f_min" in leak[0] and "raise fp.nx" in leak[0], messages
    assert abs(sol.mean_velocity / sol.V - 1.0) < 0.5  # finite and bounded (measured 3e-4)
    # the stability matrix's bounds (validation.checks.stability.judge_fp); measured residual 3e-10, the
    # exit rates of the active cells span 53 .. 1.8e13 /s
    assert sol.stats["residual"] <= 1e-8 and sol.stats["min_density"] >= -1e-10


def test_monte_carlo_reference_is_reproducible_and_checks_its_input():
    mc = monte_carlo_reference(
        "couette-2006", 0.1, runs=2, duration=200.0, effects=_MC_EFFECTS, trajectories=1
    )
    again = monte_carlo_reference(
        "couette-2006", 0.1, runs=2, duration=200.0, effects=_MC_EFFECTS, trajectories=1, threads=1
    )
    assert np.array_equal(mc.stuck_fractions, again.stuck_fractions)  # seeded, any threads
    assert np.array_equal(mc.densities, again.densities)
    assert mc.stuck_fractions[0] != mc.stuck_fractions[1]  # independent streams per run
    assert mc.densities.shape == (2, mc.edges.size - 1)
    cmp = mc.compare_pdf(mc.velocity_pdf, max_rel_sem=1.0)
    assert cmp["l1"] == 0.0 and np.all(cmp["z"] == 0.0)
    with pytest.raises(ValueError, match="bins"):
        mc.compare_pdf(mc.velocity_pdf[1:])
    for bad in ({"runs": 0}, {"duration": -1.0}, {"dt_divisor": 0.5}):
        kw = {"runs": 2, "duration": 200.0, **bad}
        with pytest.raises(ValueError, match=next(iter(bad))):
            monte_carlo_reference("couette-2006", 0.1, **kw)


def test_scene_key_x_order_selects_the_x_flux():
    """``fp.x_order = 1``: first-order x fluxes and the exact discrete <v> = V; the default
    (0 = 2) the limited correction; the grid argument overrides the scene."""
    scene = load_scene("couette-2006", {"effects": _MC_EFFECTS, "fp.x_order": 1, "fp.form": "xu"})
    assert discretise(scene, grid=SMALL[3]).info["order_x"] == 1
    assert discretise(_full(), grid=SMALL[3]).info["order_x"] == 2
    assert discretise(scene, grid={**SMALL[3], "order_x": True}).info["order_x"] == 2
    sol = solve_stationary(scene, grid=SMALL[3], check="off")
    assert sol.V - sol.mean_velocity == pytest.approx(
        sol.stats["mean_velocity_defect"], abs=1e-11 * sol.V
    )  # exact identity
    with pytest.raises(SceneError, match="x_order"):
        load_scene("couette-2006", {"fp.x_order": 3})


def test_scene_key_refine_scales_every_form():
    """``fp.refine``: every cell count (automatic or given) times the factor, the graded u
    cells' growth to its root; 1 is the automatic grid itself (same generator, bit for bit);
    the grid argument overrides the scene; out of range is a SceneError naming the key."""
    full = _full(V=0.01)
    base, fine = discretise(full), discretise(full, grid={"refine": 2})
    assert np.array_equal(discretise(full, grid={"refine": 1}).generator.data, base.generator.data)
    assert fine.axes["v"].n == 2 * base.axes["v"].n
    assert fine.axes["x"].n == 2 * base.axes["x"].n
    assert fine.info["u_growth"] == pytest.approx(base.info["u_growth"] ** 0.5, rel=1e-12)
    assert fine.info["refine"] == 2.0 and base.info["refine"] == 1.0
    # a given count is scaled too, and the scene key acts like the grid key
    scene = load_scene(
        "couette-2006", {"effects": _MC_EFFECTS, "V": 0.01, "fp.refine": 0.5, "fp.form": "xu"}
    )
    assert discretise(scene, grid={"nv": 40}).axes["v"].n == 20
    assert discretise(scene, grid={"refine": 1.0}).axes["v"].n == base.axes["v"].n
    # the 1-D and 2-D forms
    abbm = load_scene("abbm")
    assert discretise(abbm, grid={"refine": 1.5}).axes["v"].n == round(
        1.5 * discretise(abbm).axes["v"].n
    )
    two = _two_d(V=0.01)
    assert discretise(two, grid={"refine": 2}).axes["v"].n == 2 * discretise(two).axes["v"].n
    for bad in (0.1, 9.0):
        with pytest.raises(SceneError, match=r"fp\.refine"):
            load_scene("couette-2006", {"fp.refine": bad})
        with pytest.raises(SceneError, match=r"fp\.refine"):
            discretise(full, grid={"refine": bad})

"""Tests of the time evolution (stickslip.fokker_planck.evolve) on the Hermite form of the
full model and of the default adaptive solver's stop and counters."""

from __future__ import annotations

import numpy as np
import pytest

from stickslip.errors import SceneError
from stickslip.fokker_planck import evolve, solve_stationary
from stickslip.fokker_planck import FokkerPlanckPDE
from stickslip.fokker_planck.forms.hermite import HermiteSolution
from stickslip.scene import load_scene

#: a small Hermite grid: 24 x 24 (v, u) blocks (graded u: ~3e3 cells), modes 0 .. 4 (1.5e4
#: unknowns, solved directly; negative mass 2.4e-5, below the warning)
HERMITE_SMALL = {"nv": 24, "nu": 24, "modes": 4}


@pytest.fixture(autouse=True)
def _fp_errors():
    # numpy floating-point errors are failures (underflow to 0 is the intended behaviour)
    with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
        yield


def _hermite_scene():
    return load_scene("couette-2006", {"V": 0.01, "fp.form": "hermite"})


@pytest.fixture(scope="module")
def hermite_stationary():
    with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
        return solve_stationary(_hermite_scene(), grid=HERMITE_SMALL, check="off")


def test_hermite_field_layout_is_a_bijection_with_the_modes_as_planes(hermite_stationary):
    sol = hermite_stationary
    d = sol.disc
    eq = FokkerPlanckPDE(d)
    assert eq.field_shape == (d.modes + 1, d.shape[0] + 1, d.shape[1])
    x = sol.modes.T.ravel()  # the interleaved unknowns
    fld = eq.to_field(x)
    assert np.array_equal(eq.from_field(fld), x)
    assert np.unique(eq.positions).size == d.n_unknowns
    # plane n holds mode n: its moving cells are the block's moving masses of that mode
    for n in range(d.modes + 1):
        assert np.array_equal(fld.data[n, 1:].ravel(), sol.modes[n, : d.n_moving])
    # the stationary modes are a fixed point of the py-pde rate (same operator, with the
    # limited v correction): the rate-scaled residual is the solve's own (<= 1e-8 here)
    rate = eq.rate_data(fld.data)
    scale = np.abs(d.generator.diagonal() * x).sum()
    assert np.abs(rate).sum() <= 1e-8 * scale


def test_hermite_evolution_from_rest_ends_on_the_stationary_solution(hermite_stationary):
    """From all mass stuck (f at its stationary law) the default evolution stops as
    stationary and equals solve_stationary's answer, every mode: L1 <= 1e-7 (the stop at an
    estimated 1e-9, optimistic by up to ~10x, plus the stationary defect correction's own
    error)."""
    sol = hermite_stationary
    res = evolve(_hermite_scene(), 1e6, disc=sol.disc, interval=1e5)
    fin = res.final
    assert isinstance(fin, HermiteSolution)
    assert fin.stats["stationary"] and fin.stats["t_stationary"] < 1e6
    assert fin.stats["mass_error"] <= 1e-12  # mode 0's mass is kept step by step
    assert np.abs(fin.modes - sol.modes).sum() <= 1e-7
    assert res.stuck_fraction[0] == 1.0
    assert fin.stuck_fraction == pytest.approx(sol.stuck_fraction, abs=1e-7)
    assert fin.mean_velocity == pytest.approx(sol.mean_velocity, rel=1e-6)
    # the joint density in (v, u, f) and the marginals, as for the stationary solution
    f = np.linspace(-3.0, 3.0, 7) * sol.disc.sigma
    assert np.allclose(
        fin.joint_density_f(f),
        sol.joint_density_f(f),
        rtol=0.0,
        atol=1e-6 * np.abs(sol.joint_density_f(f)).max(),
    )
    for name in ("v", "f"):
        e1, p1 = fin.marginal(name)
        e0, p0 = sol.marginal(name)
        assert np.array_equal(e1, e0)
        assert np.abs(p1 - p0).max() <= 1e-6 * np.abs(p0).max()
    si = res.info["solver"]
    assert fin.stats["steps"] == si["steps"] > 0
    assert si["factorisations"] <= si["steps"] and si["solves"] >= si["steps"]


def test_hermite_evolution_through_gmres_ends_on_the_stationary_solution(
    hermite_stationary, monkeypatch
):
    """The step solves of the large grids (GMRES with the incomplete LU of I - dt G in the
    stationary solve's u-major order, single precision), forced on the small grid: from rest
    to the stationary state, which equals solve_stationary's (L1 <= 1e-7 over every mode, as
    with the direct steps: the stop's 1e-9 estimate plus the defect correction's error)."""
    from stickslip.fokker_planck import shifted

    monkeypatch.setattr(shifted, "ADAPTIVE_DIRECT_LIMIT", 0)
    sol = hermite_stationary
    res = evolve(_hermite_scene(), 1e6, disc=sol.disc, interval=1e5)
    si = res.info["solver"]
    assert si["linear_solver"] == "krylov" and si["gmres_steps"] > 0
    fin = res.final
    assert fin.stats["stationary"]
    assert np.abs(fin.modes - sol.modes).sum() <= 1e-7
    assert fin.stuck_fraction == pytest.approx(sol.stuck_fraction, abs=1e-7)


def test_hermite_stationary_start_stays_put(hermite_stationary):
    """The stationary modes as the start: every step keeps them (L1 <= 1e-8: the step's
    fixed-point tolerance, 1e-10, amplified by its slow contraction), and a run without the stationarity stop reaches its end time."""
    sol = hermite_stationary
    res = evolve(
        _hermite_scene(), 5.0, disc=sol.disc, initial=sol, interval=1.0, stationary_tol=None
    )
    assert not res.final.stats["stationary"]
    assert res.final.stats["t_reached"] == pytest.approx(5.0)
    assert np.allclose(res.times, np.arange(6.0))  # dense output at the tracker times
    assert np.abs(res.final.modes - sol.modes).sum() <= 1e-8


def test_adaptive_step_tolerance_controls_the_error_at_first_order():
    """A transient where the user asks for one (an end time and rtol): the error at t = 1 s
    against a reference falls with rtol, at first order in the mean step (fitted slope of
    log error on log(1 s / steps) over rtol = 1e-2, 3e-3, 1e-3: measured 0.97; band 0.8-1.2
    for the non-uniform step sequence), i.e. as rtol^(1/2) (local error control of a
    first-order method).  The reference: fixed-step implicit Euler at dt = 1e-4 and 2e-4 s,
    Richardson-extrapolated (below the dt = 1e-4 s run's own error, ~1e-4 in L1, itself 80x
    below the smallest error measured; checked at >= 10x)."""
    scene = load_scene("couette-2006", {"effects": ["inertia", "friction", "brownian", "stick"]})
    sol = solve_stationary(scene, grid={"nv": 40, "nu": 40, "order": 1})
    fine, coarse = (
        evolve(scene, 1.0, disc=sol.disc, method="implicit-euler", dt=dt, interval=1.0).final.masses
        for dt in (1e-4, 2e-4)
    )
    ref = 2.0 * fine - coarse
    errs, steps = [], []
    for rtol in (1e-2, 3e-3, 1e-3):
        r = evolve(scene, 1.0, disc=sol.disc, rtol=rtol, interval=1.0)
        errs.append(np.abs(r.final.masses - ref).sum())
        steps.append(r.final.stats["steps"])
    assert errs[2] < errs[1] < errs[0], errs
    order = np.polyfit(np.log(1.0 / np.asarray(steps, float)), np.log(errs), 1)[0]
    assert 0.8 <= order <= 1.2, (order, errs, steps)
    assert errs[2] >= 10.0 * np.abs(fine - ref).sum()  # the reference is good enough here


def test_evolve_refuses_a_bad_stationary_tolerance():
    with pytest.raises(SceneError, match="stationary_tol"):
        evolve("abbm", 1.0, stationary_tol=-1.0)


def test_hermite_until_stationary_by_default(hermite_stationary):
    """``evolve(scene)`` without an end time runs until stationary: no step error control,
    steps growing 16-fold from 1 s, and ends on solve_stationary's answer (L1 <= 1e-7 over
    every mode, as the controlled run: the stop's 1e-9 estimate, optimistic by up to ~10x,
    plus the defect correction's error) in a number of steps set by the growth (on this grid
    9; the bound 20 would be 16^20 s ~ 1e24 s of evolution: a count, not a timing)."""
    sol = hermite_stationary
    res = evolve(_hermite_scene(), disc=sol.disc)
    fin = res.final
    assert fin.stats["stationary"] and fin.stats["t_end"] == np.inf
    assert fin.stats["t_reached"] == fin.stats["t_stationary"] < np.inf
    assert 3 <= fin.stats["steps"] <= 20
    assert res.info["solver"]["rejected"] == 0
    assert np.abs(fin.modes - sol.modes).sum() <= 1e-7
    assert fin.stuck_fraction == pytest.approx(sol.stuck_fraction, abs=1e-7)
    assert fin.stats["mass_error"] <= 1e-12
    # stored: the start, then states at times growing as the steps do
    assert res.times[0] == 0.0 and res.stuck_fraction[0] == 1.0
    assert np.all(np.diff(res.times) > 0.0)


def test_hermite_until_stationary_through_gmres(hermite_stationary, monkeypatch):
    """The same run with the large grids' step solves (GMRES with the mass row, the
    incomplete LU kept across step sizes), forced on the small grid: stationary, on
    solve_stationary's answer (L1 <= 1e-7 as above), with fewer incomplete LUs than steps."""
    from stickslip.fokker_planck import shifted

    monkeypatch.setattr(shifted, "ADAPTIVE_DIRECT_LIMIT", 0)
    sol = hermite_stationary
    res = evolve(_hermite_scene(), disc=sol.disc)
    si = res.info["solver"]
    assert si["linear_solver"] == "krylov" and res.final.stats["stationary"]
    assert si["factorisations"] < si["steps"]
    assert np.abs(res.final.modes - sol.modes).sum() <= 1e-7
    assert res.final.stuck_fraction == pytest.approx(sol.stuck_fraction, abs=1e-7)


def test_until_stationary_in_one_and_two_dimensions():
    """The same default on the 1-D ABBM and the 2-D (v, u) form (small grid): stationary,
    and equal to solve_stationary (L1 <= 1e-7, the stop's estimate with its ~10x optimism)."""
    for preset, over, grid in (
        ("abbm", {}, {}),
        (
            "couette-2006",
            {"effects": ["inertia", "friction", "brownian", "stick"]},
            {"nv": 40, "nu": 40},
        ),
    ):
        scene = load_scene(preset, over)
        sol = solve_stationary(scene, grid=grid)
        res = evolve(scene, disc=sol.disc)
        assert res.final.stats["stationary"], preset
        assert np.abs(res.final.masses - sol.masses).sum() <= 1e-7, preset


def test_step_solve_with_the_mass_row_is_exact_and_keeps_the_mass(hermite_stationary):
    """The step solves replace the pinned equation by the mass (which I - dt G keeps): every
    other equation holds (rate-scaled residual <= 1e-11, GMRES's stop; direct ~1e-15) and the
    mass to 1e-12, at a moderate and at a very long step, by direct solves and GMRES alike.
    The plain solve agrees at dt = 1 s to 1e-6 relative (its error: the rounding of G's
    column sums, ~3e-5 /s here, times dt), which the pinned one does not have."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from stickslip.fokker_planck.shifted import ShiftedSolves
    from stickslip.fokker_planck.krylov import rate_scaled_residual

    d = hermite_stationary.disc
    eq = FokkerPlanckPDE(d)
    n = eq.G.shape[0]
    mass_pos = eq.positions[0 :: d.modes + 1]
    pin = int(eq.positions[d.pin])
    b = np.zeros(n)
    b[eq.positions] = hermite_stationary.modes.T.ravel()
    b[mass_pos[:50]] += 1e-2  # off the stationary state: the step moves it
    identity = sp.identity(n, format="csr")
    for dt in (1.0, 1e12):
        A = (identity - dt * eq.G).tocsr()
        for limit in (None, 0):  # direct; GMRES with the incomplete LU
            solves = ShiftedSolves(eq.G, {}, direct_limit=limit, pin=pin, mass_pos=mass_pos)
            y = solves(dt, b, b)
            r = A @ y - b
            r[pin] = 0.0
            assert rate_scaled_residual(r, A.diagonal(), y) <= 1e-11, (dt, limit)
            assert abs(y[mass_pos].sum() - b[mass_pos].sum()) <= 1e-12 * b[mass_pos].sum()
            if dt == 1.0:
                plain = spla.spsolve(A.tocsc(), b)
                assert np.abs(y - plain).sum() <= 1e-6 * np.abs(plain).sum(), limit


def test_until_stationary_refuses_what_it_cannot_do():
    with pytest.raises(SceneError, match="t_range"):
        evolve("abbm", method="implicit-euler", dt=0.1)
    with pytest.raises(SceneError, match="stationary_tol"):
        evolve("abbm", stationary_tol=None)

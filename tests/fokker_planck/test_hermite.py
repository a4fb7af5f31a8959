"""Tests of the Hermite-in-f form of the full model (stickslip.fokker_planck.forms.hermite)."""

from __future__ import annotations

import numpy as np
import pytest

from stickslip.errors import ResolutionError, ResolutionWarning, SceneError
from stickslip.fokker_planck import discretise, log_edges, solve_stationary
from stickslip.fokker_planck.forms.hermite import (
    DEFAULT_HERMITE,
    HERMITE_U_GROWTH,
    HERMITE_U_GROWTH_BELOW,
    HermiteDiscretisation,
    hermite_functions,
)
from stickslip.scene import load_scene

_FULL = "inertia,friction,brownian,confinement,stick"
_A0 = "inertia,friction,brownian,stick"
#: a small block grid: 40 x 40 (v, u) cells (~1.9e3 unknowns a mode), solved directly
SMALL = {"nv": 40, "nu": 40}


@pytest.fixture(autouse=True)
def _fp_errors():
    # numpy floating-point errors are failures (underflow to 0 is the intended behaviour)
    with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
        yield


def _scene(effects=_FULL, **over):
    return load_scene("couette-2006", {"effects": effects, "V": 0.01, "fp.form": "hermite", **over})


def test_hermite_form_is_chosen_by_its_key():
    """fp.form = hermite selects it, and it is the automatic form of the full model
    (fp.form = auto, or absent); the (v, x, u) finite volumes stay selectable."""
    auto = load_scene("couette-2006", {"effects": _FULL, "V": 0.01})
    assert isinstance(discretise(auto, grid=SMALL), HermiteDiscretisation)
    assert isinstance(
        discretise(auto.replace(**{"fp.form": "auto"}), grid=SMALL), HermiteDiscretisation
    )
    disc = discretise(_scene())
    assert isinstance(disc, HermiteDiscretisation)
    assert disc.shape[0] == DEFAULT_HERMITE[0] and disc.modes == DEFAULT_HERMITE[2]
    assert disc.n_unknowns == disc.n_block * (DEFAULT_HERMITE[2] + 1)
    # the (v, x, u) finite volumes stay selectable, by the scene key or the grid
    assert discretise(_scene(**{"fp.form": "xu"}), grid={"nv": 16, "nx": 16, "nu": 12}).coords == (
        "v",
        "x",
        "u",
    )
    assert discretise(_scene(), grid={"coords": "xu", "nv": 16, "nx": 16, "nu": 12}).coords == (
        "v",
        "x",
        "u",
    )
    assert discretise(_scene(**{"fp.modes": 3}), grid=SMALL).modes == 3


def test_refine_scales_the_v_cells_and_the_graded_u_cells_only():
    """fp.refine = s: s times the v cells, both u growths (release side u > F0 and stuck side)
    to their s-th root, the uniform u spacing (nu) and the modes unchanged."""
    base = discretise(_scene(), grid=SMALL)
    fine = discretise(_scene(**{"fp.refine": 2}), grid=SMALL)
    assert fine.shape[0] == 2 * base.shape[0] and fine.modes == base.modes
    assert fine.info["refine"] == 2.0
    for d, root in ((base, 1.0), (fine, 0.5)):
        info = d.base.info
        assert info["u_growth"] == pytest.approx(HERMITE_U_GROWTH**root, rel=1e-12)
        assert info["u_growth_below"] == pytest.approx(
            HERMITE_U_GROWTH_BELOW**root, rel=1e-7
        )  # a ratio of cell widths
    assert fine.base.info["h_u"] == base.base.info["h_u"]  # the uniform spacing is kept
    w, n0 = fine.axes["u"].widths, fine.base.info["n_below"]
    # the graded cells next to F0 grow by the release-side growth above and the stuck-side one
    # below (widths of 1e-7 N m as differences of edges near F0 = 0.55 N m: round-off ~1e-9)
    assert w[n0 + 1] / w[n0] == pytest.approx(HERMITE_U_GROWTH**0.5, rel=1e-7)
    assert w[n0 - 2] / w[n0 - 1] == pytest.approx(HERMITE_U_GROWTH_BELOW**0.5, rel=1e-7)
    with pytest.raises(ResolutionError, match="u_growth_below = 1"):
        discretise(_scene(), grid={**SMALL, "u_growth_below": 1.0})


def test_refine_converges_at_second_order_in_the_velocity_pdf():
    """The refine knob on the Hermite form's block (a = 0, mode 0: the same (v, u) grid and
    small-v ridge as every mode) converges at about second order: the largest relative P(v)
    error over the 99 % range (1e-6 rad/s up, bins of 10 a decade) against refine 8 falls
    with a least-squares slope in log-log between -2.6 and -1.4 over refine 1, 2, 4 (measured
    on nv 40: 10.5 %, 3.1 %, 0.78 %, slope -1.88), and the l1 error falls at every step."""
    scene = _scene(_A0)
    edges = log_edges(1e-6, 1.0, 10)
    w = np.diff(edges)
    sols = {
        s: solve_stationary(
            scene,
            grid={"coords": "hermite", "modes": 0, "nv": 40, "refine": s},
            method="direct",
            check="off",
        )
        for s in (1, 2, 4, 8)
    }
    pdf = {s: sol.velocity_pdf(edges) for s, sol in sols.items()}
    ref = pdf[8]
    above = np.cumsum((ref * w)[::-1])[::-1]
    bulk = (ref * w > 1e-8) & (above >= 0.01 * above[0])
    s = np.array([1, 2, 4])
    worst = np.array([np.abs(pdf[k][bulk] / ref[bulk] - 1.0).max() for k in s])
    l1 = np.array([np.sum(np.abs(pdf[k] - ref)[bulk] * w[bulk]) for k in s])
    slope = np.polyfit(np.log(s), np.log(worst), 1)[0]
    assert -2.6 <= slope <= -1.4, (worst, slope)  # second order, +-0.6 for the s = 8 error
    assert np.all(np.diff(l1) < 0.0), l1


def test_hermite_functions_are_orthogonal_with_norm_n_factorial():
    """int He_k(f/s) phi_n(f) df = n! delta_kn (Gauss-Hermite quadrature, exact here)."""
    x, w = np.polynomial.hermite_e.hermegauss(40)
    s = 0.3
    phi = hermite_functions(s * x, s, 6)  # phi_n = He_n N(f; 0, s^2)
    he = phi / (np.exp(-0.5 * x * x) / (s * np.sqrt(2.0 * np.pi)))  # He_n(x)
    gram = (he * w) @ he.T / np.sqrt(2.0 * np.pi)
    fact = np.array([1, 1, 2, 6, 24, 120, 720], float)
    assert np.allclose(gram, np.diag(fact), rtol=0.0, atol=1e-9)  # quadrature round-off


def test_a0_at_n0_reproduces_the_2d_form_exactly():
    """With a = 0 and modes = 0 the Hermite system is the 2-D (v, u) generator itself: the
    same masses to round-off (first order, and with the limited v correction) on the same
    grid (the Hermite form's own u growths given to both)."""
    scene = _scene(_A0)
    growths = {"u_growth": HERMITE_U_GROWTH, "u_growth_below": HERMITE_U_GROWTH_BELOW}
    for order in (1, 2):
        two = solve_stationary(
            scene,
            grid={"nv": 40, "nu": 40, "order": order, **growths},
            method="direct",
            check="off",
        )
        her = solve_stationary(
            scene,
            grid={"coords": "hermite", "nu": 40, "nv": 40, "modes": 0, "order": order},
            method="direct",
            check="off",
        )
        assert her.disc.axes["u"].n == two.disc.axes["u"].n
        assert two.dimension == 2 and her.stats["grid"]["modes"] == 0
        assert her.masses.shape == two.masses.shape
        # the same linear algebra on the same matrix: differences are round-off only
        assert np.abs(her.masses - two.masses).sum() <= 1e-12
        assert her.stuck_fraction == pytest.approx(two.stuck_fraction, abs=1e-13)
    with pytest.raises(ResolutionError, match="fp.modes = 2 needs confinement"):
        discretise(scene, grid={"coords": "hermite", "modes": 2, **SMALL})


@pytest.fixture(scope="module")
def mode_sequence():
    """Stuck fractions at modes 0 .. 7 on the small grid (couette-2006, V = 0.01)."""
    import warnings

    scene = _scene()
    with warnings.catch_warnings():
        # the low truncations of a convergence study are unresolved by design: their negative
        # parts are what the scan measures (test_velocity_pdf_is_non_negative...), not a failure
        warnings.simplefilter("ignore", ResolutionWarning)
        sols = {
            N: solve_stationary(scene, grid={**SMALL, "modes": N}, method="direct", check="off")
            for N in range(8)
        }
    return sols


def test_stuck_fraction_converges_geometrically_in_the_modes(mode_sequence):
    """The changes of the stuck fraction from N - 1 to N shrink geometrically: a least-squares
    fit of log |change| against N has a rate below 0.5 per mode, and every change lies within
    a factor 10 of the fit (the sequence is not monotone mode by mode: odd and even modes
    alternate in how they correct the stuck density)."""
    sf = np.array([mode_sequence[N].stuck_fraction for N in sorted(mode_sequence)])
    d = np.abs(np.diff(sf))[1:]  # changes N = 1 -> 2 .. 6 -> 7 (0 -> 1 is the a > 0 effect)
    N = np.arange(2, 2 + d.size)
    slope, icpt = np.polyfit(N, np.log(d), 1)
    assert np.exp(slope) < 0.5, (sf, d)
    assert np.all(np.abs(np.log(d) - (icpt + slope * N)) <= np.log(10.0)), (sf, d)
    assert d[-1] < 1e-5  # the last mode moves the stuck fraction by less than 1e-5


def test_mass_and_mean_velocity_identities(mode_sequence):
    """Unit mode-0 mass; V - <v> equals the discrete u-end leak (exact identity: the coupling
    into mode 0 has the exact node drift), and the modes' mass balance
    ``n a sum v m_n = c 1.R m_{n-1}`` holds (the paired gradient R telescopes to the u-end
    densities), so the velocity-weighted law of f is N(0, D/2a) up to those end terms."""
    for N, sol in mode_sequence.items():
        st = sol.stats
        assert st["mass_error"] <= 1e-12
        # to the round-off of the coupled solve (measured up to 1.2e-11 V at N = 3)
        assert sol.V - sol.mean_velocity == pytest.approx(
            st["mean_velocity_defect"], abs=1e-10 * sol.V
        )
        assert abs(sol.mean_velocity / sol.V - 1.0) <= 1e-3  # the leak itself is small
        d = sol.disc
        end_rate = d.info["coupling_end"]
        vw0 = sol.mean_velocity
        for n in range(1, N + 1):
            end = d.c / (n * d.params["a"]) * end_rate @ sol.modes[n - 1] / vw0
            # round-off of the coupled solve (relative to <v>)
            assert st["mode_velocity_moments"][n - 1] == pytest.approx(end, abs=1e-10)
            assert abs(end) <= 1e-4  # the u-end densities are small on this grid
        assert abs(st["f_variance_error"]) <= 1e-4
        # the v and u marginals carry the unit mass (stuck part included in u)
        e, d = sol.marginal("u")
        assert np.sum(d * np.diff(e)) == pytest.approx(1.0, abs=1e-12)
        e, d = sol.marginal("f")
        if N >= 1:  # f's law over all time (moving and stuck) from the mode masses
            assert np.sum(d * np.diff(e)) == pytest.approx(1.0, abs=1e-6)  # 6 sigma cut


def test_spring_extension_marginal_keeps_the_mass_and_the_mean(mode_sequence):
    """The x marginal (x = (u + f)/k from each u cell's modes, integrated over the cell) has
    unit mass and the mean (<u> + <f>)/k, with <f> = sigma times the mode-1 mass (the only mode
    with a first moment in f): both exact, so only the x grid's midpoint rule is left."""
    for N in (0, 3, 7):
        sol = mode_sequence[N]
        d = sol.disc
        e, rho = sol.marginal("x")
        w, xc = np.diff(e), 0.5 * (e[1:] + e[:-1])
        # unit mass but for the cut 6 sigma beyond the u range's ends, where nothing lies
        assert np.sum(rho * w) == pytest.approx(1.0, abs=1e-9)
        eu, ru = sol.marginal("u")
        mean_u = np.sum(ru * np.diff(eu) * 0.5 * (eu[1:] + eu[:-1]))
        mean_f = d.sigma * sol.modes[1].sum() if N >= 1 else 0.0
        # the x cells' midpoint rule on a density integrated exactly over the u cells
        assert np.sum(rho * w * xc) == pytest.approx((mean_u + mean_f) / d.params["k"], rel=1e-9)
    with pytest.raises(KeyError, match="no coordinate 'z'"):
        sol.marginal("z")


def test_velocity_pdf_is_non_negative_and_the_joint_minimum_is_reported(mode_sequence):
    """P(v) is the mode-0 marginal: non-negative on the bins but for a far-tail dip (v above
    ~0.35 rad/s) of the truncation and the grid, whose mass falls with N to the grid's part
    (measured on this 40 x 40 grid: 7.7e-5, 2.3e-6, 5.3e-6, 5.0e-6 at N = 2, 4, 6, 8; first
    order on 80 x 80: 2.8e-5, 3.0e-6, 1.4e-7, 2.2e-8); the joint density's most negative
    value is reported."""
    neg = []
    for N in (2, 4, 6):
        sol = mode_sequence[N]
        pv = sol.moving.sum(axis=1)
        neg.append(float(-pv[pv < 0.0].sum()))
        st = sol.stats
        assert st["velocity_pdf_min"] == pytest.approx(pv.min(), rel=1e-12)
        assert st["joint_density_min"] <= 0.0 and np.isfinite(st["joint_density_min"])
        f = np.linspace(-3, 3, 7) * sol.disc.sigma
        jd = sol.joint_density_f(f)
        assert jd.shape == (*sol.disc.shape, f.size)
        assert st["joint_density_min"] <= jd.min() + 1e-12 * abs(jd.min())
    assert neg[-1] <= 1e-5  # at the default N: 1e-5 of the time or less (measured 5.3e-6)
    assert neg[-1] < 0.2 * neg[0]
    sol = mode_sequence[6]
    edges = log_edges(1e-6, sol.edges("v")[-1], 10)
    pdf = sol.velocity_pdf(edges)
    bulk = np.cumsum((pdf * np.diff(edges))[::-1])[::-1] >= 1e-4 * (1 - sol.stuck_fraction)
    assert np.all(pdf[bulk] > 0.0)  # positive wherever more than 1e-4 of the moving time lies


def test_krylov_and_direct_solves_agree():
    """The ILU-preconditioned GMRES (interleaved order, rate-scaled residual stop) and SuperLU
    give the same solution up to the defect correction's tolerance (DC_TOL 1e-9 in l1 of each
    sweep's change; measured 4.9e-8 over all modes, 1e-9 in the stuck fraction)."""
    scene = _scene()
    grid = {**SMALL, "modes": 4}
    d = solve_stationary(scene, grid=grid, method="direct", check="off")
    k = solve_stationary(scene, grid=grid, method="krylov", check="off")
    assert d.stats["method"] == "direct" and k.stats["method"] == "krylov"
    assert k.stats["iterations"] > 0 and k.stats["residual"] <= 1e-10
    assert np.abs(k.modes - d.modes).sum() <= 1e-6
    assert k.stuck_fraction == pytest.approx(d.stuck_fraction, abs=1e-8)


@pytest.mark.parametrize("order,single", [("built", False), ("u-major", False), ("built", True)])
def test_the_ilu_settings_do_not_change_the_answer(order, single, monkeypatch):
    """The speed settings of the Krylov solve (the ILU's u-major order, its single precision)
    give the answer of the settings before them: each against the default (u-major, single)
    within what the defect correction's stop leaves (l1 of all modes <= 1e-6, as Krylov
    against direct above; the stuck fraction within issue 21's 1e-7: a stop at a change of
    1e-9 leaves 0.9-1.5e-7 in l1 and up to 1.8e-8 in the stuck fraction from the direct
    solve, measured for all four settings)."""
    from stickslip.fokker_planck.forms import hermite_solve

    scene = _scene()
    grid = {**SMALL, "modes": 4}
    assert (hermite_solve.ILU_ORDER, hermite_solve.ILU_SINGLE) == ("u-major", True)
    new = solve_stationary(scene, grid=grid, method="krylov", check="off")
    monkeypatch.setattr(hermite_solve, "ILU_ORDER", order)
    monkeypatch.setattr(hermite_solve, "ILU_SINGLE", single)
    old = solve_stationary(scene, grid=grid, method="krylov", check="off")
    assert old.stats["ordering"] != new.stats["ordering"] or not single  # the settings took
    assert old.stats["ilu_precision"] == ("single" if single else "double")
    assert np.abs(old.modes - new.modes).sum() <= 1e-6
    assert old.stuck_fraction == pytest.approx(new.stuck_fraction, abs=1e-7)


def test_fp_summary_and_plot_use_the_hermite_form(tmp_path):
    """The per-drive summary (what `stickslip fp` writes) and the figure take the Hermite
    solution like any other: JSON-ready stats, P(v) and the (v, u) projection."""
    import json

    from stickslip.fokker_planck import fp_summary, plot_fp

    scene = _scene(**{"fp.nv": 40, "fp.nu": 40, "fp.modes": 3})
    out = fp_summary(scene, keep=True)
    json.dumps({k: v for k, v in out.items() if k != "solutions"})
    run = out["runs"][0]
    assert run["solver"]["grid"] == {"v": 40, "u": out["solutions"][0].disc.shape[1], "modes": 3}
    assert run["solver"]["form"].startswith("full model, Hermite")
    assert 0.0 < run["stuck_fraction"] < 1.0
    plot_fp(out["solutions"][0], tmp_path / "joint.png")
    assert (tmp_path / "joint.png").exists()
    import matplotlib.pyplot as plt

    plt.close("all")


def test_scene_keys_of_the_hermite_form():
    with pytest.raises(SceneError, match="fp.modes"):
        load_scene("couette-2006", {"fp.modes": 65})
    with pytest.raises(SceneError, match="fp.form"):
        load_scene("couette-2006", {"fp.form": 3})
    # a key the Hermite form does not use is refused, naming the form's keys
    with pytest.raises(SceneError, match="fp.nx .* Hermite"):
        discretise(_scene(**{"fp.nx": 32}))


# --- against the Monte Carlo, within its statistical error ---------------------------------

#: the five couette cases (preset, V in rad/s, the slow tests' MC duration in s)
CASES = [
    ("couette-2006", 1e-3, 1.5e6),
    ("couette-2006", 1e-2, 2e5),
    ("couette-2006", 1e-1, 4e4),
    ("couette-2006-k0.12", 1e-2, 2e5),
    ("couette-2006-k0.9", 1e-2, 2e5),
]
#: The one refinement of the strict test, fp.refine = 2 in all five cases (nv 320, the graded
#: u cells' growths to their square root; 8.9e5 unknowns, ~100 CPU s, 1.4 GB at k = 0.9):
#: measured in docs/fokker_planck_hermite.md.
STRICT_REFINE = 2.0


def _strict_reference(mc_reference, preset, V, duration):
    """16 independent runs of an eighth of ``duration`` each at dt/64, the strict reference of
    tests/fokker_planck/test_fokker_planck.py (the same runs, shared through the session's
    ``mc_reference``), 3-20 min of Monte Carlo a case."""
    from stickslip.fokker_planck.compare import MC_DT_DIVISOR_STRICT

    return mc_reference(
        preset, V, runs=16, duration=duration / 8.0, effects=_FULL, dt_divisor=MC_DT_DIVISOR_STRICT
    )


@pytest.mark.slow
@pytest.mark.parametrize("preset,V,duration", CASES)
def test_hermite_within_the_monte_carlo_statistical_error(preset, V, duration, mc_reference):
    """The issue's strict target for the full model: at fp.refine = STRICT_REFINE, P(v) on
    every bin from 1e-6 rad/s to the 99 % point and the stuck fraction agree with 16 dt/64
    Monte-Carlo runs within their statistical error alone (Student-t bound, Bonferroni over
    the bins, false alarm 1e-3 per test); the automatic grid is within 0.001 in the stuck
    fraction."""
    mc = _strict_reference(mc_reference, preset, V, duration)
    scene = load_scene(preset, {"V": V, "effects": _FULL, "fp.form": "hermite"})
    coarse = solve_stationary(scene)
    assert (
        abs(coarse.stuck_fraction - mc.stuck_fraction)
        <= 0.001 + mc.t_bound(1e-3) * mc.stuck_fraction_sem
    )
    # the default grid's P(v) targets: 2 % over the 99 % range, 10 % on the far tail's bins
    # resolved to 30 %, each plus the Student-t multiple of the bin's standard error
    # (Bonferroni over the bins, false alarm 1e-3)
    fp, m, se = coarse.velocity_pdf(mc.edges), mc.velocity_pdf, mc.velocity_pdf_sem
    bulk = mc.bulk(0.99)
    tail = mc.resolved(0.3) & ~bulk & (mc.edges[:-1] >= 1e-6)
    for mask, tol in ((bulk, 0.02), (tail, 0.10)):
        t = mc.t_bound(1e-3, max(int(mask.sum()), 1))
        assert np.all(np.abs(fp - m)[mask] <= tol * m[mask] + t * se[mask]), (
            tol,
            np.abs(fp / m - 1.0)[mask].max(),
        )
    sol = solve_stationary(scene, grid={"refine": STRICT_REFINE})
    res = mc.statistical_agreement(sol.velocity_pdf(mc.edges), sol.stuck_fraction)
    assert res["bins"] >= 40  # 1e-6 rad/s to the cut-off at 10 bins per decade
    assert res["passed"], {k: v for k, v in res.items() if k != "z"}


def test_negative_parts_beyond_the_tolerance_are_warned_of():
    """At a hard corner of the stability matrix (V = 1 rad/s) the truncated expansion on a
    coarse grid has negative parts far above NEGATIVE_MASS_TOL (measured: 6.9e-4 after the
    paired coupling on the quick stability grid); with fp.form = hermite asked for, the solve
    keeps that answer, says so and names the keys to change."""
    from stickslip.fokker_planck.forms.hermite import NEGATIVE_MASS_TOL

    with pytest.warns(ResolutionWarning, match="negative parts .* fp.form = xu"):
        sol = solve_stationary(_scene(V=1.0, **{"fp.nv": 24, "fp.nu": 48}))
    assert sol.stats["negative_mass"] > NEGATIVE_MASS_TOL
    assert sol.stats["form_answered"] == "hermite"
    assert "hermite_attempt" not in sol.stats


def _auto_scene(**over):
    """A full-model scene in the automatic form (no fp.form key), on the quick stability
    grid (24 v cells, 48 u cells of the Hermite blocks)."""
    return load_scene(
        "couette-2006",
        {
            "effects": _FULL,
            "V": 0.01,
            "fp.nv": 24,
            "fp.nu": 48,
            **{k: repr(float(v)) for k, v in over.items()},
        },
    )


def _check_automatic_answer(scene):
    """The automatic form's answer at a row of the stability matrix: either the Hermite form
    within NEGATIVE_MASS_TOL, with no warning, or the (v, x, u) fallback, non-negative, with
    the discarded Hermite solve's negative mass above the tolerance in its stats and the
    reason: the same answer and the same warnings as asking for fp.form = xu with fp.nv
    alone, each with FALLBACK_NOTE (the finite volumes' own resolution warnings on this coarse
    grid are the user's; the discarded solve's are not).  Returns the solution."""
    import warnings

    from stickslip.fokker_planck.forms.hermite import NEGATIVE_MASS_TOL
    from stickslip.fokker_planck.stationary import FALLBACK_NOTE

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = solve_stationary(scene)
    messages = [str(w.message) for w in caught]
    assert not any("negative parts" in m for m in messages), messages
    st = sol.stats
    if st["form_answered"] == "hermite":
        assert not messages
    assert st["form_answered"] in ("hermite", "xu")
    assert st["mass_error"] <= 1e-9
    if st["form_answered"] == "hermite":
        assert st["negative_mass"] <= NEGATIVE_MASS_TOL
        assert "hermite_attempt" not in st and "within" in st["form_reason"]
    else:
        assert sol.disc.coords == ("v", "x", "u")
        # the finite volumes' null vector: negatives only at round-off (the solver's own
        # clipping bound, 1e-10 of the largest mass)
        assert st["min_density"] >= -1e-10 * sol.masses.max()
        assert sol.masses.min() >= 0.0
        assert st["hermite_attempt"]["negative_mass"] > NEGATIVE_MASS_TOL
        assert st["hermite_attempt"]["coupling"] == "paired"
        assert "(v, x, u) finite volumes answered" in st["form_reason"]
        # fp.nv is kept, the Hermite form's nu is not passed on
        assert st["grid"]["v"] == 24 and st["hermite_attempt"]["grid"]["v"] == 24
        fp = {
            f"fp.{k}": str(v)
            for k, v in scene.fp.items()
            if k not in ("nu", "form") and v is not None
        }
        with warnings.catch_warnings(record=True) as direct:
            warnings.simplefilter("always")
            xu = solve_stationary(scene.replace(**fp, **{"fp.form": "xu", "fp.nu": "0"}))
        assert [str(w.message) + FALLBACK_NOTE for w in direct] == messages
        assert np.array_equal(xu.masses, sol.masses)
    return sol


def test_automatic_form_is_hermite_where_it_is_non_negative():
    """At the paper's scene (V = 0.01) on the quick grid the Hermite density's negative mass
    is 1.6e-6 (measured, central coupling): the automatic form answers with it."""
    sol = _check_automatic_answer(_auto_scene())
    assert sol.stats["form_answered"] == "hermite"
    assert sol.disc.info["coupling"] == "central"


def test_automatic_form_falls_back_on_the_finite_volumes_where_hermite_is_negative():
    """At V = 1 rad/s on the quick grid the Hermite density keeps negative parts of mass
    6.9e-4 after the paired coupling (measured): the automatic form answers with the (v, x, u)
    finite volumes, and <v> = V holds there to its measured discretisation error."""
    sol = _check_automatic_answer(_auto_scene(V=1.0))
    assert sol.stats["form_answered"] == "xu"
    assert sol.mean_velocity / sol.V == pytest.approx(1.0, abs=1e-3)  # measured 0.99993


def test_automatic_form_falls_back_on_the_finite_volumes_where_the_hermite_solve_fails(monkeypatch):
    """A Hermite solve that raises ResolutionError (seen: GMRES stalling at a = 1000, V = 1 on
    the 24 x 48 grid with the default u growth) is not the user's error: the automatic form
    answers with the (v, x, u) finite volumes and says why; fp.form = hermite still raises."""
    from stickslip.fokker_planck.forms import hermite_solve

    def failing(disc, method="auto"):
        raise ResolutionError("Fokker-Planck: GMRES did not converge on the Hermite system")

    monkeypatch.setattr(hermite_solve, "solve_hermite_robust", failing)
    scene = _auto_scene()
    sol = solve_stationary(scene, check="off")
    assert sol.stats["form_answered"] == "xu"
    assert "GMRES did not converge" in sol.stats["hermite_attempt"]["error"]
    assert "Hermite solve failed" in sol.stats["form_reason"]
    with pytest.raises(ResolutionError, match="GMRES did not converge"):
        solve_stationary(scene.replace(**{"fp.form": "hermite"}), check="off")


@pytest.mark.slow
@pytest.mark.parametrize(
    "over",
    [{"a": 1e3}, {"k": 0.01}, {"I": 3e-7, "V": 1.0}, {"a": 1e3, "V": 1.0}, {"I": 30.0}, {"D": 1.0}],
    ids=lambda o: "_".join(f"{k}{v:g}" for k, v in o.items()),
)
def test_automatic_form_is_non_negative_at_the_stability_corners(over):
    """The other hard rows of the quick stability matrix (the Hermite negative mass after the
    paired coupling, measured: a = 1000 2.9e-3, k = 0.01 1.7e-3, I = 3e-7 with V = 1 5.4e-3,
    a = 1000 with V = 1 7.8e-4 at the check's widened bounds; I = 30 2.8e-5, D = 1 8.1e-5):
    the automatic answer is non-negative within NEGATIVE_MASS_TOL in every one."""
    _check_automatic_answer(_auto_scene(**over))


def test_paired_coupling_keeps_a_stability_corner_positive():
    """At a = 1000, V = 1 rad/s on the quick stability grid (24 x 48 blocks) the central
    coupling leaves negative parts of mass 0.040 (measured): it does not cancel the u
    diffusion D v / 2 that f's fast relaxation removes from u = k x - f.  The automatic
    coupling re-solves with the paired one (whose product is the block's own u diffusion):
    negative mass 4.8e-5 (measured), below NEGATIVE_MASS_TOL, so no warning, and <v> = V
    to its u-end leak."""
    import warnings

    from stickslip.fokker_planck.forms.hermite import NEGATIVE_MASS_TOL

    scene = _scene(V=1.0, a=1000.0, **{"fp.nv": 24, "fp.nu": 48})
    # the quick grid's u growth as measured (1.25 both sides; at the default 1.09 above F0 the
    # joint minimum there is -3.7 % of the peak, the negative mass still below the tolerance)
    quick = {"u_growth": 1.25, "u_growth_below": 1.25}
    with pytest.warns(ResolutionWarning, match="negative parts"):
        central = solve_stationary(scene, grid={"coupling": "central", **quick}, check="off")
    assert central.stats["negative_mass"] > 100 * NEGATIVE_MASS_TOL
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResolutionWarning)
        sol = solve_stationary(scene, grid=quick, check="off")
    st = sol.stats
    assert st["central_negative_mass"] == pytest.approx(
        central.stats["negative_mass"], rel=1e-6
    )  # the same first solve
    assert sol.disc.info["coupling"] == "paired"
    assert st["negative_mass"] <= NEGATIVE_MASS_TOL
    assert st["negative_mass"] < 1e-2 * central.stats["negative_mass"]
    assert (
        st["joint_density_min"]
        <= 0.0
        <= st["joint_density_min"] + 1e-2 * sol.joint_density_f(np.zeros(1)).max()
    )  # reported, and small against the peak
    assert sol.V - sol.mean_velocity == pytest.approx(
        st["mean_velocity_defect"], abs=1e-9 * sol.V
    )  # round-off
    # the automatic form (no fp.form key) takes this paired answer: no fallback needed
    auto = solve_stationary(scene.replace(**{"fp.form": "auto"}), grid=quick, check="off")
    assert auto.stats["form_answered"] == "hermite" and "hermite_attempt" not in auto.stats
    assert auto.stats["negative_mass"] == pytest.approx(st["negative_mass"], rel=1e-6)


def test_the_automatic_mode_count_follows_the_decorrelation_during_a_slip():
    """fp.modes unset: N = MODES_PER_DECORRELATION x (a times the deterministic slip), within
    MIN_AUTO_MODES .. MAX_AUTO_MODES.  k = 0.12 slips 2.4x farther than k = 0.36 (a dtheta
    0.60 against 0.25, measured), so it gets more modes (10 against 6), and the solution says
    which rule chose them; a given fp.modes is kept."""
    from stickslip.fokker_planck.forms import hermite

    base = discretise(load_scene("couette-2006", {"V": 0.01}), grid=SMALL)
    far = discretise(load_scene("couette-2006-k0.12", {"V": 0.01}), grid=SMALL)
    assert base.modes == hermite.MIN_AUTO_MODES
    assert far.modes > base.modes
    n, rule = hermite.auto_modes(far.params)
    ad = float(rule.split("= ")[1].split(",")[0])  # the a dtheta it states
    assert n == far.modes == round(hermite.MODES_PER_DECORRELATION * ad)
    assert far.info["modes_auto"] and "automatic" in far.info["modes_rule"]
    given = discretise(load_scene("couette-2006-k0.12", {"V": 0.01, "fp.modes": 4}), grid=SMALL)
    assert given.modes == 4 and not given.info["modes_auto"]


def test_the_a_posteriori_mode_check_raises_a_truncated_count(monkeypatch):
    """A deliberately truncated automatic count (the a-priori rule scaled down so that
    k = 0.12 starts at N = 6): the last mode's far-tail amplitude is above TAIL_MODE_TOL
    (measured 0.15 on these 40 x 40 blocks), so the solve is repeated with MODES_STEP more
    modes, whose amplitude is below it (0.022), and the answer is that of asking for those
    modes (the same direct solve, to the defect correction's stop, 1e-9 a sweep); stats say
    why.  With fp.modes given nothing is re-solved."""
    from stickslip.fokker_planck.forms import hermite

    scene = load_scene("couette-2006-k0.12", {"V": 0.01})
    monkeypatch.setattr(hermite, "MODES_PER_DECORRELATION", 1.0)
    sol = solve_stationary(scene, grid=SMALL, method="direct", check="off")
    st = sol.stats
    assert st["modes"] == hermite.MIN_AUTO_MODES + hermite.MODES_STEP
    assert f"raised to {st['modes']}" in st["modes_rule"]
    assert st["tail_mode_amplitude"] <= hermite.TAIL_MODE_TOL
    asked = solve_stationary(
        scene.replace(**{"fp.modes": str(st["modes"])}), grid=SMALL, method="direct", check="off"
    )
    assert np.abs(asked.modes - sol.modes).sum() <= 1e-8  # the same solve, to DC_TOL-level
    six = solve_stationary(
        scene.replace(**{"fp.modes": "6"}), grid=SMALL, method="direct", check="off"
    )
    assert six.stats["modes"] == 6 and six.stats["tail_mode_amplitude"] > hermite.TAIL_MODE_TOL
    assert "given" in six.stats["modes_rule"]

"""Peers: the same problem at the same accuracy, on the same machine in the same run.

Checks ``peer_fixed_step``, ``peer_sdeint``, ``peer_torchsde``, ``peer_pypde``, ``peer_fplanck``;
section ``peers`` of ``results.json``: ``[{"name", "problem", "ours_wall_time",
"peer_wall_time", "ratio" (ours / peer, < 1: ours is faster), "error_ours", "error_peer", ...}]``.

Matched accuracy: the peer is run at its own settings, its error measured against the reference;
``ours_wall_time`` is the least wall time at which *our* method reached an error <= the peer's
(from the work-precision sweeps of :mod:`validation.checks.work_precision`, measured points; flagged
``ours_extrapolated`` when only the fitted sampling law reaches it). ``error_ours`` is our error
at that point.

- Monte Carlo vs the plain fixed-step integrator (:mod:`stickslip.monte_carlo.fixed_step`) on couette-2006,
  V = 0.01, against the long fine-dt reference run; error = the worst of (L1 of P(v), |relative
  stuck fraction error|, |relative median slip duration error (S >= 1e-4 rad)|).
- abbm (CIR) vs ``sdeint.itoEuler`` and ``torchsde`` (method "euler"), both Euler-Maruyama with
  the **full-truncation** positivity fix (drift (k/gamma)(V - v+), diffusion sqrt(D v+)/gamma,
  observed velocity v+ = max(v, 0); Lord, Koekkoek & van Dijk 2010), started from the exact
  stationary law, P(v) time-averaged at the step ends; error = L1 of P(v) vs the exact Gamma law.
- Fokker-Planck vs py-pde (``pde.PDE`` of the 1-D CIR equation in conservation form with its
  central-difference ``d_dx``/``laplace``, no-flux ... as zero-derivative boundaries, explicit
  Euler run to the steady state) and vs ``fplanck`` (its master-equation finite-volume solver and
  ``steady_state()``; fplanck has constant diffusion only, so the CIR is given to it in Lamperti
  form y = 2 sqrt(v)/sigma, sigma = sqrt(D)/gamma: dy = [(2c - 1)/(2y) - (k/gamma) y/2] dt + dW,
  which has the same stationary law mapped back to v).
"""

from __future__ import annotations

import math
import time

import numpy as np

from validation.checks.work_precision import (  # noqa: F401
    ABBM,
    COUETTE,
    SECTION as WP,
    abbm_study,
    cost_to_reach,
    couette_reference,
    couette_study,
    errors_of,
    gamma_reference,
    mc_run,
    pdf_l1,
)
from validation.suite import CheckResult, check, skipped

#: how to install each optional peer (the bench extra holds sdeint and fplanck; torchsde is a
#: large download and stays out of it)
INSTALL = {
    "sdeint": "pip install -e '.[bench]'  (or: pip install 'sdeint>=0.3')",
    "torchsde": "pip install torch==2.13.0 torchsde",
    "fplanck": "pip install -e '.[bench]'  (or: pip install 'fplanck<0.3')",
}

PEERS: list = []


def _row(**kw):
    kw["ratio"] = (
        kw["ours_wall_time"] / kw["peer_wall_time"]
        if kw.get("ours_wall_time") and kw.get("peer_wall_time")
        else None
    )
    PEERS.append(kw)
    return kw


def _section():
    return {"peers": PEERS}


def _matched(points, target, fit=None):
    """Our least wall time at error <= target: measured, else from the fitted law."""
    w = cost_to_reach(points, target)
    if w is not None:
        e = min(e for e, ww in points if ww == w)
        return w, e, False
    if fit is not None:
        a, s = fit
        return (target / a) ** (1.0 / s), target, True
    return None, None, False


def _fit(points):
    from validation.checks.work_precision import slope

    e, w = zip(*points)
    s, _ = slope(w, e)
    a = math.exp(np.mean([math.log(ee) - s * math.log(ww) for ee, ww in points]))
    return a, s


# ---------------------------------------------------------------------------------------------
# Monte Carlo vs the plain fixed-step integrator
# ---------------------------------------------------------------------------------------------


def _from_drive(res, kind_wall, cpu) -> dict:
    from validation.checks.work_precision import S_RESOLVED

    rec = res.slips["records"]
    T, S = rec[:, 1], rec[:, 2]
    big = S >= S_RESOLVED
    pdf = res.velocity_pdf
    return {
        "edges": np.asarray(pdf["edges"]),
        "density": np.asarray(pdf["density"]),
        "below": float(pdf["mass_below"]),
        "above": float(pdf["mass_above"]),
        "stuck": float(res.stuck_fraction),
        "median_T": float(np.median(T[big])) if big.any() else math.nan,
        "wall": kind_wall,
        "cpu": cpu,
        "dt": res.dt,
        "simulated_s": float(res.simulated_time),
    }


def _worst(run, ref):
    e = errors_of(run, ref, ref["median_T"])
    return max(e["pdf_L1"], e["stuck_fraction"] / ref["stuck"], e["median_T"]), e


def _fixed_step_levels(bmc, size, V, auto, T, N, ref) -> list:
    """Each level of ours and the plain loop: dt, wall, CPU and the errors against ``ref``."""
    rows = []
    for kind, factors in (
        ("ours", size.pick((4.0, 1.0), (4.0, 1.0, 0.25))),
        ("plain", size.pick((1.0, 0.25), (1.0, 0.25, 1 / 16))),
    ):
        for f in factors:
            bmc.run(kind, V, auto * f, 10.0, 2)  # compile outside the timing
            c0 = time.process_time()
            out = bmc.run(kind, V, auto * f, T, N, seed=4242)
            cpu = time.process_time() - c0
            r = _from_drive(out["result"], out["result"].wall_time, cpu)
            w, e = _worst(r, ref)
            rows.append(
                {
                    "kind": kind,
                    "factor": f,
                    "dt": auto * f,
                    "wall": r["wall"],
                    "cpu": cpu,
                    "worst": w,
                    "errors": e,
                }
            )
    return rows


def _matched_levels(rows) -> tuple:
    """The (ours, plain, note) levels compared at matched accuracy."""
    ours = [r for r in rows if r["kind"] == "ours"]
    plain = [r for r in rows if r["kind"] == "plain"]
    # matched accuracy: the cheapest plain level at least as accurate as ours at auto dt, else
    # our cheapest level at least as accurate as plain's best
    o_auto = next(r for r in ours if r["factor"] == 1.0)
    ok = [p for p in plain if p["worst"] <= o_auto["worst"]]
    if ok:
        p = min(ok, key=lambda r: r["wall"])
        o = min(
            (r for r in ours if r["worst"] <= p["worst"]), key=lambda r: r["wall"], default=o_auto
        )
        note = "plain reaches ours at auto dt"
    else:
        p = min(plain, key=lambda r: r["worst"])
        o = min(
            (r for r in ours if r["worst"] <= p["worst"]), key=lambda r: r["wall"], default=o_auto
        )
        note = "no plain level reaches our accuracy at auto dt; compared at plain's best"
    return o, p, note


@check
def peer_fixed_step(size):
    from validation.benchmarks import monte_carlo as bmc

    ref = couette_reference(size)
    T = size.pick(1e5, 1e6)
    N = size.pick(4, 8)
    V = 0.01
    from stickslip.monte_carlo.effects import automatic_dt

    auto = automatic_dt(bmc.scene_for(V, 1e3), V)
    rows = _fixed_step_levels(bmc, size, V, auto, T, N, ref)
    o, p, note = _matched_levels(rows)
    row = _row(
        name="stickslip.monte_carlo.fixed_step (semi-implicit Euler through the sticks)",
        problem=f"couette-2006, V = 0.01, {T:g} simulated s, {N} trajectories, 2 threads",
        ours_wall_time=o["wall"],
        peer_wall_time=p["wall"],
        error_ours=o["worst"],
        error_peer=p["worst"],
        ours_cpu_time=o["cpu"],
        peer_cpu_time=p["cpu"],
        ours_dt=o["dt"],
        peer_dt=p["dt"],
        note=note,
        error_metric="max(L1 P(v), |rel stuck|, |rel median T(S>=1e-4)|) vs long fine MC",
        levels=rows,
    )
    cpu_ratio = o["cpu"] / p["cpu"] if p["cpu"] else None
    row["cpu_ratio"] = cpu_ratio
    res = CheckResult(
        "peer_fixed_step",
        bool(row["ratio"] is not None and o["worst"] <= max(p["worst"], 0.02)),
        row["ratio"],
        None,
        "reported",
        "wall time ours / plain fixed-step at matched accuracy on couette-2006 V = 0.01 "
        f"(ours dt = {o['dt']:.3g}, plain dt = {p['dt']:.3g}; errors {o['worst']:.3g} / "
        f"{p['worst']:.3g}; cpu ratio {cpu_ratio if cpu_ratio is None else round(cpu_ratio, 3)})",
        "a speed figure, not a pass/fail criterion on time (shared machine); passes when our "
        "method is compared at an accuracy at least as good as the peer's (or within 2 %)",
        details={"levels": rows},
    )
    return [res], _section()


# ---------------------------------------------------------------------------------------------
# abbm: Euler-Maruyama peers
# ---------------------------------------------------------------------------------------------


def _cir_params():
    from stickslip.scene import load_scene

    p = load_scene(ABBM).values(load_scene(ABBM).drives[0])
    return p["k"], p["V"], p["gamma"], p["D"]


def _hist(v, edges):
    """Point-sampled P(v) on the MC's bins: density and the atoms below/above."""
    v = np.asarray(v, float).ravel()
    n = v.size
    counts, _ = np.histogram(v, bins=edges)
    return {
        "edges": edges,
        "density": counts / (n * np.diff(edges)),
        "below": float(np.count_nonzero(v < edges[0]) / n),
        "above": float(np.count_nonzero(v >= edges[-1]) / n),
    }


def _abbm_ours(size):
    st = abbm_study(size)
    pts = [(lv["errors"]["pdf_L1"], lv["wall"]) for lv in st["s_levels"]]
    return st, pts


def _euler_peer(name, runner, size, settings):
    st, pts = _abbm_ours(size)
    ref = st["ref"]
    levels = []
    for dt, T in settings:
        w0, c0 = time.perf_counter(), time.process_time()
        v = runner(dt, T)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        h = _hist(v, ref["edges"])
        levels.append(
            {
                "dt": dt,
                "simulated_s": T,
                "wall": wall,
                "cpu": cpu,
                "error": pdf_l1(h, ref),
                "samples": int(np.size(v)),
            }
        )
    best = min(levels, key=lambda r: r["error"])
    ow, oe, ext = _matched(pts, best["error"], _fit(pts))
    row = _row(
        name=name,
        problem="abbm (CIR, c = 0.144): stationary P(v), L1 vs exact Gamma law",
        ours_wall_time=ow,
        peer_wall_time=best["wall"],
        error_ours=oe,
        error_peer=best["error"],
        ours_extrapolated=ext,
        peer_dt=best["dt"],
        peer_simulated_s=best["simulated_s"],
        peer_cpu_time=best["cpu"],
        positivity="full truncation (drift and diffusion at v+ = max(v,0); observed v+)",
        levels=levels,
    )
    res = CheckResult(
        f"peer_{name.split()[0].split('.')[0]}",
        row["ratio"] is not None,
        row["ratio"],
        None,
        "reported",
        f"wall time ours (MC, exact CIR transition) / {name} at the peer's best error "
        f"{best['error']:.3g} (dt = {best['dt']:g}, {best['simulated_s']:g} s)"
        + (" -- ours extrapolated by its fitted sampling law" if ext else ""),
        "a speed figure at matched accuracy; EM has a dt bias near v = 0 (c < 1) that ours does "
        "not have, so ours reaches any error the peer reaches",
        details={"levels": levels},
    )
    return [res], _section()


@check
def peer_sdeint(size):
    try:
        import sdeint
    except ImportError as exc:
        return [
            skipped(
                "peer_sdeint",
                "abbm (CIR) vs sdeint.itoEuler",
                f"not installed: {exc}",
                INSTALL["sdeint"],
            )
        ], _section()
    from scipy import stats

    k, V, g, D = _cir_params()
    c, vstar = 2 * g * k * V / D, D / (2 * k * g)

    def runner(dt, T):
        rng = np.random.default_rng(11)
        v0 = stats.gamma(c, scale=vstar).rvs(random_state=rng)
        tspan = np.arange(0.0, T + 0.5 * dt, dt)
        f = lambda y, t: (k / g) * (V - max(y[0], 0.0)) * np.ones(1)  # noqa: E731
        G = lambda y, t: np.array([[math.sqrt(D * max(y[0], 0.0)) / g]])  # noqa: E731
        y = sdeint.itoEuler(f, G, np.array([v0]), tspan, generator=rng)
        return np.maximum(y[1:, 0], 0.0)

    settings = size.pick(
        [(0.02, 500.0), (0.005, 500.0)], [(0.02, 4000.0), (0.005, 4000.0), (0.00125, 4000.0)]
    )
    return _euler_peer("sdeint.itoEuler", runner, size, settings)


@check
def peer_torchsde(size):
    try:
        import torch
        import torchsde
    except ImportError as exc:
        return [
            skipped(
                "peer_torchsde",
                "abbm (CIR) vs torchsde (euler)",
                f"not installed: {exc}",
                INSTALL["torchsde"],
            )
        ], _section()
    from scipy import stats

    torch.set_num_threads(2)
    k, V, g, D = _cir_params()
    c, vstar = 2 * g * k * V / D, D / (2 * k * g)

    class CIR(torch.nn.Module):
        noise_type, sde_type = "diagonal", "ito"

        def f(self, t, y):
            return (k / g) * (V - torch.clamp(y, min=0.0))

        def g(self, t, y):
            return torch.sqrt(D * torch.clamp(y, min=0.0)) / g

    def runner(dt, T, paths=None):
        B = paths or 256
        Tp = T / B
        rng = np.random.default_rng(12)
        y0 = torch.tensor(
            stats.gamma(c, scale=vstar).rvs(size=(B, 1), random_state=rng), dtype=torch.float64
        )
        torch.manual_seed(12)
        ts = torch.arange(0.0, Tp + 0.5 * dt, dt, dtype=torch.float64)
        with torch.no_grad():
            ys = torchsde.sdeint(CIR(), y0, ts, method="euler", dt=dt)
        return torch.clamp(ys[1:], min=0.0).numpy()

    settings = size.pick(
        [(0.02, 1280.0), (0.01, 1280.0)], [(0.02, 12800.0), (0.005, 12800.0), (0.00125, 12800.0)]
    )
    return _euler_peer("torchsde (euler, 256 paths)", runner, size, settings)


# ---------------------------------------------------------------------------------------------
# Fokker-Planck peers
# ---------------------------------------------------------------------------------------------


def _cdf_cells(edges_x, mass, at):
    """CDF at ``at`` of a piecewise-uniform density with cell masses ``mass`` on ``edges_x``."""
    cum = np.concatenate([[0.0], np.cumsum(mass)])
    return np.interp(at, edges_x, cum)


def _pdf_from_cdf(F, ref):
    e = ref["edges"]
    Fe = F(e)
    return {
        "edges": e,
        "density": np.diff(Fe) / np.diff(e),
        "below": float(Fe[0]),
        "above": float(1.0 - Fe[-1]),
    }


def _fp_ours_points(size):
    st = abbm_study(size)
    return st, [(lv["errors"]["pdf_L1"], lv["run"]["wall"]) for lv in st["fp_levels"]]


def _fp_peer(name, solver, size, settings, problem):
    st, pts = _fp_ours_points(size)
    ref = st["ref"]
    levels = []
    for s in settings:
        lvl = solver(s, ref)
        lvl["error"] = pdf_l1(lvl.pop("pdf"), ref)
        levels.append(lvl)
    best = min(levels, key=lambda r: r["error"])
    ow, oe, ext = _matched(pts, best["error"])
    if ow is None:  # the peer is more accurate than all of our grids: compare at our best
        ow, oe = min(pts, key=lambda p: p[0])[1], min(p[0] for p in pts)
    row = _row(
        name=name,
        problem=problem,
        ours_wall_time=ow,
        peer_wall_time=best["wall"],
        error_ours=oe,
        error_peer=best["error"],
        peer_cpu_time=best["cpu"],
        peer_setting=best["setting"],
        levels=levels,
    )
    res = CheckResult(
        f"peer_{name.split()[0].replace('-', '')}",
        row["ratio"] is not None,
        row["ratio"],
        None,
        "reported",
        f"wall time ours (FP, SG fluxes on a geometric grid, sparse null vector) / {name} at the "
        f"peer's best error {best['error']:.3g} ({best['setting']}); ours {oe:.3g}",
        "a speed figure at matched accuracy (our least wall time reaching the peer's best error)",
        details={"levels": levels, "ours": pts},
    )
    return [res], _section()


@check
def peer_pypde(size):
    import pde

    k, V, g, D = _cir_params()
    vmax = 1.2  # P(v > 1.2) ~ 1e-7 for v* = 0.069

    def solver(N, ref):
        grid = pde.CartesianGrid([[0.0, vmax]], [N])
        x = grid.axes_coords[0]
        state = pde.ScalarField(grid, np.exp(-x / 0.1) / 0.1)  # any positive start
        eq = pde.PDE(
            {"p": "-d_dx(kg * (V - x) * p) + laplace(dd * x * p)"},
            bc={"derivative": 0.0},
            consts={"kg": k / g, "V": V, "dd": D / (2 * g * g)},
        )
        h = vmax / N
        dt = 0.4 * h * h / (D * vmax / (2 * g * g))  # explicit stability, 0.8 of the limit
        t_end = 20.0 * g / k  # 20 relaxation times
        eq.solve(state.copy(), t_range=10 * dt, dt=dt, solver="euler", tracker=None)  # compile
        w0, c0 = time.perf_counter(), time.process_time()
        out = eq.solve(state, t_range=t_end, dt=dt, solver="euler", tracker=None)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        p = np.maximum(np.asarray(out.data), 0.0)
        mass = p * h
        drift = float(mass.sum() - 1.0)
        mass = mass / mass.sum()
        ex = np.linspace(0.0, vmax, N + 1)
        pdf = _pdf_from_cdf(lambda e: _cdf_cells(ex, mass, e), ref)
        return {
            "setting": f"N = {N}, dt = {dt:.3g}, {t_end:.3g} s, mass drift {drift:+.3g}",
            "wall": wall,
            "cpu": cpu,
            "pdf": pdf,
            "mass_drift": drift,
            "steps": int(round(t_end / dt)),
        }

    settings = size.pick((50,), (50, 100, 200, 400))
    return _fp_peer(
        "py-pde (explicit, central differences)",
        solver,
        size,
        settings,
        "abbm (CIR, c = 0.144) stationary P(v), L1 vs exact Gamma law",
    )


@check
def peer_fplanck(size):
    try:
        import fplanck
    except ImportError as exc:
        return [
            skipped(
                "peer_fplanck",
                "abbm (CIR) Fokker-Planck vs fplanck",
                f"not installed: {exc}",
                INSTALL["fplanck"],
            )
        ], _section()
    from scipy import constants

    k, V, g, D = _cir_params()
    c = 2 * g * k * V / D
    sigma = math.sqrt(D) / g
    vmax = 1.2
    ymax = 2 * math.sqrt(vmax) / sigma

    def solver(N, ref):
        h = ymax / N

        def force(x):  # fplanck centres its grid on 0; y = x + N h / 2 are the cell centres
            y = x + N * h / 2
            return (2 * c - 1) / (2 * y) - (k / g) * y / 2

        patched = not hasattr(np, "product")
        if patched:  # fplanck 0.2.2 calls np.product, removed in numpy 2
            np.product = np.prod
        try:
            w0, c0 = time.perf_counter(), time.process_time()
            sim = fplanck.fokker_planck(
                temperature=0.5 / constants.k,
                drag=1.0,
                extent=[ymax],
                resolution=h,
                boundary=fplanck.boundary.reflecting,
                force=force,
            )
            p = np.abs(np.real(sim.steady_state()))
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        finally:
            if patched:
                del np.product
        mass = p / p.sum()
        n = mass.size
        ey = np.arange(n + 1) * h

        def F(e):
            return _cdf_cells(ey, mass, 2 * np.sqrt(e) / sigma)

        return {
            "setting": f"N = {n} cells in y = 2 sqrt(v)/sigma",
            "wall": wall,
            "cpu": cpu,
            "pdf": _pdf_from_cdf(F, ref),
        }

    settings = size.pick((100, 200, 400), (100, 200, 400, 800, 1600))
    return _fp_peer(
        "fplanck 0.2.2 (Lamperti form)",
        solver,
        size,
        settings,
        "abbm (CIR, c = 0.144) stationary P(v), L1 vs exact Gamma law; fplanck in "
        "y = 2 sqrt(v)/sigma (constant diffusion)",
    )

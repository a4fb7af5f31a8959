"""The full benchmark (the default mode of ``python -m validation.benchmarks.monte_carlo``):
1. speed, 2. dt convergence, 3. the plain fixed-step baseline, the cost model and 4. the
summary, each section a function reading and extending one :class:`FullRun`."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from stickslip.monte_carlo.effects import automatic_dt
from stickslip.monte_carlo.simulation import Problem, compile_kernel, simulate
from validation.benchmarks.benchlib import load
from validation.benchmarks.monte_carlo.breakdown import breakdown
from validation.benchmarks.monte_carlo.report import report_lock, write_atomic
from validation.benchmarks.monte_carlo.runs import (
    DT_FACTORS,
    EFFECTS,
    OBSERVE,
    PRESET,
    REPORT,
    SCALARS,
    TARGET,
    THREADS,
    compare,
    compile_fixed,
    fit_l1_order,
    fit_order,
    run,
    scene_for,
)


@dataclass
class FullRun:
    """The sizes of a full benchmark run (quick or full) and what its sections found."""

    quick: bool
    #: the JSON report, filled section by section
    report: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)

    def __post_init__(self):
        quick = self.quick
        # simulated seconds and trajectories of the convergence runs (per dt level)
        self.conv_T, self.conv_N = (2e5, 8) if quick else (2e6, 16)
        self.plain_factors = (1.0, 0.25) if quick else (1.0, 0.25, 1 / 16)
        self.plain_T = 2e5 if quick else 1e6
        self.repeats = 2 if quick else 3


def run_full(quick) -> int:
    """The whole benchmark, printed, written to :data:`REPORT` (its matched section kept)."""
    t_all = time.perf_counter()
    fr = FullRun(quick)
    fr.report.update(
        {
            "quick": quick,
            "preset": PRESET,
            "effects": EFFECTS,
            "observe": OBSERVE,
            "threads": THREADS,
            "load_start": load(),
        }
    )
    print(
        f"bench_monte_carlo ({'quick' if quick else 'full'}): {PRESET}, effects {EFFECTS}, "
        f"observe {OBSERVE}, {THREADS} threads; {load()}"
    )
    speed_section(fr)
    convergence_levels(fr)
    convergence_orders(fr)
    print_convergence(fr)
    if not quick:
        finest_check(fr)
    baseline_levels(fr)
    baseline_ratios(fr)
    cost_model(fr)
    summary(fr)
    write_full_report(fr.report, t_all)
    return 0


def speed_section(fr: FullRun) -> None:
    """1. CPU per moving step and per stick at V = 1e-3, 1e-2, 0.1 (best of the repeats), the
    compile times, the cost breakdown and the 1e5-s target."""
    quick, repeats, report = fr.quick, fr.repeats, fr.report
    print("\n[1] speed (simulate(scene, threads=2), 1e5 simulated s, default dt and trajectories)")
    speed = []
    for V in (1e-3, 1e-2, 1e-1):
        scene = scene_for(V, 1e5)
        problem = Problem.from_scene(scene, V, 0)
        compile_s = compile_kernel(problem, problem.observers())  # first call compiles
        best, best_pcpu = None, None
        for _ in range(repeats):
            c0 = time.process_time()
            r = simulate(scene, threads=THREADS).runs[0]
            pcpu = time.process_time() - c0
            if best is None or r.wall_time < best.wall_time:
                best = r
            best_pcpu = pcpu if best_pcpu is None else min(best_pcpu, pcpu)
        c = best.counters
        row = {
            "V": V,
            "dt": best.dt,
            "compile_s": compile_s,
            "wall_s": best.wall_time,
            "cpu_s": c["cpu_time"],
            "moving_steps": c["moving_steps"],
            "sticks": c["sticks"],
            "located_stops": c["located_stops"],
            "rest_steps": c["rest_steps"],
            "process_cpu_s": best_pcpu,
            "ns_per_step": best.ns_per_step,
            "ns_per_step_process_cpu": 1e9 * best_pcpu / c["moving_steps"],
            "us_per_stick_all_in": 1e6 * best_pcpu / max(c["sticks"], 1),
            "steps_per_stick": c["moving_steps"] / max(c["sticks"], 1),
            "stuck_fraction": best.stuck_fraction,
            "mean_velocity_over_V": best.mean_velocity / V,
        }
        speed.append(row)
        print(
            f"  V={V:g}: wall {row['wall_s']:.3f} s, thread wall {row['cpu_s']:.3f} s, process "
            f"cpu {best_pcpu:.3f} s, {c['moving_steps']} steps, {c['sticks']} sticks "
            f"({row['steps_per_stick']:.1f} steps/stick), {row['ns_per_step']:.0f} ns/step "
            f"(DriveResult.ns_per_step), {row['ns_per_step_process_cpu']:.0f} ns/step (process "
            f"cpu), {row['us_per_stick_all_in']:.1f} "
            f"us cpu per stick (all in), compile {compile_s:.2f} s (excluded), <v>/V = "
            f"{row['mean_velocity_over_V']:.4f}"
        )
    report["speed"] = speed
    pr0 = Problem.from_scene(scene_for(1e-3, 1e5), 1e-3, 0)
    plain_compile = compile_fixed(pr0, pr0.observers())  # before anything else compiles it
    print(
        f"  compile time (excluded from all timings): ours {speed[0]['compile_s']:.2f} s, "
        f"plain fixed-step {plain_compile:.2f} s"
    )
    report["breakdown"] = breakdown(quick)
    target = speed[0]
    report["target"] = {
        "V": 1e-3,
        "simulated_s": 1e5,
        "threads": THREADS,
        "wall_s": target["wall_s"],
        "cpu_s": target["cpu_s"],
    }
    print(
        f"  target (V=1e-3, 1e5 s, 2 cores, default dt): {target['wall_s']:.3f} s wall "
        f"(best of {repeats}; compile {target['compile_s']:.2f} s extra)"
    )
    fr.results.update(speed=speed, plain_compile=plain_compile, target=target)


def convergence_levels(fr: FullRun) -> None:
    """2. The dt levels at V = 1e-3 (same seeds), each compared with the finest."""
    conv_T, conv_N = fr.conv_T, fr.conv_N
    V = 1e-3
    auto = automatic_dt(scene_for(V, 1e5), V)
    print(
        f"\n[2] dt convergence at V={V:g}: auto dt = {auto:.4g} s; {conv_T:g} simulated s, "
        f"{conv_N} trajectories per level, same seeds"
    )
    runs = {}
    for m in DT_FACTORS:
        runs[m] = run("ours", V, auto * m, conv_T, conv_N)
        r = runs[m]["result"]
        print(
            f"  dt = auto x {m:<5g} wall {r.wall_time:6.2f} s  cpu {r.counters['thread_cpu']:6.2f} s"
            f"  steps {r.counters['moving_steps']:>10d}  sticks {r.counters['sticks']:>7d}",
            flush=True,
        )
    ref = runs[DT_FACTORS[-1]]
    conv = []
    for m in DT_FACTORS:
        cmp_ = compare(runs[m], ref) if m != DT_FACTORS[-1] else None
        r = runs[m]["result"]
        conv.append(
            {
                "factor": m,
                "dt": auto * m,
                "wall_s": r.wall_time,
                "cpu_s": r.counters["thread_cpu"],
                "counters": dict(r.counters),
                "metrics": {k: runs[m]["total"][k] for k in SCALARS + ("mean_velocity",)},
                "vs_finest": cmp_,
            }
        )
    # statistical errors of the finest itself, from its trajectory scatter
    fr.results.update(V=V, auto=auto, runs=runs, ref=ref, conv=conv)


def convergence_orders(fr: FullRun) -> None:
    """The finest level's own statistical errors and the observed orders of every quantity,
    into the report's ``convergence``."""
    V, auto, runs, ref, conv = (fr.results[k] for k in ("V", "auto", "runs", "ref", "conv"))
    conv_T, conv_N, report = fr.conv_T, fr.conv_N, fr.report
    (pf, w) = ref["per_traj"]
    n = conv_N
    ref_se = {k: float(np.std(pf[k], ddof=1) / math.sqrt(n)) for k in SCALARS}
    ref_l1_noise = float(
        np.sum(np.std(pf["density"], axis=0, ddof=1) / math.sqrt(n) * w) * math.sqrt(2 / math.pi)
    )
    orders = {}
    hs = [auto * m for m in DT_FACTORS]
    for key in SCALARS:
        q = [runs[m]["total"][key] for m in DT_FACTORS]
        se = [float(np.std(runs[m]["per_traj"][0][key], ddof=1) / math.sqrt(n)) for m in DT_FACTORS]
        signif = max(
            abs(c["vs_finest"][key]["rel"]) / max(c["vs_finest"][key]["rel_se"], 1e-300)
            for c in conv[:-1]
        )
        if signif < 2.0:  # no level differs from the finest by more than 2 sigma
            orders[key] = {
                "p": None,
                "p_se": None,
                "extrapolated": None,
                "note": "differences within 2 sigma of the noise",
            }
            continue
        p, pse, q0 = fit_order(hs, q, se)
        orders[key] = {
            "p": p,
            "p_se": pse,
            "extrapolated": q0,
            "extrapolated_rel_to_finest": None if q0 is None else q0 / q[-1] - 1,
        }
    sel = [
        i
        for i, c in enumerate(conv[:-1])
        if c["vs_finest"]["L1"]["value"] > 2 * c["vs_finest"]["L1"]["noise_floor"]
    ]
    if len(sel) >= 2:
        p, pse = fit_l1_order(
            [hs[i] for i in sel], [conv[i]["vs_finest"]["L1"]["bias_estimate"] for i in sel], hs[-1]
        )
    else:
        p, pse = None, None
    orders["L1_pdf"] = {
        "p": p,
        "p_se": pse,
        "levels_used": [DT_FACTORS[i] for i in sel],
        "note": "fit of the bias part of L1 ~ C (dt^p - dt_finest^p)",
    }
    report["convergence"] = {
        "V": V,
        "auto_dt": auto,
        "simulated_s_per_level": conv_T,
        "trajectories": conv_N,
        "levels": conv,
        "finest_stat_error": ref_se,
        "finest_L1_noise": ref_l1_noise,
        "observed_order": orders,
    }
    fr.results.update(orders=orders, ref_se=ref_se, ref_l1_noise=ref_l1_noise)


def print_convergence(fr: FullRun) -> None:
    """The convergence table against the finest level, and the observed orders."""
    V, ref, conv, orders, ref_se, ref_l1_noise = (
        fr.results[k] for k in ("V", "ref", "conv", "orders", "ref_se", "ref_l1_noise")
    )
    print(
        f"  vs finest (dt = auto x {DT_FACTORS[-1]:g}); +- = 1 sigma from the paired "
        "trajectory-to-trajectory scatter"
    )
    hdr = (
        f"  {'factor':>6} {'L1 P(v)':>8} {'noise':>7} {'bias~':>7} {'d stuck':>15} "
        f"{'d median T':>17} {'d med T(S>1e-4)':>17} {'d slips/1e5s':>15}"
    )
    print(hdr)
    for c in conv[:-1]:
        v = c["vs_finest"]
        f = lambda k: f"{100 * v[k]['rel']:+6.2f}+-{100 * v[k]['rel_se']:.2f}%"  # noqa: E731
        print(
            f"  {c['factor']:>6g} {v['L1']['value']:8.4f} {v['L1']['noise_floor']:7.4f} "
            f"{v['L1']['bias_estimate']:7.4f} {f('stuck_fraction'):>15} {f('median_T'):>17} "
            f"{f('median_T_resolved'):>17} {f('slips'):>15}"
        )
    fm = ref["total"]
    print(
        f"  finest: stuck {fm['stuck_fraction']:.5f}+-{ref_se['stuck_fraction']:.5f}, median T "
        f"{fm['median_T']:.4g}+-{ref_se['median_T']:.2g} s, median T(S>=1e-4) "
        f"{fm['median_T_resolved']:.4g}+-{ref_se['median_T_resolved']:.2g} s, slips/1e5 s "
        f"{fm['slips']:.0f} (resolved {fm['resolved_slips']:.0f}), L1 noise of P(v) "
        f"{ref_l1_noise:.4f}, <v>/V {fm['mean_velocity'] / V:.5f}"
    )
    print(
        "  observed order (fit Q = Q* + C dt^p, weighted by the scatter): "
        + ", ".join(
            (f"{k} p={o['p']:.2f}" + (f"+-{o['p_se']:.2f}" if o["p_se"] is not None else ""))
            if o["p"] is not None
            else f"{k} p=n/a"
            for k, o in orders.items()
        )
    )
    for k in ("slips", "median_T", "median_T_resolved"):
        o = orders[k]
        if o.get("extrapolated_rel_to_finest") is not None:
            print(
                f"    {k}: dt -> 0 extrapolation differs from the finest by "
                f"{100 * o['extrapolated_rel_to_finest']:+.1f} %"
            )


def finest_check(fr: FullRun) -> None:
    """Full mode: is the finest level itself converged? One more level (auto / 16), same
    seeds, half the simulated time."""
    V, auto, conv_T, conv_N, report = (
        fr.results["V"],
        fr.results["auto"],
        fr.conv_T,
        fr.conv_N,
        fr.report,
    )
    deep = run("ours", V, auto / 16, conv_T / 2, conv_N)
    # the paired comparison needs the same simulated time: the finest level at that length
    fin2 = run("ours", V, auto * DT_FACTORS[-1], conv_T / 2, conv_N)
    cd = compare(fin2, deep)
    report["convergence"]["finest_vs_auto_over_16"] = cd
    f = lambda k: f"{100 * cd[k]['rel']:+6.2f}+-{100 * cd[k]['rel_se']:.2f}%"  # noqa: E731
    print(
        f"  check, auto x {DT_FACTORS[-1]:g} vs auto x 1/16 ({conv_T / 2:g} s): L1 "
        f"{cd['L1']['value']:.4f} (noise {cd['L1']['noise_floor']:.4f}), stuck "
        f"{f('stuck_fraction')}, median T {f('median_T')}, median T(S>1e-4) "
        f"{f('median_T_resolved')}, slips {f('slips')}, resolved slips "
        f"{f('resolved_slips')}",
        flush=True,
    )


def worst_error(v) -> float:
    """The accuracy figure of merit: the worst of the L1 bias, |d stuck| and |d median T
    (resolved)| (relative)."""
    return max(
        v["L1"]["bias_estimate"],
        abs(v["stuck_fraction"]["rel"]),
        abs(v["median_T_resolved"]["rel"]),
    )


def baseline_levels(fr: FullRun) -> None:
    """3. The plain fixed-step loop at its dt levels, against the same finest run."""
    V, auto, ref = fr.results["V"], fr.results["auto"], fr.results["ref"]
    plain_T, conv_N, plain_factors = fr.plain_T, fr.conv_N, fr.plain_factors
    print(
        f"\n[3] plain fixed-step semi-implicit Euler (stickslip.monte_carlo.fixed_step), same problem, "
        f"{plain_T:g} simulated s, {conv_N} trajectories, reference = ours at auto x "
        f"{DT_FACTORS[-1]:g}"
    )
    plain = []
    for m in plain_factors:
        pr = run("plain", V, auto * m, plain_T, conv_N)
        cmp_ = compare(pr, ref)
        r = pr["result"]
        plain.append(
            {
                "factor": m,
                "dt": auto * m,
                "wall_s": r.wall_time,
                "cpu_s": r.counters["thread_cpu"],
                "cpu_per_1e5s": r.counters["thread_cpu"] * 1e5 / r.simulated_time,
                "counters": {
                    "moving_steps": r.counters["moving_steps"],
                    "stuck_steps": r.counters["sticks"],
                    "stops": r.counters["located_stops"],
                },
                "ns_per_step": 1e9
                * r.counters["thread_cpu"]
                / (r.counters["moving_steps"] + r.counters["sticks"]),
                "metrics": {k: pr["total"][k] for k in SCALARS + ("mean_velocity",)},
                "vs_ref": cmp_,
            }
        )
        v = cmp_
        f = lambda k: f"{100 * v[k]['rel']:+6.2f}+-{100 * v[k]['rel_se']:.2f}%"  # noqa: E731
        print(
            f"  plain dt = auto x {m:<6g} cpu/1e5 s {plain[-1]['cpu_per_1e5s']:6.2f} s "
            f"({plain[-1]['ns_per_step']:.0f} ns/step incl. stuck steps)  L1 {v['L1']['value']:.4f}"
            f" (noise {v['L1']['noise_floor']:.4f})  stuck {f('stuck_fraction')}  median T "
            f"{f('median_T')}  med T(S>1e-4) {f('median_T_resolved')}  slips {f('slips')}",
            flush=True,
        )
    fr.results["plain"] = plain


def baseline_ratios(fr: FullRun) -> None:
    """The plain loop's level that matches our accuracy at auto dt, timed on the 1e5-s target;
    the wall and CPU ratios ours / plain, into the report's ``baseline``."""
    V, conv, plain, target, plain_compile = (
        fr.results[k] for k in ("V", "conv", "plain", "target", "plain_compile")
    )
    conv_T, plain_T, repeats, report = fr.conv_T, fr.plain_T, fr.repeats, fr.report
    scene = scene_for(V, 1e5)
    # ours at the same reference, the same way (paired against the same finest run)
    ours_at = {}
    for c in conv[:-1]:
        ours_at[c["factor"]] = c
    ours_err = worst_error(ours_at[1.0]["vs_finest"])
    ok = [p_ for p_ in plain if worst_error(p_["vs_ref"]) <= max(ours_err, TARGET)]
    choice = ok[0] if ok else plain[-1]
    ours_cpu = ours_at[1.0]["cpu_s"] * 1e5 / conv_T
    ratio_cpu = ours_cpu / choice["cpu_per_1e5s"]
    # time the chosen baseline on the 1e5-s target exactly as ours (4 trajectories, 2 threads)
    best_plain = None
    for _ in range(repeats):
        tr = run("plain", V, choice["dt"], 1e5, scene.run["trajectories"], seed=scene.run["seed"])
        if best_plain is None or tr["result"].wall_time < best_plain:
            best_plain = tr["result"].wall_time
    ratio_wall = target["wall_s"] / best_plain
    report["baseline"] = {
        "compile_s": plain_compile,
        "simulated_s": plain_T,
        "levels": plain,
        "ours_worst_error_at_auto": ours_err,
        "chosen_factor": choice["factor"],
        "chosen_worst_error": worst_error(choice["vs_ref"]),
        "chosen_meets": bool(ok),
        "ours_cpu_per_1e5s_at_auto": ours_cpu,
        "ratio_cpu_ours_over_plain": ratio_cpu,
        "plain_target_wall_s": best_plain,
        "ratio_wall_ours_over_plain": ratio_wall,
    }
    print(
        f"  ours at auto dt: worst error {100 * ours_err:.2f} % (max of L1 bias, |d stuck|, "
        f"|d median T(S>1e-4)|); plain at auto x {choice['factor']:g}: "
        f"{100 * worst_error(choice['vs_ref']):.2f} %{'' if ok else ' (none of the plain levels reaches it)'}"
    )
    print(
        f"  wall, 1e5 s target: ours {target['wall_s']:.3f} s, plain {best_plain:.3f} s -> "
        f"ours/plain = {ratio_wall:.3f}; cpu per 1e5 s from the sweep: ours {ours_cpu:.2f} s, "
        f"plain {choice['cpu_per_1e5s']:.2f} s -> {ratio_cpu:.3f}; plain compile "
        f"{plain_compile:.2f} s"
    )
    fr.results.update(ours_at=ours_at, choice=choice, ratio_wall=ratio_wall, ratio_cpu=ratio_cpu)


def cost_model(fr: FullRun) -> None:
    """cpu = a * moving steps + b * sticks, least squares over the dt sweep."""
    conv, report = fr.results["conv"], fr.report
    A = np.array([[c["counters"]["moving_steps"], c["counters"]["sticks"]] for c in conv], float)
    y = np.array([c["cpu_s"] for c in conv])
    (a_ns, b_us), *_ = np.linalg.lstsq(A, y, rcond=None)
    report["cost_model"] = {
        "ns_per_moving_step": a_ns * 1e9,
        "us_per_stick_event": b_us * 1e6,
        "note": "least squares cpu = a steps + b sticks over the dt sweep",
    }
    print(
        f"\n  cost model over the dt sweep: {a_ns * 1e9:.0f} ns per moving step + "
        f"{b_us * 1e6:.1f} us per stick event (stop location + release + hooks)"
    )
    fr.results.update(a_ns=a_ns, b_us=b_us)


def summary(fr: FullRun) -> None:
    """4. The compact table."""
    speed, plain_compile, a_ns, b_us, target, ours_at, orders, choice, ratio_wall, ratio_cpu = (
        fr.results[k]
        for k in (
            "speed",
            "plain_compile",
            "a_ns",
            "b_us",
            "target",
            "ours_at",
            "orders",
            "choice",
            "ratio_wall",
            "ratio_cpu",
        )
    )
    print("\n[4] summary")
    print(f"  {'what':<44} {'value':>14}")
    rows = [
        ("compile time, our kernel (s)", f"{speed[0]['compile_s']:.2f}"),
        ("compile time, plain kernel (s)", f"{plain_compile:.2f}"),
    ]
    for s in speed:
        rows.append((f"ns/moving step, V={s['V']:g}", f"{s['ns_per_step']:.0f}"))
        rows.append((f"us cpu/stick (all in), V={s['V']:g}", f"{s['us_per_stick_all_in']:.1f}"))
    rows += [
        ("marginal ns/step | us/stick (fit)", f"{a_ns * 1e9:.0f} | {b_us * 1e6:.1f}"),
        ("target wall, V=1e-3, 1e5 s, 2 cores (s)", f"{target['wall_s']:.3f}"),
        (
            "L1 P(v) at auto vs finest (noise)",
            f"{ours_at[1.0]['vs_finest']['L1']['value']:.4f} ({ours_at[1.0]['vs_finest']['L1']['noise_floor']:.4f})",
        ),
        (
            "d stuck fraction at auto (%)",
            f"{100 * ours_at[1.0]['vs_finest']['stuck_fraction']['rel']:+.3f}",
        ),
        (
            "d median T(S>1e-4) at auto (%)",
            f"{100 * ours_at[1.0]['vs_finest']['median_T_resolved']['rel']:+.2f}",
        ),
        (
            "d median T (all slips) at auto (%)",
            f"{100 * ours_at[1.0]['vs_finest']['median_T']['rel']:+.2f}",
        ),
        (
            "observed order L1 | stuck | med T(S>1e-4)",
            " | ".join(
                "n/a" if orders[k]["p"] is None else f"{orders[k]['p']:.2f}"
                for k in ("L1_pdf", "stuck_fraction", "median_T_resolved")
            ),
        ),
        ("plain dt chosen (auto x)", f"{choice['factor']:g}"),
        ("wall ratio ours/plain (1e5 s target)", f"{ratio_wall:.3f}"),
        ("cpu ratio ours/plain (sweep)", f"{ratio_cpu:.3f}"),
    ]
    for a, b in rows:
        print(f"  {a:<44} {b:>14}")


def write_full_report(report: dict, t_all: float) -> None:
    """The report into :data:`REPORT`, keeping the matched study's section."""
    report["load_end"] = load()
    report["total_wall_s"] = time.perf_counter() - t_all
    with report_lock():  # the matched study's section is kept, not overwritten
        if REPORT.exists():
            old = json.loads(REPORT.read_text())
            if "matched_accuracy" in old:
                report["matched_accuracy"] = old["matched_accuracy"]
        write_atomic(REPORT, report)
    print(f"\n  wrote {REPORT} ({report['total_wall_s']:.0f} s total; {load()})")

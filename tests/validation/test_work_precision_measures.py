"""The work-precision diagram's worst-bin measures (validation/checks/work_precision/): the
Fokker-Planck reference's extrapolation and error estimate, the Monte Carlo's bin-by-bin cost
model and the targets table's "not resolved", on synthetic data with known answers."""

import math
from pathlib import Path

import numpy as np
import pytest

from validation.checks import work_precision as wp  # a broken module must fail, not skip

BINS = 40


def masks():
    bulk = np.zeros(BINS, bool)
    bulk[2:30] = True
    tail = np.zeros(BINS, bool)
    tail[30:33] = True
    return {"bulk": bulk, "tail": tail}


def level(refine, density, stuck=0.75):
    return {
        "grid": {"coords": "hermite", "refine": refine},
        "run": {
            "density": np.asarray(density, float),
            "stuck": stuck,
            "edges": np.logspace(-6, 2, BINS + 1),
            "grid": {"modes": 6},
        },
    }


def test_fp_reference_recovers_the_order_and_the_limit_of_a_power_law_convergence():
    rng = np.random.default_rng(1)
    limit = rng.uniform(0.5, 2.0, BINS)
    C, p = rng.uniform(0.2e-3, 1e-3, BINS), 1.5
    levels = [
        level(r, limit * (1 + C * r**-p), 0.75 + 1e-4 * r**-p) for r in (0.5, 0.71, 1.0, 1.41, 2.0)
    ]
    trunc = level(1.0, levels[2]["run"]["density"])  # more modes, no change: no truncation
    ref = wp.fp_reference(levels, trunc, masks())
    assert ref["refine"] == [1.0, 1.41, 2.0]
    # the worst-bin change is |(1 + C a^-p) / (1 + C b^-p) - 1|, a power law up to O(C) = 1e-3
    assert ref["order"] == pytest.approx(p, rel=1e-2)
    used = masks()["bulk"] | masks()["tail"]
    # Richardson with the observed order: exact up to O(C x its error in p) ~ 1e-5
    assert np.max(np.abs(ref["density"][used] / limit[used] - 1)) < 1e-5
    assert ref["stuck"] == pytest.approx(0.75, abs=1e-7)
    # the error estimate (change from the coarser extrapolation) is as small and not negative
    assert 0.0 <= ref["error"]["pdf_worst_bin"] < 1e-5
    assert ref["truncation_change"]["pdf_worst_bin"] == 0.0


def test_fp_reference_error_includes_the_change_with_the_mode_count():
    limit = np.ones(BINS)
    levels = [level(r, limit * (1 + 1e-3 * r**-1.0)) for r in (0.71, 1.0, 1.41)]
    d = levels[1]["run"]["density"].copy()
    d[31] *= 1.02  # two more modes move one far-tail bin by 2 %
    ref = wp.fp_reference(levels, level(1.0, d), masks())
    assert ref["truncation_change"]["pdf_far_tail"] == pytest.approx(0.02, rel=1e-9)
    assert ref["error"]["pdf_far_tail"] >= 0.02
    assert ref["error"]["pdf_worst_bin"] < 1e-3


def test_mc_bin_model_predicts_the_worst_bin_of_runs_with_a_known_bias_and_spread():
    """400 synthetic runs per level, each bin relative error bias_b + s_b Z / sqrt(T); the RMS
    worst bin of 400 runs is known to ~1/sqrt(800) = 3.5 % (relative): the model's prediction
    must match it within 15 % (4 of those)."""
    rng = np.random.default_rng(7)
    m = masks()
    ref = np.ones(BINS)
    bias = np.zeros(BINS)
    bias[5] = 0.05  # one biased bin of the 99 % range, 5 %
    s = np.full(BINS, 3.0)  # 3 / sqrt(T): 3 % a bin at T = 1e4 s
    levels = []
    for T in (1e4, 1e5, 1e6):
        dens = [ref * (1 + bias + s * rng.standard_normal(BINS) / math.sqrt(T)) for _ in range(400)]
        worst = [np.abs(d[m["bulk"]] - 1).max() for d in dens]
        levels.append(
            {
                "factor": 1.0,
                "T": T,
                "cpu": 1e-5 * T,
                "wall": 1e-5 * T,
                "densities": dens,
                "run": {"edges": np.logspace(-6, 2, BINS + 1)},
                "errors": {"pdf_worst_bin": float(np.sqrt(np.mean(np.square(worst))))},
            }
        )
    model = wp.mc_bin_model(levels, ref, m)["pdf_worst_bin"][1.0]
    assert model["bias"] == pytest.approx(0.05, abs=0.002)  # the bias's own error ~3e-3/sqrt(400)
    for lv in levels:
        pred = np.interp(math.log(lv["T"]), np.log(model["T_grid"]), model["pred"])
        assert pred == pytest.approx(lv["errors"]["pdf_worst_bin"], rel=0.15)
    # the least cost to a target: none below the bias, the shortest T above it
    assert wp.mc_model_cost({1.0: model}, 0.04) is None
    cpu, wall, f, T, extrapolated = wp.mc_model_cost({1.0: model}, 0.06)
    assert f == 1.0 and cpu == pytest.approx(1e-5 * T) and 1e4 <= T <= 1e6 and not extrapolated


def test_targets_below_three_reference_errors_are_not_resolved_and_first_is_by_cpu():
    levels = [
        {"factor": 1.0, "T": 1e5, "cpu": 2.0, "wall": 1.0, "errors": {"pdf_worst_bin": 0.015}}
    ]
    fp = [
        {"error": 0.008, "cpu": 10.0, "wall": 20.0, "label": "hermite refine 1"},
        {"error": 0.05, "cpu": 1.0, "wall": 2.0, "label": "hermite refine 0.5"},
    ]
    rows = {
        r["target"]: r
        for r in wp.resolved_targets_table("s", "pdf_worst_bin", 0.002, levels, {}, fp)
    }
    assert rows[0.1]["first"] == "fokker_planck" and rows[0.1]["fp_cpu"] == 1.0
    assert rows[0.02]["first"] == "monte_carlo" and rows[0.02]["mc_over_fp_cpu"] == 0.2
    assert rows[0.01]["first"] == "fokker_planck" and rows[0.01]["mc_cpu"] is None
    assert rows[0.003]["first"] == "not resolved" and not rows[0.003]["resolved"]
    assert rows[0.01]["resolved"]  # 0.002 <= 0.01 / 3


def test_both_target_tables_judge_resolution_and_the_first_method_alike():
    """The wall-time table (targets_table) and the CPU-time one (resolved_targets_table) on
    the same costs: the same "resolved" and "first" at every target."""
    assert wp.resolves(None, 0.001)  # an exact reference resolves every target
    assert wp.resolves(0.0099, 0.03) and not wp.resolves(0.0101, 0.03)  # RESOLVED_SHARE = 1/3
    assert not wp.resolves(math.nan, 0.3) and not wp.resolves(math.inf, 0.3)
    assert wp.first_to_target(True, 1.0, 1.0) == "fokker_planck"  # a tie
    assert wp.first_to_target(True, 0.5, None, True) == "monte_carlo (extrapolated)"
    assert wp.first_to_target(True, None, None) is None
    assert wp.first_to_target(False, 0.5, 1.0) == "not resolved"
    mc = [(0.05, 1.0), (0.015, 4.0)]  # (error, seconds)
    fp = [(0.05, 2.0), (0.008, 10.0)]
    wall = wp.targets_table("s", "q", mc, fp, ref_error=0.002)
    levels = [{"factor": 1.0, "T": 1e4 * c, "cpu": c, "wall": c, "errors": {"q": e}} for e, c in mc]
    cpu = wp.resolved_targets_table(
        "s",
        "q",
        0.002,
        levels,
        {},
        [{"error": e, "cpu": c, "wall": c, "label": str(c)} for e, c in fp],
    )
    assert [(r["target"], r["first"]) for r in wall] == [(r["target"], r["first"]) for r in cpu]
    assert {r["target"]: r["first"] for r in cpu} == {
        0.3: "monte_carlo",
        0.1: "monte_carlo",
        0.03: "monte_carlo",
        0.02: "monte_carlo",
        0.01: "fokker_planck",
        0.003: "not resolved",
        0.001: "not resolved",
    }


def test_the_generator_renders_the_targets_by_cpu_time_with_the_extrapolated_mark():
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "docs" / "generate.py"
    spec = importlib.util.spec_from_file_location("docs_generate", path)
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    levels = [
        {"factor": 0.125, "T": 4e5, "cpu": 14.0, "wall": 30.0, "errors": {"pdf_worst_bin": 0.014}}
    ]
    model = {
        0.125: {
            "bias": 0.005,
            "c": 8.0,
            "cpu_per_s": 3.5e-5,
            "wall_per_s": 9e-5,
            "T_range": [2.5e4, 4e5],
        }
    }
    fp = [{"error": 0.007, "cpu": 39.0, "wall": 90.0, "label": "hermite refine 1.41"}]
    rows = wp.resolved_targets_table("couette-2006", "pdf_worst_bin", 0.0028, levels, model, fp)
    text = "\n".join(gen._targets_resolved(rows))
    by_target = {r["target"]: r for r in rows}
    assert by_target[0.01]["mc_extrapolated"]  # 8^2 / (1e-4 - 2.5e-5) = 8.5e5 s > 4e5 s
    line = next(
        ln for ln in text.splitlines() if ln.startswith("| couette-2006 | pdf_worst_bin | 0.01 |")
    )
    assert f"{by_target[0.01]['mc_cpu']:.4g}*" in line and "hermite refine 1.41" in line
    assert "| not resolved |" in text  # 0.003 < 3 x 0.0028

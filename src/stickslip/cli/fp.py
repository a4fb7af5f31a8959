"""``stickslip fp``: the stationary Fokker-Planck solution of a scene, compared with a
Monte-Carlo ``summary.json`` when ``--mc`` gives one."""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

from ..errors import SceneError
from .output import check_out_dir, staged_output, write_json
from .run import _fmt
from .scenes import fp_keys_help, load, scene_args


def _mc_columns(c: dict | None) -> str:
    if c is None:
        return "  (no Monte-Carlo run at this V)"
    return (
        f" {c['stuck_fraction']:8.4f} {c['stuck_fraction_difference']:+8.4f} "
        f"{_fmt(c['stuck_z'], '+6.1f'):>6} {c['pdf_l1']:8.4f} "
        f"{_fmt(c['pdf_max_z'], '6.1f'):>6} {_fmt(c['z_bound'], '7.1f'):>7}"
    )


def _mean_mc_runs(matched: dict | None) -> dict | None:
    """A Monte-Carlo summary with one run per drive: the mean over its runs at that drive."""
    if matched is None:
        return None
    import numpy as np

    return {
        "runs": [
            {
                "V": V,
                "stuck_fraction": float(np.mean([r["stuck_fraction"] for r in runs])),
                "velocity_pdf": {
                    "edges": runs[0]["velocity_pdf"]["edges"],
                    "density": np.mean([r["velocity_pdf"]["density"] for r in runs], axis=0),
                },
            }
            for V, runs in matched.items()
        ]
    }


def fp_run_summary(scene, keep: bool = False) -> dict:
    """The summary ``stickslip fp`` (and a sweep's Fokker-Planck point) writes:
    :func:`~stickslip.fokker_planck.fp_summary` with every run's ``wall_time`` (s: the
    solver's own, else the time since the solves began); ``keep`` keeps the solutions."""
    from ..fokker_planck import fp_summary

    start = time.perf_counter()
    summary = fp_summary(scene, keep=keep)
    for run in summary["runs"]:
        run.setdefault(
            "wall_time", run.get("solver", {}).get("wall_time", time.perf_counter() - start)
        )
    return summary


def cmd_fp(args) -> int:
    from ..fokker_planck import plot_fp
    from ..fokker_planck.mc_summary import compare_runs, match_monte_carlo
    from ..plotting import plot_velocity_comparison

    scene = load(args)
    out = Path(args.out or f"out/{scene.name}-fp")
    check_out_dir(out)
    mc = _existing_mc_summary(args.mc)
    matched, missing = None, []
    if mc is not None:  # checked before the solves: a mismatch is known at once
        matched, missing = match_monte_carlo(scene, mc, f"--mc {args.mc!r}")
        if missing:
            warnings.warn(
                f"--mc {args.mc!r}: the Monte Carlo has no run at V = "
                f"{','.join(f'{V:g}' for V in missing)}; compared at V = "
                f"{','.join(f'{V:g}' for V in matched)} only (to compare all, run the Monte "
                f"Carlo with --set V={','.join(f'{V:g}' for V in scene.drives)})",
                UserWarning,
                stacklevel=2,
            )
    summary = fp_run_summary(scene, keep=not args.no_figures)
    solutions = summary.pop("solutions", [])
    if matched is not None:
        compare_runs(summary, matched)
        summary["monte_carlo"] = {
            "source": str(args.mc),
            "scene": mc["scene"].get("name"),
            "missing_drives": missing,
        }
    with staged_output(out) as staged:
        args.staged = staged
        write_json(staged.path("summary.json"), summary)
        if not args.no_figures:
            plot_velocity_comparison(
                summary, _mean_mc_runs(matched), staged.path("velocity_pdf.png")
            )
            if solutions:
                plot_fp(solutions, staged.path("fp_projections.png"))
    head = f"{'V (rad/s)':>10} {'stuck':>7} {'<v>/V':>9} {'form':>8} {'unknowns':>9} {'wall (s)':>9} {'residual':>9}"
    if matched is not None:
        head += (
            f" {'MC stuck':>8} {'d stuck':>8} {'z':>6} {'L1 P(v)':>8} {'max z':>6} {'z bound':>7}"
        )
    print(head)
    for r in summary["runs"]:
        sv = r.get("solver", {})
        line = (
            f"{r['V']:10.3g} {r['stuck_fraction']:7.4f} {r['mean_velocity'] / r['V']:9.6f} "
            f"{sv.get('form_answered', '?'):>8} {sv.get('unknowns', 0):9d} "
            f"{r['wall_time']:9.3f} {sv.get('residual', float('nan')):9.2g}"
        )
        print(line + (_mc_columns(r.get("monte_carlo")) if matched is not None else ""))
    for r in summary["runs"]:  # the automatic full-model form fell back: say where and why
        if r.get("solver", {}).get("hermite_attempt"):
            print(f"V = {r['V']:g}: {r['solver']['form_reason']}")
    if matched is not None:
        print(
            "d stuck: Fokker-Planck minus Monte Carlo, z: in its standard errors (needs >= 2 "
            "Monte-Carlo runs per V); L1 P(v): integral of |P_FP - P_MC|; max z over the "
            "resolved bins; z bound: what an exact P(v) exceeds with probability 1e-3"
        )
    print(f"wrote {out}/")
    return 0


def _existing_mc_summary(path):
    """The ``--mc`` summary.json (a file or its folder) as data, None without ``--mc``."""
    if not path:
        return None
    p = Path(path)
    p = p / "summary.json" if p.is_dir() else p
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise SceneError(
            f"--mc {str(path)!r}: cannot read a Monte-Carlo summary.json ({exc})", "--mc"
        )


def register(sub, out_help: str) -> None:
    """Add ``fp`` to the command line's subparsers."""
    fp = sub.add_parser(
        "fp",
        help="Fokker-Planck stationary solution of a scene",
        epilog=fp_keys_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    scene_args(fp)
    fp.add_argument("--out", help=out_help % "out/SCENE-fp")
    fp.add_argument(
        "--mc",
        help="a Monte-Carlo summary.json (or its folder) of the same scene "
        "to compare with and overlay; its runs at one V count as "
        "independent runs for the standard errors",
    )
    fp.add_argument("--no-figures", action="store_true", help="write no figures")
    fp.set_defaults(func=cmd_fp)

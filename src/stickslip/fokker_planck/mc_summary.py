"""A Fokker-Planck summary against a Monte-Carlo ``summary.json`` (``stickslip fp --mc``).

:func:`match_monte_carlo` checks, before any solve, that the Monte Carlo is of the same physics
(effects and parameters) on the same velocity bins, and finds its runs at each drive;
:func:`compare_runs` then adds the comparison numbers to each Fokker-Planck run, through
:class:`~stickslip.fokker_planck.compare.MonteCarloReference` (the runs at one drive are its
independent runs: every drive index of a Monte Carlo has its own random streams).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import SceneError
from .compare import MonteCarloReference

__all__ = ["match_monte_carlo", "compare_runs", "Z_ALPHA"]

#: False-alarm rate of the reported |z| bound: an exact density exceeds it on any of the compared
#: bins with at most this probability (Student t with runs - 1 degrees of freedom, Bonferroni).
Z_ALPHA = 1e-3
#: Run keys that set the velocity bins; they must agree for a bin-by-bin comparison.
_BIN_KEYS = ("v_min", "v_max", "bins_per_decade")


def _differences(here: dict, there: dict, keys) -> list[str]:
    out = []
    for k in keys:
        a, b = here.get(k), there.get(k)
        if a != b:
            out.append(f"{k} = {b!r} there, {a!r} here")
    return out


def match_monte_carlo(scene, mc: dict, source: str) -> tuple[dict[float, list[dict]], list[float]]:
    """The Monte-Carlo runs at each drive of ``scene``.

    Parameters
    ----------
    scene : Scene
        The scene to be solved.
    mc : dict
        A Monte-Carlo ``summary.json`` (``stickslip run``).
    source : str
        How the user named it (``--mc DIR``), for messages.

    Returns
    -------
    matched : dict
        Drive (rad/s) -> its Monte-Carlo runs (one or more), for the drives the Monte Carlo has.
    missing : list of float
        The scene's drives the Monte Carlo has no run at.

    Raises
    ------
    SceneError
        The Monte Carlo is of other effects or parameters, has other velocity bins, or has no
        run at any of the scene's drives.
    """
    theirs = mc.get("scene") if isinstance(mc, dict) else None
    if not isinstance(theirs, dict) or not isinstance(mc.get("runs"), list):
        raise SceneError(
            f"{source}: not a Monte-Carlo summary.json (no 'scene' and 'runs')", "--mc"
        )
    ours = scene.to_dict()
    if list(theirs.get("effects", [])) != list(ours["effects"]):
        raise SceneError(
            f"{source}: the Monte Carlo is of another scene: effects "
            f"{theirs.get('effects')} there, {ours['effects']} here",
            "--mc",
        )
    p_ours = {k: v for k, v in ours["parameters"].items() if k != "V"}
    p_theirs = {k: v for k, v in (theirs.get("parameters") or {}).items() if k != "V"}
    diff = _differences(p_ours, p_theirs, sorted(set(p_ours) | set(p_theirs)))
    if diff:
        raise SceneError(
            f"{source}: the Monte Carlo is of another scene: " + "; ".join(diff), "--mc"
        )
    diff = _differences(ours["run"], theirs.get("run") or {}, _BIN_KEYS)
    if diff:
        raise SceneError(
            f"{source}: the Monte Carlo has other velocity bins: "
            + "; ".join(diff)
            + "; set the same run keys for both",
            "--mc",
        )
    by_V: dict[float, list[dict]] = {}
    for run in mc["runs"]:
        if isinstance(run, dict) and "velocity_pdf" in run and "V" in run:
            by_V.setdefault(float(run["V"]), []).append(run)
    if mc["runs"] and not by_V:
        raise SceneError(
            f"{source}: the Monte Carlo has no velocity_pdf (run it with velocity_pdf in observe)",
            "--mc",
        )
    matched = {float(V): by_V[float(V)] for V in scene.drives if float(V) in by_V}
    missing = [float(V) for V in scene.drives if float(V) not in by_V]
    if not matched:
        have = ",".join(f"{V:g}" for V in by_V) or "none (no runs)"
        raise SceneError(
            f"{source}: the Monte Carlo has no run at the drives here "
            f"(V = {','.join(f'{V:g}' for V in scene.drives)}); its drives are V = {have}",
            "--mc",
        )
    return matched, missing


def _reference(V: float, runs: list[dict]) -> MonteCarloReference:
    edges = np.asarray(runs[0]["velocity_pdf"]["edges"], float)
    return MonteCarloReference(
        V=V,
        dt=float(runs[0].get("dt", math.nan)),
        duration=float(runs[0].get("simulated_time", math.nan)),
        stuck_fractions=np.array([float(r["stuck_fraction"]) for r in runs]),
        densities=np.array([np.asarray(r["velocity_pdf"]["density"], float) for r in runs]),
        edges=edges,
    )


def compare_runs(summary: dict[str, Any], matched: dict[float, list[dict]]) -> None:
    """Add ``"monte_carlo"`` to each run of a Fokker-Planck summary that has a match.

    The entry holds ``runs`` (Monte-Carlo runs at this drive), ``stuck_fraction`` and
    ``stuck_fraction_sem`` (their mean and its standard error), ``stuck_fraction_difference``
    (Fokker-Planck minus Monte Carlo) and ``stuck_z`` (that difference in standard errors),
    ``pdf_l1`` (integral of |P_FP(v) - P_MC(v)| over the bins, a fraction of all time),
    ``pdf_max_z`` (largest |difference| / standard error over the bins the runs resolve to 20 %,
    :meth:`MonteCarloReference.compare_pdf`), ``pdf_bins`` (those bins) and ``z_bound`` (the
    |z| an exact density exceeds on any of them with probability :data:`Z_ALPHA`).  The
    standard errors need two or more runs at the drive (``stickslip run --set
    V=0.01,0.01,0.01,0.01``); with one they are ``None`` and ``note`` says so.
    """
    for run in summary["runs"]:
        runs = matched.get(float(run["V"]))
        if not runs:
            continue
        ref = _reference(float(run["V"]), runs)
        pdf = np.asarray(run["velocity_pdf"]["density"], float)
        if pdf.shape != ref.velocity_pdf.shape:  # a bug: the bins were checked to agree
            raise AssertionError("Fokker-Planck and Monte-Carlo velocity bins differ")
        diff = float(run["stuck_fraction"]) - ref.stuck_fraction
        sem = ref.stuck_fraction_sem
        entry: dict[str, Any] = {
            "runs": ref.runs,
            "stuck_fraction": ref.stuck_fraction,
            "stuck_fraction_sem": sem if ref.runs > 1 else None,
            "stuck_fraction_difference": diff,
            "stuck_z": diff / sem if ref.runs > 1 and sem > 0 else None,
            "pdf_l1": float(np.sum(np.abs(pdf - ref.velocity_pdf) * np.diff(ref.edges))),
            "pdf_max_z": None,
            "pdf_bins": 0,
            "z_bound": None,
        }
        if ref.runs < 2:
            entry["note"] = (
                "one Monte-Carlo run at this drive: no standard error; repeat "
                "the drive in the Monte Carlo (--set V=v,v,v,v) for z"
            )
        else:
            try:
                cmp = ref.compare_pdf(pdf)
            except ValueError as exc:  # no bin resolved
                entry["note"] = str(exc)
            else:
                entry["pdf_max_z"] = float(cmp["z"].max())
                entry["pdf_bins"] = int(cmp["mask"].sum())
                entry["z_bound"] = ref.t_bound(Z_ALPHA, entry["pdf_bins"])
        run["monte_carlo"] = entry

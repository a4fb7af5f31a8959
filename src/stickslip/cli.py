"""Command line: ``stickslip scenes | show | run | fp | cache``.

Exit status: 0 success, 2 bad input (one line on stderr naming the key or value and what is
allowed), 130 interrupted. Output goes to a temporary folder beside ``--out`` and is moved into
place only when complete, so a failed or interrupted run leaves no half-written output.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import ResolutionError, SceneError
from .results import sensor_signal_name
from .scene import load_scene, preset_names, scene_to_toml
from .simulate import STOP


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"stickslip: error: {message}\n")


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _clean(obj):
    """Replace non-finite floats by None so the JSON is standard."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def check_out_dir(out: Path) -> None:
    """Refuse an output path that is a file, or whose parent is not a writable folder."""
    if out.exists() and not out.is_dir():
        raise SceneError(f"--out {str(out)!r} is a file: it must be a folder (new or existing)")
    parent = out.resolve().parent
    if parent.exists() and not parent.is_dir():
        raise SceneError(f"--out {str(out)!r}: its parent is not a folder")


@contextmanager
def staged_output(out: Path):
    """Yield a temporary folder beside ``out``; on success it replaces ``out`` as a whole."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        yield tmp
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            out.rename(old / out.name)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def write_signal(path: Path, trace: np.ndarray) -> None:
    """The sensor's signal as CSV: a header line ``t,theta``, then one sample per line (t in s,
    theta in rad, shortest exact decimal); ``numpy.loadtxt(path, delimiter=",", skiprows=1)``
    and ``pandas.read_csv(path)`` read it."""
    with open(path, "w", newline="") as fh:
        fh.write("t,theta\n")
        fh.writelines(f"{t!r},{th!r}\n" for t, th in np.asarray(trace)[:, :2].tolist())


def _raise_interrupt(signum, frame):
    STOP.set()  # seen at the next kernel call even if this raise is swallowed
    raise KeyboardInterrupt


def _load(args) -> object:
    return load_scene(args.scene, list(args.set or []))


def cmd_scenes(args) -> int:
    for name in preset_names():
        scene = load_scene(name)
        print(f"{name:22s} {scene.description}")
    return 0


def cmd_show(args) -> int:
    sys.stdout.write(scene_to_toml(_load(args)))
    return 0


def _print_table(runs: list[dict]) -> None:
    head = f"{'V (rad/s)':>10} {'sim (s)':>10} {'wall (s)':>9} {'stuck':>7} {'<v>/V':>7} {'slips':>7} {'T50 (s)':>9} {'S50 (rad)':>10}"
    print(head)
    for r in runs:
        sl = r.get("slips", {})
        t50 = (sl.get("duration_quantiles") or {}).get("0.5")
        s50 = (sl.get("size_quantiles") or {}).get("0.5")
        print(f"{r['V']:10.3g} {r.get('simulated_time', float('nan')):10.4g} "
              f"{r.get('wall_time', float('nan')):9.3f} {r['stuck_fraction']:7.4f} "
              f"{r['mean_velocity'] / r['V']:7.4f} {sl.get('count', 0):7d} "
              f"{t50 if t50 is not None else float('nan'):9.3g} "
              f"{s50 if s50 is not None else float('nan'):10.3g}")


def _compile_notice(reason, folder):
    why = ("its cached copy did not load" if reason == "unreadable"
           else "first run of this scene structure")
    print(f"stickslip: compiling the kernel ({why}); it is kept in {folder} for the next runs",
          file=sys.stderr)


def cmd_run(args) -> int:
    from . import cache
    from .simulate import simulate

    scene = _load(args)
    out = Path(args.out or f"out/{scene.name}")
    check_out_dir(out)
    with cache.notify_compiles(_compile_notice):
        result = simulate(scene, threads=args.threads, progress=True)
    summary = result.to_summary()
    # matplotlib (~0.5 s of CPU to import) loads after the simulation, which starts sooner
    from .plotting import plot_summary, plot_trace

    with staged_output(out) as tmp:
        (tmp / "summary.json").write_text(
            json.dumps(_clean(summary), indent=1, default=_json_default) + "\n")
        with open(tmp / "slips.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["V", "start", "duration", "size", "peak_velocity"])
            for run in result.runs:
                if run.slips is None:
                    continue
                for row in run.slips["records"]:
                    writer.writerow([repr(run.V)] + [repr(float(x)) for x in row])
        for run in result.runs:
            if run.sensor is not None:
                write_signal(tmp / sensor_signal_name(run.V), run.sensor["trace"])
        if not args.no_figures:
            plot_summary(summary, tmp)
            for run in result.runs:
                if run.sensor is not None and len(run.sensor["trace"]) > 1:
                    plot_trace(run.sensor["trace"], run.sensor["slips"]["definition"],
                               tmp / f"sensor_trace_V{run.V:g}.png")
    _print_table(summary["runs"])
    print(f"wrote {out}/")
    return 0


def cmd_fp(args) -> int:
    from .fokker_planck import fp_summary, plot_fp
    from .plotting import plot_velocity_comparison

    scene = _load(args)
    out = Path(args.out or f"out/{scene.name}-fp")
    check_out_dir(out)
    mc = _existing_mc_summary(args.mc)
    start = time.perf_counter()
    summary = fp_summary(scene, keep=not args.no_figures)
    solutions = summary.pop("solutions", [])
    for run in summary["runs"]:
        run.setdefault("wall_time", run.get("solver", {}).get("wall_time", time.perf_counter() - start))
    with staged_output(out) as tmp:
        (tmp / "summary.json").write_text(
            json.dumps(_clean(summary), indent=1, default=_json_default) + "\n")
        if not args.no_figures:
            plot_velocity_comparison(summary, mc, tmp / "velocity_pdf.png")
            if solutions:
                plot_fp(solutions, tmp / "fp_projections.png")
    print(f"{'V (rad/s)':>10} {'stuck':>7} {'<v>/V':>9} {'form':>5} {'unknowns':>9} {'wall (s)':>9} {'residual':>9}")
    for r in summary["runs"]:
        sv = r.get("solver", {})
        print(f"{r['V']:10.3g} {r['stuck_fraction']:7.4f} {r['mean_velocity'] / r['V']:9.6f} "
              f"{str(sv.get('dimension', '?')) + '-D':>5} {sv.get('unknowns', 0):9d} "
              f"{r['wall_time']:9.3f} {sv.get('residual', float('nan')):9.2g}")
    print(f"wrote {out}/")
    return 0


def cmd_cache(args) -> int:
    from . import cache

    folder = cache.cache_dir()
    if folder is None:
        print(f"kernel cache: off ({cache.ENV_OFF} is set)")
        return 0
    if args.action == "clear":
        n, size = cache.clear(folder)
        print(f"removed {n} cached kernel file(s), {size / 1e6:.1f} MB, from {folder}")
        return 0
    where = f"${cache.ENV_DIR}" if os.environ.get(cache.ENV_DIR) else "the default"
    print(f"kernel cache: {folder} ({where}; {cache.ENV_DIR}=DIR moves it, "
          f"{cache.ENV_OFF}=1 turns it off)")
    entries = cache.entries(folder)
    now = cache.versions()
    current = sum(e["current"] for e in entries)
    print(f"{len(entries)} kernel(s), {sum(e['bytes'] for e in entries) / 1e6:.1f} MB; "
          f"{current} written by the installed versions (stickslip {now['stickslip']}, numba "
          f"{now['numba']}); entries of other versions are never loaded "
          f"(`stickslip cache clear` removes all)")
    for e in entries:
        state = ("current" if e["current"] else
                 f"other versions (stickslip {e.get('stickslip')}, numba {e.get('numba')})"
                 if e["valid"] else "unreadable (compiled again when needed)")
        print(f"  {e['path'].name}  {e['bytes'] / 1e3:6.0f} kB  {e.get('created', '?')}  {state}")
        if e.get("structure"):
            print(f"    {e['structure']}")
    return 0


def _existing_mc_summary(path):
    if not path:
        return None
    p = Path(path)
    p = p / "summary.json" if p.is_dir() else p
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise SceneError(f"--mc {str(path)!r}: cannot read a Monte-Carlo summary.json ({exc})")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="stickslip", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("scenes", help="list the built-in scenes").set_defaults(func=cmd_scenes)

    def scene_args(p):
        p.add_argument("scene", help="a preset name (see `stickslip scenes`) or a TOML path")
        p.add_argument("--set", action="append", metavar="NAME=VALUE",
                       help="override a key; a comma list is a sweep (V=0.001,0.01)")

    show = sub.add_parser("show", help="print a scene resolved, as TOML")
    scene_args(show)
    show.set_defaults(func=cmd_show)
    run = sub.add_parser("run", help="Monte-Carlo simulation of a scene")
    scene_args(run)
    run.add_argument("--out", help="output folder (default out/SCENE)")
    run.add_argument("--threads", type=int, default=None, help="worker threads (default: all)")
    run.add_argument("--no-figures", action="store_true", help="write no figures")
    run.set_defaults(func=cmd_run)
    fp = sub.add_parser("fp", help="Fokker-Planck stationary solution of a scene")
    scene_args(fp)
    fp.add_argument("--out", help="output folder (default out/SCENE-fp)")
    fp.add_argument("--mc", help="a Monte-Carlo summary.json (or its folder) to overlay")
    fp.add_argument("--no-figures", action="store_true", help="write no figures")
    fp.set_defaults(func=cmd_fp)
    cache = sub.add_parser("cache", help="the cache of compiled kernels: where it is, what it "
                           "holds (info), or empty it (clear)")
    cache.add_argument("action", choices=["info", "clear"])
    cache.set_defaults(func=cmd_cache)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "threads", None) is not None and args.threads < 1:
        print(f"stickslip: error: --threads = {args.threads}: must be an integer >= 1",
              file=sys.stderr)
        return 2
    STOP.clear()
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        return args.func(args)
    except (SceneError, ResolutionError) as exc:
        print(f"stickslip: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stickslip: interrupted; no output written", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        STOP.clear()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

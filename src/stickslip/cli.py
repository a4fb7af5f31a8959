"""Command line: ``stickslip scenes | show | run | fp | analyse | fit | cache``.

Exit status: 0 success, 1 a failure to write the outputs, 2 bad input (one line on stderr
naming the key or value and what is allowed), 130 interrupted by SIGINT, 143 by SIGTERM.
Warnings are one line each, ``stickslip: warning: ...``.

Output: a command writes only its own files into ``--out`` (made if missing; ``.`` works),
each first to a hidden temporary file in that folder, all renamed onto their names at the end
(:class:`StagedOutput`).  It removes nothing else; a failed or interrupted command leaves the
folder as it was, earlier outputs of the same names intact.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import os
import signal
import sys
import tempfile
import threading
import time
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import ResolutionError, SceneError
from .interrupt import STOP
from .scene import FP_SPECS, key_help, load_scene, preset_names, scene_to_toml

# numpy, numba (the kernels), matplotlib (the figures) and the results' code are imported by
# the commands that use them: `show`, `scenes` and `--help` need none of them.
if TYPE_CHECKING:
    import numpy as np


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"stickslip: error: {message}\n")


def check_out_dir(out: Path) -> None:
    """Refuse, before any work, an output path that cannot become a writable folder.

    ``out`` may exist (a folder) or not (its missing folders are made when the outputs are
    written); the nearest existing folder on its path must be writable.
    """
    if out.exists() and not out.is_dir():
        raise SceneError(f"--out {str(out)!r} is a file: it must be a folder (new or existing)",
                         "--out")
    here = out.absolute()
    while not here.exists():
        here = here.parent
    if not here.is_dir():
        raise SceneError(f"--out {str(out)!r}: {str(here)!r} on its path is a file, not a folder",
                         "--out")
    if not os.access(here, os.W_OK | os.X_OK):
        raise SceneError(f"--out {str(out)!r}: the folder {str(here)!r} is not writable",
                         "--out")


class _Hold:
    """While ``active``, the command line's signal handler records SIGINT/SIGTERM in
    ``pending`` instead of raising (see :func:`_signals_held`)."""

    active = False
    pending: list[int] = []


@contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM until the end of the block, then raise KeyboardInterrupt for
    them: the renames of one command's outputs are not split by an interrupt.  (A Python-level
    hold: blocking the signal in this thread would not stop another thread receiving it.)"""
    _Hold.active = True
    try:
        yield
    finally:
        _Hold.active = False
    if _Hold.pending:
        _Hold.pending.clear()
        raise KeyboardInterrupt


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


class StagedOutput:
    """The files one command writes into its output folder.

    Every output is first written to a hidden temporary file in the folder itself
    (:meth:`path`); :meth:`commit` renames them all onto their names (``os.replace``: each
    file is the old one or the new one, never a mix) with SIGINT/SIGTERM held.  Nothing else in
    the folder is touched; until :meth:`commit`, earlier outputs of the same names are intact.
    """

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._temps: dict[str, Path] = {}
        self.replaced: list[Path] = []  # outputs renamed into place so far
        self.committed = False

    def path(self, name: str) -> Path:
        """The temporary file to write the output ``name`` to (its suffix kept, so writers
        that choose a format from it, such as matplotlib, work)."""
        if name in self._temps or Path(name).name != name or name.startswith("."):
            raise ValueError(f"output name {name!r}: must be a new plain file name")
        stem, suffix = os.path.splitext(name)
        fd, tmp = tempfile.mkstemp(prefix=f".{stem}.", suffix=f".partial{suffix}",
                                   dir=self.folder)
        os.close(fd)
        self._temps[name] = Path(tmp)
        return Path(tmp)

    def commit(self) -> list[Path]:
        """Rename every temporary file onto its output name; returns the output paths.

        Raises
        ------
        SceneError
            An output name is an existing folder (nothing is renamed then).
        """
        for name in self._temps:
            target = self.folder / name
            if target.is_dir() and not target.is_symlink():
                raise SceneError(f"--out {str(self.folder)!r}: {name!r} there is a folder; "
                                 "move it away or choose another --out", "--out")
        mode = _file_mode()
        for tmp in self._temps.values():
            os.chmod(tmp, mode)  # mkstemp makes 0600; an output gets the usual permissions
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        with _signals_held():
            for name, tmp in list(self._temps.items()):
                os.replace(tmp, self.folder / name)
                del self._temps[name]
                self.replaced.append(self.folder / name)
            self.committed = True
        return list(self.replaced)

    def discard(self) -> None:
        """Remove the temporary files not yet renamed."""
        for tmp in self._temps.values():
            tmp.unlink(missing_ok=True)
        self._temps.clear()


@contextmanager
def staged_output(out: Path):
    """Yield a :class:`StagedOutput` for the folder ``out``, committed when the block ends
    without an error.

    Missing folders of ``out`` are made; on an error or an interrupt the temporary files are
    removed, and so are the folders this made (when still empty), so a failed command leaves
    the file system as it was.
    """
    if STOP.is_set():  # a signal whose KeyboardInterrupt was lost in a callback
        raise KeyboardInterrupt
    out = Path(out)
    made = []
    here = out
    while not here.exists():
        made.append(here)
        here = here.parent
    out.mkdir(parents=True, exist_ok=True)
    staged = StagedOutput(out)
    try:
        yield staged
        staged.commit()
    finally:
        staged.discard()
        if not staged.committed:
            for folder in made:  # deepest first
                try:
                    folder.rmdir()
                except OSError:
                    break


def write_signal(path: Path, trace: np.ndarray, columns=None) -> None:
    """The sensor's signal as CSV: a header line of ``columns`` (t,theta,torque), then one sample
    per line (t in s, theta in rad, the spring torque k x in N m, the shortest decimal that reads
    back exactly);
    ``numpy.loadtxt(path, delimiter=",", skiprows=1)``, ``pandas.read_csv(path)`` and
    ``stickslip analyse`` read it.

    ``trace`` has one column per name in ``columns``, in that order. The lines are made column
    by column (``repr`` of each list, then joined): 1.3x faster than a line at a time, ~1.4 µs
    a sample; numpy.savetxt and pandas.to_csv were slower.
    """
    import numpy as np

    if columns is None:
        from .results import SENSOR_COLUMNS as columns
    trace = np.asarray(trace, dtype=float)
    if trace.ndim != 2 or trace.shape[1] != len(columns):
        raise ValueError(f"trace of shape {trace.shape}: must have one column per name in "
                         f"{list(columns)}")
    cells = [map(repr, trace[:, j].tolist()) for j in range(len(columns))]
    with open(path, "w", newline="") as fh:
        fh.write(",".join(columns) + "\n")
        if len(trace):
            fh.write("\n".join(map(",".join, zip(*cells))))
            fh.write("\n")


def _load(args) -> object:
    return load_scene(args.scene, list(args.set or []))


def cmd_scenes(args) -> int:
    for name in preset_names():
        scene = load_scene(name)
        print(f"{name:22s} {scene.description}")
    return 0


def cmd_show(args) -> int:
    sys.stdout.write(scene_to_toml(_load(args), comments=True))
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


def _since_process_start() -> float | None:
    """Wall seconds since this process started (Linux: from /proc, 10 ms resolution), else
    None."""
    try:
        with open("/proc/self/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: start, ticks since boot
        return time.clock_gettime(time.CLOCK_BOOTTIME) - started
    except (OSError, ValueError, IndexError, AttributeError):
        return None


class _Phases:
    """The CPU (all threads, ``time.process_time``) and wall seconds of a command's phases,
    printed by ``--timings``. The first phase, ``import``, is the interpreter's start and the
    imports up to the command: its CPU is the process's so far, its wall is read from /proc.
    With figures, matplotlib is imported during ``simulate`` (in a thread) and counted there."""

    def __init__(self):
        self.rows: list[tuple[str, float, float | None]] = [
            ("import", time.process_time(), _since_process_start())]
        self._name = None
        self.first_step: tuple[float, float | None] | None = None

    def next(self, name: str | None) -> None:
        """End the current phase and start ``name`` (None: end the last one)."""
        now = time.process_time(), time.perf_counter()
        if self._name is not None:
            self.rows.append((self._name, now[0] - self._start[0], now[1] - self._start[1]))
        self._name, self._start = name, now

    def mark_first_step(self) -> None:
        """Note the moment the kernel is ready to step (CPU, wall since the process started)."""
        wall = self.rows[0][2]
        spent = sum(r[2] for r in self.rows[1:]) + time.perf_counter() - self._start[1]
        self.first_step = time.process_time(), None if wall is None else wall + spent

    def report(self, file) -> None:
        print(f"{'phase':10s} {'CPU (s)':>8s} {'wall (s)':>9s}", file=file)
        for name, cpu, wall in self.rows:
            print(f"{name:10s} {cpu:8.3f} {_fmt(wall, '9.3f'):>9s}", file=file)
        walls = [r[2] for r in self.rows]
        total = None if None in walls else sum(walls)
        print(f"{'total':10s} {time.process_time():8.3f} {_fmt(total, '9.3f'):>9s}", file=file)
        if self.first_step is not None:
            cpu, wall = self.first_step
            print(f"first step: {_fmt(wall, '.3f')} s wall, {cpu:.3f} s CPU after the process "
                  "started", file=file)


def _import_in_background(name: str) -> None:
    """Start importing the module ``name`` in a daemon thread: the kernels release the GIL, so
    the import runs while they simulate instead of after them. A failure is left to the
    import that needs the module (it raises there)."""
    def target():
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - raised again by the import in the main thread
            pass

    threading.Thread(target=target, name=f"import {name}", daemon=True).start()


def _write_json(path: Path, obj) -> None:
    from .jsondata import to_json_data

    path.write_text(json.dumps(to_json_data(obj), indent=1, allow_nan=False) + "\n")


def cmd_run(args) -> int:
    from .monte_carlo import kernel_cache as cache
    from .results import sensor_signal_name
    from .monte_carlo.simulation import Problem, compile_kernel, simulate

    phases = _Phases()
    phases.next("scene")
    scene = _load(args)
    out = Path(args.out or f"out/{scene.name}")
    check_out_dir(out)
    phases.next("compile")  # or load from the disk cache: apart from the simulation's time
    with cache.notify_compiles(_compile_notice):
        for index, V in enumerate(scene.drives):
            problem = Problem.from_scene(scene, V, index)
            compile_kernel(problem, problem.observers())
        phases.mark_first_step()
        phases.next("simulate")
        if not args.no_figures:  # matplotlib's import (~0.5 s CPU) while the kernels run
            _import_in_background("stickslip.plotting")
        result = simulate(scene, threads=args.threads, progress=True)
    phases.next("summary")
    summary = result.to_summary()
    with staged_output(out) as staged:
        args.staged = staged
        phases.next("write")
        _write_json(staged.path("summary.json"), summary)
        with open(staged.path("slips.csv"), "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["V", "start", "duration", "size", "peak_velocity"])
            for run in result.runs:
                if run.slips is None:
                    continue
                for row in run.slips["records"]:
                    writer.writerow([repr(run.V)] + [repr(float(x)) for x in row])
        phases.next("signal")
        for run in result.runs:
            if run.sensor is not None:
                write_signal(staged.path(sensor_signal_name(run.V)), run.sensor["trace"])
        if not args.no_figures:
            phases.next("figures")
            from .plotting import plot_summary, plot_trace  # waits for the background import

            plot_summary(summary, None, path_for=staged.path)
            for run in result.runs:
                if run.sensor is not None and len(run.sensor["trace"]) > 1:
                    plot_trace(run.sensor["trace"], run.sensor["slips"]["definition"],
                               staged.path(f"sensor_trace_V{run.V:g}.png"))
        phases.next("commit")
    phases.next(None)
    _print_table(summary["runs"])
    for r in summary["runs"]:
        if "sensor" in r:
            print(f"{r['sensor']['signal']['file']}: {r['sensor']['signal']['limit']}")
    print(f"wrote {out}/")
    if args.timings:
        phases.report(sys.stderr)
    return 0


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _mc_columns(c: dict | None) -> str:
    if c is None:
        return "  (no Monte-Carlo run at this V)"
    return (f" {c['stuck_fraction']:8.4f} {c['stuck_fraction_difference']:+8.4f} "
            f"{_fmt(c['stuck_z'], '+6.1f'):>6} {c['pdf_l1']:8.4f} "
            f"{_fmt(c['pdf_max_z'], '6.1f'):>6} {_fmt(c['z_bound'], '7.1f'):>7}")


def _mean_mc_runs(matched: dict | None) -> dict | None:
    """A Monte-Carlo summary with one run per drive: the mean over its runs at that drive."""
    if matched is None:
        return None
    import numpy as np

    return {"runs": [{"V": V, "stuck_fraction": float(np.mean([r["stuck_fraction"] for r in runs])),
                      "velocity_pdf": {"edges": runs[0]["velocity_pdf"]["edges"],
                                       "density": np.mean([r["velocity_pdf"]["density"]
                                                           for r in runs], axis=0)}}
                     for V, runs in matched.items()]}


def cmd_fp(args) -> int:
    from .fokker_planck import fp_summary, plot_fp
    from .fokker_planck.mc_summary import compare_runs, match_monte_carlo
    from .plotting import plot_velocity_comparison

    scene = _load(args)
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
                UserWarning, stacklevel=2)
    start = time.perf_counter()
    summary = fp_summary(scene, keep=not args.no_figures)
    solutions = summary.pop("solutions", [])
    for run in summary["runs"]:
        run.setdefault("wall_time", run.get("solver", {}).get("wall_time", time.perf_counter() - start))
    if matched is not None:
        compare_runs(summary, matched)
        summary["monte_carlo"] = {"source": str(args.mc), "scene": mc["scene"].get("name"),
                                  "missing_drives": missing}
    with staged_output(out) as staged:
        args.staged = staged
        _write_json(staged.path("summary.json"), summary)
        if not args.no_figures:
            plot_velocity_comparison(summary, _mean_mc_runs(matched),
                                     staged.path("velocity_pdf.png"))
            if solutions:
                plot_fp(solutions, staged.path("fp_projections.png"))
    head = f"{'V (rad/s)':>10} {'stuck':>7} {'<v>/V':>9} {'form':>8} {'unknowns':>9} {'wall (s)':>9} {'residual':>9}"
    if matched is not None:
        head += f" {'MC stuck':>8} {'d stuck':>8} {'z':>6} {'L1 P(v)':>8} {'max z':>6} {'z bound':>7}"
    print(head)
    for r in summary["runs"]:
        sv = r.get("solver", {})
        line = (f"{r['V']:10.3g} {r['stuck_fraction']:7.4f} {r['mean_velocity'] / r['V']:9.6f} "
                f"{sv.get('form_answered', '?'):>8} {sv.get('unknowns', 0):9d} "
                f"{r['wall_time']:9.3f} {sv.get('residual', float('nan')):9.2g}")
        print(line + (_mc_columns(r.get("monte_carlo")) if matched is not None else ""))
    for r in summary["runs"]:  # the automatic full-model form fell back: say where and why
        if r.get("solver", {}).get("hermite_attempt"):
            print(f"V = {r['V']:g}: {r['solver']['form_reason']}")
    if matched is not None:
        print("d stuck: Fokker-Planck minus Monte Carlo, z: in its standard errors (needs >= 2 "
              "Monte-Carlo runs per V); L1 P(v): integral of |P_FP - P_MC|; max z over the "
              "resolved bins; z bound: what an exact P(v) exceeds with probability 1e-3")
    print(f"wrote {out}/")
    return 0


def cmd_cache(args) -> int:
    from .monte_carlo import kernel_cache as cache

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


#: The apparatus constants ``analyse`` needs, from ``--set`` or a scene file.
APPARATUS_KEYS = ("I", "k", "V")


def _measured_inputs(args, command: str, suffix: str):
    """The scene, sensor settings, output folder and signal of ``analyse`` and ``fit``, all
    checked before any work (one-line errors, exit 2)."""
    from .measured import read_signal
    from .scene import SENSOR_SPECS, parse_assignments

    given = parse_assignments(list(args.set or []))
    if args.scene is None:
        missing = [key for key in APPARATUS_KEYS if key not in given]
        if missing:
            raise SceneError(
                f"{command} needs the apparatus constants {', '.join(APPARATUS_KEYS)}: "
                f"{', '.join(missing)} not given; use --set I=... --set k=... --set V=... or "
                "--scene FILE", missing[0])
    scene = load_scene(args.scene or "couette-2006", list(args.set or []))
    if len(scene.drives) != 1:
        raise SceneError(f"V = {list(scene.drives)}: {command} takes the one drive of the "
                         "signal", "V")
    p = scene.parameters
    if "I" not in p:
        raise SceneError(f"I: {command} needs the inertia (the scene has no 'inertia' effect)",
                         "I")
    sensor = dict(scene.sensor) if scene.sensor is not None else {
        key: spec.default for key, spec in SENSOR_SPECS.items()}
    out = Path(args.out or f"out/{Path(args.file).stem}-{suffix}")
    check_out_dir(out)
    return scene, sensor, out, read_signal(args.file)


def cmd_analyse(args) -> int:
    from .measured import analyse_signal
    from .monte_carlo.observers import log_edges

    scene, sensor, out, signal_ = _measured_inputs(args, "analyse", "analysis")
    p, run = scene.parameters, scene.run
    edges = log_edges(run["v_min"], run["v_max"], run["bins_per_decade"])
    analysis = analyse_signal(
        signal_, p["I"], p["k"], scene.drives[0], window=sensor["window"],
        threshold=sensor["velocity_threshold"],
        low_threshold=sensor.get("velocity_threshold_low"),
        min_duration=sensor["min_duration"], edges=edges)
    summary = {"scene": scene.to_dict(), "runs": [analysis]}
    from .plotting import plot_summary

    with staged_output(out) as staged:
        args.staged = staged
        _write_json(staged.path("summary.json"), summary)
        if not args.no_figures:
            plot_summary(summary, None, path_for=staged.path)
    _print_table(summary["runs"])
    fit = analysis.get("force_spectrum", {}).get("lorentzian_fit")
    if fit is not None:
        print(f"fluctuation spectrum: a = {fit['a']['value']:.4g} +- {fit['a']['stderr']:.2g} "
              f"1/rad, D = {fit['D']['value']:.4g} +- {fit['D']['stderr']:.2g} N^2 m^2/rad "
              "(of the friction less its mean at the same velocity)")
    print(f"wrote {out}/")
    return 0


def cmd_fit(args) -> int:
    from .fit import fit_signal, plot_fit
    from .measured import check_drive

    scene, sensor, out, signal_ = _measured_inputs(args, "fit", "fit")
    check_drive(signal_, scene.drives[0])
    if args.sim_ratio is not None and not 0.1 <= args.sim_ratio <= 100:
        raise SceneError(f"--sim-ratio = {args.sim_ratio!r}: must be in [0.1, 100] simulated "
                         "s per s of signal", "--sim-ratio")
    p = scene.parameters
    from .monte_carlo import kernel_cache as cache

    with cache.notify_compiles(_compile_notice):
        result = fit_signal(signal_, scene, I=p["I"], k=p["k"], V=scene.drives[0],
                            sensor=sensor, seed=scene.run["seed"], sim_ratio=args.sim_ratio,
                            threads=args.threads, progress=True)
    figure = result.pop("_figure")
    result["scene"] = scene.to_dict()
    with staged_output(out) as staged:
        args.staged = staged
        _write_json(staged.path("fit.json"), result)
        if not args.no_figures:
            plot_fit(figure, staged.path("fit.png"))
    print(f"{'parameter':>10} {'value':>11} {'stderr':>10}  unit")
    for name, v in result["parameters"].items():
        err = "fixed" if v["stderr"] is None else f"{v['stderr']:10.3g}"
        print(f"{name:>10} {v['value']:11.5g} {err:>10}  {v['unit']}")
    for name, v in result["parameters"].items():
        if not v["fixed"] and not v["determined"]:
            print(f"{name} is not determined by this signal: {v['why']}")
    g = result["goodness_of_fit"]
    print(f"goodness of fit: sum of z^2 = {g['chi2_diagonal']:.3g} over "
          f"{g['statistics_used']} statistics ({g['dof']} after the fit), max |z| = "
          f"{g['max_abs_z']:.2g}; {result['simulation']['evaluations']} simulations of "
          f"{result['simulation']['seconds_per_evaluation']:.3g} s, "
          f"{result['cpu_time']:.0f} s CPU")
    print(f"wrote {out}/")
    return 0


def _existing_mc_summary(path):
    if not path:
        return None
    p = Path(path)
    p = p / "summary.json" if p.is_dir() else p
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise SceneError(f"--mc {str(path)!r}: cannot read a Monte-Carlo summary.json ({exc})",
                         "--mc")


def _fp_keys_help() -> str:
    lines = ["Fokker-Planck keys (--set fp.KEY=VALUE; `stickslip show` prints them with their "
             "values):"]
    for key, spec in FP_SPECS.items():
        lines.append(f"  fp.{key:<8} {key_help(spec)}; default {spec.default!r}")
    return "\n".join(lines)


def _measured_args(parser, file_help: str, scene_gives: str, set_help: str, out_help: str) -> None:
    """The arguments of the commands that read a measured signal (analyse, fit): the file,
    --scene, --set, --out and --no-figures."""
    parser.add_argument("file", help=file_help)
    parser.add_argument("--scene", help=f"a preset or TOML path giving {scene_gives} (default: "
                                        "--set I, k, V are required, the rest as in "
                                        "couette-2006)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", help=set_help)
    parser.add_argument("--out", help=out_help)
    parser.add_argument("--no-figures", action="store_true", help="write no figures")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(prog="stickslip", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("scenes", help="list the built-in scenes").set_defaults(func=cmd_scenes)

    def scene_args(p):
        p.add_argument("scene", help="a preset name (see `stickslip scenes`) or a TOML path")
        p.add_argument("--set", action="append", metavar="NAME=VALUE",
                       help="override a key, each key once; a comma list is a sweep "
                            "(V=0.001,0.01)")

    raw = argparse.RawDescriptionHelpFormatter
    show = sub.add_parser("show", help="print a scene resolved, as TOML, every key explained",
                          epilog=_fp_keys_help(), formatter_class=raw)
    scene_args(show)
    show.set_defaults(func=cmd_show)
    out_help = ("output folder (default %s, made if missing); the command writes only its own "
                "files there, each replaced whole at the end, and removes nothing")
    run = sub.add_parser("run", help="Monte-Carlo simulation of a scene")
    scene_args(run)
    run.add_argument("--out", help=out_help % "out/SCENE")
    run.add_argument("--threads", type=int, default=None, help="worker threads (default: all)")
    run.add_argument("--no-figures", action="store_true", help="write no figures")
    run.add_argument("--timings", action="store_true",
                     help="print the CPU and wall seconds of each phase (import, scene, "
                          "compile, simulate, summary, write, signal, figures, commit) to "
                          "stderr")
    run.set_defaults(func=cmd_run)
    fp = sub.add_parser("fp", help="Fokker-Planck stationary solution of a scene",
                        epilog=_fp_keys_help(), formatter_class=raw)
    scene_args(fp)
    fp.add_argument("--out", help=out_help % "out/SCENE-fp")
    fp.add_argument("--mc", help="a Monte-Carlo summary.json (or its folder) of the same scene "
                                 "to compare with and overlay; its runs at one V count as "
                                 "independent runs for the standard errors")
    fp.add_argument("--no-figures", action="store_true", help="write no figures")
    fp.set_defaults(func=cmd_fp)
    analyse = sub.add_parser(
        "analyse", help="a measured signal (CSV t,theta[,torque]) analysed as a run",
        description="Read a sampled plate angle (CSV with a header line: t in s, theta in rad, "
                    "optional torque in N m) and write what `run` writes for one drive: P(v), "
                    "the stuck fraction, slips by the sensor's detector, the friction curve "
                    "and the friction's fluctuation spectrum with a Lorentzian fit.")
    _measured_args(analyse, "the signal file", "I, k, V and the sensor's settings",
                  "I (kg m^2), k (N m/rad), V (rad/s), sensor.* detector keys",
                  out_help % "out/FILE-analysis")
    analyse.set_defaults(func=cmd_analyse)
    fit = sub.add_parser(
        "fit", help="fit F0, gamma, v0, a, D to a measured signal (CSV t,theta[,torque])",
        description="Estimate the model's F0, gamma, v0, a and D from a sampled plate angle "
                    "(and spring torque; without it F0 is held at the scene's value) by "
                    "matching summary statistics of sensor-model simulations; writes fit.json "
                    "and fit.png (data against the fitted model).")
    _measured_args(fit, "the signal file (.csv, or .npy/.npz: see docs/measured_data.md)",
                  "I, k, V, the sensor's settings and the model's effects",
                  "I (kg m^2), k (N m/rad), V (rad/s), sensor.* detector keys, seed",
                  out_help % "out/FILE-fit")
    fit.add_argument("--threads", type=int, default=None, help="worker threads (default: all)")
    fit.add_argument("--sim-ratio", type=float, default=None,
                     help="simulated s per s of signal in each evaluation (default: 4e4 s per "
                          "evaluation, between 1 and 8 times the signal)")
    fit.set_defaults(func=cmd_fit)
    cache = sub.add_parser("cache", help="the cache of compiled kernels: where it is, what it "
                           "holds (info), or empty it (clear)")
    cache.add_argument("action", choices=["info", "clear"])
    cache.set_defaults(func=cmd_cache)
    from .sweep import add_sweep_parser  # dask is imported only when a sweep runs

    add_sweep_parser(sub, scene_args)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """``warnings.showwarning`` of the command line: ``stickslip: warning: ...``, one line."""
    text = " ".join(str(message).split())
    print(f"stickslip: warning: {text}", file=sys.stderr if file is None else file)


def _outcome(args) -> str:
    """What an interrupted or failed command left in its output folder."""
    staged = getattr(args, "staged", None)
    if staged is not None and staged.committed:
        return f"its outputs in {staged.folder}/ were complete before it"
    if staged is not None and staged.replaced:  # a rename failed part way (e.g. permissions)
        return (f"{len(staged.replaced)} outputs in {staged.folder}/ were replaced before it: "
                + ", ".join(p.name for p in staged.replaced))
    return "nothing written, the output folder as it was"


def _quiet_lost_interrupts(previous):
    """A ``sys.unraisablehook`` that drops the KeyboardInterrupt of our signal handler when it
    is raised inside a callback that cannot pass it on (numba's compiler calls Python through
    ctypes): ``STOP`` was set with it and ends the command; other reports go to ``previous``."""
    def hook(unraisable):
        if issubclass(unraisable.exc_type, KeyboardInterrupt) and STOP.is_set():
            return
        previous(unraisable)
    return hook


#: Exit status of an interrupt, 128 + the signal's number.
INTERRUPT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


#: Commands whose process ends with ``os._exit`` once their outputs are written and their
#: streams flushed: the interpreter's teardown of numba's and matplotlib's objects was ~0.3 s
#: CPU, a tenth of a `run`. (sweep is left to the usual exit: it may run a dask cluster.)
FAST_EXIT = ("run", "fp", "analyse", "fit", "cache")


def main(argv: list[str] | None = None) -> int:
    """The command line (``argv`` None: the process's own, ``sys.argv[1:]``); returns the exit
    status (a process's own command line of a :data:`FAST_EXIT` command ends the process)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    status = _main(args, argv)
    if argv is None and args.command in FAST_EXIT:
        _end_process(status)
    return status


def _end_process(status: int) -> None:
    """Flush stdout and stderr, then end the process at once with ``status``."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said
            pass
    os._exit(status)


def _main(args, argv) -> int:
    try:
        if getattr(args, "threads", None) is not None:
            from .inputs import check_count

            check_count("--threads", args.threads)
    except SceneError as exc:
        print(f"stickslip: error: {exc}", file=sys.stderr)
        return 2
    received: list[int] = []

    def on_signal(signum, frame):
        received.append(signum)
        STOP.set()  # seen at the next kernel call even if this raise is swallowed
        if _Hold.active:
            _Hold.pending.append(signum)
            return
        raise KeyboardInterrupt

    STOP.clear()
    _Hold.pending.clear()
    previous = {s: signal.signal(s, on_signal) for s in INTERRUPT_STATUS}
    shown, unraisable = warnings.showwarning, sys.unraisablehook
    warnings.showwarning = _one_line_warning
    sys.unraisablehook = _quiet_lost_interrupts(unraisable)
    try:
        return args.func(args)
    except (SceneError, ResolutionError) as exc:
        print(f"stickslip: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a full disk while writing: the folder is left as it was
        print(f"stickslip: error: {' '.join(str(exc).split())}; {_outcome(args)}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        signum = received[0] if received else signal.SIGINT
        print(f"stickslip: interrupted ({signal.Signals(signum).name}); {_outcome(args)}",
              file=sys.stderr)
        status = INTERRUPT_STATUS.get(signum, 128 + int(signum))
        if argv is None:
            # the process's own command line: end here, so that the interpreter's shutdown
            # cannot change the status (seen: -SIGINT, CPython killing itself as after an
            # unhandled KeyboardInterrupt, with this message already printed); the outputs
            # were settled before this point
            _end_process(status)
        return status
    finally:
        warnings.showwarning, sys.unraisablehook = shown, unraisable
        for s, handler in previous.items():
            signal.signal(s, handler)
        STOP.clear()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

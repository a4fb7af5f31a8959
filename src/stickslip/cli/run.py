"""``stickslip run``: a Monte-Carlo simulation of a scene, its summary, slips, sensor
signals and figures, with ``--timings`` of its phases."""

from __future__ import annotations

import csv
import importlib
import os
import sys
import threading
import time
from pathlib import Path

from .output import check_out_dir, staged_output, write_json, write_signal
from .scenes import load, scene_args


def print_table(runs: list[dict]) -> None:
    head = f"{'V (rad/s)':>10} {'sim (s)':>10} {'wall (s)':>9} {'stuck':>7} {'<v>/V':>7} {'slips':>7} {'T50 (s)':>9} {'S50 (rad)':>10}"
    print(head)
    for r in runs:
        sl = r.get("slips", {})
        t50 = (sl.get("duration_quantiles") or {}).get("0.5")
        s50 = (sl.get("size_quantiles") or {}).get("0.5")
        print(
            f"{r['V']:10.3g} {r.get('simulated_time', float('nan')):10.4g} "
            f"{r.get('wall_time', float('nan')):9.3f} {r['stuck_fraction']:7.4f} "
            f"{r['mean_velocity'] / r['V']:7.4f} {sl.get('count', 0):7d} "
            f"{t50 if t50 is not None else float('nan'):9.3g} "
            f"{s50 if s50 is not None else float('nan'):10.3g}"
        )


def compile_notice(reason, folder):
    why = (
        "its cached copy did not load"
        if reason == "unreadable"
        else "first run of this scene structure"
    )
    print(
        f"stickslip: compiling the kernel ({why}); it is kept in {folder} for the next runs",
        file=sys.stderr,
    )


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
            ("import", time.process_time(), _since_process_start())
        ]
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
            print(
                f"first step: {_fmt(wall, '.3f')} s wall, {cpu:.3f} s CPU after the process "
                "started",
                file=file,
            )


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


def cmd_run(args) -> int:
    from ..monte_carlo import kernel_cache as cache
    from ..monte_carlo.simulation import Problem, compile_kernel, simulate
    from ..results import sensor_signal_name

    phases = _Phases()
    phases.next("scene")
    scene = load(args)
    out = Path(args.out or f"out/{scene.name}")
    check_out_dir(out)
    phases.next("compile")  # or load from the disk cache: apart from the simulation's time
    with cache.notify_compiles(compile_notice):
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
        write_json(staged.path("summary.json"), summary)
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
            from ..plotting import plot_summary, plot_trace  # waits for the background import

            plot_summary(summary, None, path_for=staged.path)
            for run in result.runs:
                if run.sensor is not None and len(run.sensor["trace"]) > 1:
                    plot_trace(
                        run.sensor["trace"],
                        run.sensor["slips"]["definition"],
                        staged.path(f"sensor_trace_V{run.V:g}.png"),
                    )
        phases.next("commit")
    phases.next(None)
    print_table(summary["runs"])
    for r in summary["runs"]:
        if "sensor" in r:
            print(f"{r['sensor']['signal']['file']}: {r['sensor']['signal']['limit']}")
    print(f"wrote {out}/")
    if args.timings:
        phases.report(sys.stderr)
    return 0


def _fmt(x, spec: str) -> str:
    """``x`` formatted by ``spec``, or "-" for None."""
    return "-" if x is None else format(x, spec)


def register(sub, out_help: str) -> None:
    """Add ``run`` to the command line's subparsers."""
    run = sub.add_parser("run", help="Monte-Carlo simulation of a scene")
    scene_args(run)
    run.add_argument("--out", help=out_help % "out/SCENE")
    run.add_argument("--threads", type=int, default=None, help="worker threads (default: all)")
    run.add_argument("--no-figures", action="store_true", help="write no figures")
    run.add_argument(
        "--timings",
        action="store_true",
        help="print the CPU and wall seconds of each phase (import, scene, "
        "compile, simulate, summary, write, signal, figures, commit) to "
        "stderr",
    )
    run.set_defaults(func=cmd_run)

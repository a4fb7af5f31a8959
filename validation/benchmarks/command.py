"""Benchmark of one whole command (issue 22: "the second command of the day in <= 3 s wall on
2 cores"). Prints numbers, asserts nothing; writes validation/report/bench_command.json.

Run::

    python -m validation.benchmarks.command [--warm 2] [--no-split]

``stickslip run couette-2006 --set V=0.001 --set duration=1e5 --timings`` in fresh processes
sharing one temporary kernel cache (the user's is not touched): first with the cache empty
(cold), then ``--warm`` times with it filled, then once warm with ``--no-figures``. Each
command's own ``--timings`` table gives the CPU (all threads, ``time.process_time``) and wall
seconds of its phases: import (interpreter start and imports, wall from /proc), scene,
compile (compile or load the kernel), simulate, summary, write (summary.json, slips.csv),
signal (sensor_V*.csv), figures (matplotlib's import included), commit (renames). The
phases are printed side by side for the cold and the warm commands, with the time from the
process's start to the kernel's first step.

Then the commands that run no kernel, ``stickslip --help``, ``show couette-2006`` and
``scenes``, each in a fresh process beside ``python -c pass`` (the interpreter alone): CPU and
wall, and whether numba and matplotlib were imported (``-X importtime``).

Last, an estimate of the warm command's wall time on an idle 2-core machine from its CPU per
phase: every phase runs on one core except ``simulate`` (the trajectories in two threads,
matplotlib's import beside them: its CPU over two cores), plus the process's CPU outside the
phases (start before the first reading, exit).

``--split`` (default on) also runs, in one more process, one trajectory of the same drive with
the kernel of the scene and with the same kernel without its sensor (both loaded or compiled
before timing): the sensor's share of the simulation, in CPU seconds, side by side.

The machine may be shared: the load average is printed before and after, and CPU times are
the ones to compare.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from validation import REPORT_DIR
from validation.benchmarks.benchlib import load, write_report

REPORT = REPORT_DIR / "bench_command.json"
COMMAND = ["run", "couette-2006", "--set", "V=0.001", "--set", "duration=1e5", "--timings"]

SPLIT_PROBE = r"""
import json, sys, time
import numpy as np
from stickslip.scene import load_scene
from stickslip.monte_carlo.simulation import Problem, compile_kernel, run_trajectory
from stickslip.monte_carlo.observers import SensorObserver
scene = load_scene("couette-2006", ["V=0.001", "duration=1e5"])
problem = Problem.from_scene(scene, 0.001)
out = {"samples_per_trajectory": problem.per_trajectory * scene.sensor["rate"]}
for name in ("with sensor", "without sensor"):
    observers = [o for o in problem.observers()
                 if name == "with sensor" or not isinstance(o, SensorObserver)]
    compile_kernel(problem, observers)
    c = time.process_time()
    tr = run_trajectory(problem, observers, np.random.SeedSequence(1))
    out[name] = {"cpu_s": time.process_time() - c, "moving_steps": int(tr.stats[0])}
print(json.dumps(out))
"""


def parse_timings(stderr: str) -> dict:
    """The ``--timings`` table: {phase: (cpu, wall)}, plus ``first_step`` (wall, cpu)."""
    rows, lines = {}, stderr.splitlines()
    start = max(i for i, ln in enumerate(lines) if ln.startswith("phase "))
    for ln in lines[start + 1 :]:
        parts = ln.split()
        if ln.startswith("first step:"):
            rows["first_step"] = (None if parts[2] == "-" else float(parts[2]), float(parts[5]))
        elif len(parts) == 3:
            rows[parts[0]] = (float(parts[1]), None if parts[2] == "-" else float(parts[2]))
    return rows


def run_command(env: dict, out: Path, extra: list[str]) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "stickslip.cli", *COMMAND, "--out", str(out), *extra],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "phases": parse_timings(proc.stderr),
        "compiled": "compiling the kernel" in proc.stderr,
        "load": load(),
        "extra": extra,
    }


#: The commands without a kernel, timed for their imports (``--help`` exits 0 after printing).
LIGHT_COMMANDS = {
    "interpreter only": None,
    "--help": ["--help"],
    "show couette-2006": ["show", "couette-2006"],
    "scenes": ["scenes"],
}


def run_light(env: dict, args: list[str] | None) -> dict:
    """One process of ``stickslip ARGS`` (or ``python -c pass``): CPU, wall, heavy imports."""
    cmd = [sys.executable, "-X", "importtime"]
    cmd += ["-c", "pass"] if args is None else ["-m", "stickslip.cli", *args]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    imported = {
        ln.rsplit("|", 1)[-1].strip()
        for ln in proc.stderr.splitlines()
        if ln.startswith("import time:")
    }
    return {
        "wall_s": wall,
        "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        "load": load(),
        "imports": {m: m in imported for m in ("numpy", "numba", "matplotlib", "scipy")},
    }


def compare_trees(env: dict, tmp: Path, src: str, repeats: int) -> dict:
    """The warm command of the tree at ``src`` and of this one, alternately ``repeats`` times
    each (same kernel cache); prints the mean CPU per phase side by side and the ratio."""
    other = dict(
        env, PYTHONPATH=os.pathsep.join([src, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    )
    run_command(other, tmp / "against-fill", [])  # its kernels, if its cache key differs
    runs: dict = {"against": [], "this": []}
    for j in range(repeats):
        for label, e in (("against", other), ("this", env)):
            runs[label].append(run_command(e, tmp / f"{label}{j}", []))
    names = [n for n in runs["this"][0]["phases"] if n not in ("first_step", "total")]
    mean = {
        label: {n: sum(r["phases"][n][0] for r in rs) / len(rs) for n in names}
        for label, rs in runs.items()
    }
    for label, rs in runs.items():
        mean[label]["process"] = sum(r["cpu_s"] for r in rs) / len(rs)
        mean[label]["process wall"] = sum(r["wall_s"] for r in rs) / len(rs)
    print(
        f"\nwarm command, mean CPU s over {repeats} alternate runs each: {src} against "
        f"this tree; {load()}"
    )
    print(f"{'phase':14s} {'against':>8s} {'this':>8s} {'ratio':>6s}")
    for n in mean["this"]:
        a, b = mean["against"][n], mean["this"][n]
        print(f"{n:14s} {a:8.3f} {b:8.3f} {b / a if a > 0 else float('nan'):6.2f}")
    return {"src": src, "mean_cpu": mean, "runs": runs}


def idle_estimate(run: dict) -> dict:
    """Wall seconds of ``run`` on an idle 2-core machine, estimated from its CPU per phase
    (see the module docstring): {phase: seconds, ..., "total": seconds}."""
    est = {}
    for name, (cpu, _) in run["phases"].items():
        if name in ("first_step", "total"):
            continue
        est[name] = cpu / 2.0 if name == "simulate" else cpu
    est["outside the phases"] = max(0.0, run["cpu_s"] - run["phases"]["total"][0])
    est["total"] = sum(est.values())
    return est


def fmt(x, spec=".3f") -> str:
    return "-" if x is None else format(x, spec)


def print_side_by_side(runs: list[dict]) -> None:
    names = [n for n in runs[0]["phases"] if n != "first_step"]
    head = "phase      " + "".join(f" {r['label']:>17s}" for r in runs)
    print(head)
    print("           " + "".join(f" {'CPU':>8s} {'wall':>8s}" for _ in runs))
    for n in names:
        cells = "".join(
            f" {fmt(r['phases'].get(n, (None, None))[0]):>8s} "
            f"{fmt(r['phases'].get(n, (None, None))[1]):>8s}"
            for r in runs
        )
        print(f"{n:10s} {cells}")
    print(
        "first step "
        + "".join(
            f" {fmt(r['phases']['first_step'][1]):>8s} {fmt(r['phases']['first_step'][0]):>8s}"
            for r in runs
        )
    )
    print(
        "process    "
        + "".join(f" {r['cpu_s']:8.3f} {r['wall_s']:8.3f}" for r in runs)
        + "   (CPU: user + system of the child; wall: spawn to exit)"
    )


def _parse_args(argv):
    """The command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", type=int, default=2, help="warm commands with figures (default 2)")
    ap.add_argument("--no-split", action="store_true", help="skip the sensor's share")
    ap.add_argument(
        "--against",
        metavar="SRC",
        default=None,
        help="another tree's src folder: its warm command and ours alternately, "
        "--warm times each (one untimed run of it first fills its kernels)",
    )
    ap.add_argument(
        "--only-against",
        action="store_true",
        help="with --against: only the alternate runs, in the kernel cache of the "
        "environment (STICKSLIP_CACHE_DIR or the user's), no cold run",
    )
    args = ap.parse_args(argv)
    return args


def _timed_runs(env, tmp: Path, n_warm: int, report: dict) -> None:
    """The cold, warm and no-figure runs, their phases and the idle estimate, into ``report``."""
    runs = []
    for i, (label, extra) in enumerate(
        [("cold", [])]
        + [(f"warm {j + 1}", []) for j in range(n_warm)]
        + [("warm, no fig", ["--no-figures"])]
    ):
        r = run_command(env, tmp / f"out{i}", extra)
        r["label"] = label
        runs.append(r)
        print(
            f"{label}: {r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU, kernel "
            f"{'compiled' if r['compiled'] else 'loaded'}; {r['load']}"
        )
    print(
        f"\nstickslip {' '.join(COMMAND)}: phases, seconds (first step: wall and CPU "
        "from the process's start to the kernel's first step)"
    )
    print_side_by_side(runs)
    report["runs"] = runs
    warm = [r for r in runs if r["label"].startswith("warm ")]
    est = idle_estimate(min(warm, key=lambda r: r["cpu_s"]))
    report["idle_estimate"] = est
    print(
        "\nidle 2-core estimate of the warm command (its least-CPU run), s: "
        + ", ".join(f"{k} {v:.2f}" for k, v in est.items())
    )


def _light_commands(env, report: dict) -> None:
    """The light commands' CPU, wall and heavy imports, printed and into ``report``."""
    light = {}
    for label, args_ in LIGHT_COMMANDS.items():
        light[label] = run_light(env, args_)
    report["light_commands"] = light
    print(f"\n{'command':22s} {'CPU':>7s} {'wall':>7s}  imports")
    for label, r in light.items():
        got = ", ".join(m for m, yes in r["imports"].items() if yes) or "-"
        print(f"{label:22s} {r['cpu_s']:7.3f} {r['wall_s']:7.3f}  {got}")


def _sensor_split(env, report: dict) -> None:
    """One trajectory with and without the sensor: the sensor's cost a sample, into ``report``."""
    proc = subprocess.run(
        [sys.executable, "-c", SPLIT_PROBE],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    split = json.loads(proc.stdout.strip().splitlines()[-1])
    w, wo = split["with sensor"], split["without sensor"]
    per_sample = (w["cpu_s"] - wo["cpu_s"]) / split["samples_per_trajectory"]
    print(
        f"\none trajectory ({split['samples_per_trajectory']:.3g} sensor samples, "
        f"{w['moving_steps']} moving steps), CPU: with the sensor {w['cpu_s']:.3f} s,"
        f" without {wo['cpu_s']:.3f} s: the sensor {1e9 * per_sample:.1f} ns a sample"
    )
    report["sensor_split"] = dict(split, sensor_ns_per_sample=1e9 * per_sample)


def main(argv=None) -> int:
    args = _parse_args(argv)
    report: dict = {"command": ["stickslip", *COMMAND], "load_start": load()}
    print(load())
    with tempfile.TemporaryDirectory(prefix="bench-command-") as tmp:
        tmp = Path(tmp)
        if args.only_against and args.against:
            env = dict(os.environ, MPLBACKEND="Agg")
            report["against"] = compare_trees(env, tmp, args.against, args.warm)
            report["load_end"] = load()
            write_report(report, REPORT.with_name("bench_command_against.json"))
            return 0
        env = dict(os.environ, MPLBACKEND="Agg", STICKSLIP_CACHE_DIR=str(tmp / "kernels"))
        env.pop("STICKSLIP_NO_CACHE", None)
        _timed_runs(env, tmp, args.warm, report)
        if args.against:
            report["against"] = compare_trees(env, tmp, args.against, args.warm)
        _light_commands(env, report)
        if not args.no_split:
            _sensor_split(env, report)
    report["load_end"] = load()
    print(load())
    write_report(report, REPORT)
    return 0


if __name__ == "__main__":
    sys.exit(main())

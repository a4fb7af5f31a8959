"""Benchmark of the compiled-kernel cache (issue 22, "compile once per machine"). Prints numbers,
asserts nothing; writes validation/report/bench_kernel_cache.json.

Run::

    python -m validation.benchmarks.kernel_cache [--warm 3] [--skip numba,cli]

Every process below is a fresh interpreter with its own temporary cache folder
(``STICKSLIP_CACHE_DIR``, ``NUMBA_CACHE_DIR``); the user's cache is not touched.

1. ``numba``: numba's own ``cache=True`` (``enable_caching()``) on the assembled kernel, in two
   processes: cache hits, and the hash of the pickled closure cells that numba keys it by.
2. ``floor``: numba's own cache loading a trivial module-level function (what a kernel written
   as a generated module would go through), against :mod:`stickslip.monte_carlo.kernel_cache` loading the
   couette-2006 kernel.
3. ``cli``: ``stickslip run couette-2006 --set V=0.001 --set duration=1e5`` as the first command
   (empty cache) and as the next ones: wall and CPU of the whole command, the time from the
   process's start to its first trajectory (the simulation starting; printed cold and warm
   side by side, ``first_step`` in the JSON), the simulation's wall time and what follows it
   (summary, figures). The phases of the command: ``validation/benchmarks/command.py``.

Times: wall (perf_counter / time.time across processes) and CPU (user + system of the child);
the machine may be shared, so the load average is printed with them.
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

REPORT = REPORT_DIR / "bench_kernel_cache.json"
COMMAND = ["run", "couette-2006", "--set", "V=0.001", "--set", "duration=1e5"]

NUMBA_PROBE = r"""
import hashlib, json, sys
from numba.core.serialize import dumps
from stickslip.scene import load_scene
from stickslip.monte_carlo.simulation import Problem, compile_kernel
from stickslip.monte_carlo.kernels import make_kernel
scene = load_scene(sys.argv[1], ["duration=1"])
problem = Problem.from_scene(scene, scene.drives[0])
observers = problem.observers()
kernel = make_kernel(scene, observers)
kernel.enable_caching()  # numba's own cache, as cache=True gives (replaces stickslip's)
cells = tuple(c.cell_contents for c in kernel.py_func.__closure__)
seconds = compile_kernel(problem, observers, kernel)
print(json.dumps({
    "closure_pickle_sha256": hashlib.sha256(dumps(cells)).hexdigest()[:16],
    "first_cell_uuid": cells[0]._uuid,
    "hits": sum(kernel.stats.cache_hits.values()),
    "misses": sum(kernel.stats.cache_misses.values()),
    "compile_or_load_s": seconds,
}))
"""

FLOOR_MODULE = """
import numba
@numba.njit(cache=True, nogil=True)
def trivial(x):
    return x + 1.0
"""

FLOOR_PROBE = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
w, c = time.perf_counter(), time.process_time()
import numba
import floor_module
w1, c1 = time.perf_counter(), time.process_time()
floor_module.trivial(1.0)
w2, c2 = time.perf_counter(), time.process_time()
print(json.dumps({"load_wall_s": w2 - w1, "load_cpu_s": c2 - c1,
                  "hits": sum(floor_module.trivial.stats.cache_hits.values())}))
"""

OURS_PROBE = r"""
import json, time
from stickslip.monte_carlo import kernel_cache as cache
from stickslip.scene import load_scene
from stickslip.monte_carlo.simulation import Problem, compile_kernel
from stickslip.monte_carlo.kernels import make_kernel
scene = load_scene("couette-2006", ["V=0.001"])
problem = Problem.from_scene(scene, 0.001)
observers = problem.observers()
w, c = time.perf_counter(), time.process_time()
compile_kernel(problem, observers, make_kernel(scene, observers))
print(json.dumps({"load_wall_s": time.perf_counter() - w, "load_cpu_s": time.process_time() - c,
                  "stats": cache.stats()}))
"""

# the real command line, with the time of its first trajectory noted (the simulation starting)
CLI_PROBE = r"""
import json, resource, sys, time
T0 = float(sys.argv[1])
marks = {}
import stickslip
import stickslip.monte_carlo.simulation as sim
_run = sim.run_trajectory
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
def run_trajectory(*args, **kwargs):
    if "first_trajectory_s" not in marks:
        marks["first_trajectory_s"] = time.time() - T0
        marks["first_trajectory_cpu_s"] = cpu()
    return _run(*args, **kwargs)
sim.run_trajectory = run_trajectory
from stickslip.monte_carlo import kernel_cache as cache
from stickslip.cli import main
rc = main(sys.argv[2:])
marks["end_s"] = time.time() - T0
marks["cpu_s"] = cpu()
marks["rc"] = rc
marks["stats"] = cache.stats()
print("PROBE " + json.dumps(marks))
"""


def child(code: str, args: list[str], env: dict) -> tuple[str, float, float]:
    """Run ``python -c code args``: (stdout, wall s, CPU s of the child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=900
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    return proc.stdout, wall, cpu


def last_json(out: str, prefix: str = "") -> dict:
    line = [ln for ln in out.splitlines() if ln.startswith(prefix)][-1]
    return json.loads(line[len(prefix) :])


def bench_numba(env: dict, scene: str) -> dict:
    print(f"\n1. numba's own cache=True on the assembled {scene} kernel, two processes")
    rows = []
    for i in range(2):
        out, wall, cpu = child(NUMBA_PROBE, [scene], env)
        r = last_json(out)
        rows.append(r)
        print(
            f"   process {i + 1}: hits {r['hits']} misses {r['misses']}, compile/load "
            f"{r['compile_or_load_s']:.1f} s, pickled closure sha256 "
            f"{r['closure_pickle_sha256']}, first cell's uuid {r['first_cell_uuid']}"
        )
    files = sorted(p.name for p in Path(env["NUMBA_CACHE_DIR"]).rglob("*.nb*"))
    print(f"   numba cache files after two processes: {files}")
    return {"processes": rows, "files": files}


def bench_floor(env: dict, folder: Path) -> dict:
    print(
        "\n2. numba's own cache loading a trivial module-level function, against "
        "stickslip.monte_carlo.kernel_cache loading the couette-2006 kernel"
    )
    (folder / "floor_module.py").write_text(FLOOR_MODULE)
    child(FLOOR_PROBE, [str(folder)], env)  # fills numba's cache
    floor = [last_json(child(FLOOR_PROBE, [str(folder)], env)[0]) for _ in range(3)]
    child(OURS_PROBE, [], env)  # fills stickslip's cache
    ours = [last_json(child(OURS_PROBE, [], env)[0]) for _ in range(3)]
    for name, rows in (
        ("numba cache=True, trivial", floor),
        ("stickslip.monte_carlo.kernel_cache, couette", ours),
    ):
        print(
            f"   {name:28s} load wall "
            + " ".join(f"{r['load_wall_s']:.3f}" for r in rows)
            + " s; CPU "
            + " ".join(f"{r['load_cpu_s']:.3f}" for r in rows)
            + " s"
        )
    return {"numba_trivial": floor, "stickslip_couette": ours}


def bench_cli(env: dict, out_dir: Path, warm: int) -> dict:
    print(
        f"\n3. stickslip {' '.join(COMMAND)}  (first: empty cache; then {warm} more, and one "
        "with --no-figures)"
    )
    rows = []
    for i in range(2 + warm):
        figures = i <= warm
        args = [*COMMAND, "--out", str(out_dir / f"run{i}")] + ([] if figures else ["--no-figures"])
        t0 = time.time()
        out, wall, cpu = child(CLI_PROBE, [repr(t0), *args], env)
        marks = last_json(out, "PROBE ")
        summary = json.loads((out_dir / f"run{i}" / "summary.json").read_text())
        sim_wall = summary["runs"][0]["wall_time"]
        sim_cpu = summary["runs"][0]["counters"]["cpu_time"]
        after_cpu = marks["cpu_s"] - marks["first_trajectory_cpu_s"] - sim_cpu
        row = dict(
            marks,
            wall_s=wall,
            child_cpu_s=cpu,
            figures=figures,
            simulation_wall_s=sim_wall,
            simulation_cpu_s=sim_cpu,
            after_simulation_s=marks["end_s"] - marks["first_trajectory_s"] - sim_wall,
            after_simulation_cpu_s=after_cpu,
            load=load(),
        )
        rows.append(row)
        kind = "first" if i == 0 else "next " if figures else "next, --no-figures"
        st = marks["stats"]
        print(
            f"   {kind}: wall {wall:6.2f} s (CPU {cpu:5.2f} s) | simulating from "
            f"{marks['first_trajectory_s']:5.2f} s (CPU {marks['first_trajectory_cpu_s']:.2f} s)"
            f" | simulation {sim_wall:5.2f} s wall ({sim_cpu:.2f} s CPU) | after it "
            f"{row['after_simulation_s']:5.2f} s (CPU {after_cpu:.2f} s) | kernel "
            f"{'loaded' if st['hits'] else 'compiled' if st['saved'] else st} | {row['load']}"
        )
    cold, warm = rows[0], rows[1:]
    first_step = {
        "cold": {"wall_s": cold["first_trajectory_s"], "cpu_s": cold["first_trajectory_cpu_s"]},
        "warm": [
            {"wall_s": r["first_trajectory_s"], "cpu_s": r["first_trajectory_cpu_s"]} for r in warm
        ],
    }
    print(
        "   time from the process's start to the first step (the first trajectory), cold | "
        "warm: wall "
        + f"{cold['first_trajectory_s']:.2f} | "
        + " ".join(f"{r['first_trajectory_s']:.2f}" for r in warm)
        + " s; CPU "
        + f"{cold['first_trajectory_cpu_s']:.2f} | "
        + " ".join(f"{r['first_trajectory_cpu_s']:.2f}" for r in warm)
        + " s (target: warm within 1 s)"
    )
    return {"command": COMMAND, "runs": rows, "first_step": first_step}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", type=int, default=3, help="commands after the first (default 3)")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: numba,floor,cli")
    ap.add_argument(
        "--numba-scene",
        default="couette-2006",
        help="scene of part 1 (default couette-2006; 'deterministic' is quicker)",
    )
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    print(load())
    report: dict = {"load_start": load()}
    with tempfile.TemporaryDirectory(prefix="bench-kernel-cache-") as tmp:
        tmp = Path(tmp)
        env = dict(
            os.environ,
            MPLBACKEND="Agg",
            STICKSLIP_CACHE_DIR=str(tmp / "stickslip"),
            NUMBA_CACHE_DIR=str(tmp / "numba"),
        )
        env.pop("STICKSLIP_NO_CACHE", None)
        if "numba" not in skip:
            report["numba_cache_true"] = bench_numba(env, args.numba_scene)
        if "floor" not in skip:
            report["load_floor"] = bench_floor(env, tmp)
        if "cli" not in skip:
            cli_env = dict(env, STICKSLIP_CACHE_DIR=str(tmp / "stickslip-cli"))
            report["cli"] = bench_cli(cli_env, tmp / "out", args.warm)
    report["load_end"] = load()
    print(load())
    write_report(report, REPORT)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of ``stickslip sweep``: the overhead per task against task run times of ~0.1 s,
1 s and 10 s on a local 2-worker cluster.

Run:  python -m validation.benchmarks.sweep [--workers 2] [--out validation/report/bench_sweep.json]

Each size is one sweep of M points over ``seed`` (abbm, the same cost a point, ``duration``
calibrated on a worker to the target run time), through :func:`stickslip.sweeps.run_sweep` on an
already running cluster whose workers have compiled the kernel (compilation is a once-per-process
cost, reported separately).  Measured:

- ``wall``: the whole ``run_sweep`` call (plan, connect, submit, results written point by point,
  table and no figure);
- ``fixed``: the same call again, every point finished (plan, table: no task);
- ``in-task``: the sum of the points' own wall times (``run_point``, on the workers);
- overhead per task = (workers x (wall - fixed) - in-task) / M: worker time not spent inside a
  point, per point (scheduling, transfer of the summary, the client's writing it, idle tails);
- efficiency = in-task / (workers x wall);
- gap: from the scheduler's task stream, the median (and mean) time a worker waits between the
  end of one point's computation and the start of its next (the dispatch cost alone, without the idle
  tail at the end of a sweep, which the overhead above includes).

The same sizes with ``time.sleep`` tasks submitted by plain ``client.map`` give dask's own share.
Prints a table, never asserts on time; the machine may be shared (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from validation import REPORT_DIR
from validation.benchmarks.benchlib import load

os.environ.setdefault("MPLBACKEND", "Agg")

SIZES = ((0.1, 60), (1.0, 16), (10.0, 6))  # (target seconds per task, tasks)
SCENE = "abbm"
CALIBRATION_DURATION = 400.0  # simulated s of the calibration point


def _payload(duration: float) -> dict:
    from stickslip.sweeps import plan_sweep

    return plan_sweep(SCENE, [f"duration={duration!r}"]).payload(0)


def _warm(duration: float) -> float:
    """Compile the kernel in this worker process; returns the seconds it took."""
    from stickslip.sweeps import run_point

    start = time.perf_counter()
    run_point(_payload(duration))
    return time.perf_counter() - start


def _gaps(stream: list[dict]) -> tuple[float, float]:
    """Median and mean idle time of a worker between two consecutive point computations, s."""
    by_worker: dict[str, list[tuple[float, float]]] = {}
    for rec in stream:
        if not str(rec.get("key", "")).startswith("stickslip-point-"):
            continue
        for ss in rec["startstops"]:
            if ss["action"] == "compute":
                by_worker.setdefault(rec["worker"], []).append((ss["start"], ss["stop"]))
    gaps = []
    for spans in by_worker.values():
        spans.sort()
        gaps += [b[0] - a[1] for a, b in zip(spans, spans[1:])]
    if not gaps:
        return float("nan"), float("nan")
    return statistics.median(gaps), statistics.fmean(gaps)


def _parse_args() -> argparse.Namespace:
    """The command line: workers and the output JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(REPORT_DIR / "bench_sweep.json"))
    args = ap.parse_args()
    return args


def _start(args: argparse.Namespace):
    """A local cluster, its start-up and compile times, and the wall per simulated second."""
    from distributed import Client, LocalCluster

    from stickslip.sweeps import run_point

    print(load())
    start = time.perf_counter()
    cluster = LocalCluster(
        n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    client = Client(cluster)
    startup = time.perf_counter() - start
    compile_s = client.run(_warm, 1.0)  # on every worker, outside the task threads
    # cost of a simulated second, measured on a worker (the conditions the points run in)
    wall = client.submit(run_point, _payload(CALIBRATION_DURATION), pure=False).result()["point"][
        "wall_time"
    ]
    per_second = wall / CALIBRATION_DURATION
    print(
        f"cluster of {args.workers} started in {startup:.1f} s; kernel compile per worker "
        f"{', '.join(f'{v:.1f}' for v in compile_s.values())} s; "
        f"{per_second * 1e3:.3f} ms of wall per simulated second ({SCENE})"
    )
    return cluster, client, startup, compile_s, per_second


def _measure_size(client, cluster, workers: int, target: float, m: int, per_second: float) -> dict:
    """One row: ``m`` tasks of about ``target`` s, swept twice (fresh, then all points fixed)."""
    from stickslip.sweeps import run_sweep

    duration = max(target / per_second, 1.0)
    grid = [f"duration={duration:.6g}", "seed=" + ",".join(str(s) for s in range(1, m + 1))]
    with tempfile.TemporaryDirectory() as tmp:
        stream_start = time.time()
        t0 = time.perf_counter()
        first = run_sweep(
            SCENE,
            grid,
            scheduler=cluster.scheduler_address,
            out=tmp,
            figures=False,
            progress=False,
        )
        t_wall = time.perf_counter() - t0
        gap, gap_mean = _gaps(client.get_task_stream(start=stream_start))
        t0 = time.perf_counter()
        run_sweep(
            SCENE,
            grid,
            scheduler=cluster.scheduler_address,
            out=tmp,
            figures=False,
            progress=False,
        )
        t_fixed = time.perf_counter() - t0
    assert (first.table["status"] == "ok").all(), first.table["error"].dropna().tolist()
    in_task = float(first.table["wall_time"].sum())
    over = (workers * (t_wall - t_fixed) - in_task) / m
    t0 = time.perf_counter()
    client.gather(client.map(time.sleep, [target] * m, pure=False))
    t_sleep = time.perf_counter() - t0
    over_sleep = (workers * t_sleep - target * m) / m
    return {
        "target_s": target,
        "tasks": m,
        "duration": duration,
        "mean_task_s": in_task / m,
        "wall_s": t_wall,
        "fixed_s": t_fixed,
        "overhead_per_task_s": over,
        "overhead_fraction": over / (in_task / m),
        "efficiency": in_task / (workers * t_wall),
        "sleep_wall_s": t_sleep,
        "sleep_overhead_per_task_s": over_sleep,
        "gap_s": gap,
        "gap_mean_s": gap_mean,
    }


def _print_table(rows: list[dict]) -> None:
    """The overhead table, one line per task size."""
    print(
        f"\n{'target':>7} {'tasks':>6} {'task s':>8} {'wall s':>8} {'fixed s':>8} "
        f"{'overhead/task s':>16} {'of task':>8} {'efficiency':>10} {'gap s':>7} "
        f"{'mean gap s':>10} {'dask alone/task s':>18}"
    )
    for r in rows:
        print(
            f"{r['target_s']:7g} {r['tasks']:6d} {r['mean_task_s']:8.3f} {r['wall_s']:8.2f} "
            f"{r['fixed_s']:8.2f} {r['overhead_per_task_s']:16.3f} "
            f"{100 * r['overhead_fraction']:7.1f}% {100 * r['efficiency']:9.1f}% "
            f"{r['gap_s']:7.3f} {r['gap_mean_s']:10.3f} {r['sleep_overhead_per_task_s']:18.4f}"
        )


def main() -> int:
    args = _parse_args()
    cluster, client, startup, compile_s, per_second = _start(args)

    client.get_task_stream()  # installs the scheduler's task-stream plugin, which records from now on
    rows = []
    for target, m in SIZES:
        rows.append(_measure_size(client, cluster, args.workers, target, m, per_second))
        print(f"  {target:g} s tasks done ({load()})", flush=True)

    client.close()
    cluster.close()
    _print_table(rows)
    print(load())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "workers": args.workers,
                "startup_s": startup,
                "compile_s": list(compile_s.values()),
                "wall_per_simulated_s": per_second,
                "rows": rows,
            },
            indent=1,
        )
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

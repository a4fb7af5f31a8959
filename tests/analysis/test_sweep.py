"""`stickslip sweep`: the table does not depend on the workers, a re-run resumes, a killed
worker's task is retried, a failing point is recorded, bad input is refused before any task.

Every run is tiny (abbm, 20 simulated seconds a point); the workers of one local cluster are
shared by the tests of this module so the numba kernels compile once per worker process.
"""

import functools
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip(
    "distributed",
    reason="the sweep tests need the distributed extra (pip install '.[distributed]')",
)
pd = pytest.importorskip("pandas", reason="the sweep tests need pandas (the distributed extra)")
pytest.importorskip("pyarrow", reason="the sweep tests need pyarrow (the distributed extra)")
import cloudpickle  # noqa: E402  (installed with distributed)

from stickslip.cli import main  # noqa: E402
from stickslip.errors import SceneError  # noqa: E402
from stickslip.scene import load_scene  # noqa: E402
from stickslip.monte_carlo.simulation import simulate_drive  # noqa: E402
from stickslip.sweeps import plan_sweep, read_table, run_point, run_sweep, split_sets  # noqa: E402

# the task wrappers below run on the workers, which cannot import this test module
cloudpickle.register_pickle_by_value(sys.modules[__name__])

MC_GRID = ["V=0.01,0.1", "k=0.36,0.9", "duration=20"]
FP_GRID = ["V=0.01,0.03,0.1"]
#: Columns that measure the run (times, which process), not its numbers.
TIMING = ["wall_time", "solver_wall_time", "worker"]


def numbers(table):
    return table.drop(columns=TIMING)


#: Deaths of a worker running a task that the fixture's scheduler tolerates (dask's default is
#: 3): one, so a task killed once is retried and one killed every time gives up at the second.
ALLOWED_FAILURES = 1


@pytest.fixture(scope="module")
def cluster():
    """A 2-process local cluster for the module; its address is passed as --scheduler."""
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    with c:
        yield c


@pytest.fixture(scope="module")
def sequential_mc(tmp_path_factory):
    out = tmp_path_factory.mktemp("seq") / "mc"
    outcome = run_sweep("abbm", MC_GRID, scheduler="sequential", out=out, progress=False)
    assert outcome.computed == 4 and outcome.failed == 0
    return outcome


def _counting_task(payload, log):
    """run_point, with one line per start appended to ``log`` (O_APPEND: safe across processes)."""
    with open(log, "a") as fh:
        fh.write(f"{payload['index']}\n")
    return run_point(payload)


def _starts(log):
    return [int(x) for x in Path(log).read_text().split()] if Path(log).exists() else []


def test_a_local_cluster_gives_the_sequential_table(cluster, sequential_mc, tmp_path):
    seq = sequential_mc.table
    assert list(seq["status"]) == ["ok"] * 4
    assert list(zip(seq["V"], seq["k"])) == [(0.01, 0.36), (0.01, 0.9), (0.1, 0.36), (0.1, 0.9)]
    two = run_sweep(
        "abbm", MC_GRID, scheduler=cluster.scheduler_address, out=tmp_path / "two", progress=False
    )
    one = run_sweep("abbm", MC_GRID, workers=1, out=tmp_path / "one", progress=False)
    assert two.computed == one.computed == 4
    pd.testing.assert_frame_equal(numbers(two.table), numbers(seq))
    pd.testing.assert_frame_equal(numbers(one.table), numbers(seq))
    assert two.table["worker"].nunique() >= 1  # which process ran a point is recorded
    # the files agree with the returned table, and each point keeps the run's full summary
    pd.testing.assert_frame_equal(read_table(tmp_path / "two"), two.table)
    csv = pd.read_csv(tmp_path / "two" / "table.csv")
    assert np.array_equal(csv["stuck_fraction"], two.table["stuck_fraction"])
    summary = json.loads((tmp_path / "two" / "points" / "3" / "summary.json").read_text())
    assert summary["point"]["parameters"] == {"V": 0.1, "k": 0.9}
    assert summary["point"]["seed"]["spawn_key"] == [3]
    assert {"velocity_pdf", "slips", "counters"} <= set(summary["runs"][0])
    assert (tmp_path / "two" / "sweep.png").stat().st_size > 1000


def test_a_point_is_the_run_of_its_drive_with_the_spawn_key_of_its_index(sequential_mc):
    # drive i of `stickslip run --set V=...` and point i of a V-only sweep share their seed
    plan = plan_sweep("abbm", MC_GRID)
    for i in (0, 3):
        scene = plan.points[i]["scene"]
        direct = simulate_drive(scene, scene.drives[0], i, threads=1)
        row = sequential_mc.table.iloc[i]
        assert row["stuck_fraction"] == direct.stuck_fraction
        assert row["mean_velocity"] == direct.mean_velocity
        assert row["slip_count"] == direct.slips["count"]


def test_a_second_run_resumes_without_recomputing(cluster, tmp_path):
    out, log = tmp_path / "res", tmp_path / "starts.log"
    task = functools.partial(_counting_task, log=str(log))
    first = run_sweep(
        "abbm", MC_GRID, scheduler=cluster.scheduler_address, out=out, progress=False, task=task
    )
    assert sorted(_starts(log)) == [0, 1, 2, 3]
    again = run_sweep(
        "abbm", MC_GRID, scheduler=cluster.scheduler_address, out=out, progress=False, task=task
    )
    assert (again.computed, again.skipped) == (0, 4)
    assert sorted(_starts(log)) == [0, 1, 2, 3]  # no point started again
    pd.testing.assert_frame_equal(again.table, first.table)
    # a point lost (as if interrupted before it was written) is the only one run again
    (out / "points" / "2" / "summary.json").unlink()
    third = run_sweep(
        "abbm", MC_GRID, scheduler=cluster.scheduler_address, out=out, progress=False, task=task
    )
    assert (third.computed, third.skipped) == (1, 3)
    assert sorted(_starts(log)) == [0, 1, 2, 2, 3]
    pd.testing.assert_frame_equal(numbers(third.table), numbers(first.table))
    # another sweep into the same folder is refused and leaves its files as they were
    before = (out / "table.csv").read_text()
    with pytest.raises(SceneError, match="holds another sweep"):
        run_sweep(
            "abbm",
            ["V=0.01,0.2", "k=0.36,0.9", "duration=20"],
            scheduler="sequential",
            out=out,
            progress=False,
        )
    assert (out / "table.csv").read_text() == before


def _interrupted_task(payload, log):
    """As a Ctrl-C (or SIGTERM, which the CLI turns into one) during point 2."""
    if payload["index"] == 2:
        raise KeyboardInterrupt
    return _counting_task(payload, log)


def test_an_interrupted_sweep_keeps_its_finished_points(sequential_mc, tmp_path):
    out, log = tmp_path / "int", tmp_path / "starts.log"
    cut = run_sweep(
        "abbm",
        MC_GRID,
        scheduler="sequential",
        out=out,
        progress=False,
        task=functools.partial(_interrupted_task, log=str(log)),
    )
    assert cut.interrupted and cut.computed == 2
    assert list(cut.table["status"]) == ["ok", "ok", "pending", "pending"]
    assert sorted(p.name for p in (out / "points").iterdir()) == ["0", "1"]
    assert not [p for p in out.rglob(".*")]  # no temporary file left
    resumed = run_sweep(
        "abbm",
        MC_GRID,
        scheduler="sequential",
        out=out,
        progress=False,
        task=functools.partial(_counting_task, log=str(log)),
    )
    assert (resumed.computed, resumed.skipped) == (2, 2) and _starts(log) == [0, 1, 2, 3]
    pd.testing.assert_frame_equal(numbers(resumed.table), numbers(sequential_mc.table))


def _killing_task(payload, marker_dir):
    """Kill the worker process the first time point 1 starts; run it normally afterwards."""
    marker = Path(marker_dir) / f"killed-{payload['index']}"
    if payload["index"] == 1:
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass
        else:
            os.close(fd)
            os.kill(os.getpid(), signal.SIGKILL)
    return run_point(payload)


def test_a_killed_workers_task_is_retried(cluster, tmp_path):
    task = functools.partial(_killing_task, marker_dir=str(tmp_path))
    seq = run_sweep(
        "abbm",
        FP_GRID,
        solver="fp",
        scheduler="sequential",
        out=tmp_path / "seq",
        progress=False,
        figures=False,
    )
    got = run_sweep(
        "abbm",
        FP_GRID,
        solver="fp",
        scheduler=cluster.scheduler_address,
        out=tmp_path / "par",
        progress=False,
        task=task,
        figures=False,
    )
    assert (tmp_path / "killed-1").exists()  # the worker did die once, running point 1
    assert list(got.table["status"]) == ["ok"] * 3 and got.failed == 0
    pd.testing.assert_frame_equal(numbers(got.table), numbers(seq.table))


def _always_killing_task(payload, log):
    """Point 0 kills its worker at every attempt; the others run normally."""
    with open(log, "a") as fh:
        fh.write(f"{payload['index']}\n")
    if payload["index"] == 0:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_point(payload)


def test_a_point_that_kills_every_worker_is_recorded_as_failed(cluster, tmp_path):
    log = tmp_path / "starts.log"
    got = run_sweep(
        "abbm",
        FP_GRID,
        solver="fp",
        scheduler=cluster.scheduler_address,
        out=tmp_path / "out",
        progress=False,
        figures=False,
        task=functools.partial(_always_killing_task, log=str(log)),
    )
    assert list(got.table["status"]) == ["error", "ok", "ok"]
    assert got.table["error"][0].startswith("KilledWorker")
    assert _starts(log).count(0) == ALLOWED_FAILURES + 1  # the first try and each retry


def _failing_task(payload):
    """Point 0 fails inside run_point (an invalid scene), point 1 before it (in the wrapper)."""
    if payload["index"] == 0:
        payload = dict(
            payload,
            scene={**payload["scene"], "parameters": {**payload["scene"]["parameters"], "k": -1.0}},
        )
    if payload["index"] == 1:
        raise RuntimeError("injected failure of point 1")
    return run_point(payload)


def test_a_failing_point_is_recorded_and_the_sweep_goes_on(cluster, tmp_path):
    out = tmp_path / "fail"
    got = run_sweep(
        "abbm",
        FP_GRID,
        solver="fp",
        scheduler=cluster.scheduler_address,
        out=out,
        progress=False,
        task=_failing_task,
    )
    t = got.table
    assert list(t["status"]) == ["error", "error", "ok"] and got.failed == 2
    assert t["error"][0].startswith("SceneError: k = -1.0: must be a finite float > 0")
    assert t["error"][1] == "RuntimeError: injected failure of point 1"
    assert np.isnan(t["stuck_fraction"][0]) and not np.isnan(t["stuck_fraction"][2])
    record = json.loads((out / "points" / "1" / "summary.json").read_text())
    assert "injected failure" in record["point"]["traceback"] and record["runs"] == []
    # failed points are not finished: the next run computes them, and only them
    again = run_sweep(
        "abbm", FP_GRID, solver="fp", scheduler=cluster.scheduler_address, out=out, progress=False
    )
    assert (again.computed, again.skipped, again.failed) == (2, 1, 0)
    assert list(again.table["status"]) == ["ok"] * 3


def test_the_command_line_sweep(cluster, tmp_path, capsys):
    out = tmp_path / "cli"
    code = main(
        [
            "sweep",
            "abbm",
            "--set",
            "V=log:0.01:0.1:3",
            "--solver",
            "fp",
            "--scheduler",
            cluster.scheduler_address,
            "--out",
            str(out),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "3 points: 3 run now, 0 finished before, 0 failed now" in captured.out
    table = read_table(out)
    assert np.allclose(table["V"], [0.01, 10**-1.5, 0.1], rtol=1e-14, atol=0)  # round-off
    for i in range(3):
        assert (
            json.loads((out / "points" / str(i) / "summary.json").read_text())["point"]["status"]
            == "ok"
        )
    assert {p.name for p in out.iterdir()} == {
        "points",
        "sweep.json",
        "table.csv",
        "table.parquet",
        "sweep.png",
    }


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "never"
    code = main(
        [
            "sweep",
            "abbm",
            "--set",
            "V=0.01,0.1",
            "--scheduler",
            f"tcp://127.0.0.1:{_free_port()}",
            "--timeout",
            "1",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "--scheduler 'tcp://127.0.0.1:" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "sets, message",
    [
        (["V=0.01,0.1", "k=-1,0.5"], "k = -1.0: must be a finite float > 0"),
        (["V=log:1e-4:1e-1:x"], "V = 'log:1e-4:1e-1:x': a range must be log:START:STOP:N"),
        (["V=log:0:1e-1:3"], "a log range needs START > 0"),
        (["V=0.01,0.01"], "swept values must not repeat"),
        (["V=0.01,0.1", "bogus=1,2"], "unknown key 'bogus'"),
        (
            ["V=0.01,0.1", "duration=0.01", "effects=friction,brownian,stick,sensor"],
            "sensor.window",
        ),
    ],
)
def test_bad_input_is_refused_before_any_task(tmp_path, capsys, sets, message):
    out = tmp_path / "bad"
    args = ["sweep", "abbm", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bad_workers_and_a_foreign_out_folder(tmp_path, capsys):
    assert main(["sweep", "abbm", "--workers", "0", "--out", str(tmp_path / "w")]) == 2
    assert "--workers = 0: must be an integer >= 1" in capsys.readouterr().err
    assert (
        main(
            [
                "sweep",
                "abbm",
                "--workers",
                "2",
                "--scheduler",
                "tcp://127.0.0.1:1",
                "--out",
                str(tmp_path / "w"),
            ]
        )
        == 2
    )
    assert "--workers applies to the local cluster only" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    assert main(["sweep", "abbm", "--scheduler", "sequential", "--out", str(user)]) == 2
    assert "no sweep.json" in capsys.readouterr().err
    assert [p.name for p in user.iterdir()] == ["notes.txt"]


def test_the_grid_is_the_cartesian_product_of_the_lists():
    fixed, swept = split_sets(
        ["V=log:1e-4:1e-1:4", "k=lin:0.2:0.6:3", "duration=10", "effects=friction,brownian,stick"]
    )
    assert fixed == {"duration": 10, "effects": "friction,brownian,stick"}
    assert np.allclose(swept["V"], 10.0 ** np.arange(-4, -0.5), rtol=1e-13, atol=0)  # round-off
    assert np.allclose(swept["k"], [0.2, 0.4, 0.6], rtol=1e-13, atol=0)  # round-off
    plan = plan_sweep("abbm", ["V=0.01,0.1", "k=0.36,0.9,1.2", "duration=10"])
    assert [tuple(p["parameters"].values()) for p in plan.points] == [
        (V, k) for V in (0.01, 0.1) for k in (0.36, 0.9, 1.2)
    ]  # the last key varies fastest
    for p in plan.points:  # what a worker rebuilds is the point's scene
        assert load_scene(plan.payload(p["index"])["scene"]) == p["scene"]
        assert p["scene"].drives == (p["parameters"]["V"],) and p["scene"].run["duration"] == 10
    # a scene with a list of V sweeps it
    plan = plan_sweep(
        {
            **load_scene("abbm").to_dict(),
            "parameters": {**load_scene("abbm").to_dict()["parameters"], "V": [0.01, 0.02]},
        }
    )
    assert plan.keys == ("V",) and [p["parameters"]["V"] for p in plan.points] == [0.01, 0.02]


def test_the_package_does_not_import_dask():
    code = (
        "import sys, stickslip, stickslip.cli, stickslip.sweeps; "
        "stickslip.cli.build_parser(); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed', 'pandas')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

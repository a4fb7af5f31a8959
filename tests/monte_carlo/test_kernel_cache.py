"""The on-disk kernel cache (:mod:`stickslip.monte_carlo.kernel_cache`): a second process loads what the first
compiled, a version change or a corrupted entry compiles again, two processes filling the cache
at once both succeed, and the numbers are the same with and without the cache.

Each process is a fresh interpreter (a subprocess) with ``STICKSLIP_CACHE_DIR`` pointing at a
temporary folder; what it did is read from the cache's own counts, not from timings.
"""

import json
import os
import subprocess
import sys

import pytest

from stickslip.monte_carlo import kernel_cache as cache
from stickslip.cli import main
from stickslip.monte_carlo.kernels import make_kernel
from stickslip.scene import load_scene
from stickslip.monte_carlo.simulation import Problem

# a small kernel (inertial, no random friction, one observer) to keep each compilation short
SCENE = ["deterministic", "duration=20", "trajectories=2", "observe=slips"]

CHILD = r"""
import json, sys
import numpy as np
import stickslip, numba
from stickslip import load_scene, simulate
from stickslip.monte_carlo import kernel_cache as cache
args = json.loads(sys.argv[1])
if args.get("stickslip_version"):
    stickslip.__version__ = args["stickslip_version"]
if args.get("numba_version"):
    numba.__version__ = args["numba_version"]
def numbers(scene):
    run = simulate(load_scene(scene[0], scene[1:]), threads=1).runs[0]
    return [run.simulated_time, run.stuck_fraction, run.mean_velocity,
            {k: v for k, v in run.counters.items() if k != "cpu_time"}]
run = simulate(load_scene(args["scene"][0], args["scene"][1:]), threads=1).runs[0]
out = {
    "numbers": [run.simulated_time, run.stuck_fraction, run.mean_velocity,
                {k: v for k, v in run.counters.items() if k != "cpu_time"}],
    "slips": np.asarray(run.slips["records"]).tolist(),
}
if args.get("then"):  # another scene structure after the first kernel
    out["then"] = numbers(args["then"])
out["stats"] = cache.stats()
print(json.dumps(out))
"""


def _child(folder, env=None, wait=True, **args):
    extra = env or {}
    env = dict(os.environ, STICKSLIP_CACHE_DIR=str(folder))
    env.pop("STICKSLIP_NO_CACHE", None)
    env.update(extra)
    cmd = [sys.executable, "-c", CHILD, json.dumps(dict(args, scene=SCENE))]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    return proc if not wait else _result(proc)


def _result(proc):
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1]), err


def _entries(folder):
    return sorted(folder.glob("kernel-*.nbk"))


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A cache folder filled by one process, and what that process computed."""
    folder = tmp_path_factory.mktemp("kernels")
    first, _ = _child(folder)
    return folder, first


def test_first_process_compiles_and_saves(filled):
    folder, first = filled
    assert first["stats"]["misses"] == 1 and first["stats"]["saved"] == 1
    assert first["stats"]["hits"] == 0
    assert len(_entries(folder)) == 1


def test_second_process_loads_instead_of_compiling(filled):
    folder, first = filled
    second, _ = _child(folder)
    assert second["stats"]["hits"] == 1
    assert second["stats"]["misses"] == 0 and second["stats"]["saved"] == 0
    assert second["numbers"] == first["numbers"] and second["slips"] == first["slips"]
    assert len(_entries(folder)) == 1  # no new entry (numba's own cache adds one per process)


def test_numbers_are_the_same_without_the_cache(filled, tmp_path):
    folder, first = filled
    off, _ = _child(tmp_path / "unused", env={"STICKSLIP_NO_CACHE": "1"})
    assert off["stats"] == dict.fromkeys(off["stats"], 0)
    assert not (tmp_path / "unused").exists()
    assert off["numbers"] == first["numbers"] and off["slips"] == first["slips"]


@pytest.mark.parametrize("which", ["stickslip_version", "numba_version"])
def test_a_version_change_compiles_again(filled, which):
    folder, first = filled
    before = set(_entries(folder))
    other, _ = _child(folder, **{which: "0.0.0+test"})
    assert other["stats"]["hits"] == 0 and other["stats"]["misses"] == 1
    assert other["stats"]["saved"] == 1
    assert other["numbers"] == first["numbers"]
    new = set(_entries(folder)) - before
    assert len(new) == 1
    # the entry of the other version is listed as such and never loaded by this one
    listed = {e["path"]: e for e in cache.entries(folder)}
    assert not listed[new.pop()]["current"]


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage"])
def test_a_corrupted_entry_compiles_again_and_is_replaced(tmp_path, damage):
    folder = tmp_path / "kernels"
    first, _ = _child(folder)
    (entry,) = _entries(folder)
    data = bytearray(entry.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "flip":  # one byte of the compiled code: caught by the checksum
        data[-1000] ^= 0xFF
    else:
        data = bytearray(b"not a cache entry at all")
    entry.write_bytes(bytes(data))
    again, _ = _child(folder)
    assert again["stats"]["corrupt"] == 1 and again["stats"]["hits"] == 0
    assert again["stats"]["saved"] == 1
    assert again["numbers"] == first["numbers"] and again["slips"] == first["slips"]
    third, _ = _child(folder)
    assert third["stats"]["hits"] == 1 and third["stats"]["corrupt"] == 0


def test_two_processes_filling_at_once_both_succeed(tmp_path):
    folder = tmp_path / "kernels"
    procs = [_child(folder, wait=False) for _ in range(2)]
    (a, _), (b, _) = [_result(p) for p in procs]
    assert a["numbers"] == b["numbers"] and a["slips"] == b["slips"]
    assert len(_entries(folder)) == 1
    assert not list(folder.glob(".*.tmp"))  # no temporary file left behind
    c, _ = _child(folder)
    assert c["stats"]["hits"] == 1 and c["numbers"] == a["numbers"]


def test_an_unwritable_cache_warns_once_and_the_run_goes_on(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    res, err = _child(blocker / "kernels")
    assert res["stats"]["save_errors"] == 1 and res["stats"]["saved"] == 0
    assert err.count("CacheWarning") == 1 and "STICKSLIP_CACHE_DIR" in err
    assert blocker.read_text() == "not a folder"


def test_a_process_that_loaded_a_kernel_still_compiles_others(filled, tmp_path):
    """Loading skips numba's full target refresh; a compilation after it in the same process
    must still work and give the numbers a process without the cache gives."""
    folder, first = filled
    then = ["abbm", "duration=5", "trajectories=1", "observe=velocity_pdf"]
    both, _ = _child(folder, then=then)
    assert both["stats"]["hits"] == 1 and both["stats"]["misses"] == 1
    assert both["numbers"] == first["numbers"]
    off, _ = _child(tmp_path / "unused", env={"STICKSLIP_NO_CACHE": "1"}, then=then)
    assert both["then"] == off["then"]


def _problem(*sets):
    scene = load_scene("couette-2006", ["V=0.01", *sets])
    problem = Problem.from_scene(scene, 0.01)
    return scene, problem.observers()


def _closure_over(value):
    import numba as nb

    @nb.njit
    def inner(x):
        return x * value

    @nb.njit
    def outer(x):
        return inner(x) + 1.0

    return outer


def test_fingerprint_covers_what_the_closures_bake_in():
    """A value baked into a closure reached through another (a constant of the compiled code
    that no scene structure names) changes the fingerprint; the same value does not, and the
    scene's kernel gets the same fingerprint however often it is built."""
    assert cache.fingerprint(_closure_over(2.0)) == cache.fingerprint(_closure_over(2.0))
    assert cache.fingerprint(_closure_over(2.0)) != cache.fingerprint(_closure_over(3.0))
    scene, obs = _problem()
    again = cache.fingerprint(make_kernel(*_problem()))
    assert again is not None and cache.fingerprint(make_kernel(scene, obs)) == again


def test_cache_info_and_clear(filled, tmp_path, monkeypatch, capsys):
    folder, _ = filled
    monkeypatch.setenv("STICKSLIP_CACHE_DIR", str(folder))
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert str(folder) in out and "kernel-" in out and "current" in out
    # clear removes the cache's own files only
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("a user's file")
    (mine / "kernel-0.nbk").write_bytes(b"x")
    monkeypatch.setenv("STICKSLIP_CACHE_DIR", str(mine))
    assert main(["cache", "clear"]) == 0
    assert "removed 1 " in capsys.readouterr().out
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    monkeypatch.setenv("STICKSLIP_NO_CACHE", "1")
    assert main(["cache", "info"]) == 0
    assert "off" in capsys.readouterr().out


def test_the_command_line_says_when_it_compiles(tmp_path):
    """The first ``stickslip run`` of a structure says on stderr that it compiles and where
    the kernel is kept; the next one, which loads it, says nothing of it."""
    env = dict(os.environ, STICKSLIP_CACHE_DIR=str(tmp_path / "kernels"))
    env.pop("STICKSLIP_NO_CACHE", None)
    cmd = [
        sys.executable,
        "-m",
        "stickslip.cli",
        "run",
        SCENE[0],
        *[a for s in SCENE[1:] for a in ("--set", s)],
        "--no-figures",
    ]
    errs = []
    for i in range(2):
        proc = subprocess.run(
            [*cmd, "--out", str(tmp_path / f"out{i}")],
            capture_output=True,
            text=True,
            env=env,
            timeout=240,
        )
        assert proc.returncode == 0, proc.stderr
        errs.append(proc.stderr)
    assert "compiling the kernel" in errs[0] and str(tmp_path / "kernels") in errs[0]
    assert "compiling" not in errs[1]


FIXED_STEP_CHILD = r"""
import json, sys
import numpy as np
from stickslip import load_scene
from stickslip.monte_carlo import kernel_cache as cache
from stickslip.monte_carlo.fixed_step import make_fixed_step_kernel
from stickslip.monte_carlo.simulation import Problem, run_trajectory
scene = load_scene(sys.argv[1], sys.argv[2:])
problem = Problem.from_scene(scene, scene.drives[0])
observers = problem.observers()
kernel = make_fixed_step_kernel(scene, observers)
again = make_fixed_step_kernel(scene, problem.observers())  # the same kernel, not a second
tr = run_trajectory(problem, observers, np.random.SeedSequence(5), kernel=kernel)
print(json.dumps({"numbers": tr.state.tolist() + tr.stats.tolist(), "same": again is kernel,
                  "stats": cache.stats()}))
"""


def test_the_fixed_step_baseline_is_cached_on_disk_too(tmp_path):
    """The plain fixed-step kernel (stickslip.monte_carlo.fixed_step) goes through the same cache: the
    first process compiles and saves it, a second loads it and gives the same numbers, and
    within a process one structure is one kernel."""
    env = dict(os.environ, STICKSLIP_CACHE_DIR=str(tmp_path / "kernels"))
    env.pop("STICKSLIP_NO_CACHE", None)
    runs = []
    for _ in range(2):
        proc = subprocess.run(
            [sys.executable, "-c", FIXED_STEP_CHILD, *SCENE],
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    first, second = runs
    assert first["same"] and second["same"]
    assert first["stats"]["misses"] == 1 and first["stats"]["saved"] == 1
    assert second["stats"]["hits"] == 1 and second["stats"]["misses"] == 0
    assert second["numbers"] == first["numbers"]
    (entry,) = cache.entries(tmp_path / "kernels")
    assert entry["structure"].startswith("('fixed_step',")

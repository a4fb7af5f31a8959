"""The command line: the summary.json contract, exit status 2 with one line on bad input, and
output that is complete or absent."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from stickslip.cli import main

QUICK = ["--set", "duration=40", "--set", "trajectories=2"]


def _run_cli(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_scenes_and_show(capsys):
    code, out, _ = _run_cli(["scenes"], capsys)
    assert code == 0 and "couette-2006" in out and "abbm" in out
    code, out, _ = _run_cli(["show", "couette-2006", "--set", "V=0.001,0.1"], capsys)
    assert code == 0 and "V = [0.001, 0.1]" in out and "[sensor]" in out


def test_run_writes_the_contract(tmp_path, capsys):
    out_dir = tmp_path / "res"
    code, out, _ = _run_cli(["run", "couette-2006", "--set", "V=0.01,0.1", *QUICK,
                             "--out", str(out_dir)], capsys)
    assert code == 0, out
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["scene"]["name"] == "couette-2006"
    assert [r["V"] for r in summary["runs"]] == [0.01, 0.1]
    for r in summary["runs"]:
        for key in ("V", "simulated_time", "wall_time", "stuck_fraction", "mean_velocity",
                    "velocity_pdf", "slips"):
            assert key in r
        vp = r["velocity_pdf"]
        edges, dens = np.array(vp["edges"]), np.array(vp["density"])
        assert len(edges) == len(dens) + 1
        total = (dens * np.diff(edges)).sum() + r["stuck_fraction"] + vp["mass_below"] + vp["mass_above"]
        assert abs(total - 1) < 1e-9  # a partition of the simulated time, up to round-off
        sl = r["slips"]
        assert set(sl["duration_quantiles"]) == {"0.1", "0.25", "0.5", "0.75", "0.9"}
        assert set(sl["size_quantiles"]) == {"0.1", "0.25", "0.5", "0.75", "0.9"}
        for key in ("duration_pdf", "size_pdf"):
            e, d = np.array(sl[key]["edges"]), np.array(sl[key]["density"])
            if sl["count"]:
                assert abs((d * np.diff(e)).sum() - 1) < 1e-9  # all slips fall inside the edges
    rows = (out_dir / "slips.csv").read_text().splitlines()
    assert rows[0] == "V,start,duration,size,peak_velocity"
    assert len(rows) - 1 == sum(r["slips"]["count"] for r in summary["runs"])
    for fig in ("velocity_pdf.png", "size_pdf.png", "duration_pdf.png", "friction_curve.png"):
        assert (out_dir / fig).stat().st_size > 1000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


def test_rerun_replaces_output_whole(tmp_path, capsys):
    out_dir = tmp_path / "res"
    out_dir.mkdir()
    (out_dir / "stale.txt").write_text("old")
    code, _, _ = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", str(out_dir)], capsys)
    assert code == 0
    assert not (out_dir / "stale.txt").exists() and (out_dir / "summary.json").exists()


BAD_ARGS = [
    (["run", "nope"], "unknown scene 'nope'"),
    (["run", "abbm", "--set", "k=-1"], "k = -1.0: must be a finite float > 0"),
    (["run", "abbm", "--set", "bogus=1"], "unknown key 'bogus'"),
    (["run", "abbm", "--set", "V=nan"], "V = nan"),
    (["run", "abbm", "--set", "I=0.03"], "'I' belongs to the effect 'inertia'"),
    (["run", "abbm", "--set", "novalue"], "expected name=value"),
    (["run", "abbm", "--threads", "0"], "--threads"),
    (["show", "couette-2006", "--set", "sensor.rate=-5"], "sensor.rate"),
    # a grid key the scene's Fokker-Planck form would ignore
    (["fp", "couette-2006", "--set", "fp.nf=12"],
     "fp.nf = 12 is not used by the Hermite-in-f (v, u) form"),
    (["fp", "abbm", "--set", "fp.nx=40"], "fp.nx = 40 is not used by the 1-D (v) form"),
]


@pytest.mark.parametrize("args,words", BAD_ARGS, ids=[" ".join(a[0]) for a in BAD_ARGS])
def test_bad_input_exit_2_one_line(args, words, capsys, tmp_path):
    code, out, err = _run_cli(
        args + (["--out", str(tmp_path / "o")] if args[0] in ("run", "fp") else []), capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_toml_syntax_error_names_the_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('effects = ["friction", "stick"]\n\n[parameters\nk = 1\n')
    code, _, err = _run_cli(["run", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "line 3" in err and len(err.strip().splitlines()) == 1


def test_output_path_that_is_a_file(tmp_path, capsys):
    target = tmp_path / "file.txt"
    target.write_text("keep me")
    code, _, err = _run_cli(["run", "abbm", *QUICK, "--out", str(target)], capsys)
    assert code == 2 and "is a file" in err
    assert target.read_text() == "keep me"


def test_unknown_option_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "abbm", "--frobnicate"])
    assert exc.value.code == 2


def test_sigterm_leaves_no_output(tmp_path):
    """An interrupted run leaves neither the output folder nor a staging folder."""
    out_dir = tmp_path / "res"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "stickslip.cli", "run", "abbm", "--set", "duration=1e9",
         "--out", str(out_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    time.sleep(6.0)  # past start-up and compilation, inside the simulation
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode in (130, -signal.SIGTERM), err
    assert not out_dir.exists()
    assert list(tmp_path.iterdir()) == []


def test_fp_writes_the_contract(tmp_path, capsys):
    out_dir = tmp_path / "fp"
    code, out, _ = _run_cli(["fp", "abbm", "--set", "V=0.01,0.02", "--out", str(out_dir)], capsys)
    assert code == 0, out
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["scene"]["name"] == "abbm"
    for r in summary["runs"]:
        for key in ("V", "stuck_fraction", "mean_velocity", "velocity_pdf", "solver"):
            assert key in r
        assert r["solver"]["dimension"] == 1
        e, d = np.array(r["velocity_pdf"]["edges"]), np.array(r["velocity_pdf"]["density"])
        assert np.all(d >= 0) and len(e) == len(d) + 1
    assert (out_dir / "velocity_pdf.png").stat().st_size > 1000


def test_stop_flag_ends_a_run_at_the_next_kernel_call():
    # the SIGTERM handler's KeyboardInterrupt can be swallowed inside numba's compiler
    # (a ctypes callback); the flag it also sets must still stop the run
    import stickslip as ss
    from stickslip.simulate import STOP

    scene = ss.load_scene("abbm", {"duration": 1e9})
    STOP.set()
    try:
        with pytest.raises(KeyboardInterrupt):
            ss.simulate(scene, threads=1)
    finally:
        STOP.clear()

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


def test_version(capsys):
    import stickslip

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"stickslip {stickslip.__version__}"


def test_scenes_and_show(capsys):
    code, out, _ = _run_cli(["scenes"], capsys)
    assert code == 0 and "couette-2006" in out and "abbm" in out
    code, out, _ = _run_cli(["show", "couette-2006", "--set", "V=0.001,0.1"], capsys)
    assert code == 0 and "V = [0.001, 0.1]" in out and "[sensor]" in out


def test_run_writes_the_contract(tmp_path, capsys):
    out_dir = tmp_path / "res"
    code, out, _ = _run_cli(
        ["run", "couette-2006", "--set", "V=0.01,0.1", *QUICK, "--out", str(out_dir)], capsys
    )
    assert code == 0, out
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["scene"]["name"] == "couette-2006"
    assert [r["V"] for r in summary["runs"]] == [0.01, 0.1]
    for r in summary["runs"]:
        for key in (
            "V",
            "simulated_time",
            "wall_time",
            "stuck_fraction",
            "mean_velocity",
            "velocity_pdf",
            "slips",
        ):
            assert key in r
        vp = r["velocity_pdf"]
        edges, dens = np.array(vp["edges"]), np.array(vp["density"])
        assert len(edges) == len(dens) + 1
        total = (
            (dens * np.diff(edges)).sum()
            + r["stuck_fraction"]
            + vp["mass_below"]
            + vp["mass_above"]
        )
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
    for r in summary["runs"]:  # the sensor's signal, one CSV per V, header t,theta,torque
        sig = r["sensor"]["signal"]
        path = out_dir / sig["file"]
        assert path.read_text().splitlines()[0] == "t,theta,torque"
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        assert data.shape == (sig["samples"], 3) and sig["samples"] > 1000
        assert np.allclose(np.diff(data[:, 0]), 1e-3)  # 1 kHz
        pd = pytest.importorskip("pandas")
        np.testing.assert_array_equal(pd.read_csv(path)[["t", "theta", "torque"]].to_numpy(), data)
    for fig in ("velocity_pdf.png", "size_pdf.png", "duration_pdf.png", "friction_curve.png"):
        assert (out_dir / fig).stat().st_size > 1000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left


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
    (
        ["fp", "couette-2006", "--set", "fp.nf=12"],
        "fp.nf = 12 is not used by the Hermite-in-f (v, u) form",
    ),
    (["fp", "couette-2006", "--set", "fp.nx=48"], "(fp.form = xu takes fp.nx and fp.x_order)"),
    (["fp", "abbm", "--set", "fp.nx=40"], "fp.nx = 40 is not used by the 1-D (v) form"),
    # fp.nx is x cells; the 2-D (v, u) form's u cells are fp.nu
    (
        [
            "fp",
            "couette-2006",
            "--set",
            "effects=inertia,friction,brownian,stick",
            "--set",
            "fp.nx=40",
        ],
        "fp.nx = 40 sets the x cells of the (v, x, u) form; the 2-D (v, u) form "
        "has no x axis: its u cells are fp.nu",
    ),
    (["run", "abbm", "--set", "V=0.01,,0.1"], "V = '0.01,,0.1': an empty item"),
    (["run", "abbm", "--set", "V=0.01,"], "V = '0.01,': an empty item"),
    (["run", "abbm", "--set", "V=0.01", "--set", "V=0.1"], "'V' is already set by --set 'V=0.01'"),
    (
        ["run", "abbm", "--set", "duration=5", "--set", "run.duration=6"],
        "'run.duration' is already set by --set 'duration=5'",
    ),
    (
        ["fp", "abbm", "--set", "fp.method=fast"],
        "fp.method = 'fast': must be one of auto, direct, krylov (or 0, 1, 2)",
    ),
    (["fp", "abbm", "--set", "fp.method=3"], "fp.method = 3: must be one of auto, direct"),
    (
        ["run", "couette-2006", "--set", "sensor.record=1e9"],
        "sensor.record = 1000000000.0: the signal kept would be 2.5e+07 samples (25000 s at 1000 "
        "Hz, ~1150 MB of sensor_V*.csv); at most 2e+06 samples (~92 MB): sensor.record <= 2000 s",
    ),
]


@pytest.mark.parametrize("args,words", BAD_ARGS, ids=[" ".join(a[0]) for a in BAD_ARGS])
def test_bad_input_exit_2_one_line(args, words, capsys, tmp_path):
    code, out, err = _run_cli(
        args + (["--out", str(tmp_path / "o")] if args[0] in ("run", "fp") else []), capsys
    )
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], err
    assert "Traceback" not in err, err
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
    from stickslip.monte_carlo.simulation import STOP

    scene = ss.load_scene("abbm", {"duration": 1e9})
    STOP.set()
    try:
        with pytest.raises(KeyboardInterrupt):
            ss.simulate(scene, threads=1)
    finally:
        STOP.clear()


# -- the --out contract: only the command's own files, each replaced whole, nothing removed ------


def _tree(folder):
    """Every file under ``folder`` with its bytes (hidden ones included)."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def _user_files(folder):
    (folder / "mydata").mkdir(parents=True)
    (folder / "NOTES.txt").write_text("my notes\n")
    (folder / "mydata" / "keep.csv").write_text("a,b\n1,2\n")


def test_out_keeps_user_files_and_replaces_its_own(tmp_path, capsys):
    out_dir = tmp_path / "res"
    _user_files(out_dir)
    (out_dir / "summary.json").write_text("an earlier summary")
    code, _, err = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", str(out_dir)], capsys)
    assert code == 0, err
    assert (out_dir / "NOTES.txt").read_text() == "my notes\n"
    assert (out_dir / "mydata" / "keep.csv").read_text() == "a,b\n1,2\n"
    assert json.loads((out_dir / "summary.json").read_text())["scene"]["name"] == "abbm"
    assert sorted(_tree(out_dir)) == [
        "NOTES.txt",
        "mydata/keep.csv",
        "slips.csv",
        "summary.json",
    ]  # no temporary file left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]  # nothing beside it
    assert (out_dir / "summary.json").stat().st_mode & 0o077 != 0  # not mkstemp's 0600


def test_out_dot_is_the_current_folder(tmp_path, capsys, monkeypatch):
    _user_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    code, out, err = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", "."], capsys)
    assert code == 0 and "Traceback" not in err, err
    assert sorted(_tree(tmp_path)) == ["NOTES.txt", "mydata/keep.csv", "slips.csv", "summary.json"]
    assert (tmp_path / "NOTES.txt").read_text() == "my notes\n"
    assert json.loads((tmp_path / "summary.json").read_text())["runs"]


def test_out_nested_new_folders(tmp_path, capsys):
    out_dir = tmp_path / "a" / "b" / "c"
    code, _, err = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", str(out_dir)], capsys)
    assert code == 0, err
    assert sorted(_tree(tmp_path)) == ["a/b/c/slips.csv", "a/b/c/summary.json"]


def test_out_below_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "file.txt").write_text("keep me")
    code, _, err = _run_cli(
        ["run", "abbm", *QUICK, "--out", str(tmp_path / "file.txt" / "x")], capsys
    )
    assert code == 2 and "is a file, not a folder" in err and len(err.strip().splitlines()) == 1
    assert _tree(tmp_path) == {"file.txt": b"keep me"}


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def test_interrupt_while_writing_keeps_earlier_outputs(tmp_path, capsys, monkeypatch):
    """An interrupt after summary.json and slips.csv are written, in the figures: the earlier
    run's files stay byte for byte, the user's too, and no temporary file is left."""
    import stickslip.plotting

    out_dir = tmp_path / "res"
    _user_files(out_dir)
    code, _, _ = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", str(out_dir)], capsys)
    assert code == 0
    before = _tree(out_dir)
    monkeypatch.setattr(stickslip.plotting, "plot_summary", _interrupt)
    code, _, err = _run_cli(
        ["run", "abbm", *QUICK, "--set", "seed=7", "--out", str(out_dir)], capsys
    )
    assert code == 130 and "nothing written" in err, err
    assert _tree(out_dir) == before


def test_interrupt_while_writing_into_a_new_folder_leaves_nothing(tmp_path, capsys, monkeypatch):
    import stickslip.plotting

    monkeypatch.setattr(stickslip.plotting, "plot_summary", _interrupt)
    code, _, _ = _run_cli(["run", "abbm", *QUICK, "--out", str(tmp_path / "new" / "res")], capsys)
    assert code == 130
    assert list(tmp_path.iterdir()) == []  # the folders it made are gone too


def test_failed_write_leaves_nothing(tmp_path, capsys, monkeypatch):
    import stickslip.plotting

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    out_dir = tmp_path / "res"
    _user_files(out_dir)
    before = _tree(out_dir)
    monkeypatch.setattr(stickslip.plotting, "plot_summary", full_disk)
    code, _, err = _run_cli(["run", "abbm", *QUICK, "--out", str(out_dir)], capsys)
    assert code == 1 and "No space left" in err and len(err.strip().splitlines()) == 1
    assert _tree(out_dir) == before


def test_an_output_name_that_is_a_folder(tmp_path, capsys):
    out_dir = tmp_path / "res"
    (out_dir / "summary.json").mkdir(parents=True)
    code, _, err = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", str(out_dir)], capsys)
    assert code == 2 and "'summary.json' there is a folder" in err
    assert sorted(p.name for p in out_dir.iterdir()) == ["summary.json"]  # nothing renamed


def test_signal_during_the_renames_is_held_until_all_are_done(tmp_path, capsys, monkeypatch):
    """A SIGTERM arriving between two renames is delivered after the last: every output is the
    new run's (none the earlier run's), and the exit status is still 143."""
    import stickslip.cli as cli

    out_dir = tmp_path / "res"
    code, _, _ = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", str(out_dir)], capsys)
    assert code == 0
    before = _tree(out_dir)
    real_replace, calls = os.replace, []

    def replace_then_signal(src, dst):
        real_replace(src, dst)
        calls.append(dst)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(cli.os, "replace", replace_then_signal)
    code, _, err = _run_cli(
        ["run", "abbm", *QUICK, "--set", "seed=7", "--no-figures", "--out", str(out_dir)], capsys
    )
    assert code == 143 and "were complete before it" in err, err
    assert len(calls) == 2
    after = _tree(out_dir)
    assert sorted(after) == sorted(before)
    assert all(after[name] != before[name] for name in before)  # both files are the new run's
    assert json.loads(after["summary.json"])["scene"]["run"]["seed"] == 7


def _caught_signals(pid):
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("SigCgt:"):
                return int(line.split()[1], 16)
    return 0


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux /proc")
@pytest.mark.parametrize(
    "signum,status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["SIGTERM", "SIGINT"]
)
def test_signal_mid_run_exit_status_and_folder_unchanged(tmp_path, signum, status):
    """A signal in the middle of a run: exit 128 + signal, the folder as it was."""
    out_dir = tmp_path / "res"
    _user_files(out_dir)
    (out_dir / "summary.json").write_text("an earlier summary")
    before = _tree(out_dir)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stickslip.cli",
            "run",
            "abbm",
            "--set",
            "duration=1e9",
            "--out",
            str(out_dir),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    try:
        # the command's handlers are in place once SIGTERM is caught; a second more puts the
        # signal inside the compilation or the simulation
        deadline = time.monotonic() + 120
        while not _caught_signals(proc.pid) & (1 << (signal.SIGTERM - 1)):
            assert proc.poll() is None and time.monotonic() < deadline, "no handler installed"
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err = err.decode()
    assert proc.returncode == status, err
    assert (
        err.strip()
        .splitlines()[-1]
        .startswith(f"stickslip: interrupted ({signal.Signals(signum).name}); nothing written")
    ), err
    assert "Traceback" not in err, err
    assert _tree(out_dir) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


# -- the command line's messages -------------------------------------------------------------


def test_show_and_help_explain_every_fp_key(capsys):
    from stickslip.scene import FP_SPECS

    code, out, _ = _run_cli(["show", "couette-2006", "--set", "fp.method=2"], capsys)
    assert code == 0
    # every key has its line, an unset one commented out ("# modes = (not set)  # ...")
    lines = {
        ln.removeprefix("# ").split("=")[0].strip(): ln
        for ln in out.split("[fp]")[1].strip().splitlines()
    }
    assert set(lines) == set(FP_SPECS)
    for key, spec in FP_SPECS.items():
        assert f"# {spec.doc}" in lines[key], lines[key]
    assert lines["method"].startswith('method = "krylov"')  # an integer is read as its name
    with pytest.raises(SystemExit):
        main(["fp", "--help"])
    help_text = capsys.readouterr().out
    for key, spec in FP_SPECS.items():
        assert f"fp.{key}" in help_text and spec.doc in help_text


def test_fp_method_by_name(tmp_path, capsys):
    code, _, err = _run_cli(
        ["fp", "abbm", "--set", "fp.method=krylov", "--no-figures", "--out", str(tmp_path / "o")],
        capsys,
    )
    assert code == 0, err
    run = json.loads((tmp_path / "o" / "summary.json").read_text())["runs"][0]
    assert run["solver"]["method"] == "krylov"


@pytest.mark.filterwarnings("always::stickslip.errors.ResolutionWarning")
def test_a_solver_warning_is_one_line(tmp_path, capsys, monkeypatch):
    """A package warning with a line break reaches the command line's stderr as one line, with
    neither its category nor its source line; main puts the usual display back afterwards."""
    import warnings

    import stickslip.fokker_planck as fpk
    from stickslip.errors import ResolutionWarning

    real = fpk.fp_summary

    def warning_summary(*args, **kwargs):
        warnings.warn(
            "Fokker-Planck: mass near the domain boundary\n   exceeds 1e-05: "
            "v_max 2e-05; raise fp.refine",
            ResolutionWarning,
            stacklevel=2,
        )
        return real(*args, **kwargs)

    monkeypatch.setattr(fpk, "fp_summary", warning_summary)
    before = warnings.showwarning
    code, _, err = _run_cli(["fp", "abbm", "--no-figures", "--out", str(tmp_path / "o")], capsys)
    assert code == 0
    assert err.splitlines() == [
        "stickslip: warning: Fokker-Planck: mass near the domain "
        "boundary exceeds 1e-05: v_max 2e-05; raise fp.refine"
    ]
    assert warnings.showwarning is before


# -- fp --mc: the same scene and drives, or a clear error; the comparison numbers -------------

#: the 2-D (v, u) form of couette-2006 (a = 0): a Fokker-Planck solve of ~2 s
COUETTE_2D = ["--set", "effects=inertia,friction,brownian,stick"]


@pytest.fixture(scope="module")
def mc_summary(tmp_path_factory):
    """Four independent Monte-Carlo runs at V = 0.01 (one drive repeated: its own streams)."""
    out_dir = tmp_path_factory.mktemp("mc") / "mc"
    code = main(
        [
            "run",
            "couette-2006",
            *COUETTE_2D,
            "--set",
            "V=0.01,0.01,0.01,0.01",
            "--set",
            "duration=200",
            "--set",
            "trajectories=2",
            "--no-figures",
            "--out",
            str(out_dir),
        ]
    )
    assert code == 0
    return out_dir


MC_MISMATCH = [
    (
        ["--set", "V=0.01", "--set", "k=0.5"],
        "the Monte Carlo is of another scene: k = 0.36 there, 0.5 here",
    ),
    (
        ["--set", "V=0.01", "--set", "effects=inertia,friction,stick"],
        "the Monte Carlo is of another scene: effects",
    ),
    (
        ["--set", "V=0.02,0.1"],
        "the Monte Carlo has no run at the drives here (V = 0.02,0.1); its drives are V = 0.01",
    ),
    (["--set", "V=0.01", "--set", "bins_per_decade=5"], "other velocity bins: bins_per_decade"),
]


@pytest.mark.parametrize("extra,words", MC_MISMATCH, ids=["parameter", "effects", "drives", "bins"])
def test_fp_mc_of_another_scene_or_drives_is_an_error(mc_summary, tmp_path, capsys, extra, words):
    extra = extra if "effects=" in " ".join(extra) else COUETTE_2D + extra
    code, _, err = _run_cli(
        ["fp", "couette-2006", *extra, "--mc", str(mc_summary), "--out", str(tmp_path / "o")],
        capsys,
    )
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.filterwarnings("always::UserWarning")
def test_fp_mc_comparison_numbers(mc_summary, tmp_path, capsys):
    """A subset of the drives: one warning line naming the key; the matched drive carries the
    comparison in summary.json and the table."""
    out_dir = tmp_path / "o"
    code, out, err = _run_cli(
        [
            "fp",
            "couette-2006",
            *COUETTE_2D,
            "--set",
            "V=0.01,0.1",
            "--mc",
            str(mc_summary),
            "--no-figures",
            "--out",
            str(out_dir),
        ],
        capsys,
    )
    assert code == 0, err
    warns = [ln for ln in err.splitlines() if ln.startswith("stickslip: warning:")]
    assert len(warns) == 1 and "no run at V = 0.1" in warns[0] and "--set V=0.01,0.1" in warns[0]
    assert "UserWarning" not in err and "warnings.warn" not in err
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["monte_carlo"]["missing_drives"] == [0.1]
    fp01, fp1 = summary["runs"]
    assert "monte_carlo" not in fp1
    c = fp01["monte_carlo"]
    mc = json.loads((mc_summary / "summary.json").read_text())["runs"]
    sf = np.array([r["stuck_fraction"] for r in mc])
    assert c["runs"] == 4 and c["stuck_fraction"] == pytest.approx(sf.mean(), rel=1e-12)
    assert c["stuck_fraction_difference"] == pytest.approx(
        fp01["stuck_fraction"] - sf.mean(), abs=1e-12
    )
    assert c["stuck_z"] == pytest.approx(
        c["stuck_fraction_difference"] / (sf.std(ddof=1) / 2), rel=1e-9
    )
    dens = np.array([r["velocity_pdf"]["density"] for r in mc])
    w = np.diff(fp01["velocity_pdf"]["edges"])
    l1 = np.sum(np.abs(np.array(fp01["velocity_pdf"]["density"]) - dens.mean(axis=0)) * w)
    assert c["pdf_l1"] == pytest.approx(l1, rel=1e-9)
    assert c["pdf_bins"] > 0 and np.isfinite(c["pdf_max_z"]) and c["z_bound"] > 3
    row = [ln for ln in out.splitlines() if ln.split() and ln.split()[0] == "0.01"][0]
    assert f"{c['stuck_fraction_difference']:+.4f}" in row and f"{c['pdf_l1']:.4f}" in row
    assert (
        "no Monte-Carlo run at this V"
        in [ln for ln in out.splitlines() if ln.split() and ln.split()[0] == "0.1"][0]
    )


def test_fp_mc_figure(mc_summary, tmp_path, capsys):
    code, _, err = _run_cli(
        [
            "fp",
            "couette-2006",
            *COUETTE_2D,
            "--set",
            "V=0.01",
            "--mc",
            str(mc_summary),
            "--out",
            str(tmp_path / "o"),
        ],
        capsys,
    )
    assert code == 0, err
    assert (tmp_path / "o" / "velocity_pdf.png").stat().st_size > 1000


def test_a_signal_lost_in_a_callback_still_ends_the_command(tmp_path, capsys, monkeypatch):
    """SIGTERM delivered while Python runs inside a ctypes callback (as in numba's compiler):
    its KeyboardInterrupt cannot leave the callback; the command still ends with 143 before
    writing anything, and stderr holds the one interrupt line, no 'Exception ignored' report."""
    import ctypes

    import stickslip.fokker_planck as fpk

    real = fpk.fp_summary

    def signal_in_a_callback():
        os.kill(os.getpid(), signal.SIGTERM)  # the handler runs here, inside the callback

    def summary_with_a_lost_signal(*args, **kwargs):
        ctypes.CFUNCTYPE(None)(signal_in_a_callback)()
        return real(*args, **kwargs)

    monkeypatch.setattr(fpk, "fp_summary", summary_with_a_lost_signal)
    code, _, err = _run_cli(["fp", "abbm", "--no-figures", "--out", str(tmp_path / "o")], capsys)
    assert code == 143
    assert err.splitlines() == [
        "stickslip: interrupted (SIGTERM); nothing written, the output folder as it was"
    ]
    assert list(tmp_path.iterdir()) == []


def test_a_rename_failing_part_way_is_reported(tmp_path, capsys, monkeypatch):
    """If the second rename fails (e.g. permissions), exit 1 names the output already replaced
    and leaves no temporary file."""
    import stickslip.cli as cli

    real_replace, calls = os.replace, []

    def replace_once(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise PermissionError(13, "Permission denied", str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(cli.os, "replace", replace_once)
    out_dir = tmp_path / "res"
    code, _, err = _run_cli(["run", "abbm", *QUICK, "--no-figures", "--out", str(out_dir)], capsys)
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "1 outputs in" in err and "replaced before it: summary.json" in err, err
    assert sorted(_tree(out_dir)) == ["summary.json"]


@pytest.mark.parametrize("record,complete", [(5.0, False), (1e3, True)])
def test_the_signal_file_says_how_much_it_holds_and_why(tmp_path, capsys, record, complete):
    """sensor.record seconds of the first trajectory (20 s measured here) are written, or the
    whole trajectory when record covers it; summary.json and the command's output say which."""
    out_dir = tmp_path / "res"
    code, out, _ = _run_cli(
        [
            "run",
            "couette-2006",
            *QUICK,
            "--set",
            f"sensor.record={record}",
            "--no-figures",
            "--out",
            str(out_dir),
        ],
        capsys,
    )
    assert code == 0, out
    sig = json.loads((out_dir / "summary.json").read_text())["runs"][0]["sensor"]["signal"]
    data = np.loadtxt(out_dir / sig["file"], delimiter=",", skiprows=1)
    assert sig["trajectory_seconds"] == pytest.approx(20.0)  # 40 s in 2 trajectories
    kept = sig["trajectory_seconds"] if complete else record
    assert len(data) == sig["samples"] == round(kept * 1000)  # 1 kHz
    assert sig["seconds"] == pytest.approx(kept) and sig["complete"] is complete
    assert sig["start"] == data[0, 0]
    assert f"sensor.record = {record:g} s" in sig["limit"]
    assert ("whole measured part" in sig["limit"]) is complete
    assert f"{sig['file']}: {sig['limit']}" in out.splitlines()


@pytest.mark.parametrize(
    "args", [["--help"], ["show", "couette-2006"], ["scenes"]], ids=["help", "show", "scenes"]
)
def test_commands_without_a_kernel_do_not_import_numba(args):
    """numba (~0.3 s CPU of import) is loaded only by the commands that run a kernel."""
    code = (
        "import sys\nfrom stickslip.cli import main\ntry:\n    main(%r)\n"
        "except SystemExit:\n    pass\nprint(sorted(m for m in ('numba', 'matplotlib') "
        "if m in sys.modules))" % (args,)
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_fp_says_which_full_model_form_answered(tmp_path, capsys):
    """The automatic full-model form on the quick stability grid: at V = 0.01 the Hermite
    form answers; at V = 1 its density stays negative (6.9e-4 after the paired coupling,
    measured), and the output says that the (v, x, u) finite volumes answered and why."""
    out_dir = tmp_path / "o"
    code, out, err = _run_cli(
        [
            "fp",
            "couette-2006",
            "--set",
            "V=0.01,1",
            "--set",
            "fp.nv=24",
            "--set",
            "fp.nu=48",
            "--no-figures",
            "--out",
            str(out_dir),
        ],
        capsys,
    )
    assert code == 0, err
    rows = [ln.split() for ln in out.splitlines() if ln.strip()[:1].isdigit()]
    assert [r[3] for r in rows] == ["hermite", "xu"]
    note = [ln for ln in out.splitlines() if ln.startswith("V = 1:")]
    assert len(note) == 1 and "stayed negative" in note[0] and "(v, x, u)" in note[0]
    runs = json.loads((out_dir / "summary.json").read_text())["runs"]
    assert runs[0]["solver"]["form_answered"] == "hermite"
    assert runs[1]["solver"]["hermite_attempt"]["negative_mass"] > 1e-4

"""``stickslip analyse`` (a measured signal analysed as a run) and ``stickslip fit`` (the
model's parameters fitted to it): their inputs, checked before any work, and outputs."""

from __future__ import annotations

from pathlib import Path

from ..errors import SceneError
from ..scene import load_scene
from .output import check_out_dir, staged_output, write_json
from .run import compile_notice, print_table


#: The apparatus constants ``analyse`` needs, from ``--set`` or a scene file.
APPARATUS_KEYS = ("I", "k", "V")


def _measured_inputs(args, command: str, suffix: str):
    """The scene, sensor settings, output folder and signal of ``analyse`` and ``fit``, all
    checked before any work (one-line errors, exit 2)."""
    from ..analysis import read_signal
    from ..scene import SENSOR_SPECS, parse_assignments

    given = parse_assignments(list(args.set or []))
    if args.scene is None:
        missing = [key for key in APPARATUS_KEYS if key not in given]
        if missing:
            raise SceneError(
                f"{command} needs the apparatus constants {', '.join(APPARATUS_KEYS)}: "
                f"{', '.join(missing)} not given; use --set I=... --set k=... --set V=... or "
                "--scene FILE",
                missing[0],
            )
    scene = load_scene(args.scene or "couette-2006", list(args.set or []))
    if len(scene.drives) != 1:
        raise SceneError(
            f"V = {list(scene.drives)}: {command} takes the one drive of the signal", "V"
        )
    p = scene.parameters
    if "I" not in p:
        raise SceneError(f"I: {command} needs the inertia (the scene has no 'inertia' effect)", "I")
    sensor = (
        dict(scene.sensor)
        if scene.sensor is not None
        else {key: spec.default for key, spec in SENSOR_SPECS.items()}
    )
    out = Path(args.out or f"out/{Path(args.file).stem}-{suffix}")
    check_out_dir(out)
    return scene, sensor, out, read_signal(args.file)


def cmd_analyse(args) -> int:
    from ..analysis import analyse_signal
    from ..monte_carlo.observers import log_edges

    scene, sensor, out, signal_ = _measured_inputs(args, "analyse", "analysis")
    p, run = scene.parameters, scene.run
    edges = log_edges(run["v_min"], run["v_max"], run["bins_per_decade"])
    analysis = analyse_signal(
        signal_,
        p["I"],
        p["k"],
        scene.drives[0],
        window=sensor["window"],
        threshold=sensor["velocity_threshold"],
        low_threshold=sensor.get("velocity_threshold_low"),
        min_duration=sensor["min_duration"],
        edges=edges,
    )
    summary = {"scene": scene.to_dict(), "runs": [analysis]}
    from ..plotting import plot_summary

    with staged_output(out) as staged:
        args.staged = staged
        write_json(staged.path("summary.json"), summary)
        if not args.no_figures:
            plot_summary(summary, None, path_for=staged.path)
    print_table(summary["runs"])
    fit = analysis.get("force_spectrum", {}).get("lorentzian_fit")
    if fit is not None:
        print(
            f"fluctuation spectrum: a = {fit['a']['value']:.4g} +- {fit['a']['stderr']:.2g} "
            f"1/rad, D = {fit['D']['value']:.4g} +- {fit['D']['stderr']:.2g} N^2 m^2/rad "
            "(of the friction less its mean at the same velocity)"
        )
    print(f"wrote {out}/")
    return 0


def cmd_fit(args) -> int:
    from ..analysis import check_drive, fit_signal, plot_fit

    scene, sensor, out, signal_ = _measured_inputs(args, "fit", "fit")
    check_drive(signal_, scene.drives[0])
    if args.sim_ratio is not None and not 0.1 <= args.sim_ratio <= 100:
        raise SceneError(
            f"--sim-ratio = {args.sim_ratio!r}: must be in [0.1, 100] simulated s per s of signal",
            "--sim-ratio",
        )
    p = scene.parameters
    from ..monte_carlo import kernel_cache as cache

    with cache.notify_compiles(compile_notice):
        result = fit_signal(
            signal_,
            scene,
            I=p["I"],
            k=p["k"],
            V=scene.drives[0],
            sensor=sensor,
            seed=scene.run["seed"],
            sim_ratio=args.sim_ratio,
            threads=args.threads,
            progress=True,
        )
    figure = result.pop("_figure")
    result["scene"] = scene.to_dict()
    with staged_output(out) as staged:
        args.staged = staged
        write_json(staged.path("fit.json"), result)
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
    print(
        f"goodness of fit: sum of z^2 = {g['chi2_diagonal']:.3g} over "
        f"{g['statistics_used']} statistics ({g['dof']} after the fit), max |z| = "
        f"{g['max_abs_z']:.2g}; {result['simulation']['evaluations']} simulations of "
        f"{result['simulation']['seconds_per_evaluation']:.3g} s, "
        f"{result['cpu_time']:.0f} s CPU"
    )
    print(f"wrote {out}/")
    return 0


def _measured_args(parser, file_help: str, scene_gives: str, set_help: str, out_help: str) -> None:
    """The arguments of the commands that read a measured signal (analyse, fit): the file,
    --scene, --set, --out and --no-figures."""
    parser.add_argument("file", help=file_help)
    parser.add_argument(
        "--scene",
        help=f"a preset or TOML path giving {scene_gives} (default: "
        "--set I, k, V are required, the rest as in "
        "couette-2006)",
    )
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", help=set_help)
    parser.add_argument("--out", help=out_help)
    parser.add_argument("--no-figures", action="store_true", help="write no figures")


def register(sub, out_help: str) -> None:
    """Add ``analyse`` and ``fit`` to the command line's subparsers."""
    analyse = sub.add_parser(
        "analyse",
        help="a measured signal (CSV t,theta[,torque]) analysed as a run",
        description="Read a sampled plate angle (CSV with a header line: t in s, theta in rad, "
        "optional torque in N m) and write what `run` writes for one drive: P(v), "
        "the stuck fraction, slips by the sensor's detector, the friction curve "
        "and the friction's fluctuation spectrum with a Lorentzian fit.",
    )
    _measured_args(
        analyse,
        "the signal file",
        "I, k, V and the sensor's settings",
        "I (kg m^2), k (N m/rad), V (rad/s), sensor.* detector keys",
        out_help % "out/FILE-analysis",
    )
    analyse.set_defaults(func=cmd_analyse)
    fit = sub.add_parser(
        "fit",
        help="fit F0, gamma, v0, a, D to a measured signal (CSV t,theta[,torque])",
        description="Estimate the model's F0, gamma, v0, a and D from a sampled plate angle "
        "(and spring torque; without it F0 is held at the scene's value) by "
        "matching summary statistics of sensor-model simulations; writes fit.json "
        "and fit.png (data against the fitted model).",
    )
    _measured_args(
        fit,
        "the signal file (.csv, or .npy/.npz: see docs/measured_data.md)",
        "I, k, V, the sensor's settings and the model's effects",
        "I (kg m^2), k (N m/rad), V (rad/s), sensor.* detector keys, seed",
        out_help % "out/FILE-fit",
    )
    fit.add_argument("--threads", type=int, default=None, help="worker threads (default: all)")
    fit.add_argument(
        "--sim-ratio",
        type=float,
        default=None,
        help="simulated s per s of signal in each evaluation (default: 4e4 s per "
        "evaluation, between 1 and 8 times the signal)",
    )
    fit.set_defaults(func=cmd_fit)

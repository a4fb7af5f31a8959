"""Every public entry checks its arguments: one-line messages naming the argument, the value
and what is allowed, worded as the command line's, raised as the package's own errors."""

import math

import numpy as np
import pytest

import stickslip as ss
from stickslip import inputs
from stickslip.cli import main
from stickslip.errors import InputTypeError, SceneError
from stickslip.fokker_planck import discretise, evolve, fp_summary, solve_stationary
from stickslip.scene import scene_to_toml
from stickslip.monte_carlo.simulation import simulate, simulate_drive


@pytest.fixture(scope="module")
def abbm():
    return ss.load_scene("abbm")


def _one_line(exc_info, *words):
    msg = str(exc_info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg
    return msg


def test_error_types():
    assert issubclass(SceneError, ValueError)
    assert issubclass(InputTypeError, SceneError) and issubclass(InputTypeError, TypeError)


BAD_DRIVES = [0, 0.0, -0.01, -0.1, math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("V", BAD_DRIVES, ids=[repr(v) for v in BAD_DRIVES])
@pytest.mark.parametrize("scene_name", ["abbm", "couette-2006"])
def test_solve_stationary_refuses_a_bad_drive(scene_name, V):
    scene = ss.load_scene(scene_name)
    with pytest.raises(SceneError) as exc:
        solve_stationary(scene, V=V)
    assert exc.value.key == "V"
    _one_line(exc, f"V = {float(V)!r}", "must be a finite float > 0 (rad/s)")


@pytest.mark.parametrize("V", ["0", "-0.01", "nan"])
def test_the_api_and_the_command_line_say_the_same(V, abbm, capsys, tmp_path):
    code = main(["fp", "abbm", "--set", f"V={V}", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    with pytest.raises(SceneError) as exc:
        solve_stationary(abbm, V=float(V))
    assert err == f"stickslip: error: {exc.value}"


def test_an_array_is_not_one_drive(abbm):
    with pytest.raises(InputTypeError) as exc:
        solve_stationary(abbm, V=np.array([0.01, 0.02]))
    _one_line(exc, "V = array([0.01, 0.02])", "must be one drive velocity", "> 0 (rad/s)")
    with pytest.raises(InputTypeError):
        solve_stationary(abbm, V=[0.01])
    with pytest.raises(InputTypeError, match="V = '0.01': must be a finite float"):
        solve_stationary(abbm, V="0.01")
    with pytest.raises(InputTypeError):
        solve_stationary(abbm, V=True)


def test_numpy_scalars_are_one_drive(abbm):
    a = solve_stationary(abbm, V=0.01)
    for V in (np.float64(0.01), np.array(0.01), np.array([0.01, 0.02])[0]):
        b = solve_stationary(abbm, V=V)
        assert b.V == a.V and np.array_equal(b.masses, a.masses)


def test_the_other_stationary_arguments(abbm):
    with pytest.raises(SceneError) as exc:
        solve_stationary(abbm, method="fast")
    _one_line(exc, "method = 'fast'", "auto, direct, krylov")
    with pytest.raises(SceneError) as exc:
        solve_stationary(abbm, check="never")
    _one_line(exc, "check = 'never'", "auto, warn, off")
    with pytest.raises(InputTypeError) as exc:
        solve_stationary(abbm, grid="fine")
    _one_line(exc, "grid = 'fine'", "dict")
    with pytest.raises(SceneError, match="V = nan"):
        discretise(abbm, V=math.nan)
    with pytest.raises(InputTypeError, match="keep = 1: must be True or False"):
        fp_summary(abbm, keep=1)


def test_a_scene_argument_may_be_a_preset_name_or_a_path(abbm, tmp_path):
    # a name or a path is loaded (what `simulate("couette-2006")` means); anything else is
    # refused naming what is allowed
    assert inputs.check_scene("abbm") == abbm
    a = solve_stationary(abbm, V=0.02)
    b = solve_stationary("abbm", V=0.02)
    assert np.array_equal(a.masses, b.masses)
    path = tmp_path / "short.toml"
    path.write_text(scene_to_toml(ss.load_scene("abbm", {"duration": 20, "trajectories": 2})))
    by_path, by_scene = (
        simulate(path, threads=1).runs[0],
        simulate(ss.load_scene(path), threads=1).runs[0],
    )
    assert by_path.stuck_fraction == by_scene.stuck_fraction
    assert by_path.mean_velocity == by_scene.mean_velocity
    assert np.array_equal(by_path.velocity_pdf["density"], by_scene.velocity_pdf["density"])
    for entry in (simulate, solve_stationary, fp_summary):
        with pytest.raises(InputTypeError) as exc:
            entry(42)
        _one_line(exc, "scene = 42", "must be a Scene", "couette-2006", ".toml path")
    with pytest.raises(SceneError, match="unknown scene 'couette-2007'"):
        simulate("couette-2007")


def test_simulate_arguments(abbm):
    with pytest.raises(SceneError) as exc:
        simulate(abbm, threads=0)
    _one_line(exc, "threads = 0", "an integer >= 1")
    with pytest.raises(InputTypeError, match="threads = 1.5"):
        simulate(abbm, threads=1.5)
    with pytest.raises(SceneError, match="V = -0.1: must be a finite float > 0"):
        simulate_drive(abbm, -0.1)
    with pytest.raises(SceneError, match="index = -1"):
        simulate_drive(abbm, 0.01, index=-1)


def test_evolve_names_its_methods(abbm):
    with pytest.raises(SceneError) as exc:
        evolve(abbm, 1.0, method="RK99")
    msg = _one_line(exc, "method = 'RK99'")
    for name in inputs.EVOLVE_METHODS:
        assert name in msg
    assert "implicit-euler" in inputs.EVOLVE_METHODS and "<class" not in msg
    with pytest.raises(SceneError, match="dt = None: method 'implicit-euler'"):
        evolve(abbm, 1.0, method="implicit-euler")
    for t_range in (0.0, -1.0, math.nan, (2.0, 1.0)):
        with pytest.raises(SceneError, match="t_range"):
            evolve(abbm, t_range)
    with pytest.raises(SceneError, match="V = 0.0"):
        evolve(abbm, 1.0, V=0.0)
    with pytest.raises(SceneError, match="rtol = -1"):
        evolve(abbm, 1.0, rtol=-1)


def test_evolve_with_a_discretisation_at_another_drive(abbm):
    disc = discretise(abbm, V=0.02)
    with pytest.raises(SceneError, match="is at V = 0.02"):
        evolve(abbm, 1.0, V=0.01, disc=disc, method="implicit-euler", dt=0.1)


# -- scene values: comma lists, repeated keys, fp.method by name ------------------------------


def test_an_empty_item_in_a_comma_list():
    for text in ("0.01,,0.1", "0.01,", ",0.01"):
        with pytest.raises(SceneError, match="an empty item in the comma list"):
            ss.load_scene("abbm", {"V": text})
    assert ss.load_scene("abbm", {"V": "0.01, 0.1"}).drives == (0.01, 0.1)


def test_a_repeated_override_is_an_error():
    from stickslip.scene import parse_assignments

    with pytest.raises(SceneError, match="'V' is already set by --set 'V=0.01'"):
        parse_assignments(["V=0.01", "V=0.1"])
    with pytest.raises(SceneError, match="'parameters.k' is already set"):
        parse_assignments(["k=1", "parameters.k=2"])
    assert parse_assignments(["V=0.01", "k=1"]) == {"V": "0.01", "k": "1"}


@pytest.mark.parametrize(
    "given,name",
    [
        ("auto", "auto"),
        ("direct", "direct"),
        ("krylov", "krylov"),
        (0, "auto"),
        (1, "direct"),
        (2, "krylov"),
        ("2", "krylov"),
    ],
)
def test_fp_method_names_and_their_integers(given, name):
    scene = ss.load_scene("abbm", {"fp.method": given})
    assert scene.fp["method"] == name
    assert ss.load_scene("abbm").replace(**{"fp.method": name}).fp["method"] == name
    assert inputs.fp_method(scene, None) == name
    # the TOML written by `stickslip show` reads back as the same scene
    import tomllib

    text = scene_to_toml(scene, comments=True)
    assert ss.load_scene(tomllib.loads(text)) == scene


@pytest.mark.parametrize("bad", ["fast", 3, -1, True, 1.5])
def test_fp_method_refused(bad):
    with pytest.raises(SceneError) as exc:
        ss.load_scene("abbm", {"fp.method": bad})
    _one_line(exc, "fp.method = ", "must be one of auto, direct, krylov (or 0, 1, 2)")


def test_monte_carlo_reference_arguments():
    from stickslip.fokker_planck import monte_carlo_reference

    good = dict(V=0.01, runs=2, duration=10.0)
    for bad, words in [
        ({"V": 0.0}, "V = 0.0: must be a finite float > 0 (rad/s)"),
        ({"runs": 0}, "runs = 0: must be an integer >= 1"),
        ({"duration": math.nan}, "duration = nan: must be a finite float > 0 (s)"),
        ({"dt_divisor": 0.5}, "dt_divisor = 0.5: must be a finite float >= 1"),
        ({"trajectories": 0}, "trajectories = 0"),
        ({"threads": 0}, "threads = 0"),
    ]:
        with pytest.raises(SceneError) as exc:
            monte_carlo_reference("abbm", **{**good, **bad})
        _one_line(exc, words)
    with pytest.raises(InputTypeError, match="scene = 3"):
        monte_carlo_reference(3, **good)


def test_evolve_start_by_name(abbm):
    with pytest.raises(SceneError) as exc:
        evolve(abbm, 1.0, initial="moving")
    _one_line(exc, "initial = 'moving'", "stuck, uniform")

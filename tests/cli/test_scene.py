"""Scenes: presets, overrides, and every kind of bad input gets a one-line SceneError."""

import math

import pytest

from stickslip import SceneError, load_scene, preset_names
from stickslip.scene import EFFECT_PARAMETERS, scene_to_toml

PRESETS = {"couette-2006", "couette-2006-k0.12", "couette-2006-k0.9", "abbm", "deterministic"}


def test_presets_listed_and_load():
    assert PRESETS <= set(preset_names())
    for name in preset_names():
        scene = load_scene(name)
        assert scene.name == name
        assert scene.drives and all(V > 0 for V in scene.drives)


def test_couette_has_all_effects_and_paper_parameters():
    s = load_scene("couette-2006")
    assert set(s.effects) >= {"inertia", "friction", "brownian", "confinement", "stick"}
    p = s.parameters
    assert (p["I"], p["k"], p["F0"], p["gamma"], p["v0"], p["D"], p["a"]) == (
        1.5 * 0.02,
        0.36,
        0.55,
        0.20,
        0.03,
        0.01,
        15.0,
    )
    assert s.drives == (0.01,)
    assert load_scene("couette-2006-k0.12").parameters["k"] == 0.12
    assert load_scene("couette-2006-k0.9").parameters["k"] == 0.9


def test_abbm_and_deterministic_effects():
    abbm = load_scene("abbm")
    assert abbm.is_abbm and not abbm.inertial and abbm.linear_friction
    det = load_scene("deterministic")
    assert not det.has("brownian") and det.inertial


def test_overrides_sweep_and_types():
    s = load_scene("couette-2006", ["V=0.001,0.01,0.1", "seed=7", "sensor.rate=500"])
    assert s.drives == (0.001, 0.01, 0.1)
    assert s.run["seed"] == 7
    assert s.sensor["rate"] == 500.0
    # integers are accepted for floats
    assert load_scene("abbm", {"k": 1}).parameters["k"] == 1.0


def test_removing_an_effect_drops_its_values():
    s = load_scene("couette-2006", {"effects": "inertia,friction,stick"})
    assert "D" not in s.parameters and "a" not in s.parameters and s.sensor is None


def test_show_roundtrip(tmp_path):
    s = load_scene("couette-2006", ["V=0.001,0.1"])
    path = tmp_path / "scene.toml"
    path.write_text(scene_to_toml(s))
    t = load_scene(str(path))
    assert t.parameters == s.parameters and t.drives == s.drives and t.effects == s.effects
    assert dict(t.run) == dict(s.run) and dict(t.sensor) == dict(s.sensor)


def test_replace_returns_new_scene():
    s = load_scene("abbm")
    t = s.replace(V="0.02")
    assert t.drives == (0.02,) and s.drives == (0.01,)


BAD = [
    # (overrides, words the message must contain)
    ({"bogus": "1"}, ["bogus"]),
    ({"k": "-1"}, ["k", "> 0"]),
    ({"k": "0"}, ["k", "> 0"]),
    ({"V": "nan"}, ["V", "finite"]),
    ({"D": "inf"}, ["D", "finite"]),
    ({"gamma": '"fast"'}, ["gamma", "float"]),
    ({"seed": "1.5"}, ["seed", "int"]),
    ({"seed": "-3"}, ["seed", ">= 0"]),
    ({"trajectories": "0"}, ["trajectories", ">= 1"]),
    ({"duration": "0"}, ["duration", "> 0"]),
    ({"a": "-1"}, ["a", ">= 0"]),
    ({"effects": "inertia,friction,stick,confinement"}, ["confinement", "brownian"]),
    ({"effects": "inertia,friction"}, ["stick", "required"]),
    ({"effects": "inertia,friction,stick,warp"}, ["warp", "allowed"]),
    ({"observe": "velocity_pdf,nothing"}, ["nothing", "allowed"]),
    ({"k": "0.1,0.2"}, ["k", "only V"]),
    ({"sensor.rate": "0"}, ["sensor.rate", "> 0"]),
    ({"sensor.window": "0"}, ["sensor.window", ">= 1"]),
    ({"sensor.nonsense": "1"}, ["sensor.nonsense"]),
    ({"sensor.window": "100000", "duration": "10"}, ["sensor.window", "shorter"]),
    ({"v_max": "1e-7"}, ["v_max", "v_min"]),
]


@pytest.mark.parametrize("overrides,words", BAD, ids=[str(b[0]) for b in BAD])
def test_bad_input_is_one_line_naming_the_key(overrides, words):
    with pytest.raises(SceneError) as err:
        load_scene("couette-2006", overrides)
    msg = str(err.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_parameter_of_an_absent_effect():
    with pytest.raises(SceneError, match="'I' belongs to the effect 'inertia'.*does not include"):
        load_scene("abbm", {"I": "0.1"})
    with pytest.raises(SceneError, match="'a' belongs to the effect 'confinement'"):
        load_scene("deterministic", {"a": "1"})


def test_overdamped_weakening_is_refused():
    with pytest.raises(SceneError, match="v0.*ill-posed"):
        load_scene("couette-2006", {"effects": "friction,brownian,confinement,stick"})


def test_missing_parameter_of_an_effect():
    with pytest.raises(SceneError, match="missing parameter 'I'"):
        load_scene(
            {
                "effects": ["inertia", "friction", "stick"],
                "parameters": {"k": 1.0, "V": 0.1, "F0": 0.5, "gamma": 0.2},
                "run": {"duration": 1.0, "seed": 0},
            }
        )


def test_unknown_scene_and_files(tmp_path):
    with pytest.raises(SceneError, match="unknown scene 'nope'"):
        load_scene("nope")
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(str(tmp_path / "missing.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text('effects = ["friction", "stick"]\n[parameters]\nk = = 1\n')
    with pytest.raises(SceneError, match="line 3"):
        load_scene(str(bad))


def test_every_effect_parameter_has_a_spec():
    from stickslip.scene import PARAMETER_SPECS

    for params in EFFECT_PARAMETERS.values():
        for p in params:
            assert p in PARAMETER_SPECS


def test_values_fills_absent_effects_with_neutral_values():
    v = load_scene("abbm").values(0.01)
    assert v["I"] == 0.0 and v["a"] == 0.0 and v["v0"] == 0.0 and math.isclose(v["V"], 0.01)

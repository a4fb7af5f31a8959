"""Tests of the typed grid of the Fokker-Planck forms (stickslip.fokker_planck.grids.GridSpec)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stickslip.errors import InputTypeError, SceneError
from stickslip.fokker_planck import discretise, solve_stationary
from stickslip.fokker_planck.discretisation import grid_spec
from stickslip.fokker_planck.grids import GridSpec
from stickslip.fokker_planck.widening import _widen
from stickslip.scene import load_scene

_A0 = ["inertia", "friction", "brownian", "stick"]


def _two_d(**over):
    return load_scene("couette-2006", {"effects": _A0, **over})


def _xu(**over):
    return load_scene("couette-2006", {"fp.form": "xu", **over})


def test_a_mapping_is_resolved_once_into_typed_fields():
    spec = grid_spec(
        _two_d(**{"fp.nv": 30, "fp.refine": 1.5}),
        {"nu": 36, "u_range": [0.1, 0.5], "order": 1, "v_max": None},
    )
    assert isinstance(spec, GridSpec) and spec.form == 2 and spec.dimension == 2
    assert (spec.nv, spec.nu, spec.nx, spec.refine, spec.order) == (30, 36, 0, 1.5, 1)
    assert spec.u_range == (0.1, 0.5) and spec.v_max is None and spec.widened == frozenset()
    assert spec.scaled(30) == 45 and spec.scaled(0) == 0
    assert grid_spec(_two_d(), spec) is spec  # a GridSpec is used as it is
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.nv = 3  # type: ignore[misc]
    # the public solve takes a mapping (its automatic full-model form edits the keys)
    with pytest.raises(InputTypeError, match="must be None or a dict of grid keys"):
        solve_stationary(_two_d(), grid=spec)


@pytest.mark.parametrize(
    "scene,grid",
    [(_two_d, {"nv": 24, "nu": 24}), (_xu, {"nv": 16, "nx": 16, "nu": 12, "q_ratio": 3.0})],
    ids=["2-D", "xu"],
)
def test_a_grid_spec_gives_the_generator_of_its_mapping(scene, grid):
    sc = scene()
    a = discretise(sc, grid=grid)
    b = discretise(sc, grid=grid_spec(sc, grid))
    assert a.shape == b.shape and (a.generator != b.generator).nnz == 0


def test_nu_is_the_u_cells_of_the_uniform_spacing_in_every_form_with_u():
    """fp.nu = n: the uniform u spacing is the (automatic) u range over n in the 2-D, Hermite
    and (v, x, u) forms, so 2n halves it; the graded cells at the release line come on top
    (more u cells than n)."""
    scenes = {
        "2-D": lambda n: _two_d(**{"fp.nu": n}),
        "hermite": lambda n: load_scene("couette-2006", {"fp.form": "hermite", "fp.nu": n}),
        "xu": lambda n: _xu(**{"fp.nu": n, "fp.nv": 16, "fp.nx": 16}),
    }
    for name, scene in scenes.items():
        d30, d60 = (discretise(scene(n)) for n in (30, 60))
        d30, d60 = (getattr(d, "base", d) for d in (d30, d60))  # the Hermite form's block
        # the same range over twice the cells; relative tolerance: round-off only
        assert d30.info["h_u"] == pytest.approx(2.0 * d60.info["h_u"], rel=1e-12), name
        assert d30.axes["u"].n > 30 and d60.axes["u"].n > 60, name


@pytest.mark.parametrize(
    "scene,grid,words",
    [
        (
            lambda: _two_d(**{"fp.nx": 40}),
            None,
            "fp.nx = 40 sets the x cells of the (v, x, u) form; the 2-D (v, u) form has no x axis: "
            "its u cells are fp.nu",
        ),
        (
            _two_d,
            {"nv": 40, "nx": 40},
            "grid nx = 40 sets the x cells of the (v, x, u) form; the 2-D (v, u) form has no x axis: "
            "its u cells are grid nu",
        ),
        (_two_d, {"coords": "hermite", "nx": 40}, "Hermite-in-f (v, u) form has no x axis"),
        (
            lambda: load_scene("abbm"),
            {"nu": 40},
            "grid nu = 40 is not used by the 1-D (v) form of this scene; its grid keys are grid nv",
        ),
        (_two_d, {"nv": 40, "nz": 4}, "grid key 'nz' is unknown; the grid keys are nv, nx, nu"),
        (_two_d, {"nv": 40.5}, "grid nv = 40.5: must be an integer >= 0"),
        (_two_d, {"u_range": (0.1,)}, "grid u_range = (0.1,): must be a pair (low, high)"),
        (_two_d, {"v_max": "big"}, "grid v_max = 'big': must be a finite float"),
    ],
    ids=[
        "fp.nx 2-D",
        "grid nx 2-D",
        "grid nx 2-D Hermite",
        "grid nu 1-D",
        "unknown key",
        "count",
        "range",
        "float",
    ],
)
def test_bad_grid_keys_are_one_line_scene_errors(scene, grid, words):
    with pytest.raises(SceneError) as err:
        discretise(scene(), grid=grid)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_widening_gives_a_new_spec_and_keeps_the_users_bounds():
    sc = _xu()
    spec = grid_spec(sc, {"nv": 16, "nx": 16, "nu": 12, "u_range": (0.3, 0.7)})
    disc = discretise(sc, grid=spec)
    bad = {"v_max": 1e-3, "x_min": 1e-3, "u_max": 1e-3, "f_max": 1e-3}
    wide = _widen(disc, spec, bad)
    assert spec.widened == frozenset() and spec.v_max is None  # the old spec is unchanged
    assert wide.widened == {"v_max", "x_range", "f_max"} and wide.u_range == (0.3, 0.7)
    assert wide.v_max == 1.5 * disc.axes["v"].edges[-1]
    assert wide.f_max == 1.3 * disc.info["f_max"]
    x = disc.axes["x"].edges
    assert wide.x_range == (x[0] - 0.3 * (x[-1] - x[0]), x[-1])
    # a widened bound stays automatic: widened again; a user's bound is never touched
    again = _widen(discretise(sc, grid=wide), wide, {"v_max": 1e-3})
    assert again.v_max > wide.v_max
    assert _widen(disc, spec, {"u_max": 1e-3}) is None


def test_a_none_bound_is_automatic_and_widened():
    """``v_max: None`` means automatic (as discretise reads it), so the boundary check may
    widen it (it used to be taken as given and only warned)."""
    sc = _two_d(V=0.1)
    grid = {"nv": 30, "nu": 30}
    d_none = discretise(sc, grid={**grid, "v_max": None})
    d_auto = discretise(sc, grid=grid)
    assert np.array_equal(d_none.axes["v"].edges, d_auto.axes["v"].edges)
    wide = _widen(d_none, grid_spec(sc, {**grid, "v_max": None}), {"v_max": 1e-3})
    assert wide is not None and "v_max" in wide.widened

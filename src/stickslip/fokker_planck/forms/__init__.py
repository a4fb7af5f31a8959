"""The Fokker-Planck forms: one module per form, plugged into :func:`~..discretisation.discretise`
through the :data:`FORMS` table.

A form is the finite-volume (or spectral) layout of one class of scenes: its coordinates, its
grid and its generator.  The table's key is the form's ``dimension`` (1, 2) or its
grid ``coords`` name (``"xu"``, ``"hermite"``); :func:`~..discretisation.discretise` picks
it from the scene (:func:`~..discretisation.choose_dimension`,
:func:`~..discretisation.full_model_form`), refuses the scene's grid keys the form does not
read, and calls its ``build``.

The contract a form fulfils (a :class:`Form` record):

``name``
    How errors and reports name it (``"2-D (v, u)"``).
``coords``
    The axis names of its moving density, in the order of ``Discretisation.shape``.
``scene_keys``
    The scene's ``fp.*`` grid keys it reads (of ``nv``, ``nf``, ``nx``, ``nu``, ``x_order``,
    ``modes``); a scene (or a grid mapping's cell count) setting another is refused with a
    one-line :class:`~stickslip.errors.SceneError` (``nx`` where there is no x axis names
    ``nu``).
``build(p, g, v_min_obs)``
    The discretisation: ``p`` the scene's physical values at the drive (``scene.values(V)``),
    ``g`` the grid, a :class:`~..grids.GridSpec` (the scene's ``fp`` keys with the overrides,
    its refinement factor, ``g.scaled(n)`` a cell count after refinement, the scene's
    ``g.dimension``), ``v_min_obs`` the smallest velocity observed (rad/s, the first v cell lies
    below it).  Returns a :class:`~..discretisation.Discretisation` (its generator,
    the layout of moving and stuck unknowns, ``pin``, ``boundary``, ``v_mean``, ``leak``,
    ``info["form"]``) or, for the Hermite form, a
    :class:`~.hermite.HermiteDiscretisation`.
``marginals``
    The coordinates :meth:`~..solution.FokkerPlanckSolution.marginal` gives for it.

Modules: :mod:`.cir` (1-D CIR in v), :mod:`.vu` (2-D (v, u = k x - f), a = 0), :mod:`.xu`
(3-D (v, x, u) finite volumes of the full model), :mod:`.hermite` (the full model as Hermite
modes in f of 2-D (v, u) blocks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from . import cir, hermite, vu, xu

__all__ = ["FORMS", "Form"]


@dataclass(frozen=True)
class Form:
    """One Fokker-Planck form (see the module docstring for the contract)."""

    name: str
    coords: tuple[str, ...]
    scene_keys: tuple[str, ...]
    build: Callable[..., Any]
    marginals: tuple[str, ...]


def _build_hermite(p, g, v_min_obs):
    """The Hermite form's build: ``nv`` (refined) and ``nu`` (the uniform u spacing, which
    does not limit P(v), so not refined: docs/fokker_planck_hermite.md) cells, modes
    ``g.modes`` or, in 3-D, from the scene (:func:`~.hermite.auto_modes`); the deterministic
    slip is integrated once for the mode count and both automatic bounds."""
    from ..bounds import _deterministic_cycle

    cycle = _deterministic_cycle(p)
    modes = g.modes
    rule = None
    if modes is None and g.dimension == 3:  # the mode count follows the scene (hermite.auto_modes)
        modes, rule = hermite.auto_modes(p, cycle)
    elif modes is None:
        modes = 0
    nv_ = g.scaled(g.nv or hermite.DEFAULT_HERMITE[0])
    nu_ = int(g.nu or hermite.DEFAULT_HERMITE[1])
    disc = hermite.build_hermite(p, nv_, nu_, modes, g, v_min_obs, cycle=cycle)
    disc.info["modes_rule"] = rule or f"fp.modes = {modes} (given)"
    disc.info["modes_auto"] = rule is not None
    disc.info["build"] = (p, nv_, nu_, g, v_min_obs)  # a rebuild with more modes
    return disc


#: The forms by dimension (1, 2) or grid ``coords`` name.
FORMS: dict[int | str, Form] = {
    1: Form("1-D (v)", ("v",), ("nv",), cir.build, ("v",)),
    2: Form("2-D (v, u)", ("v", "u"), ("nv", "nu"), vu.build, ("v", "u")),
    "xu": Form(
        "3-D (v, x, u)", ("v", "x", "u"), ("nv", "nx", "nu", "x_order"), xu.build, ("v", "x", "u")
    ),
    "hermite": Form(
        "Hermite-in-f (v, u)",
        ("v", "u"),
        ("nv", "nu", "modes"),
        _build_hermite,
        ("v", "u", "f", "x"),
    ),
}

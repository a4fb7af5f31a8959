"""Fixtures shared by the Fokker-Planck tests."""

import pytest


@pytest.fixture(scope="session")
def mc_reference():
    """Monte-Carlo references (:func:`stickslip.fokker_planck.monte_carlo_reference`) built once
    a session and shared by every test that asks for the same one: the slow and strict
    references take 3-20 min a case, and the 2-D, 3-D and Hermite strict tests ask for the same
    full-model ones."""
    from stickslip.fokker_planck import monte_carlo_reference

    built = {}

    def get(preset, V, *, runs, duration, effects, dt_divisor):
        key = (preset, float(V), int(runs), float(duration), effects, float(dt_divisor))
        if key not in built:
            built[key] = monte_carlo_reference(
                preset, V, runs=runs, duration=duration, effects=effects, dt_divisor=dt_divisor
            )
        return built[key]

    return get

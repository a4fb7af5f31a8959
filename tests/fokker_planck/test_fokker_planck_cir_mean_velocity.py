"""The 1-D (CIR) Fokker-Planck form holds <v> = V as a discrete identity, like the 2-D and 3-D
forms: each cell's velocity is the one the chain's drift moves the spring with."""

from __future__ import annotations

import numpy as np
import pytest

from stickslip.fokker_planck import solve_stationary
from stickslip.fokker_planck.discretisation import mean_velocity_identity_defect
from stickslip.scene import load_scene


@pytest.fixture(autouse=True)
def _fp_errors():
    with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
        yield


def _drift_of_nodes(disc):
    """sum_j G_ji (node_j - node_i): the generator's mean rate of change of v in cell i (rad/s^2)."""
    G = disc.generator.tocoo()
    nodes = disc.info["nodes"]
    off = G.row != G.col
    return np.bincount(
        G.col[off],
        weights=G.data[off] * (nodes[G.row[off]] - nodes[G.col[off]]),
        minlength=nodes.size,
    )


@pytest.mark.parametrize("V, nv", [(0.02, 400), (0.003, 100), (0.1, 1600)])
def test_cir_mean_velocity_is_V_as_a_discrete_identity(V, nv):
    sol = solve_stationary(load_scene("abbm", {"V": V}), grid={"nv": nv})
    disc = sol.disc
    p = disc.params
    k, gam = p["k"], p["gamma"]
    nodes, m = disc.info["nodes"], sol.masses
    # the cell velocities are those of the spring's drift: gamma dv/dt = k (V - v_i) per cell
    assert np.allclose(
        k * (V - disc.v_mean), gam * _drift_of_nodes(disc), rtol=0.0, atol=1e-12 * k * V
    )
    # hence V - <v> = (gamma/k) node . (G m), the stationary solve's residual, to round-off of
    # the rates (which span 1e-1 .. 1e9 1/s on the geometric grid)
    resid = gam / k * float(nodes @ (disc.generator @ m))
    assert V - sol.mean_velocity == pytest.approx(resid, abs=1e-12 * V)
    # and the residual of the direct solve is small: <v> = V to 1e-8 relative (measured
    # 2.2e-10 at V = 0.02 and 400 cells, 2.5e-8 at V = 0.003 (c = 0.043) and 100 cells; it was
    # 8e-5 at V = 0.02 and 400 cells with the cell centres as velocities)
    assert abs(sol.mean_velocity / V - 1.0) <= 1e-7
    # no boundary term: both v ends are closed
    assert mean_velocity_identity_defect(disc, m) == 0.0
    assert sol.stats["mean_velocity_defect"] == 0.0


def test_cir_cell_velocities_are_second_order_close_to_the_nodes():
    # the drift's truncation error is O(h^2) (h = the log spacing of the geometric grid), so
    # v_i - node_i = O(h^2) max(V, node_i): measured at most 5.4 h^2 (the cells near the closed
    # top, holding ~1e-12 of the mass) and the same at 400 and 1600 cells
    V = 0.02
    ratios = []
    for nv in (400, 1600):
        sol = solve_stationary(load_scene("abbm", {"V": V}), grid={"nv": nv})
        nodes = sol.disc.info["nodes"]
        h = np.log(nodes[2] / nodes[1])
        held = sol.masses > 1e-12
        r = np.abs(sol.disc.v_mean - nodes)[held] / (h * h * np.maximum(V, nodes[held]))
        ratios.append(r.max())
    assert max(ratios) <= 10.0  # second order: a bounded multiple of h^2, not growing with nv
    assert ratios[1] <= 1.5 * ratios[0]

"""The 1-D (v) form: overdamped, linear friction, a = 0 -- the CIR equation in v.

``dt P = -dv[(k/gamma)(V - v) P] + dv^2[(D v / (2 gamma^2)) P]``: Scharfetter-Gummel
(exponentially fitted) fluxes on a geometric v grid; the first cell ``[0, v_lo]`` uses the local
power law ``P ~ v^(c-1)`` of the degenerate boundary to relate its mass to its nodal density.
Grid key: ``nv`` (cells).  No stuck state: the overdamped plate has no finite stick phase.
"""

from __future__ import annotations

import math

import numpy as np

from ...errors import ResolutionError
from ..discretisation import Discretisation
from ..fluxes import _Transitions, sg_coefficients
from ..grids import Axis, GridSpec

#: Automatic number of v cells.
DEFAULT_NV = 400


def build(p, g: GridSpec, v_min_obs) -> Discretisation:
    """The form's build (see :mod:`stickslip.fokker_planck.forms`): ``nv`` cells."""
    return _build_cir(p, g.scaled(g.nv or DEFAULT_NV), g, v_min_obs)


def _build_cir(p, nv, g: GridSpec, v_min_obs) -> Discretisation:
    k, V, gam, D = p["k"], p["V"], p["gamma"], p["D"]
    c = 2.0 * gam * k * V / D
    vstar = D / (2.0 * k * gam)
    if nv < 8:
        raise ResolutionError(f"fp.nv = {nv}: the 1-D solver needs at least 8 cells")
    v_lo = float(g.v_lo or min(1e-10, v_min_obs * 1e-4))
    v_hi = float(g.v_max or vstar * (c + 40.0 + 10.0 * math.sqrt(c)))
    edges = np.concatenate([[0.0], np.geomspace(v_lo, v_hi, nv)])
    ax = Axis("v", edges, "rad/s")
    # nodes: geometric centres; node 0 continues the geometric progression below v_lo
    nodes = np.empty(nv)
    nodes[1:] = np.sqrt(edges[1:-1] * edges[2:])
    r = edges[2] / edges[1]
    nodes[0] = nodes[1] / r
    widths = ax.widths.copy()
    # effective width of cell 0 under the local power law P ~ v^(c-1): m0 = P(node0) * w_eff
    w_eff = widths.copy()
    w_eff[0] = edges[1] * (edges[1] / nodes[0]) ** (c - 1.0) / c
    # flux J = btil P - d P' with btil = b - d', b = (k/gamma)(V - v), d = D v / (2 gamma^2)
    e = edges[1:-1]  # faces between node i and i+1
    btil = (k / gam) * (V - e) - D / (2.0 * gam * gam)
    dif = D * e / (2.0 * gam * gam)
    h = np.diff(nodes)
    fwd, bwd = sg_coefficients(btil, dif, h)
    T = _Transitions(nv)
    i = np.arange(nv - 1)
    T.add(i, i + 1, fwd / w_eff[:-1])
    T.add(i + 1, i, bwd / w_eff[1:])
    G = T.matrix()
    # the velocity of each cell for means: the one the chain drifts the spring with.  Overdamped,
    # gamma v = u - F0 with u = k x - f moving at k (V - v); the chain moves the node coordinate
    # of cell i at drift_i = sum_j G_ji (node_j - node_i), so u = gamma v moves at k (V - v_i)
    # with v_i = V - (gamma/k) drift_i, and G m = 0 gives sum_i v_i m_i = V exactly (as the u
    # drift k (V - v_i) of the 2-D form does).  v_i = node_i + O(h^2) (V - node_i).
    drift = np.zeros(nv)
    drift[:-1] += fwd / w_eff[:-1] * h
    drift[1:] -= bwd / w_eff[1:] * h
    v_mean = V - (gam / k) * drift
    pin = int(np.argmin(np.abs(nodes - V)))
    return Discretisation(
        dimension=1,
        coords=("v",),
        axes={"v": ax},
        shape=(nv,),
        stuck_mask=None,
        generator=G,
        n_moving=nv,
        n_stuck=0,
        v_mean=v_mean,
        pin=pin,
        boundary={"v_max": np.array([nv - 1])},
        params=dict(p),
        info={"form": "CIR (v)", "c": c, "v_star": vstar, "nodes": nodes, "w_eff": w_eff},
    )

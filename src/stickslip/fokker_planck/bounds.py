"""Automatic domain bounds of the Fokker-Planck forms, from one noise-free slip and the noise.

The slip from release (:func:`stickslip.model.deterministic_slip`) sets the x (u) range a
stick-slip cycle sweeps and its largest velocity; the noise over one slip (a = 0) or f's
stationary spread sigma_f (a > 0) widens them.  The stationary solve checks the mass in the
outermost cells and widens a bound the density reaches (``widening._widen``).
"""

from __future__ import annotations

import math

from ..model import deterministic_slip, mean_friction, mean_friction_slope, sigma_f

__all__: list[str] = []


def _deterministic_cycle(p: dict[str, float]):
    """The noise-free slip from release at the parameters ``p`` (:func:`~stickslip.model.deterministic_slip`)."""
    return deterministic_slip(p["I"], p["k"], p["V"], p["F0"], p["gamma"], p["v0"])


def _auto_bounds(p, cycle=None) -> dict[str, float]:
    """Automatic domain bounds of the 2-D (v, u) form (a = 0) from one deterministic slip
    (``cycle``, computed if not given) and the noise amplitude over it."""
    k, V, D, gam = p["k"], p["V"], p["D"], p["gamma"]
    cyc = _deterministic_cycle(p) if cycle is None else cycle
    span = max(cyc["x_max"] - cyc["x_min"], 1e-6)  # rad
    sig_f = math.sqrt(D * max(span, V * math.sqrt(p["I"] / k)))  # noise over one slip
    out = {"f_max": 0.0}
    lo = cyc["x_min"] - 0.15 * span - 8.0 * sig_f / k
    hi = cyc["x_max"] + 0.05 * span + 5.0 * sig_f / k
    hi += 0.02 * (hi - lo)
    out["u_range"] = (k * lo, k * hi)
    out["v_max"] = 1.4 * max(cyc["v_max"], V) + 4.0 * sig_f / gam
    if D == 0.0:  # deterministic: only the upwind scheme's numerical diffusion spreads the cycle
        out["v_max"] = 2.5 * max(cyc["v_max"], V)
        lo, hi = cyc["x_min"] - 0.5 * span, cyc["x_max"] + 0.3 * span
        out["u_range"] = (k * lo, k * hi)
    out["cycle"] = cyc
    return out


def _auto_bounds_fu(p, cycle=None) -> dict[str, float]:
    """Automatic bounds of the full model (a > 0) in f and u = k x - f: f within 6 stationary
    standard deviations, u from below the largest stress drop (of the deterministic slip
    ``cycle``, computed if not given) up to a little above the release line u = F0 (the name
    is that of the (v, f, u) form they were made for)."""
    k, D, a, gam, F0 = p["k"], p["D"], p["a"], p["gamma"], p["F0"]
    cyc = _deterministic_cycle(p) if cycle is None else cycle
    span = max(cyc["x_max"] - cyc["x_min"], 1e-6)  # rad slipped in one deterministic slip
    sig_f = sigma_f(D, a)
    # noise on u over one slip, plus the confinement drift a f dtheta at 3 sigma_f
    drop = k * span + 3.0 * a * sig_f * span
    # measured (couette-2006, V = 1e-3 .. 0.1): the u marginal has 1e-6 tails at F0 - 0.10 and
    # F0 + 0.09 N m (about 5.5 sigma_f); P(v) puts 4e-7 of its mass in the last two v cells
    # at V = 0.1 with 6 sigma_f / gamma (1e-5 with 5, which made the boundary check widen and
    # re-solve; a wider v range is also less accurate: stuck fraction +0.0015 at 1.3x v_max)
    u_range = (F0 - 1.5 * drop - 6.5 * sig_f, F0 + drop + 5.5 * sig_f)
    V, v0 = p["V"], p["v0"]
    slope = mean_friction_slope(V, gam, v0)  # dF/dv at V
    if not cyc["stops"] and slope > 0.0 and V > 8.0 * sig_f / slope:
        # steady sliding that the noise cannot stop (velocity fluctuations ~ sigma_f / F'(V)):
        # u = k x - f stays near the friction at V, and the deterministic transient from the
        # release point would set a u range 4x too wide (V = 1); the release line F0 stays
        # inside, with the stuck region below it
        u_star = float(mean_friction(p["V"], F0, gam, p["v0"]))
        u_range = (min(F0, u_star) - 6.5 * sig_f, max(F0, u_star) + 6.5 * sig_f)
    out = {
        "f_max": 6.0 * sig_f,
        "u_range": u_range,
        "v_max": 1.4 * max(cyc["v_max"], p["V"]) + 6.0 * sig_f / gam,
        "cycle": cyc,
    }
    return out

"""The spring force sampled on a regular angle grid (for the force spectrum), the random friction
bridged between steps."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..effects import P_A, P_D
from .base import Observer, no_stick


class ForceSampler(Observer):
    """F_f sampled on a uniform angle grid of spacing ``dtheta`` (rad), ``points`` samples.

    Within a step the force is known at both ends; the values at grid angles inside are drawn
    from the exact Ornstein-Uhlenbeck (a > 0) or Brownian (a = 0) bridge, with the observer's own
    random stream. Sampling along theta, not time, is what the Lorentzian D/(a^2 + q^2) describes.
    """

    name = "spectrum"
    HEADER = 4  # dtheta, next_theta, count, capacity

    def __init__(self, dtheta: float, points: int, confined: bool):
        self.dtheta = dtheta
        self.points = points
        self.confined = confined

    def structure(self):
        return (type(self).__name__, self.confined)

    def allocate(self):
        acc = np.zeros(self.HEADER + self.points)
        acc[0], acc[3] = self.dtheta, self.points
        return acc

    def start(self, acc, state):
        acc[1] = state[4]
        acc[2] = 0.0

    def make_hooks(self, slot):
        H = self.HEADER
        if self.confined:

            @nb.njit(inline="always")
            def var_rho(tau, p):
                a = p[P_A]
                return p[P_D] * (-math.expm1(-2.0 * a * tau)) / (2.0 * a), math.exp(-a * tau)

        else:

            @nb.njit(inline="always")
            def var_rho(tau, p):
                return p[P_D] * tau, 1.0

        @nb.njit
        def on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
            acc = accs[slot]
            end = th0 + dth
            th_prev, f_prev = th0, f0
            while acc[2] < acc[3] and acc[1] <= end:
                tau1 = acc[1] - th_prev
                tau2 = end - acc[1]
                s1, r1 = var_rho(tau1, p)
                s2, r2 = var_rho(tau2, p)
                if s1 <= 0.0:
                    val = f_prev
                elif s2 <= 0.0:
                    val = f1
                else:  # Gaussian posterior of f(grid) given f_prev and f1
                    prec = 1.0 / s1 + r2 * r2 / s2
                    mean = (r1 * f_prev / s1 + r2 * f1 / s2) / prec
                    val = mean + orng.standard_normal() / math.sqrt(prec)
                acc[H + int(acc[2])] = val
                acc[2] += 1.0
                th_prev, f_prev = acc[1], val
                acc[1] += acc[0]
            return False

        return on_step, no_stick

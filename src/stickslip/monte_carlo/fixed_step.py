"""A plain fixed-step integrator of the inertial model: the reference point for the kernels.

This is deliberately the loop one would write first, with none of the machinery of
:mod:`stickslip.monte_carlo.kernels`: semi-implicit (symplectic) Euler on

    I dv/dt = k x - F(v) - f,   dx/dt = V - v,   df = OU transition over the angle step,

stepping *through* the stick phases one fixed step ``h = p[P_DT]`` at a time, with the stick rule
applied per step (the plate is stuck while v = 0 and k x - f < F0; a step that would end at v < 0
ends at v = 0). No step-size control, no located stops, no closed-form stick skipping. Its errors
are O(h): the stop is placed on the grid, the release is seen up to one step late, and F_f is
frozen over the step.

It uses the same compiled pieces (mean friction, exact OU transition of F_f) and the same observer
hooks as the Monte-Carlo kernel, and has the same calling convention as the kernels of
:func:`stickslip.monte_carlo.kernels.make_kernel`, so the two can be run, observed and compared
identically
(``validation/benchmarks/monte_carlo.py``).
"""

from __future__ import annotations

import numba as nb

from . import kernel_cache
from .effects import P_DT, P_F0, P_I, P_K, P_V, effects_of
from .observers import chain_hooks


def make_fixed_step_kernel(scene, observers):
    """The compiled fixed-step kernel for an inertial scene and its observers.

    Returns ``advance(state, t_end, p, rng, orng, accs, stats, max_steps) -> status`` with the
    conventions of :mod:`stickslip.monte_carlo.kernels` (``state`` = [t, v, x, f, theta, stuck_time]; status 0
    when ``t_end`` is reached, 1 when an observer buffer is full, 2 after ``max_steps`` steps),
    except for ``stats``: int64 [moving steps, stuck steps, stops (v clipped to 0), unused].
    Kept per process and on disk across processes, as the kernels are
    (:func:`stickslip.monte_carlo.kernel_cache.shared_kernel`).
    """
    if not scene.inertial:
        raise ValueError("the fixed-step baseline integrates the inertial model only")
    from .kernels import as_tuple, borrowed, kernel_structure

    eff = effects_of(scene)
    mean_friction = eff["friction"].make_mean_friction()
    force_step = eff["random"].make_force_step()
    on_step, on_stick = chain_hooks([o.make_hooks(i) for i, o in enumerate(observers)])

    @nb.njit(nogil=True)
    def advance(state, t_end, p_array, rng, orng_counted, accs_counted, stats, max_steps):
        """Semi-implicit Euler with the per-step stick rule, fixed step p[P_DT], until t_end.

        Per step of length h (the last one is cut at t_end):

        - stuck (v == 0 and k x - f < F0): x += V h, the stuck time grows by h, theta and f
          are frozen;
        - moving: v1 = max(v + h (k x - F(v) - f)/I, 0), dtheta = v1 h, x1 = x + V h - dtheta,
          f1 = exact OU transition of f over dtheta.
        """
        t, v, x, f, th, stuck = state[0], state[1], state[2], state[3], state[4], state[5]
        # as the Monte-Carlo kernel: parameters in registers, observers' arrays uncounted (the
        # comparison is of the integrators, not of numba's bookkeeping)
        p, accs, orng = as_tuple(p_array), borrowed(accs_counted), borrowed(orng_counted)
        k, V, F0, I, dt = p[P_K], p[P_V], p[P_F0], p[P_I], p[P_DT]
        status = 0
        steps = 0
        while t < t_end:
            if steps >= max_steps:
                status = 2
                break
            steps += 1
            h = min(dt, t_end - t)
            if v == 0.0 and k * x - f < F0:  # stuck for this step
                full = on_stick(accs, t, h, x, f, th, p, orng)
                x += V * h
                stuck += h
                t += h
                stats[1] += 1
                if full:
                    status = 1
                    break
                continue
            F, _, _ = mean_friction(v, p)
            v1 = v + h * (k * x - F - f) / I
            if v1 <= 0.0:
                v1 = 0.0
                stats[2] += 1
            dth = v1 * h
            x1 = x + V * h - dth
            f1 = force_step(f, dth, p, rng)
            full = on_step(accs, t, h, v, v1, x, x1, f, f1, th, dth, p, orng)
            t += h
            v, x, f, th = v1, x1, f1, th + dth
            stats[0] += 1
            if full:
                status = 1
                break
        state[0], state[1], state[2], state[3], state[4], state[5] = t, v, x, f, th, stuck
        return status

    structure = ("fixed_step",) + kernel_structure(scene, observers)
    return kernel_cache.shared_kernel(advance, structure)

"""Compiled Monte-Carlo kernels, assembled from a scene's effects and observers.

``make_kernel(scene, observers)`` returns
``advance(state, t_end, p, rng, orng, accs, stats, max_events)``, a numba function (``nogil``)
that advances one trajectory until ``t_end`` (returns 0), until an observer's record buffer is
full (returns 1), or after ``max_events`` moving steps and stick events (returns 2). Returning
early never cuts a step: only ``t_end`` does, so how a run is split into calls (progress,
cancellation) does not change the trajectory.

``state`` = [t (s), v (rad/s), x (rad), f (N m), theta (rad), stuck_time (s), t_release (s),
the time of the last release: inertial kernels only];
``stats`` = int64 [moving steps, stick events, located stops, grazes].

Inertial kernel (the ``inertia`` effect)
    Moving steps, split symmetrically (Strang) in the random force: F_f moves by its exact
    transition over the predicted half angle v h / 2; the mechanics (v, x) with F_f frozen at
    that value are advanced by the two-stage L-stable Rosenbrock method ROS2 (Verwer et al.
    1999), whose linear solve treats the damping dF/dv and the spring implicitly: stiff damping
    (I/gamma far below the step) neither blows up nor forces small steps; then F_f moves on
    over the rest of the step's angle dtheta = V h - (x1 - x0), or, where the plate slipped
    less than v h / 2 (a stop), is drawn on the exact bridge between its start and mid values.
    The step is the base step ``dt``, shortened only where the friction
    weakens (h <= 0.1 I/|dF/dv|: the slip instability must be resolved) and where the plate would
    pass more than 0.1/a of the correlation angle, and at small velocity to the noise time
    (:data:`stickslip.monte_carlo.effects.C_NOISE`), so that creep and re-sticks after a release are resolved. A step that would end at v < 0 is cut at the
    exact zero of the scheme's own v(h) (Illinois root finding, to 1e-13 of the step); there the
    stick rule decides: stuck if k x - f < F0, else the plate moves on. A stick is skipped in one
    event: release after (F0 + f - k x)/(k V), at k x - f = F0, with v = 0 and zero acceleration.

Overdamped kernel (no inertia; linear friction)
    gamma v = k x - F0 - f. With a = 0 (ABBM) the velocity is a CIR process and each step samples
    its exact transition (scaled non-central chi-squared). With a > 0 the extra drift a f v / gamma
    is linear in v, so the step samples the CIR transition with the rate frozen at
    (k - a f)/gamma: positivity-preserving, exact as a -> 0. Without random friction the
    relaxation is exponential and exact.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba.core import cgutils
from numba.extending import intrinsic

from .effects import (
    P_A,
    P_C_INST,
    P_C_THETA,
    P_D,
    P_DT,
    P_F0,
    P_GAMMA,
    P_I,
    P_K,
    P_V,
    RandomFriction,
    effects_of,
)
from . import kernel_cache
from .observers import chain_hooks

#: gamma of the ROS2 scheme, 1 + 1/sqrt(2): L-stable, second order.
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


def kernel_structure(scene, observers) -> tuple:
    """What the compiled kernel depends on: effect kinds and observer structure, not values."""
    eff = effects_of(scene)
    random = eff["random"]
    return (
        "inertial" if scene.inertial else "overdamped",
        "linear" if eff["friction"].linear else "weakening",
        type(random).__name__,
        isinstance(random, RandomFriction) and random.a > 0,
        tuple(o.structure() for o in observers),
    )


def make_kernel(scene, observers):
    """The compiled kernel for a scene and its observers.

    Kept per process, and on disk across processes (:mod:`stickslip.monte_carlo.kernel_cache`), under the
    fingerprint of the assembled code: everything the closures bake in (observer slots, buffer
    layouts) is in the key, not only :func:`kernel_structure`.
    """
    eff = effects_of(scene)
    on_step, on_stick = chain_hooks([o.make_hooks(i) for i, o in enumerate(observers)])
    if scene.inertial:
        rnd = eff["random"]
        kernel = make_inertial_kernel(
            eff["friction"].make_mean_friction(),
            rnd.make_force_step(),
            rnd.make_force_bridge(),
            rnd.make_noise_step_limit(),
            rnd.make_noise_free_velocity(),
            on_step,
            on_stick,
        )
    else:
        kernel = make_overdamped_kernel(make_overdamped_velocity_step(eff["random"]), on_step)
    return kernel_cache.shared_kernel(kernel, kernel_structure(scene, observers))


# ---------------------------------------------------------------------------------------------
# inertial
# ---------------------------------------------------------------------------------------------


def make_ros2_step(mean_friction):
    """The compiled ROS2 step of I v' = k x - F(v) - f, x' = V - v:
    ``ros2_step_at(v, x, f, h, F, n, d, p) -> (v1, x1)`` given F(v) and dF/dv(v) = n/d already
    evaluated (the kernel needs them for the step size too: one logarithm fewer per step)."""
    G = ROS2_GAMMA

    @nb.njit(inline="always")
    def ros2_step_at(v, x, f, h, F, n, d, p):
        k, V = p[P_K], p[P_V]
        inv_i = 1.0 / p[P_I]  # multiplications, not divisions, on the step's critical path
        av, ax = (k * x - F - f) * inv_i, V - v
        # W = Id - G h J with J = [[-dF/I, k/I], [-1, 0]], dF = n/d; scaled by d, so that one
        # division gives W^-1 (Cramer's rule): d W = [[n11, d m12], [d m21, d]]
        m12, m21 = -G * h * k * inv_i, G * h
        n11 = d + G * h * n * inv_i
        inv_det = 1.0 / (n11 - d * (m12 * m21))  # 1 / (d det W)
        c11, c12 = d * inv_det, d * m12 * inv_det  # W^-1 = [[c11, -c12], [-c21, c22]]
        c21, c22 = d * m21 * inv_det, n11 * inv_det
        k1v, k1x = c11 * av - c12 * ax, c22 * ax - c21 * av
        F2, _, _ = mean_friction(v + h * k1v, p)
        rv = (k * (x + h * k1x) - F2 - f) * inv_i - 2.0 * k1v
        rx = V - (v + h * k1v) - 2.0 * k1x
        k2v, k2x = c11 * rv - c12 * rx, c22 * rx - c21 * rv
        return v + h * (1.5 * k1v + 0.5 * k2v), x + h * (1.5 * k1x + 0.5 * k2x)

    return ros2_step_at


def _uncounted(context, builder, ty, value):
    """``value`` (an array or a Generator) with its meminfo and parent pointers set to null."""
    proxy = cgutils.create_struct_proxy(ty)(context, builder, value=value)
    proxy.meminfo = cgutils.get_null_value(proxy.meminfo.type)
    proxy.parent = cgutils.get_null_value(proxy.parent.type)
    return proxy._getvalue()


def _countable(ty):
    return isinstance(ty, (nb.types.Array, nb.types.NumPyRandomGeneratorType))


@intrinsic
def borrowed(typingctx, obj):
    """``obj`` (an array, a numpy Generator, or a tuple of arrays) without reference counting.

    Its meminfo is null, so numba's increments and decrements of it do nothing. The kernel's
    caller keeps the objects alive for the call; counted, each hook's ``accs[slot]`` and each
    pass of ``orng`` cost an atomic increment and decrement per step, which numba's pruning
    does not remove across the hooks' branches.
    """
    if isinstance(obj, nb.types.BaseTuple) and all(_countable(t) for t in obj):

        def codegen(context, builder, sig, args):
            out = [
                _uncounted(context, builder, ty, builder.extract_value(args[0], i))
                for i, ty in enumerate(sig.args[0])
            ]
            return context.make_tuple(builder, sig.return_type, out)

        return obj(obj), codegen
    if _countable(obj):
        return obj(obj), lambda context, builder, sig, args: _uncounted(
            context, builder, sig.args[0], args[0]
        )
    return None


@nb.njit(inline="always")
def as_tuple(p):
    """The parameter vector ``p`` (length :data:`stickslip.monte_carlo.effects.N_PARAMS`) as a tuple."""
    return (
        p[0],
        p[1],
        p[2],
        p[3],
        p[4],
        p[5],
        p[6],
        p[7],
        p[8],
        p[9],
        p[10],
        p[11],
        p[12],
        p[13],
        p[14],
    )


def make_step_size(noise_step_limit):
    """The compiled step-size rule of the inertial kernel: the base step, the instability and
    correlation-angle limits, and the noise limit where it can bind."""

    @nb.njit(inline="always")
    def step_size(v, n, d, t, t_end, t_rel, quiet, p):
        """The step at velocity v (dF/dv = n/d there, d > 0), t_rel the last release; above
        the velocity where the noise limit is known to exceed the base step (``quiet``, from
        ``noise_free_velocity``) it is not evaluated (a cube root per step saved)."""
        h = p[P_DT]
        # each limit divides only where it binds (the division is on the critical path)
        if n < 0.0 and p[P_C_INST] * p[P_I] * d < -n * h:
            h = p[P_C_INST] * p[P_I] * d / -n
        av = p[P_A] * v
        if av > 0.0 and p[P_C_THETA] < av * h:
            h = p[P_C_THETA] / av
        v_quiet, v_quiet_release, window = quiet
        if t - t_rel < window:
            if v < v_quiet_release:
                h = min(h, noise_step_limit(v, True, p))
        elif v < v_quiet:
            h = min(h, noise_step_limit(v, False, p))
        return min(h, t_end - t)

    return step_size


def make_locate_stop(ros2_step_at):
    """The compiled location of a stop inside a step (Illinois on the scheme's own v(tau))."""

    @nb.njit
    def locate_stop(v, x, f, h, v_end, F, n, d, p):
        """Zero of the scheme's v(tau) on (0, h), v(0) = v > 0 > v(h) = v_end (Illinois);
        (F, n, d) is the friction at v, the same for every trial tau (one log1p each saved)."""
        a, b, ga, gb = 0.0, h, v, v_end
        side = 0
        c, xc = h, x
        for _ in range(100):
            c = (a * gb - b * ga) / (gb - ga)
            vc, xc = ros2_step_at(v, x, f, c, F, n, d, p)
            if vc < 0.0:
                b, gb = c, vc
                if side == -1:
                    ga *= 0.5
                side = -1
            elif vc > 0.0:
                a, ga = c, vc
                if side == 1:
                    gb *= 0.5
                side = 1
            else:
                break
            if b - a <= 1e-13 * h:
                break
        return c, xc

    return locate_stop


def make_inertial_kernel(
    mean_friction,
    force_step,
    force_bridge,
    noise_step_limit,
    noise_free_velocity,
    on_step,
    on_stick,
):
    """Assemble the inertial kernel from compiled pieces (see the module docstring)."""
    ros2_step_at = make_ros2_step(mean_friction)
    step_size = make_step_size(noise_step_limit)
    locate_stop = make_locate_stop(ros2_step_at)

    @nb.njit(nogil=True)
    def advance(state, t_end, p_array, rng, orng_counted, accs_counted, stats, max_events):
        t, v, x, f, th, stuck = state[0], state[1], state[2], state[3], state[4], state[5]
        t_rel = state[6]
        # the parameters as a tuple of registers: read from the array, every piece would reload
        # them after each store to an accumulator (numba cannot tell the arrays apart) and
        # recompute their reciprocals and products in every step
        p = as_tuple(p_array)
        accs, orng = borrowed(accs_counted), borrowed(orng_counted)
        k, V, F0 = p[P_K], p[P_V], p[P_F0]
        quiet = noise_free_velocity(p)
        status = 0
        events = 0
        while t < t_end:
            if events >= max_events:
                status = 2
                break
            events += 1
            if v == 0.0 and k * x - f < F0:  # stuck: skip to the release in one event
                wait = (F0 + f - k * x) / (k * V)
                if t + wait >= t_end:
                    dur = t_end - t
                    full = on_stick(accs, t, dur, x, f, th, p, orng)
                    x += V * dur
                    stuck += dur
                    t = t_end
                    if full:
                        status = 1
                    break
                full = on_stick(accs, t, wait, x, f, th, p, orng)
                t += wait
                stuck += wait
                x = (F0 + f) / k  # release exactly on k x - f = F0
                t_rel = t
                stats[1] += 1
                if full:
                    status = 1
                    break
                # no `continue`: (F0 + f)/k can round to k x - f < F0 by one ulp, and re-testing
                # the stick condition would then release again forever; the released plate
                # takes its first moving step now
            F, n, d = mean_friction(v, p)
            h = step_size(v, n, d, t, t_end, t_rel, quiet, p)
            # symmetric splitting: F_f moves to the step's predicted mid-angle, the mechanics
            # runs with it frozen, then F_f moves on to the step's end angle
            half = 0.5 * v * h
            fm = force_step(f, half, p, rng)
            v1, x1 = ros2_step_at(v, x, fm, h, F, n, d, p)
            if v1 < 0.0:
                if v == 0.0:  # at rest with k x - f >= F0: cannot move back, waits one step
                    v1, x1 = 0.0, x + V * h
                    stats[3] += 1
                else:
                    h, x1 = locate_stop(v, x, fm, h, v1, F, n, d, p)
                    v1 = 0.0
                    stats[2] += 1
            # theta = V t - x holds exactly; only the force transition needs dtheta >= 0 (a
            # located stop can leave the scheme's angle increment negative by round-off)
            dth = V * h - (x1 - x)
            dthp = max(dth, 0.0)
            if dthp >= half:
                f1 = force_step(fm, dthp - half, p, rng)
            else:  # the plate slipped less than predicted (a stop): F_f on the bridge f -> fm
                f1 = force_bridge(f, fm, dthp, half, p, rng)
            full = on_step(accs, t, h, v, v1, x, x1, f, f1, th, dth, p, orng)
            t += h
            v, x, f, th = v1, x1, f1, th + dth
            stats[0] += 1
            if full:
                status = 1
                break
        state[0], state[1], state[2], state[3], state[4], state[5] = t, v, x, f, th, stuck
        state[6] = t_rel
        return status

    return advance


# ---------------------------------------------------------------------------------------------
# overdamped
# ---------------------------------------------------------------------------------------------


def make_overdamped_velocity_step(random):
    """Compiled ``(v, x, f, h, p, rng) -> (v1, x1, f1, dtheta)`` for gamma v = k x - F0 - f."""
    if isinstance(random, RandomFriction):

        @nb.njit(inline="always")
        def velocity_step(v, x, f, h, p, rng):
            k, V, F0, g, D = p[P_K], p[P_V], p[P_F0], p[P_GAMMA], p[P_D]
            kappa = (k - p[P_A] * f) / g  # = k/gamma when a = 0
            sig2 = D / (g * g)
            kh = kappa * h
            if abs(kh) > 1e-10:
                ct = sig2 * (-math.expm1(-kh)) / (4.0 * kappa)
            else:
                ct = sig2 * h * (1.0 - 0.5 * kh) / 4.0
            dof = 4.0 * k * V * g / D
            lam = v * math.exp(-kh) / ct
            v1 = ct * rng.noncentral_chisquare(dof, lam)
            dth = 0.5 * h * (v + v1)
            x1 = x + V * h - dth
            return v1, x1, k * x1 - F0 - g * v1, dth

    else:

        @nb.njit(inline="always")
        def velocity_step(v, x, f, h, p, rng):
            k, V, F0, g = p[P_K], p[P_V], p[P_F0], p[P_GAMMA]
            v1 = V + (v - V) * math.exp(-k * h / g)
            x1 = (F0 + g * v1) / k
            return v1, x1, 0.0, V * h - (x1 - x)

    return velocity_step


def make_overdamped_kernel(velocity_step, on_step):
    """Assemble the overdamped kernel (fixed step ``dt``; no finite stick phase exists)."""

    @nb.njit(nogil=True)
    def advance(state, t_end, p, rng, orng, accs, stats, max_events):
        t, v, x, f, th = state[0], state[1], state[2], state[3], state[4]
        dt = p[P_DT]
        status = 0
        events = 0
        while t < t_end:
            if events >= max_events:
                status = 2
                break
            events += 1
            h = min(dt, t_end - t)
            v1, x1, f1, dth = velocity_step(v, x, f, h, p, rng)
            full = on_step(accs, t, h, v, v1, x, x1, f, f1, th, dth, p, orng)
            t += h
            v, x, f, th = v1, x1, f1, th + dth
            stats[0] += 1
            if full:
                status = 1
                break
        state[0], state[1], state[2], state[3], state[4] = t, v, x, f, th
        return status

    return advance


def dummy_accumulators() -> tuple[np.ndarray]:
    """A one-element accumulator tuple for kernels without observers (numba needs a type)."""
    return (np.zeros(1),)

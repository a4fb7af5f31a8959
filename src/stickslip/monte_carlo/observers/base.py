"""The observer contract and the chaining of the compiled hooks (see :mod:`.observers`)."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit
def no_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
    return False


@nb.njit
def no_stick(accs, t, dur, x, f, th, p, orng):
    return False


def _inline(hook):
    """The hook recompiled to be inlined where it is called (numba IR inlining): a hook left
    as a separate function costs ~100 ns per step and hook in the kernel's loop."""
    py = getattr(hook, "py_func", None)
    return nb.njit(inline="always")(py) if py is not None else hook


def chain_hooks(hooks: list[tuple]) -> tuple:
    """Combine a list of (on_step, on_stick) pairs into one pair, called in order."""
    step, stick = no_step, no_stick
    for s2, k2 in hooks:
        step, stick = _chain2(step, _inline(s2)), _chain2_stick(stick, _inline(k2))
    return step, stick


def _chain2(a, b):
    @nb.njit(inline="always")
    def step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng):
        ra = a(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng)
        rb = b(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng)
        return ra or rb

    return step


def _chain2_stick(a, b):
    @nb.njit(inline="always")
    def stick(accs, t, dur, x, f, th, p, orng):
        ra = a(accs, t, dur, x, f, th, p, orng)
        rb = b(accs, t, dur, x, f, th, p, orng)
        return ra or rb

    return stick


class Observer:
    """Base class: an accumulator, compiled hooks and a finaliser.

    Subclasses define :meth:`allocate` (a fresh accumulator), :meth:`make_hooks` (compiled
    hooks for a slot, structure only: configuration is read from the accumulator header),
    :meth:`start` (prepare the accumulator for the state at the start of measurement),
    :meth:`flush` (take the records out) and :meth:`combine` (merge the accumulators of all
    trajectories into a result).
    """

    name = "observer"

    def structure(self) -> tuple:
        """What the compiled hooks depend on (for the kernel cache)."""
        return (type(self).__name__,)

    def allocate(self) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def make_hooks(self, slot: int):  # pragma: no cover - interface
        raise NotImplementedError

    def start(self, acc: np.ndarray, state: np.ndarray) -> None:
        """Prepare ``acc`` for measurement starting at ``state`` (t, v, x, f, theta, ...)."""

    def flush(self, acc: np.ndarray):
        """Records taken out of a full buffer (None for observers without records)."""
        return None


# ---------------------------------------------------------------------------------------------
# velocity PDF
# ---------------------------------------------------------------------------------------------

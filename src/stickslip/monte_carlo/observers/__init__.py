"""Observers: what the scene asks to measure, compiled into the kernel only when asked for.

An observer owns a float64 accumulator array (its configuration in a header, then its sums or
records) and provides two compiled hooks, made by ``make_hooks(slot)``:

``on_step(accs, t, h, v0, v1, x0, x1, f0, f1, th0, dth, p, orng) -> bool``
    called after each moving step [t, t + h] (velocity v0 -> v1, extension x0 -> x1, force
    f0 -> f1, angle th0 -> th0 + dth);
``on_stick(accs, t, dur, x, f, th, p, orng) -> bool``
    called for each stick interval [t, t + dur] (x grows at V, theta and f are frozen).

``accs`` is the tuple of all accumulators and ``slot`` this observer's index in it. A hook returns
True when its record buffer is full: the kernel then returns so that Python can :meth:`flush` it.
``orng`` is a random stream of its own for measurement noise and bridge sampling, so observing
never changes the simulated trajectory.

Histograms (velocity, friction curve) are accumulated in place: memory does not grow with the run.

One module per observer: :mod:`.histogram` (velocity distribution, friction curve),
:mod:`.slips`, :mod:`.force` (force sampler), :mod:`.sensor`; :mod:`.base` holds the contract.
"""

from .base import Observer, chain_hooks
from .force import ForceSampler
from .histogram import FrictionCurve, VelocityHistogram, log_edges
from .sensor import SensorObserver
from .slips import SlipRecorder

__all__ = [
    "Observer",
    "VelocityHistogram",
    "SlipRecorder",
    "FrictionCurve",
    "ForceSampler",
    "SensorObserver",
    "chain_hooks",
    "log_edges",
]

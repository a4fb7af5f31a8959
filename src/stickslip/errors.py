"""Typed exceptions of the package.

Every problem with user input raises :class:`SceneError`, whose message is one line naming the
offending key or value and what is allowed; the command line turns it into exit status 2.  An
argument of the wrong kind (a string where a :class:`~stickslip.scene.Scene` belongs, an array
where one drive belongs) raises :class:`InputTypeError`, a :class:`SceneError` that is also a
:class:`TypeError`.
"""

from __future__ import annotations


class SceneError(ValueError):
    """A scene (preset, TOML file or ``--set`` override) is invalid.

    Parameters
    ----------
    message : str
        One line naming the offending key or value and the allowed range.
    key : str, optional
        The offending key, when there is one.
    """

    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.key = key


class InputTypeError(SceneError, TypeError):
    """An argument of the wrong kind: the message names the argument, what was given and what
    is allowed.  Both a :class:`SceneError` (exit status 2 on the command line) and a
    :class:`TypeError`.
    """


class SignalError(SceneError):
    """A measured signal (a file or arrays) is unusable: its message is one line naming the
    file, the line or sample, and what is wrong (exit status 2 on the command line)."""


class ResolutionError(RuntimeError):
    """A numerical method cannot resolve the scene at the requested settings.

    The message says what to change (for example a finer grid or a smaller time step).
    """


class ResolutionWarning(RuntimeWarning):
    """A solution was computed, but the grid does not resolve the scene to the solver's
    tolerances (mass near a domain edge, drift held back by a closed edge, or f smeared by the
    grid).  The message names what is off and the scene key to raise or widen.

    A subclass of :class:`RuntimeWarning`, so filters on that still catch it.
    """

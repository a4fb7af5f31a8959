"""Command line: ``stickslip scenes | show | run | fp | analyse | fit | cache``.

Exit status: 0 success, 1 a failure to write the outputs, 2 bad input (one line on stderr
naming the key or value and what is allowed), 130 interrupted by SIGINT, 143 by SIGTERM.
Warnings are one line each, ``stickslip: warning: ...``.

Output: a command writes only its own files into ``--out`` (made if missing; ``.`` works),
each first to a hidden temporary file in that folder, all renamed onto their names at the end
(:class:`~stickslip.cli.output.StagedOutput`).  It removes nothing else; a failed or
interrupted command leaves the folder as it was, earlier outputs of the same names intact.

Modules: :mod:`~stickslip.cli.output` (the ``--out`` checks and every write),
:mod:`~stickslip.cli.scenes` (``scenes``, ``show``), :mod:`~stickslip.cli.run`,
:mod:`~stickslip.cli.fp`, :mod:`~stickslip.cli.measured` (``analyse``, ``fit``),
:mod:`~stickslip.cli.cache` and :mod:`~stickslip.cli.sweep`; each registers its commands'
arguments.  This module holds :func:`main`, the parser and the process's handling of signals,
warnings and errors.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings

from ..errors import ResolutionError, SceneError
from ..interrupt import STOP
from .output import _Hold

# numpy, numba (the kernels), matplotlib (the figures) and the results' code are imported by
# the commands that use them: `show`, `scenes` and `--help` need none of them.

__all__ = ["main", "build_parser", "INTERRUPT_STATUS", "FAST_EXIT"]


class _Parser(argparse.ArgumentParser):
    """argparse with the command line's one-line errors."""

    def error(self, message):  # one line, exit 2
        self.exit(2, f"stickslip: error: {message}\n")


#: The ``--out`` help of the commands that write, with the default folder to fill in.
OUT_HELP = (
    "output folder (default %s, made if missing); the command writes only its own "
    "files there, each replaced whole at the end, and removes nothing"
)


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: every command, each registered by its module."""
    from .. import __version__
    from . import cache, fp, measured, run, scenes, sweep

    parser = _Parser(prog="stickslip", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    scenes.register(sub)
    run.register(sub, OUT_HELP)
    fp.register(sub, OUT_HELP)
    measured.register(sub, OUT_HELP)
    cache.register(sub)
    sweep.register(sub)  # dask is imported only when a sweep runs
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """``warnings.showwarning`` of the command line: ``stickslip: warning: ...``, one line."""
    text = " ".join(str(message).split())
    print(f"stickslip: warning: {text}", file=sys.stderr if file is None else file)


def _outcome(args) -> str:
    """What an interrupted or failed command left in its output folder."""
    staged = getattr(args, "staged", None)
    if staged is not None and staged.committed:
        return f"its outputs in {staged.folder}/ were complete before it"
    if staged is not None and staged.replaced:  # a rename failed part way (e.g. permissions)
        return (
            f"{len(staged.replaced)} outputs in {staged.folder}/ were replaced before it: "
            + ", ".join(p.name for p in staged.replaced)
        )
    return "nothing written, the output folder as it was"


def _quiet_lost_interrupts(previous):
    """A ``sys.unraisablehook`` that drops the KeyboardInterrupt of our signal handler when it
    is raised inside a callback that cannot pass it on (numba's compiler calls Python through
    ctypes): ``STOP`` was set with it and ends the command; other reports go to ``previous``."""

    def hook(unraisable):
        if issubclass(unraisable.exc_type, KeyboardInterrupt) and STOP.is_set():
            return
        previous(unraisable)

    return hook


#: Exit status of an interrupt, 128 + the signal's number.
INTERRUPT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


#: Commands whose process ends with ``os._exit`` once their outputs are written and their
#: streams flushed, skipping the interpreter's slow teardown of numba's and matplotlib's
#: objects (docs/command_speed.md); sweep is left to the usual exit: it may run a dask cluster.
FAST_EXIT = ("run", "fp", "analyse", "fit", "cache")


def main(argv: list[str] | None = None) -> int:
    """The command line (``argv`` None: the process's own, ``sys.argv[1:]``); returns the exit
    status (a process's own command line of a :data:`FAST_EXIT` command ends the process)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    status = _main(args, argv)
    if argv is None and args.command in FAST_EXIT:
        _end_process(status)
    return status


def _end_process(status: int) -> None:
    """Flush stdout and stderr, then end the process at once with ``status``."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said
            pass
    os._exit(status)


def _main(args, argv) -> int:
    """Run the parsed command with the command line's handling of signals, warnings and
    errors; returns the exit status."""
    try:
        if getattr(args, "threads", None) is not None:
            from ..inputs import check_count

            check_count("--threads", args.threads)
    except SceneError as exc:
        print(f"stickslip: error: {exc}", file=sys.stderr)
        return 2
    received: list[int] = []

    def on_signal(signum, frame):
        received.append(signum)
        STOP.set()  # seen at the next kernel call even if this raise is swallowed
        if _Hold.active:
            _Hold.pending.append(signum)
            return
        raise KeyboardInterrupt

    STOP.clear()
    _Hold.pending.clear()
    previous = {s: signal.signal(s, on_signal) for s in INTERRUPT_STATUS}
    shown, unraisable = warnings.showwarning, sys.unraisablehook
    warnings.showwarning = _one_line_warning
    sys.unraisablehook = _quiet_lost_interrupts(unraisable)
    try:
        return args.func(args)
    except (SceneError, ResolutionError) as exc:
        print(f"stickslip: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. a full disk while writing: the folder is left as it was
        print(f"stickslip: error: {' '.join(str(exc).split())}; {_outcome(args)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        signum = received[0] if received else signal.SIGINT
        print(
            f"stickslip: interrupted ({signal.Signals(signum).name}); {_outcome(args)}",
            file=sys.stderr,
        )
        status = INTERRUPT_STATUS.get(signum, 128 + int(signum))
        if argv is None:
            # the process's own command line: end here, so that the interpreter's shutdown
            # cannot change the status (seen: -SIGINT, CPython killing itself as after an
            # unhandled KeyboardInterrupt, with this message already printed); the outputs
            # were settled before this point
            _end_process(status)
        return status
    finally:
        warnings.showwarning, sys.unraisablehook = shown, unraisable
        for s, handler in previous.items():
            signal.signal(s, handler)
        STOP.clear()

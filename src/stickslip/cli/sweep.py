"""``stickslip sweep``: a parameter sweep (:func:`stickslip.sweeps.run_sweep`), its arguments
and its short report."""

from __future__ import annotations

from .scenes import scene_args

#: The solvers of ``--solver`` (:data:`stickslip.sweeps.plan.SOLVERS`, not imported here: the
#: parser loads no numpy).
SOLVERS = ("mc", "fp")


def register(sub) -> None:
    """Add ``sweep`` to the command line's subparsers (dask is imported only when it runs)."""
    p = sub.add_parser("sweep", help="a parameter sweep, one task per point, on dask.distributed")
    scene_args(p)
    p.add_argument(
        "--solver",
        choices=SOLVERS,
        default="mc",
        help="mc: Monte Carlo (as `run`); fp: Fokker-Planck (as `fp`)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a dask scheduler (tcp://HOST:PORT); default a local cluster; "
        "'sequential' runs in this process",
    )
    p.add_argument("--workers", type=int, help="processes of the local cluster (default: cores)")
    p.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for --scheduler (default 10)"
    )
    p.add_argument("--out", required=True, help="output folder (new, or this sweep's to resume)")
    p.add_argument("--no-figures", action="store_true", help="write no figure")
    p.set_defaults(func=sweep_command)


def sweep_command(args) -> int:
    """``stickslip sweep``: run, print a short report; exit 0, or the CLI's status of the
    signal that interrupted it (130 SIGINT, 143 SIGTERM) once the finished points are kept."""
    import signal
    import sys

    from ..sweeps import run_sweep
    from . import INTERRUPT_STATUS

    received: list[int] = []

    def noting(previous):
        def handler(signum, frame):
            received.append(signum)
            return previous(signum, frame)

        return handler

    previous = {s: signal.getsignal(s) for s in INTERRUPT_STATUS}
    for s, handler in previous.items():
        if callable(handler):  # the CLI's handler, which raises KeyboardInterrupt
            signal.signal(s, noting(handler))
    try:
        outcome = run_sweep(
            args.scene,
            list(args.set or []),
            solver=args.solver,
            scheduler=args.scheduler,
            workers=args.workers,
            out=args.out,
            timeout=args.timeout,
            figures=not args.no_figures,
        )
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    table = outcome.table
    if len(table) <= 40:
        scalars = ["slip_count"] if args.solver == "mc" else ["solver_unknowns", "solver_residual"]
        cols = [
            "index",
            *[c for c in table.columns[1 : table.columns.get_loc("status")]],
            "status",
            "stuck_fraction",
            "mean_velocity_over_V",
            *scalars,
            "wall_time",
        ]
        print(table[cols].to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    ok = int((table["status"] == "ok").sum())
    print(
        f"{len(table)} points: {outcome.computed} run now, {outcome.skipped} finished before, "
        f"{outcome.failed} failed now; {ok} ok in total"
    )
    if outcome.interrupted:
        signum = received[0] if received else signal.SIGINT
        print(
            f"stickslip: interrupted ({signal.Signals(signum).name}); the finished points "
            f"are kept in {outcome.out}/ (run the same command to resume)",
            file=sys.stderr,
        )
        return INTERRUPT_STATUS.get(signum, 128 + int(signum))
    print(f"wrote {outcome.out}/")
    return 0

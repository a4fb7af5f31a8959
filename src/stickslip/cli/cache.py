"""``stickslip cache info | clear``: where the compiled kernels are kept, what is there, and
emptying it."""

from __future__ import annotations

import os


def cmd_cache(args) -> int:
    from ..monte_carlo import kernel_cache as cache

    folder = cache.cache_dir()
    if folder is None:
        print(f"kernel cache: off ({cache.ENV_OFF} is set)")
        return 0
    if args.action == "clear":
        n, size = cache.clear(folder)
        print(f"removed {n} cached kernel file(s), {size / 1e6:.1f} MB, from {folder}")
        return 0
    where = f"${cache.ENV_DIR}" if os.environ.get(cache.ENV_DIR) else "the default"
    print(
        f"kernel cache: {folder} ({where}; {cache.ENV_DIR}=DIR moves it, "
        f"{cache.ENV_OFF}=1 turns it off)"
    )
    entries = cache.entries(folder)
    now = cache.versions()
    current = sum(e["current"] for e in entries)
    print(
        f"{len(entries)} kernel(s), {sum(e['bytes'] for e in entries) / 1e6:.1f} MB; "
        f"{current} written by the installed versions (stickslip {now['stickslip']}, numba "
        f"{now['numba']}); entries of other versions are never loaded "
        f"(`stickslip cache clear` removes all)"
    )
    for e in entries:
        state = (
            "current"
            if e["current"]
            else f"other versions (stickslip {e.get('stickslip')}, numba {e.get('numba')})"
            if e["valid"]
            else "unreadable (compiled again when needed)"
        )
        print(f"  {e['path'].name}  {e['bytes'] / 1e3:6.0f} kB  {e.get('created', '?')}  {state}")
        if e.get("structure"):
            print(f"    {e['structure']}")
    return 0


def register(sub) -> None:
    """Add ``cache`` to the command line's subparsers."""
    cache = sub.add_parser(
        "cache",
        help="the cache of compiled kernels: where it is, what it "
        "holds (info), or empty it (clear)",
    )
    cache.add_argument("action", choices=["info", "clear"])
    cache.set_defaults(func=cmd_cache)

"""On-disk cache of the compiled Monte-Carlo kernels, shared by all processes of a user.

A kernel is assembled per scene from closures (:func:`stickslip.monte_carlo.kernels.make_kernel`), and
numba's own ``cache=True`` does not serve closures across processes: numba keys a closure by the
pickle of its cell contents, and a pickled dispatcher carries a random uuid drawn anew in every
process, so every process misses (and adds one more file to the same index). Here a kernel is
keyed instead by a fingerprint of its whole code graph, the same in every process: the byte code,
constants and closure values of the kernel and of every function it reaches through its closure
cells and globals, with the versions of stickslip, numba, llvmlite, numpy and Python, the call
signature, the CPU numba compiles for (``codegen.magic_tuple()``) and the numba settings that
change the generated code (``NUMBA_OPT``, ``NUMBA_BOUNDSCHECK``, ...). A different scene
structure, a changed function or another version gives another key, hence a new compilation.

One entry is one file ``kernel-<key>.nbk``: a header line, a JSON line (versions, the scene
structure it was compiled for, the payload's SHA-256) and numba's serialised compile result.
Entries are written to a temporary file and renamed into place, so two processes filling the
cache at once each write a complete entry, and a reader sees either none or a whole one. An
entry that does not load (truncated, altered, another format) is compiled again and replaced.

Location: ``$STICKSLIP_CACHE_DIR`` if set, else the user's cache folder
(``platformdirs.user_cache_dir("stickslip")``, ``~/.cache/stickslip`` on Linux). Setting
``STICKSLIP_NO_CACHE`` to a non-empty value other than ``0`` turns the disk cache off.
``stickslip cache info`` lists the entries, ``stickslip cache clear`` removes them (only the
``*.nbk`` files this module writes, never other files of the folder).
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import json
import os
import pickle
import sys
import threading
import time
import types
import uuid
import warnings
from pathlib import Path

import numpy as np

#: Version of the entry format; part of the key.
FORMAT = 1
MAGIC = b"stickslip-kernel-cache\n"
SUFFIX = ".nbk"
ENV_DIR = "STICKSLIP_CACHE_DIR"
ENV_OFF = "STICKSLIP_NO_CACHE"

_lock = threading.Lock()
#: Counts of this process: ``hits`` (loaded from disk), ``misses`` (compiled: no entry),
#: ``corrupt`` (an entry that did not load, compiled again), ``saved``, ``save_errors``,
#: ``uncachable`` (numba refused to serialise the result).
_stats = dict.fromkeys(("hits", "misses", "corrupt", "saved", "save_errors", "uncachable"), 0)
_warned_save = False
#: Called with (reason, folder) before a kernel is compiled for want of an entry (see
#: :func:`notify_compiles`); reason is "missing" or "unreadable".
_on_compile = None


class CacheWarning(UserWarning):
    """The kernel cache could not be written; kernels are compiled in every process."""


def stats() -> dict[str, int]:
    """This process's cache counts (see ``_stats``): a copy."""
    with _lock:
        return dict(_stats)


def _count(name: str) -> None:
    with _lock:
        _stats[name] += 1


@contextlib.contextmanager
def notify_compiles(callback):
    """Within the block, call ``callback(reason, folder)`` before each kernel compilation that
    the cache could not spare (reason "missing" or "unreadable"); the command line tells the
    user why the command waits."""
    global _on_compile
    previous, _on_compile = _on_compile, callback
    try:
        yield
    finally:
        _on_compile = previous


def _miss(name: str, reason: str, folder: Path) -> None:
    _count(name)
    if _on_compile is not None:
        _on_compile(reason, folder)


def cache_dir() -> Path | None:
    """The folder of the kernel cache, or None when it is turned off (``STICKSLIP_NO_CACHE``)."""
    if os.environ.get(ENV_OFF, "") not in ("", "0"):
        return None
    env = os.environ.get(ENV_DIR)
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("stickslip", appauthor=False))


def versions() -> dict[str, str]:
    """What every key depends on besides the code: the versions of the compiling stack."""
    import llvmlite
    import numba

    from .. import __version__

    return {
        "format": str(FORMAT),
        "stickslip": __version__,
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "numpy": np.__version__,
        "python": f"{sys.implementation.cache_tag}{getattr(sys, 'abiflags', '')}",
    }


# ---------------------------------------------------------------------------------------------
# fingerprint of a kernel's code graph
# ---------------------------------------------------------------------------------------------


class _Unknown(Exception):
    """A value in the code graph with no stable description: the kernel is not cached."""


def fingerprint(function) -> str | None:
    """Hex SHA-256 of a numba dispatcher's code graph, the same in every process.

    Covers the byte code, constants, defaults and closure values of ``function`` and of every
    dispatcher or Python function reachable through closure cells, globals and defaults; modules
    by name, numbers and strings by value, arrays by dtype, shape and bytes. Returns None if the
    graph holds a value without a stable description (such a kernel is not cached on disk).
    """
    h = hashlib.sha256()
    try:
        _walk(function, h, {})
    except _Unknown:
        return None
    return h.hexdigest()


def _token(h, *parts) -> None:
    for part in parts:
        b = part if isinstance(part, bytes) else str(part).encode()
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)


def _walk(obj, h, seen: dict) -> None:
    from numba.core import types as nbtypes
    from numba.core.dispatcher import Dispatcher
    from numba.core.extending import _Intrinsic as Intrinsic

    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes)):
        _token(h, type(obj).__name__, repr(obj))
    elif isinstance(obj, (np.generic,)):
        _token(h, "np", type(obj).__name__, repr(obj.item()))
    elif isinstance(obj, np.ndarray):
        _token(h, "array", obj.dtype.str, obj.shape, hashlib.sha256(obj.tobytes()).hexdigest())
    elif isinstance(obj, (tuple, list, frozenset, set)):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        _token(h, type(obj).__name__, len(items))
        for item in items:
            _walk(item, h, seen)
    elif isinstance(obj, dict):
        _token(h, "dict", len(obj))
        for k in sorted(obj, key=repr):
            _walk(k, h, seen)
            _walk(obj[k], h, seen)
    elif isinstance(obj, types.ModuleType):
        _token(h, "module", obj.__name__)
    elif isinstance(obj, (Dispatcher, types.FunctionType, types.CodeType)):
        if id(obj) in seen:  # shared or recursive: a back reference by visit order
            _token(h, "ref", seen[id(obj)])
            return
        seen[id(obj)] = len(seen)
        if isinstance(obj, Dispatcher):
            _token(h, "dispatcher", type(obj).__name__)
            _walk(obj.targetoptions, h, seen)
            _walk(obj.locals, h, seen)
            _walk(obj.py_func, h, seen)
        elif isinstance(obj, types.CodeType):
            _token(
                h,
                "code",
                obj.co_code,
                obj.co_argcount,
                obj.co_kwonlyargcount,
                obj.co_flags & _SEMANTIC_FLAGS,
                obj.co_names,
                obj.co_varnames,
                obj.co_freevars,
                obj.co_cellvars,
            )
            _walk(obj.co_consts, h, seen)
        else:
            _token(h, "function", obj.__module__, obj.__qualname__)
            _walk(obj.__code__, h, seen)
            _walk(obj.__defaults__, h, seen)
            _walk(obj.__kwdefaults__, h, seen)
            cells = obj.__closure__ or ()
            try:
                values = [c.cell_contents for c in cells]
            except ValueError:  # an empty cell
                raise _Unknown("empty closure cell") from None
            _walk(tuple(values), h, seen)
            # the globals the code names (names of attributes too: over-inclusion is harmless)
            for name in _global_names(obj.__code__):
                if name in obj.__globals__:
                    _token(h, "global", name)
                    _walk(obj.__globals__[name], h, seen)
    elif isinstance(obj, Intrinsic):  # a numba intrinsic: the function that generates it
        _token(h, "intrinsic", obj._name)
        _walk(obj._defn, h, seen)
    elif isinstance(obj, type):
        _token(h, "type", obj.__module__, obj.__qualname__)
    elif isinstance(obj, nbtypes.Type):
        _token(h, "nbtype", str(obj))
    elif isinstance(obj, (types.BuiltinFunctionType, np.ufunc)):
        _token(h, "builtin", getattr(obj, "__module__", None), obj.__name__)
    else:
        raise _Unknown(type(obj).__name__)


#: The code flags that change what a function means (varargs, generators, coroutines). The
#: others are left out: CO_OPTIMIZED and CO_FUTURE_ANNOTATIONS of a kernel's code were seen to
#: change within one process (under cProfile), which would only cost a needless compilation.
_SEMANTIC_FLAGS = (
    inspect.CO_VARARGS
    | inspect.CO_VARKEYWORDS
    | inspect.CO_GENERATOR
    | inspect.CO_COROUTINE
    | inspect.CO_ITERABLE_COROUTINE
    | inspect.CO_ASYNC_GENERATOR
)


def _global_names(code) -> list[str]:
    names = list(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names += _global_names(const)
    return names


# ---------------------------------------------------------------------------------------------
# the numba cache object attached to a kernel's dispatcher
# ---------------------------------------------------------------------------------------------


_kernels: dict[tuple, object] = {}
_kernels_lock = threading.Lock()


def shared_kernel(kernel, structure: tuple):
    """The process's one copy of a freshly assembled (not yet compiled) kernel, disk-cached.

    Every kernel maker (:func:`stickslip.monte_carlo.kernels.make_kernel`, the fixed-step baseline of
    :mod:`stickslip.monte_carlo.fixed_step`) ends here. Kernels with the same :func:`fingerprint` are the
    same kernel: the first one is kept for the process and given the disk entry of its
    fingerprint (:func:`attach`: loaded, or compiled and saved, at its first call). A kernel
    whose code graph has no fingerprint is kept per ``structure`` and compiled in every process.

    Parameters
    ----------
    kernel : numba dispatcher
        The kernel just assembled.
    structure : tuple
        What it was assembled for (e.g. :func:`stickslip.monte_carlo.kernels.kernel_structure`), shown by
        ``stickslip cache info``.

    Returns
    -------
    numba dispatcher
        ``kernel``, or the equal one this process made before.
    """
    code = fingerprint(kernel)
    key = ("code", code) if code is not None else ("structure", structure)
    with _kernels_lock:
        if key in _kernels:
            return _kernels[key]
        if code is not None:
            attach(kernel, code, repr(structure))
        _kernels[key] = kernel
    return kernel


def attach(dispatcher, key: str, description: str = "") -> bool:
    """Give ``dispatcher`` (not compiled yet) the disk cache under ``key``; False if it is off."""
    folder = cache_dir()
    if folder is None:
        return False
    dispatcher._cache = KernelCache(folder, key, description)
    return True


def _prepare(target_context) -> None:
    """What rebuilding a compiled kernel needs of numba's target: its runtime (NRT) symbols.

    numba's own cache calls ``target_context.refresh()``, which loads every typing and lowering
    registry (and imports scipy.linalg for BLAS): measured 0.35 s of CPU against 0.07 s for the
    whole load without it. A compilation later in the process refreshes the context itself.
    """
    try:
        from numba.core.runtime import rtsys
    except ImportError:  # another numba layout: the full refresh
        target_context.refresh()
        return
    rtsys.initialize(target_context)


def _entry_name(key: str, sig, magic_tuple) -> str:
    from numba.core import config

    h = hashlib.sha256()
    # numba settings that change the generated code (NUMBA_OPT, NUMBA_BOUNDSCHECK, ...)
    settings = [
        getattr(config, name, None)
        for name in (
            "OPT",
            "BOUNDSCHECK",
            "DEBUGINFO_DEFAULT",
            "ENABLE_AVX",
            "CPU_NAME",
            "CPU_FEATURES",
        )
    ]
    _token(
        h, key, str(sig), repr(magic_tuple), json.dumps(versions(), sort_keys=True), repr(settings)
    )
    return f"kernel-{h.hexdigest()[:40]}{SUFFIX}"


def _read_entry(path: Path) -> tuple[dict, bytes]:
    """(header, payload) of an entry; ValueError if it is not a complete entry of this format."""
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise ValueError("not a stickslip kernel cache entry")
    line_end = data.index(b"\n", len(MAGIC))
    header = json.loads(data[len(MAGIC) : line_end])
    payload = data[line_end + 1 :]
    if len(payload) != header["size"] or hashlib.sha256(payload).hexdigest() != header["sha256"]:
        raise ValueError("payload does not match its checksum")
    return header, payload


class KernelCache:
    """numba's cache interface (``load_overload``/``save_overload``) over one entry per signature.

    Parameters
    ----------
    folder : Path
        The cache folder.
    key : str
        The kernel's fingerprint (:func:`fingerprint`).
    description : str
        What the entry was compiled for (the scene structure), shown by ``stickslip cache info``.
    """

    def __init__(self, folder: Path, key: str, description: str = ""):
        self._folder = Path(folder)
        self._key = key
        self._description = description

    @property
    def cache_path(self) -> str:
        return str(self._folder)

    def enable(self):
        pass

    def disable(self):
        pass

    def flush(self):
        pass

    def load_overload(self, sig, target_context):
        """The compile result of entry ``sig``, or None (no entry, or one that does not load)."""
        from numba.core.compiler import CompileResult

        _prepare(target_context)
        path = self._folder / _entry_name(self._key, sig, target_context.codegen().magic_tuple())
        try:
            header, payload = _read_entry(path)
        except (FileNotFoundError, NotADirectoryError):
            _miss("misses", "missing", self._folder)
            return None
        except (OSError, ValueError, KeyError):
            _miss("corrupt", "unreadable", self._folder)
            return None
        try:
            reduced = pickle.loads(payload)
            cres = CompileResult._rebuild(target_context, *reduced)
        except Exception:  # checksum right but numba cannot rebuild it: compile anew
            _miss("corrupt", "unreadable", self._folder)
            return None
        _count("hits")
        return cres

    def save_overload(self, sig, cres):
        """Write the entry of ``sig`` atomically (temporary file, then rename)."""
        global _warned_save
        from numba.core.serialize import dumps

        if any(not x.can_cache for x in cres.lifted) or cres.library.has_dynamic_globals:
            _count("uncachable")
            return
        payload = dumps(cres._reduce())
        header = dict(
            versions(),
            fingerprint=self._key,
            created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            structure=self._description,
            signature=str(sig),
            size=len(payload),
            sha256=hashlib.sha256(payload).hexdigest(),
        )
        path = self._folder / _entry_name(self._key, sig, cres.codegen.magic_tuple())
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
        try:
            self._folder.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as fh:
                fh.write(MAGIC + json.dumps(header).encode() + b"\n" + payload)
            os.replace(tmp, path)
        except OSError as exc:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass
            _count("save_errors")
            if not _warned_save:
                _warned_save = True
                warnings.warn(
                    f"kernel cache {str(self._folder)!r} not written ({exc}); kernels "
                    f"are compiled in every process (set {ENV_DIR} to a writable "
                    "folder)",
                    CacheWarning,
                    stacklevel=2,
                )
            return
        _count("saved")


# ---------------------------------------------------------------------------------------------
# listing and clearing (``stickslip cache info | clear``)
# ---------------------------------------------------------------------------------------------


def entries(folder: Path | None = None) -> list[dict]:
    """The entries in the cache folder: ``path``, ``bytes``, ``current`` (written by these
    versions), ``valid`` and the header fields (versions, structure, created)."""
    folder = cache_dir() if folder is None else Path(folder)
    if folder is None or not folder.is_dir():
        return []
    now = versions()
    out = []
    for path in sorted(folder.glob(f"kernel-*{SUFFIX}")):
        try:
            header, _ = _read_entry(path)
            valid = True
        except (OSError, ValueError, KeyError):
            header, valid = {}, False
        try:
            size = path.stat().st_size
        except OSError:  # removed meanwhile
            continue
        current = valid and all(header.get(k) == v for k, v in now.items())
        out.append(dict(header, path=path, bytes=size, valid=valid, current=current))
    return out


def clear(folder: Path | None = None) -> tuple[int, int]:
    """Remove the cache's entries (and temporary files left by killed writers).

    Only files named as this module names them are removed. Returns (files, bytes) removed.
    """
    folder = cache_dir() if folder is None else Path(folder)
    if folder is None or not folder.is_dir():
        return 0, 0
    n = size = 0
    paths = [*folder.glob(f"kernel-*{SUFFIX}"), *folder.glob(f".kernel-*{SUFFIX}.*.tmp")]
    for path in paths:
        try:
            s = path.stat().st_size
            path.unlink()
        except OSError:
            continue
        n, size = n + 1, size + s
    return n, size

"""What a command writes, and how: the ``--out`` folder's checks (:func:`check_out_dir`), the
staged outputs renamed into place at the end (:class:`StagedOutput`, :func:`staged_output`),
single files replaced whole (:func:`write_atomic`), JSON (:func:`write_json`) and the sensor's
CSV (:func:`write_signal`).

A command writes only its own files, each first to a hidden temporary file in the target
folder, then renamed onto its name (``os.replace``: the old file or the new one, never a mix).
It removes nothing else; a failed or interrupted command leaves the folder as it was.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from ..errors import SceneError
from ..interrupt import STOP

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "check_out_dir",
    "StagedOutput",
    "staged_output",
    "write_atomic",
    "write_json",
    "json_text",
    "write_signal",
]


def check_out_dir(out: Path) -> None:
    """Refuse, before any work, an output path that cannot become a writable folder.

    ``out`` may exist (a folder) or not (its missing folders are made when the outputs are
    written); the nearest existing folder on its path must be writable.
    """
    if out.exists() and not out.is_dir():
        raise SceneError(
            f"--out {str(out)!r} is a file: it must be a folder (new or existing)", "--out"
        )
    here = out.absolute()
    while not here.exists():
        here = here.parent
    if not here.is_dir():
        raise SceneError(
            f"--out {str(out)!r}: {str(here)!r} on its path is a file, not a folder", "--out"
        )
    if not os.access(here, os.W_OK | os.X_OK):
        raise SceneError(f"--out {str(out)!r}: the folder {str(here)!r} is not writable", "--out")


class _Hold:
    """While ``active``, the command line's signal handler records SIGINT/SIGTERM in
    ``pending`` instead of raising (see :func:`_signals_held`)."""

    active = False
    pending: list[int] = []


@contextmanager
def _signals_held():
    """Hold SIGINT and SIGTERM until the end of the block, then raise KeyboardInterrupt for
    them: the renames of one command's outputs are not split by an interrupt.  (A Python-level
    hold: blocking the signal in this thread would not stop another thread receiving it.)"""
    _Hold.active = True
    try:
        yield
    finally:
        _Hold.active = False
    if _Hold.pending:
        _Hold.pending.clear()
        raise KeyboardInterrupt


def _file_mode() -> int:
    """The permissions ``open()`` gives a new file under the current umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


class StagedOutput:
    """The files one command writes into its output folder.

    Every output is first written to a hidden temporary file in the folder itself
    (:meth:`path`); :meth:`commit` renames them all onto their names (``os.replace``: each
    file is the old one or the new one, never a mix) with SIGINT/SIGTERM held.  Nothing else in
    the folder is touched; until :meth:`commit`, earlier outputs of the same names are intact.
    """

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._temps: dict[str, Path] = {}
        self.replaced: list[Path] = []  # outputs renamed into place so far
        self.committed = False

    def path(self, name: str) -> Path:
        """The temporary file to write the output ``name`` to (its suffix kept, so writers
        that choose a format from it, such as matplotlib, work)."""
        if name in self._temps or Path(name).name != name or name.startswith("."):
            raise ValueError(f"output name {name!r}: must be a new plain file name")
        stem, suffix = os.path.splitext(name)
        fd, tmp = tempfile.mkstemp(prefix=f".{stem}.", suffix=f".partial{suffix}", dir=self.folder)
        os.close(fd)
        self._temps[name] = Path(tmp)
        return Path(tmp)

    def commit(self) -> list[Path]:
        """Rename every temporary file onto its output name; returns the output paths.

        Raises
        ------
        SceneError
            An output name is an existing folder (nothing is renamed then).
        """
        for name in self._temps:
            target = self.folder / name
            if target.is_dir() and not target.is_symlink():
                raise SceneError(
                    f"--out {str(self.folder)!r}: {name!r} there is a folder; "
                    "move it away or choose another --out",
                    "--out",
                )
        mode = _file_mode()
        for tmp in self._temps.values():
            os.chmod(tmp, mode)  # mkstemp makes 0600; an output gets the usual permissions
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        with _signals_held():
            for name, tmp in list(self._temps.items()):
                os.replace(tmp, self.folder / name)
                del self._temps[name]
                self.replaced.append(self.folder / name)
            self.committed = True
        return list(self.replaced)

    def discard(self) -> None:
        """Remove the temporary files not yet renamed."""
        for tmp in self._temps.values():
            tmp.unlink(missing_ok=True)
        self._temps.clear()


@contextmanager
def staged_output(out: Path):
    """Yield a :class:`StagedOutput` for the folder ``out``, committed when the block ends
    without an error.

    Missing folders of ``out`` are made; on an error or an interrupt the temporary files are
    removed, and so are the folders this made (when still empty), so a failed command leaves
    the file system as it was.
    """
    if STOP.is_set():  # a signal whose KeyboardInterrupt was lost in a callback
        raise KeyboardInterrupt
    out = Path(out)
    made = []
    here = out
    while not here.exists():
        made.append(here)
        here = here.parent
    out.mkdir(parents=True, exist_ok=True)
    staged = StagedOutput(out)
    try:
        yield staged
        staged.commit()
    finally:
        staged.discard()
        if not staged.committed:
            for folder in made:  # deepest first
                try:
                    folder.rmdir()
                except OSError:
                    break


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Create or replace ``path`` whole: ``write(tmp)`` fills a temporary file beside it, which
    is then renamed onto ``path`` (its missing folders are made)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb+") as fh:  # on disk before the name points at it
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode())  # mkstemp's 0600 -> what open() would have given
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def json_text(obj: Any) -> str:
    """``obj`` as the JSON text of the outputs (plain data, indent 1, no NaN)."""
    from ..jsondata import to_json_data

    return json.dumps(to_json_data(obj), indent=1, allow_nan=False) + "\n"


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` to ``path`` as :func:`json_text`."""
    Path(path).write_text(json_text(obj))


def write_signal(path: Path, trace: np.ndarray, columns=None) -> None:
    """The sensor's signal as CSV: a header line of ``columns`` (t,theta,torque), then one sample
    per line (t in s, theta in rad, the spring torque k x in N m, the shortest decimal that reads
    back exactly);
    ``numpy.loadtxt(path, delimiter=",", skiprows=1)``, ``pandas.read_csv(path)`` and
    ``stickslip analyse`` read it.

    ``trace`` has one column per name in ``columns``, in that order. The lines are made column
    by column (``repr`` of each list, then joined), the fastest of the writers measured
    (docs/command_speed.md).
    """
    import numpy as np

    if columns is None:
        from ..results import SENSOR_COLUMNS as columns
    trace = np.asarray(trace, dtype=float)
    if trace.ndim != 2 or trace.shape[1] != len(columns):
        raise ValueError(
            f"trace of shape {trace.shape}: must have one column per name in {list(columns)}"
        )
    cells = [map(repr, trace[:, j].tolist()) for j in range(len(columns))]
    with open(path, "w", newline="") as fh:
        fh.write(",".join(columns) + "\n")
        if len(trace):
            fh.write("\n".join(map(",".join, zip(*cells))))
            fh.write("\n")

"""Output paths: an existing file is replaced only when asked, never an input and never a file
another process has open; new files appear in one step, and an HDF5 file is never truncated.

HDF5 truncates a file it creates *before* it takes its lock, so creating over a file that a run
is writing empties that run's file. Here a new HDF5 file is created with ``O_EXCL``, or, to
replace a file (``overwrite``), written next to it and renamed over it while an exclusive
``flock`` shows that no other process has the old one open (HDF5's own locks are ``flock``
locks: a writer holds LOCK_EX, a locking reader LOCK_SH). Without ``fcntl`` (Windows) the
open-file checks are skipped.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import h5py

from jaxpd.checks import require, require_flag

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

_OVERWRITE_HINT = "pass --overwrite (overwrite=True in Python) to replace it"


def _flock(path: Path, operation: int):
    """An open descriptor of ``path`` holding the lock ``operation`` (non-blocking), or None if
    another open file holds a conflicting one."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, operation | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def being_written(path) -> bool:
    """Whether an HDF5 writer (any process, this one included) has ``path`` open; False if it does not exist."""
    if fcntl is None or not Path(path).is_file():
        return False
    fd = _flock(Path(path), fcntl.LOCK_SH)
    if fd is None:
        return True
    os.close(fd)
    return False


@contextlib.contextmanager
def _unused(path: Path, what: str):
    """Hold an exclusive lock on ``path`` for the body; ValueError if another process has it open."""
    fd = None if fcntl is None or not path.exists() else _flock(path, fcntl.LOCK_EX)
    require(fd is not None or fcntl is None or not path.exists(),
            f"{what} {path} is open in another process (a run still writing it?): it is not replaced")
    try:
        yield
    finally:
        if fd is not None:
            os.close(fd)


def _same_file(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _probe(directory: Path, what: str, path: Path) -> None:
    """ValueError unless a file can be created in ``directory``."""
    try:
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".jaxpd-probe-")
    except OSError as err:
        raise ValueError(f"{what} {path}: directory {directory} is not writable ({err.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def check_output(path, *, overwrite: bool = False, inputs=(), what: str = "output file") -> Path:
    """``path`` as a Path, if a new file may be written there; ValueError naming it otherwise.

    Refused: a missing or unwritable directory, a directory, one of the files ``inputs``, and an
    existing file unless ``overwrite`` (even then one that an HDF5 writer has open). ``what``
    names the file in the message (e.g. "XDMF file").
    """
    require_flag("overwrite", overwrite)
    path = Path(path)
    require(path.parent.is_dir(), f"{what} {path}: directory {path.parent} does not exist")
    require(not path.is_dir(), f"{what} {path} is a directory: give a file name")
    for source in map(Path, inputs):
        require(not _same_file(path, source), f"{what} {path} is the input file {source}: choose another name")
    if os.path.lexists(path):
        require(overwrite, f"{what} {path} exists: {_OVERWRITE_HINT}")
        require(not being_written(path), f"{what} {path} is being written by another process: it is not replaced")
    _probe(path.parent, what, path)
    return path


def _temporary(path: Path) -> Path:
    """A new empty file next to ``path`` (same directory, so a rename onto ``path`` is atomic),
    with the permissions a plain new file gets (0666 less the umask)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    return Path(tmp)


def create_hdf5(path, *, overwrite: bool = False) -> h5py.File:
    """A new HDF5 file at ``path``, open for writing (HDF5 holds its lock until it is closed).

    Checked as :func:`check_output`. A new name is created with ``O_EXCL`` (never truncating a
    file that appeared meanwhile); an existing file (``overwrite``) is replaced by a new file
    renamed over it while no other process has it open.
    """
    path = check_output(path, overwrite=overwrite)
    if not os.path.lexists(path):
        try:
            return h5py.File(path, "x")
        except FileExistsError:
            raise ValueError(f"output file {path} exists: {_OVERWRITE_HINT}") from None
        except OSError as err:
            raise ValueError(f"output file {path} cannot be created ({err.strerror or err})") from None
    with _unused(path, "output file"):
        tmp = _temporary(path)
        f = None
        try:
            f = h5py.File(tmp, "w")
            os.replace(tmp, path)
        except BaseException:
            if f is not None:
                f.close()
            tmp.unlink(missing_ok=True)
            raise
    return f


def write_replacing(path: Path, write) -> None:
    """Write ``path`` in one step: ``write(tmp)`` fills a temporary file next to it, which is then
    renamed onto ``path`` (readers see the old file or the new one, never a part)."""
    tmp = _temporary(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise

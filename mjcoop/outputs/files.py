"""Output files written whole or not at all (CSV traces, PNG figures, JSON reports, CAN
logs, .rrd recordings).

Every output goes to a temporary file beside its target, named ``.NAME.partial-PID``
(hidden, obviously disposable, and on the same file system so that the final
:func:`os.replace` is atomic), created with the mode ``open()`` would give (the umask's,
not ``mkstemp``'s 0600). On success it is renamed onto the target; on any exception,
including an interrupt, it is removed. A process killed with SIGKILL cannot clean up:
its ``.NAME.partial-PID`` stays, and the next run that writes NAME (or checks it before
a run, :func:`check_target`) removes every such file whose process is gone.

Outputs are created only in directories that exist; an output directory (``--out``) is
created, without parents, only when the files are written, after the run succeeded.
"""

from __future__ import annotations

import contextlib
import glob
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from mjcoop.errors import InputError

PARTIAL = ".partial-"


def partial_path(target: Path) -> Path:
    """This process's temporary file for ``target``."""
    return target.with_name(f".{target.name}{PARTIAL}{os.getpid()}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # someone else's process (or nothing we may judge): leave its file
    return True


def clean_partials(target: Path) -> list[Path]:
    """Remove the ``.NAME.partial-PID`` files beside ``target`` left by processes that
    no longer run (killed while writing). Returns what was removed."""
    removed = []
    pattern = str(target.with_name(f".{glob.escape(target.name)}{PARTIAL}*"))
    for name in glob.glob(pattern):
        pid = name.rsplit(PARTIAL, 1)[1]
        if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
            continue
        try:
            os.unlink(name)
            removed.append(Path(name))
        except OSError:
            pass
    return removed


def _create(path: Path) -> None:
    """Create ``path`` empty with open()'s mode (0666 less the umask)."""
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666))


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``target`` (already created, empty) to write to by
    name; rename it onto ``target`` when the block ends normally, remove it otherwise.
    The directory must exist."""
    target = Path(target)
    clean_partials(target)
    tmp = partial_path(target)
    _create(tmp)
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(target: str | os.PathLike, mode: str = "w", **kwargs):
    """``open()`` a temporary file beside ``target``; renamed onto it on success."""
    with atomic_path(target) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh


def check_writable_dir(directory: Path, option: str) -> None:
    """``directory`` exists and a file can be created in it (tried, then removed)."""
    try:
        with tempfile.TemporaryFile(dir=directory):
            pass
    except OSError as exc:
        raise InputError(f"{option}: cannot write in {directory}: {exc.strerror}") from None


def check_target(path: Path, option: str, suffix: str | None = None) -> None:
    """Before a run: ``path`` can be written (its directory exists and is writable, it is
    not a directory, the suffix is right); stale partial files of it are removed."""
    if suffix is not None and path.suffix.lower() != suffix:
        raise InputError(f"{option}: the file name must end in {suffix}, got {path.name}")
    if not path.parent.is_dir():
        raise InputError(f"{option}: directory {path.parent} does not exist")
    if path.is_dir():
        raise InputError(f"{option}: {path} is a directory")
    check_writable_dir(path.parent, option)
    clean_partials(path)


def check_out_dir(directory: Path, option: str = "--out") -> None:
    """Before a run: an output directory that exists and is writable, or one that can be
    created (its parent exists and is writable). Nothing is created here."""
    if directory.exists():
        if not directory.is_dir():
            raise InputError(f"{option}: {directory} exists and is not a directory")
        check_writable_dir(directory, option)
        return
    parent = directory.parent
    if not parent.is_dir():
        raise InputError(f"{option}: cannot create {directory}: directory {parent} does not exist")
    try:  # what mkdir will need, tried and undone
        os.rmdir(tempfile.mkdtemp(dir=parent, prefix=".mjcoop-check-"))
    except OSError as exc:
        raise InputError(f"{option}: cannot create {directory}: {exc.strerror}") from None


def make_out_dir(directory: Path) -> Path:
    """Create the output directory (not its parents) when the files are written."""
    directory = Path(directory)
    directory.mkdir(exist_ok=True)
    return directory

"""Atomic file output: a file is either written whole or not at all."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from psidesign.errors import DesignError


def write_atomically(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Write a file through a temporary name in the same folder, then rename it into place.

    Parameters
    ----------
    path : path-like
        The file to create or replace.
    write : callable
        Called with the temporary path; it writes the content there.

    Raises
    ------
    DesignError
        If the folder does not exist or cannot be written, or ``path`` is a folder; an existing
        file is left untouched.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise DesignError(f"{target}: cannot write: folder '{folder}' does not exist")
    if target.is_dir():
        raise DesignError(f"{target}: cannot write: it is a folder; name a file")
    try:
        handle, temporary = tempfile.mkstemp(prefix=f".{target.name}.", dir=folder)
    except OSError as error:
        raise DesignError(f"{target}: cannot write: {error.strerror}") from None
    os.close(handle)
    temporary = Path(temporary)
    umask = os.umask(0)
    os.umask(umask)
    try:
        write(temporary)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes it private; give it the usual mode
        os.replace(temporary, target)
    finally:
        temporary.unlink(missing_ok=True)
    return target


def writable_folder(path: str | os.PathLike, option: str) -> Path:
    """The folder ``path``, made (with its parents) if need be, once it is known that files can
    be written into it: checked before any work is done, so that nothing computed is lost to a
    folder that cannot take it.

    Parameters
    ----------
    path : path-like
        The folder.
    option : str
        What named it (``--out``, ``--calibration-dir``, ``$PSISIM_CALIBRATION_DIR``), for the
        message.

    Raises
    ------
    DesignError
        When ``path`` is a file, or the folder cannot be made or written into.
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise DesignError(f"{option} {folder}: is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass  # the permission bits do not tell root, nor a read-only file system: a file does
    except OSError as error:
        raise DesignError(f"{option} {folder}: cannot write there ({error.strerror})") from None
    return folder


@contextlib.contextmanager
def written_together(folder: str | os.PathLike) -> Iterator[Path]:
    """A temporary folder beside ``folder`` to write a set of files into; when the block ends
    without an error they are moved into ``folder`` (made if need be), else all are discarded,
    so that a failure part-way loses nothing ``folder`` had and adds nothing to it. A ``folder``
    that is a file, or beside which nothing can be written, is refused before the block runs."""
    target = Path(folder)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise DesignError(f"{target}: cannot write: folder '{parent}' does not exist")
    if target.exists() and not target.is_dir():
        raise DesignError(f"{target}: cannot write: it is a file, not a folder")
    try:
        aside_folder = tempfile.TemporaryDirectory(prefix=f".{target.name}-", dir=parent)
    except OSError as error:
        raise DesignError(f"{target}: cannot write in '{parent}' ({error.strerror})") from None
    with aside_folder as aside:
        yield Path(aside)
        target.mkdir(exist_ok=True)
        for path in Path(aside).iterdir():
            os.replace(path, target / path.name)

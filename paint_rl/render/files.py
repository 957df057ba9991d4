"""Atomic file writes: a file is either its old self or its complete new self, never half-written."""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import torch

__all__ = ["check_writable", "torch_save_atomic", "write_atomic", "write_text_atomic"]


def _umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """``write(fh)`` into ``path.name.XXXX.tmp`` beside ``path``, flushed to disk and renamed into
    place (:func:`os.replace`); the temporary file is removed on any error. The file gets the
    permissions of any new file under the umask (``mkstemp`` alone makes it owner-only)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def torch_save_atomic(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` to ``path``, atomically (:func:`write_atomic`): a policy exported into a
    shared install gets the umask's permissions, so its other users can read it."""
    return write_atomic(path, lambda fh: torch.save(obj, fh))


def write_text_atomic(path: str | Path, text: str) -> Path:
    """``text`` (UTF-8) to ``path``, atomically: a report is never left half-written."""
    return write_atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def check_writable(path: str | Path, option: str = "--out", *, folder: bool = False) -> Path:
    """Check, before a long job, that its result file ``path`` (``folder=True``: a folder for its
    files) can be written; returns it.

    Refuses a folder in place of the file (a file in place of the folder), and a place where no
    file can be made (a file where a parent folder should be, a read-only folder), with one
    :class:`OSError` naming the path and the ``option`` it came from. Leaves nothing behind: a
    probe file is made and removed at once in the nearest folder that exists, and missing folders
    are left to the writer to make."""
    path = Path(path)
    if not folder and path.is_dir():
        raise OSError(f"{option} {path}: is a folder, not a file")
    if folder and path.exists() and not path.is_dir():
        raise OSError(f"{option} {path}: is a file, not a folder")
    nearest = path.absolute() if folder else path.absolute().parent
    while not nearest.exists() and nearest != nearest.parent:
        nearest = nearest.parent
    try:
        if not nearest.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, f"{nearest} is not a folder")
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=nearest)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OSError(
            f"{option} {path}: cannot write {'there' if folder else 'a file there'} ({exc.strerror or exc})"
        ) from None
    return path

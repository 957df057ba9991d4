"""The painter's output folder: what may be replaced, and the final move that never loses a file.

* :func:`check_out_dir` (before painting): refuses an ``--out`` that is or contains the input or
  the current folder, an existing folder without ``--overwrite``, and (even with ``--overwrite``)
  one that the painter did not make (anything but its own output files, or no ``metrics.json``)
  unless ``force``; it also makes sure the parent folder is writable, so that a read-only or
  missing place fails before the painting, not after.
* :func:`snapshot` + :func:`publish` (after painting): the finished folder replaces ``out_dir``
  only if ``out_dir`` is still what it was when painting began (absent, or the same folder). A
  folder that appeared meanwhile (another painter, the user) is left untouched, and the new
  painting is kept beside it (``NAME-2``, ``NAME-3``, ...) with a :class:`OutputConflict` naming both.
* :func:`json_safe`: metrics with ``inf``/``nan`` (the PSNR of a perfect painting) as ``null``, so
  that ``metrics.json`` is JSON.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["OUTPUT_FILES", "OutputConflict", "check_out_dir", "json_safe", "publish", "snapshot"]

#: What a painter's output folder holds.
OUTPUT_FILES = frozenset({"painting.png", "strokes.npz", "painting.svg", "timelapse.gif", "metrics.json"})


class OutputConflict(FileExistsError):
    """The output folder appeared or changed while painting; the new painting was kept elsewhere."""


def _contains(folder: Path, path: Path) -> bool:
    return folder == path or folder in path.parents


def check_out_dir(
    out: str | Path, *, inputs: tuple[str | Path, ...] = (), overwrite: bool = False, force: bool = False
) -> None:
    """Refuse (``ValueError``, or ``OSError`` for an unwritable place) an output folder that
    painting into would destroy something; see the module's docstring."""
    out = Path(out)
    where = out.resolve()
    for p in inputs:
        src = Path(p).resolve()
        if _contains(where, src):
            raise ValueError(
                f"{out}: holds the input {p}; replacing it would delete the input (choose another --out)"
            )
    if _contains(where, Path.cwd().resolve()):
        raise ValueError(f"{out}: is (or holds) the current folder; choose another --out")
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        if not overwrite:
            raise ValueError(
                f"{out}: already exists and is not a folder (pass --overwrite --force to replace it)"
            )
        if not force:
            raise ValueError(f"{out}: is a file, not a painter's output folder (pass --force to replace it)")
    elif out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ValueError(
                f"{out}: already exists and is not an empty folder (pass --overwrite to replace it)"
            )
        names = {p.name for p in out.iterdir()}
        if not force and ("metrics.json" not in names or not names <= OUTPUT_FILES):
            foreign = sorted(names - OUTPUT_FILES)[:3] or ["no metrics.json"]
            raise ValueError(
                f"{out}: is not a folder the painter made ({', '.join(foreign)}); --overwrite replaces only "
                "painter output folders (pass --force to replace it anyway)"
            )
    _check_writable(out.parent)


def _check_writable(parent: Path) -> None:
    """Make ``parent`` (and its parents) and check that a folder can be made in it."""
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=".paint_rl-probe.", dir=parent)
    except OSError as exc:
        raise OSError(f"{parent}: cannot write the output folder here ({exc.strerror or exc})") from None
    os.rmdir(probe)


def snapshot(path: str | Path) -> tuple | None:
    """What ``path`` is now, or ``None`` if nothing is there: its identity (device, inode), its
    modification time and size and, for a folder, the name, size and modification time of each
    entry; so a folder that gained, lost or changed a file compares unequal."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    entries = ()
    if os.path.isdir(path) and not os.path.islink(path):
        listing = []
        with contextlib.suppress(OSError), os.scandir(path) as it:
            for entry in it:
                with contextlib.suppress(OSError):
                    est = entry.stat(follow_symlinks=False)
                    listing.append((entry.name, est.st_size, est.st_mtime_ns))
        entries = tuple(sorted(listing))
    return st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size, entries


def _keep(tmp: Path, out_dir: Path) -> Path:
    """Move the finished folder ``tmp`` to the first free ``out_dir-K`` (K = 2, 3, ...)."""
    for k in range(2, 10_000):
        candidate = out_dir.with_name(f"{out_dir.name}-{k}")
        if snapshot(candidate) is None:
            try:
                os.rename(tmp, candidate)
            except OSError:
                continue
            return candidate
    raise OSError(f"{out_dir}: no free name to keep the painting under")  # pragma: no cover


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def publish(tmp: str | Path, out_dir: str | Path, expected: tuple | None) -> Path:
    """Move the finished folder ``tmp`` to ``out_dir`` if ``out_dir`` is still ``expected``
    (:func:`snapshot` taken when painting began); otherwise keep ``tmp`` beside it and raise
    :class:`OutputConflict`."""
    tmp, out_dir = Path(tmp), Path(out_dir)

    def conflict() -> OutputConflict:
        kept = _keep(tmp, out_dir)
        return OutputConflict(
            f"{out_dir}: appeared or changed while painting (another painter or program wrote it); "
            f"left it untouched and kept this painting in {kept}"
        )

    if snapshot(out_dir) != expected:
        raise conflict()
    old = None
    if expected is not None:
        old = out_dir.with_name(f".{out_dir.name}.old{os.getpid()}")
        os.rename(out_dir, old)
    try:
        os.rename(tmp, out_dir)  # fails if a non-empty folder or a file took the name meanwhile
    except OSError:
        if old is not None:
            with contextlib.suppress(OSError):  # the name was taken twice: keep both
                os.rename(old, out_dir)
        raise conflict() from None
    if old is not None:
        _remove(old)
    return out_dir


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None`` (JSON has no ``Infinity``)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value

"""Atomic file output: a reader never sees a half-written file.

Everything satfuse writes goes through :func:`atomic_write` (a temporary file in the
same folder, fsync'd, then ``os.replace``d over the target, which is atomic on POSIX) or
:func:`atomic_dir` (a temporary sibling folder renamed into place when complete).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from .errors import InputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", **open_kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` atomically.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file 0600; the finished file should carry the usual permissions.
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        with open(tmp, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb") as handle:
        handle.write(data)


@contextlib.contextmanager
def atomic_dir(path: str | Path, overwrite: bool = False) -> Iterator[Path]:
    """Build a folder under a temporary name; rename it to ``path`` only when complete.

    An interrupted build leaves a ``.<name>.partial-*`` folder that no reader takes for
    a drive, never a half-filled ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.partial-", dir=path.parent))
    # mkdtemp makes the folder 0700; a finished drive should carry the usual permissions.
    tmp.chmod(0o777 & ~_umask())
    try:
        yield tmp
        if path.exists():
            if not overwrite:
                raise FileExistsError(f"{path} already exists")
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def text_rows(path: str | Path, what: str) -> Iterator[tuple[int, list[str]]]:
    """``(line number, whitespace-split columns)`` of each non-blank line of a text table; one
    clear line (``InputError``) when the file is missing, ``what`` naming it."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} is missing")
    for i, raw in enumerate(path.read_text().splitlines(), start=1):
        cols = raw.split()
        if cols:
            yield i, cols

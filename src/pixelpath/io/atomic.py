"""Atomic file writing: a temporary file beside the target, renamed into place only when complete.

A reader never sees a half-written file, and an interrupted or failed write leaves the previous file
untouched. A target that cannot be written (a folder, a missing or read-only folder, a full disk) is
an :class:`~pixelpath.errors.OutputError` naming it (exit code 2 in the CLI). The file gets the
usual permissions (``0o666`` less the umask), not the private ``0o600`` of a bare ``mkstemp``.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from pixelpath.errors import OutputError

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text"]


def _default_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``final``; on success it replaces ``final``, on error it goes."""
    target = Path(final)
    if target.is_dir():
        raise OutputError(f"{target}: is a directory; give a file name")
    if target.is_symlink() or (target.exists() and not stat.S_ISREG(target.stat().st_mode)):
        raise OutputError(f"{target}: not a regular file; pixelpath replaces only regular files")
    try:
        fd, name = tempfile.mkstemp(
            prefix=f".{target.stem[:100]}.", suffix=f".partial{suffix}", dir=target.parent
        )
    except OSError as exc:
        raise OutputError(f"{target}: cannot write: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, _default_mode())
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{target}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (flushed to disk before the rename)."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically (no newline translation)."""
    atomic_write_bytes(path, text.encode("utf-8"))

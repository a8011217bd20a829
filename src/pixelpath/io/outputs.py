"""A run's outputs appear together or not at all.

* :func:`check_output_file` validates an output file's path before a run starts: its folder exists
  and is writable, and the path is not a folder, a symbolic link, a device or a FIFO — pixelpath
  only replaces regular files;
* :func:`staged_output_dir` yields a temporary sibling folder to write a run's files into; only when
  every file is written does it take the place of the output folder (the previous run's folder is
  swapped out whole, never mixed with the new one). On any error, Ctrl-C or SIGTERM the temporary
  folder is removed and the previous outputs are untouched. It refuses an output folder that holds
  files pixelpath did not write (a folder it wrote carries a ``.pixelpath-run`` marker).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from pixelpath.errors import OutputError

__all__ = ["MARKER", "check_output_file", "staged_output_dir"]

#: The file that marks a folder as a pixelpath run's output folder.
MARKER = ".pixelpath-run"


def check_output_file(path: str | os.PathLike[str], flag: str) -> Path:
    """``path`` as a Path if pixelpath may write it; :class:`OutputError` naming ``flag`` if not."""
    p = Path(path)
    if p.is_symlink():
        raise OutputError(f"{flag}: {p} is a symbolic link; give the file it points to")
    if p.exists():
        mode = p.stat().st_mode
        if stat.S_ISDIR(mode):
            raise OutputError(f"{flag}: {p} is a folder, not a file")
        if not stat.S_ISREG(mode):
            raise OutputError(f"{flag}: {p} is not a regular file (a device or a FIFO?)")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{flag}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{flag}: cannot write in {parent} (permission denied)")
    return p


def _check_output_dir(p: Path, flag: str, *, create_parent: bool) -> None:
    if p.is_symlink():
        raise OutputError(f"{flag}: {p} is a symbolic link; give the folder it points to")
    if p.exists():
        if not p.is_dir():
            raise OutputError(f"{flag}: {p} exists and is not a directory")
        if any(p.iterdir()) and not (p / MARKER).is_file():
            raise OutputError(
                f"{flag}: {p} holds files pixelpath did not write; give an empty or new folder"
            )
    parent = p.parent if str(p.parent) else Path(".")
    if create_parent:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{flag}: cannot create {parent}: {exc.strerror}") from None
    existing = next(a for a in (parent, *parent.parents) if a.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"{flag}: cannot write in {existing} (permission denied)")


def check_output_dir(path: str | os.PathLike[str], flag: str) -> Path:
    """Validate an output folder before a run (see :func:`staged_output_dir`); creates nothing."""
    p = Path(path)
    _check_output_dir(p, flag, create_parent=False)
    return p


@contextlib.contextmanager
def staged_output_dir(path: str | os.PathLike[str], flag: str = "--out") -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; on success it becomes ``path``, whole.

    Raises
    ------
    OutputError
        ``path`` cannot be used (see the module docstring), or writing failed (a full disk, a
        permission): one line naming ``flag`` and the reason.
    """
    final = Path(path)
    _check_output_dir(final, flag, create_parent=True)
    parent = final.parent if str(final.parent) else Path(".")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.partial-", dir=parent))
    except OSError as exc:
        raise OutputError(f"{flag}: cannot write in {parent}: {exc.strerror}") from None
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        yield tmp
        (tmp / MARKER).write_text("written by pixelpath; safe to delete with the folder\n")
        old: Path | None = None
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=parent))
            os.replace(final, old / final.name)
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"{flag}: cannot write {final}: {exc.strerror or exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask

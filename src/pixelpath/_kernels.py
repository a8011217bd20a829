"""Which kernels run the per-robot step: the compiled ones (``"c"``) or the Python forms.

The observer (EKF), the path reference and the flatness controller each have a compiled form in
the C extension ``pixelpath._ckernel`` (built by ``pip install .``; ``docs/architecture.md``) and a
Python form, which is the reference the compiled one is tested against. An object picks its form
when it is built: the compiled one if the extension imports, unless ``PIXELPATH_KERNEL=python`` is
set (or a test selects the Python forms with :func:`use_backend`). Run from a source tree without
the built extension, everything falls back to the Python forms (slower, the same results to
~1e-12 px).

>>> kernel_backend() in ("c", "python")
True
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType
from typing import Literal

__all__ = ["Backend", "ckernel", "kernel_backend", "use_backend"]

Backend = Literal["c", "python"]


def _load() -> ModuleType | None:
    try:
        from pixelpath import _ckernel  # type: ignore[attr-defined]
    except ImportError:
        return None
    module: ModuleType = _ckernel
    return module


_MODULE = _load()
_FORCED: Backend | None = "python" if os.environ.get("PIXELPATH_KERNEL") == "python" else None


def kernel_backend() -> Backend:
    """``"c"`` when the compiled kernels are in use for objects built now, else ``"python"``."""
    if _FORCED == "python" or _MODULE is None:
        return "python"
    return "c"


def ckernel() -> ModuleType | None:
    """The compiled kernels' module, or None when the Python forms are in use."""
    return _MODULE if kernel_backend() == "c" else None


@contextmanager
def use_backend(name: Backend) -> Iterator[None]:
    """Objects built inside the block use ``name``'s kernels (``"c"`` needs the extension).

    Raises
    ------
    ValueError
        An unknown name, or ``"c"`` without the built extension.
    """
    global _FORCED
    if name not in ("c", "python"):
        raise ValueError(f"backend: must be 'c' or 'python', got {name!r:.40}")
    if name == "c" and _MODULE is None:
        raise ValueError("backend: the compiled kernels are not built (pip install .)")
    before = _FORCED
    _FORCED = name
    try:
        yield
    finally:
        _FORCED = before

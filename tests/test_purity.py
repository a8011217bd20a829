"""The core packages are pure computation: importing them pulls in no GUI, vision, network or
concurrency machinery (and none of pixelpath's own edge packages)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import pixelpath

CORE = [
    "pixelpath.geometry",
    "pixelpath.flatness",
    "pixelpath.path",
    "pixelpath.control",
    "pixelpath.estimation",
]
FORBIDDEN = [
    "cv2",
    "matplotlib",
    "PIL",
    "asyncio",
    "socket",
    "ssl",
    "selectors",
    "http",
    "urllib.request",
    "threading",
    "multiprocessing",
    "concurrent.futures",
    "subprocess",
    "rich",
    "pydantic",
    "pixelpath.sim",
    "pixelpath.vision",
    "pixelpath.report",
    "pixelpath.cli",
    "pixelpath.scenario",
    "pixelpath.io",
]

_PROBE = """
import json, sys
import numpy  # the baseline: numpy's own imports are fine
forbidden = json.loads(sys.argv[1])
out = {"<numpy>": sorted(m for m in forbidden if m in sys.modules)}
for name in json.loads(sys.argv[2]):
    before = set(sys.modules)
    __import__(name)
    out[name] = sorted(m for m in forbidden if m in sys.modules and m not in before)
print(json.dumps(out))
"""


def _imports(modules: list[str]) -> dict[str, list[str]]:
    res = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(FORBIDDEN), json.dumps(modules)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return json.loads(res.stdout)


def test_the_probe_sees_forbidden_imports() -> None:
    """The check can fail: numpy alone is clean, and a forbidden import is seen."""
    found = _imports(["json", "asyncio"])
    assert found["<numpy>"] == [] and found["json"] == []
    assert {"asyncio", "socket"} <= set(found["asyncio"])


def test_core_packages_import_nothing_forbidden() -> None:
    found = _imports(CORE)
    assert found == {"<numpy>": [], **{name: [] for name in CORE}}


_CALIBRATION = sorted(
    f"pixelpath.calibration.{p.stem}"
    for p in (Path(pixelpath.__file__).parent / "calibration").glob("*.py")
    if p.stem != "__init__"
)


@pytest.mark.skipif(not _CALIBRATION, reason="no calibration package yet")
def test_calibration_imports_nothing_forbidden() -> None:
    found = _imports(_CALIBRATION)
    assert found == {"<numpy>": [], **{name: [] for name in _CALIBRATION}}


# ---------------------------------------------------------------------- no file I/O in the core (ast)
_IO_PACKAGES = ["geometry", "flatness", "path", "control", "estimation", "calibration"]
_IO_MODULES = {"csv", "json", "tempfile"}
_IO_METHODS = {"read_text", "write_text", "read_bytes", "write_bytes", "open"}


def _io_uses(source: str) -> list[str]:
    """What in ``source`` reads or writes files: ``open(...)``, ``Path`` I/O methods,
    ``os.replace``, and imports of ``csv``, ``json``, ``tempfile``."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source)):
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.Import):
            found += [
                f"{line}: import {a.name}"
                for a in node.names
                if a.name.split(".")[0] in _IO_MODULES
            ]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] in _IO_MODULES:
                found.append(f"{line}: from {node.module} import ...")
            if node.module == "os" and any(a.name == "replace" for a in node.names):
                found.append(f"{line}: from os import replace")
        elif isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id == "open":
                found.append(f"{line}: open(...)")
            elif isinstance(f, ast.Attribute) and f.attr in _IO_METHODS:
                found.append(f"{line}: .{f.attr}(...)")
            elif (
                isinstance(f, ast.Attribute)
                and f.attr == "replace"
                and isinstance(f.value, ast.Name)
                and f.value.id == "os"
            ):
                found.append(f"{line}: os.replace(...)")
    return found


def test_io_finder_sees_file_io() -> None:
    """The check can fail: each forbidden form is seen, ordinary code is not."""
    bad = (
        "import json\nimport csv as c\nfrom tempfile import mkstemp\nimport os\n"
        "open('x')\np.read_text()\np.write_bytes(b'')\nfh = p.open('w')\nos.replace(a, b)\n"
    )
    assert len(_io_uses(bad)) == 8
    assert (
        _io_uses("import math\nimport numpy as np\nx = np.ones(3)\ns = 'a'.replace('a', 'b')\n")
        == []
    )


def test_core_does_no_file_io() -> None:
    root = Path(pixelpath.__file__).parent
    offenders = {
        str(p.relative_to(root)): uses
        for pkg in _IO_PACKAGES
        for p in sorted((root / pkg).rglob("*.py"))
        if (uses := _io_uses(p.read_text(encoding="utf-8")))
    }
    assert offenders == {}

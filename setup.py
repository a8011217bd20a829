"""The one compiled part of pixelpath: the per-robot step kernels (``pixelpath._ckernel``).

Everything else is in ``pyproject.toml``. The extension uses the plain CPython API and the buffer
protocol (no numpy headers at build time) and is compiled without floating-point contraction or
fast-math, so that it computes the same floats as the Python forms (``docs/architecture.md``).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "pixelpath._ckernel",
            sources=["src/pixelpath/_csrc/module.c"],
            depends=[
                "src/pixelpath/_csrc/ekf.h",
                "src/pixelpath/_csrc/path.h",
                "src/pixelpath/_csrc/ekf_gen.h",
                "src/pixelpath/_csrc/flat.h",
            ],
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c99"],
        )
    ]
)

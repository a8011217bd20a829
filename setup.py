"""The one compiled part of pixelpath: the per-robot step kernels (``pixelpath._ckernel``).

Everything else is in ``pyproject.toml``. The extension uses the plain CPython API and the buffer
protocol (no numpy headers at build time) and is compiled without floating-point contraction or
fast-math, so that it computes the same floats as the Python forms (``docs/architecture.md``).
Where it cannot be built (no C compiler or Python headers) the install goes on without it and the
Python forms run (``pixelpath.runtime.kernel_backend()`` says ``"python"``); CI checks it is built.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "pixelpath._ckernel",
            sources=["src/ckernel/module.c"],
            depends=[
                "src/ckernel/ekf.h",
                "src/ckernel/path.h",
                "src/ckernel/ekf_gen.h",
                "src/ckernel/flat.h",
            ],
            extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c99"],
            optional=True,
        )
    ]
)

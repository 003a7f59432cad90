"""Build of the C parts: taskctl.control._kernel, _tick, and the solvers' _fast, _hqp, _lm, _daqp.

Everything else is declared in pyproject.toml. _tick uses NumPy's C API (its outputs are
arrays it creates), so NumPy is a build requirement too. _daqp links daqp's C sources
(third_party/daqp, those of the daqp wheel pyproject.toml pins), built first as a static
library with daqp's own flags (those of daqp's setup.py) and hidden symbols.
"""

from pathlib import Path

import numpy
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

COMPILE_ARGS = ["-O3", "-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter"]
DAQP = Path("third_party/daqp")
DAQP_FLAGS = [
    "-O3", "-DPROFILING", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math",
    "-fvisibility=hidden", "-fPIC",
]  # fmt: skip


class BuildWithDaqp(build_ext):
    """build_ext that builds the daqp library first (an editable install skips build_clib)."""

    def build_extensions(self) -> None:
        """Every extension, daqp linked into _daqp only."""
        # build_ext.run links every extension with the C libraries; only _daqp needs daqp
        self.compiler.set_libraries([name for name in self.libraries if name != "daqp"])
        super().build_extensions()

    def run(self) -> None:
        """build_clib (the daqp library), then the extensions."""
        self.run_command("build_clib")
        super().run()


setup(
    libraries=[
        (
            "daqp",
            {
                "sources": sorted(str(p) for p in (DAQP / "src").glob("*.c")),
                "include_dirs": [str(DAQP / "include")],
                "cflags": DAQP_FLAGS,
            },
        )
    ],
    cmdclass={"build_ext": BuildWithDaqp},
    ext_modules=[
        Extension(
            "taskctl.control._kernel",
            sources=["taskctl/control/_kernel.c"],
            extra_compile_args=COMPILE_ARGS,
        ),
        Extension(
            "taskctl.control._tick",
            sources=["taskctl/control/_tick.c"],
            depends=[
                "taskctl/control/solvers/_hqp.c",
                "taskctl/control/solvers/_lm.c",
                "taskctl/control/collision/_capsules.h",
            ],
            include_dirs=[numpy.get_include()],
            extra_compile_args=COMPILE_ARGS,
        ),
        Extension(
            "taskctl.control.solvers._hqp",
            sources=["taskctl/control/solvers/_hqp.c"],
            extra_compile_args=COMPILE_ARGS,
        ),
        Extension(
            "taskctl.control.solvers._fast",
            sources=["taskctl/control/solvers/_fast.c"],
            depends=["taskctl/control/solvers/_equalize.h"],
            extra_compile_args=COMPILE_ARGS,
        ),
        Extension(
            "taskctl.control.solvers._lm",
            sources=["taskctl/control/solvers/_lm.c"],
            extra_compile_args=COMPILE_ARGS,
        ),
        Extension(
            "taskctl.control.solvers._daqp",
            sources=["taskctl/control/solvers/_daqp.c"],
            depends=["taskctl/control/solvers/_equalize.h"],
            include_dirs=[str(DAQP / "include")],
            libraries=["daqp", "m"],
            extra_compile_args=COMPILE_ARGS,
        ),
    ],
)

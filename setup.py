"""Build of the C parts: taskctl.control._kernel, _tick, and the solvers' _fast, _hqp, _lm.

Everything else is declared in pyproject.toml. _tick uses NumPy's C API (its outputs are
arrays it creates), so NumPy is a build requirement too.
"""

import numpy
from setuptools import Extension, setup

COMPILE_ARGS = ["-O3", "-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter"]

setup(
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
            extra_compile_args=COMPILE_ARGS,
        ),
        Extension(
            "taskctl.control.solvers._lm",
            sources=["taskctl/control/solvers/_lm.c"],
            extra_compile_args=COMPILE_ARGS,
        ),
    ]
)

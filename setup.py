"""Build of hdpg: the C kernels in csrc/ compiled into Cython extensions.

Metadata lives in pyproject.toml; this file only knows how to compile.

- Every ``hdpg/*.pyx`` becomes the extension ``hdpg.<name>``, linked with every
  ``csrc/*.c`` (the same sources ``make -C csrc`` builds into libhdpg.a).
- OpenMP is probed: ``-fopenmp`` when the compiler takes it, a serial build
  when it does not, and one line in the build log says which.
  ``HDPG_OPENMP=0`` forces the serial build.
- ``HDPG_CFLAGS`` adds compiler flags (e.g. ``-march=native``; off by default
  so that a build gives the same numbers on every machine of one ISA).
- The top-level ``cli/`` folder ships as ``hdpg.cli``.
"""
import glob
import os
import shutil
import sys
import tempfile

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = os.path.dirname(os.path.abspath(__file__))
CSRC = sorted(os.path.relpath(p, HERE) for p in glob.glob(os.path.join(HERE, "csrc", "*.c"))
              if not os.path.basename(p).startswith(("test_", "main_", "run_")))
# -fno-wrapv undoes Python's own -fwrapv, which stops gcc vectorising the
# kernels' reductions (actor_mean 10x slower, measured); csrc never relies on
# signed overflow (the int16 kernels wrap in unsigned types).
BASE_FLAGS = ["-O3", "-std=c99", "-fno-wrapv", "-fno-math-errno", "-fno-trapping-math",
              "-Wall", "-Wextra", "-Wno-unused-function",
              "-Werror=implicit-function-declaration"]


def _compiler_accepts(compiler, flags):
    """True when `compiler` compiles and links a tiny OpenMP program with `flags`."""
    tmp = tempfile.mkdtemp()
    try:
        src = os.path.join(tmp, "probe.c")
        with open(src, "w") as f:
            f.write("#include <omp.h>\nint main(void){int n=0;\n#pragma omp parallel\n"
                    "{\n#pragma omp atomic\nn++;}\nreturn n>0?0:1;}\n")
        objs = compiler.compile([src], output_dir=tmp, extra_postargs=flags)
        compiler.link_executable(objs, "probe", output_dir=tmp, extra_postargs=flags)
        return True
    except Exception:
        return False
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class BuildExt(build_ext):
    """build_ext that probes OpenMP once and says what it found."""

    def build_extensions(self):
        want = os.environ.get("HDPG_OPENMP", "1") != "0"
        omp = want and _compiler_accepts(self.compiler, ["-fopenmp"])
        extra = os.environ.get("HDPG_CFLAGS", "").split()
        if omp:
            print("hdpg: building with OpenMP (-fopenmp)", file=sys.stderr)
        elif want:
            print("hdpg: compiler does not take -fopenmp; building the serial kernels",
                  file=sys.stderr)
        else:
            print("hdpg: HDPG_OPENMP=0; building the serial kernels", file=sys.stderr)
        for ext in self.extensions:
            ext.extra_compile_args = BASE_FLAGS + extra + (["-fopenmp"] if omp else [])
            ext.extra_link_args = (["-fopenmp"] if omp else []) + ["-lm"]
        super().build_extensions()


def extensions():
    exts = []
    for pyx in sorted(glob.glob(os.path.join(HERE, "hdpg", "*.pyx"))):
        name = os.path.splitext(os.path.basename(pyx))[0]
        exts.append(Extension(
            f"hdpg.{name}",
            sources=[os.path.relpath(pyx, HERE)] + CSRC,
            include_dirs=["csrc", numpy.get_include()],
            define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
        ))
    return cythonize(exts, compiler_directives={
        "language_level": 3, "boundscheck": False, "wraparound": False,
        "initializedcheck": False, "cdivision": True,
    })


setup(
    packages=["hdpg", "hdpg.q15", "hdpg.cli"],
    package_dir={"hdpg": "hdpg", "hdpg.cli": "cli"},
    package_data={"hdpg": ["hyperparams.toml", "py.typed", "*.pyi"]},
    ext_modules=extensions(),
    cmdclass={"build_ext": BuildExt},
)

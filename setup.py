"""Build of the C kernel (nestedctl/_engine.c) as an extension; the metadata is in pyproject.toml.

The kernel is plain C99 loaded with ctypes (nestedctl/engine.py), compiled here by the machine's
C compiler at ``pip install`` (also ``pip install -e .``). Flags: -O3 and the IEEE-safe
-fno-math-errno -fno-trapping-math; no -ffast-math (it would make isfinite(NaN) true and break
the divergence check), no fused multiply-add contraction (the same figures on every machine),
no -march=native (the build must run on any machine of its architecture).
"""

import sys

from setuptools import Extension, setup

if sys.platform == "win32":
    flags = ["/O2", "/fp:precise"]
else:
    flags = ["-std=c99", "-O3", "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off"]

setup(ext_modules=[Extension("nestedctl._engine", sources=["nestedctl/_engine.c"], extra_compile_args=flags,
                             py_limited_api=False)])

"""The host C compiler, and the flags ``modelgen bench`` compiles the generated code with.

The runtimes do not use these flags: the Python runtime's library and the C
runtime are built by runtime_c's CMake (-O3 -ffp-contract=off), from one
compile of the generated code per target (runtime_py.native.compiled.build_library).
"""
from __future__ import annotations

import os
import shutil

#: no -ffast-math: the runtimes rely on IEEE semantics (NaN checks, exact zeros)
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared")


class CompileError(RuntimeError):
    """The C compiler failed; the message carries its output."""


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise CompileError("no C compiler found (set CC or install gcc)")
    return cc

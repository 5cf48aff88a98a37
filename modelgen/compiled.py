"""Python access to the compiled generated C (not the CasADi virtual machine).

:func:`build_library` compiles ``generated/stewart.c`` into a shared library in
an ignored build folder; :class:`CompiledModel` calls it through ctypes.
``casadi.external`` is avoided on purpose (it has crashed on generated code,
casadi#2616) and each library's file name carries a hash of its source and
flags, because ``dlopen`` caches by path: a rebuilt library gets a new name.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_GENERATED = REPO_ROOT / "generated"
DEFAULT_BUILD = REPO_ROOT / "build" / "host"
#: no -ffast-math: the runtimes rely on IEEE semantics (NaN checks, exact zeros)
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared")


class CompileError(RuntimeError):
    """The C compiler failed; the message carries its output."""


def compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise CompileError("no C compiler found (set CC or install gcc)")
    return cc


def build_library(generated: str | Path = DEFAULT_GENERATED,
                  build_dir: str | Path = DEFAULT_BUILD) -> Path:
    """Compile ``generated/stewart.c`` once; returns the shared library's path.

    The name is ``libstewart-<hash>.so`` with the hash of the source, header
    and compiler flags, so an unchanged source is never rebuilt and a changed
    one never collides with a library already loaded in this process.
    """
    generated = Path(generated)
    src = generated / "stewart.c"
    if not src.exists():
        raise CompileError(f"{src} not found: run `python -m modelgen generate` first")
    cc = compiler()
    digest = hashlib.sha256()
    for part in (src.read_bytes(), (generated / "stewart.h").read_bytes(),
                 " ".join((cc,) + CFLAGS).encode()):
        digest.update(part)
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    lib = build_dir / f"libstewart-{digest.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=build_dir)
    os.close(fd)
    cmd = [cc, *CFLAGS, "-o", tmp, str(src), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise CompileError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    os.replace(tmp, lib)   # atomic: parallel builders never see a half-written file
    return lib


class CompiledFunction:
    """One generated function with preallocated buffers.

    Call with the inputs (array-likes of the manifest's shapes); returns the
    outputs as new numpy arrays, a column of n as shape (n,), a matrix as
    (rows, cols). One output is returned bare, several as a tuple.
    """

    def __init__(self, lib: ctypes.CDLL, entry: dict):
        self.name = entry["name"]
        self.c_name = entry["c_name"]
        self.inputs = [(io["name"], tuple(io["shape"])) for io in entry["inputs"]]
        self.outputs = [(io["name"], tuple(io["shape"])) for io in entry["outputs"]]
        self.operations = entry["operations"]
        self.operations_exact = entry.get("operations_exact", True)
        fn = getattr(lib, self.c_name)
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.POINTER(ctypes.POINTER(ctypes.c_double)),
                       ctypes.POINTER(ctypes.POINTER(ctypes.c_double)),
                       ctypes.POINTER(ctypes.c_int),
                       ctypes.POINTER(ctypes.c_double), ctypes.c_int]
        self._fn = fn
        sz = [ctypes.c_int() for _ in range(4)]
        work = getattr(lib, self.c_name + "_work")
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise RuntimeError(f"{self.c_name}_work failed")
        sz_arg, sz_res, sz_iw, sz_w = (s.value for s in sz)
        self.in_buf = [np.zeros(int(np.prod(shape))) for _, shape in self.inputs]
        self.out_buf = [np.zeros(int(np.prod(shape))) for _, shape in self.outputs]
        dptr = ctypes.POINTER(ctypes.c_double)
        self._arg = (dptr * max(sz_arg, 1))()
        self._res = (dptr * max(sz_res, 1))()
        for i, b in enumerate(self.in_buf):
            self._arg[i] = b.ctypes.data_as(dptr)
        for i, b in enumerate(self.out_buf):
            self._res[i] = b.ctypes.data_as(dptr)
        self._iw = (ctypes.c_int * max(sz_iw, 1))()
        self._w = (ctypes.c_double * max(sz_w, 1))()

    def bind_input(self, i: int, array: np.ndarray) -> None:
        """Read input ``i`` straight from ``array`` (float64, C-contiguous, of the
        input's size), which the caller keeps alive: saves a copy per call."""
        if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != self.in_buf[i].size:
            raise ValueError(f"{self.name}: input {self.inputs[i][0]} needs a contiguous float64 "
                             f"array of {self.in_buf[i].size} values")
        self.in_buf[i] = array
        self._arg[i] = array.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def call(self) -> None:
        """Evaluate on ``in_buf`` into ``out_buf`` (column-major), no allocation."""
        status = self._fn(self._arg, self._res, self._iw, self._w, 0)
        if status != 0:
            raise RuntimeError(f"{self.c_name} returned status {status}")

    def __call__(self, *args):
        if len(args) != len(self.inputs):
            raise TypeError(f"{self.name} takes {len(self.inputs)} inputs "
                            f"({', '.join(n for n, _ in self.inputs)}), got {len(args)}")
        for buf, a, (name, shape) in zip(self.in_buf, args, self.inputs):
            a = np.asarray(a, dtype=float)
            if a.size != buf.size:
                raise ValueError(f"{self.name}: input {name} must have shape {shape}, got {a.shape}")
            buf[:] = a.reshape(-1, order="F") if a.ndim == 2 else a.reshape(-1)
        self.call()
        outs = [b.reshape(shape, order="F").copy() if shape[1] > 1 else b.copy()
                for b, (_, shape) in zip(self.out_buf, self.outputs)]
        return outs[0] if len(outs) == 1 else tuple(outs)


class CompiledModel:
    """The generated functions of one ``generated/`` folder, by their short names.

    ``CompiledModel().fl_forces(q, qd, u)`` evaluates ``stewart_fl_forces`` in C.
    """

    def __init__(self, generated: str | Path = DEFAULT_GENERATED,
                 build_dir: str | Path = DEFAULT_BUILD, library: str | Path | None = None):
        generated = Path(generated)
        self.generated = generated
        self.manifest = json.loads((generated / "manifest.json").read_text())
        self.library_path = Path(library) if library else build_library(generated, build_dir)
        self._lib = ctypes.CDLL(str(self.library_path))
        int_size = getattr(self._lib, "stewart_casadi_int_size")
        if int_size() != ctypes.sizeof(ctypes.c_int):   # casadi_int is int
            raise RuntimeError("generated code was built with an unexpected casadi_int")
        self.functions = {}
        for entry in self.manifest["functions"]:
            f = CompiledFunction(self._lib, entry)
            self.functions[entry["name"]] = f
            setattr(self, entry["name"], f)

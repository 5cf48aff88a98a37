"""Python access to the compiled generated C (not the CasADi virtual machine).

:func:`build_library` gives the shared library of every generated function
(``generated/stewart_ctrl_model.c``, the controller's, and
``generated/stewart.c``, the others; the C runtime's CMake host build links it
from the objects it compiles once for every consumer; see there) and
:func:`fast_library` the library of the fast estimator
(``generated/stewart_fast.c``, the same for every parameter file of one
Jacobian pattern: built once per machine); :class:`CompiledModel` calls them
through ctypes.
``casadi.external`` is avoided on purpose (it has crashed on generated code,
casadi#2616) and each library's file name carries a hash of its bytes,
because ``dlopen`` caches by path: a rebuilt library gets a new name.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import re
import tempfile
from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen.cc import CompileError

from runtime_py.native.c_build import BuildError, build_folder, configure_and_build, locked

__all__ = ["CompileError", "GeneratedError", "ProvenanceError", "build_library",
           "read_manifest", "read_constants", "CompiledFunction", "CompiledModel"]


class GeneratedError(ValueError):
    """A generated folder is missing, incomplete or corrupt."""


class ProvenanceError(ValueError):
    """Generated code (or a log) was made from other parameters than the ones given."""


def read_manifest(generated: str | Path) -> dict:
    """``manifest.json`` of a generated folder, checked enough to be used."""
    path = Path(generated) / "manifest.json"
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise GeneratedError(f"{path} not found: not a generated folder "
                             "(run `python -m modelgen generate --out FOLDER`)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GeneratedError(f"{path} is not readable JSON ({exc}): regenerate the folder "
                             "with `python -m modelgen generate`") from None
    if (not isinstance(manifest, dict) or not isinstance(manifest.get("functions"), list)
            or not isinstance(manifest.get("params_sha256"), str)):
        raise GeneratedError(f"{path} lacks the functions or params_sha256 of a modelgen "
                             "manifest: regenerate the folder with `python -m modelgen generate`")
    return manifest


_DEFINE = re.compile(r"^#define (STEWART_\w+) (\S+)", re.M)
_ARRAY = re.compile(r"/\* [^\n]* \((\d+) x (\d+)\) \*/\nstatic const double (\w+)\[(\d+)\] = \{"
                    r"([^}]*)\};")


def read_constants(generated: str | Path) -> dict:
    """The constants of ``stewart_params.h``, the one file every runtime reads
    them from: ``#define`` values as int, float or str, arrays as numpy arrays
    of their documented shape (column-major in the file; a column as (n,))."""
    path = Path(generated) / "stewart_params.h"
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise GeneratedError(f"{path} cannot be read ({exc})") from None
    out: dict = {}
    for name, value in _DEFINE.findall(text):
        if value.startswith('"'):
            out[name] = value.strip('"')
            continue
        try:
            out[name] = int(value)
        except ValueError:
            try:
                out[name] = float(value)
            except ValueError:
                continue     # include guards, macros with expressions
    for rows, cols, name, size, body in _ARRAY.findall(text):
        values = np.array([float(v) for v in body.replace("\n", " ").split(",") if v.strip()])
        rows, cols = int(rows), int(cols)
        if values.size != rows * cols or int(size) != values.size:
            raise GeneratedError(f"{path}: {name} holds {values.size} values, not {rows} x {cols}")
        out[name] = values if cols == 1 else values.reshape((rows, cols), order="F")
    if "STEWART_LQR_GAIN" not in out:
        raise GeneratedError(f"{path} holds no STEWART_LQR_GAIN: not a modelgen parameter header")
    return out


#: the Python runtime's library in the C runtime's host build (the CMake target stewart_model)
MODEL_LIBRARY = "libstewart_model.so"
FAST_LIBRARY = "libstewart_fast.so"


def build_library(generated: str | Path | None = None, build_dir: str | Path | None = None) -> Path:
    """The shared library of the generated functions of ``stewart_ctrl_model.c``
    and ``stewart.c`` of ``generated`` (every one but the fast estimator's,
    :func:`fast_library`); returns its path.

    It is the CMake target ``stewart_model`` of the C runtime's host build of
    that folder (:func:`runtime_py.native.c_build.build`, built on demand): the
    generated code is compiled once per host build, into the objects that the
    controller library, the C loop, the board program and this library all
    link. CMake decides what to rebuild (a changed source or flag recompiles,
    an unchanged one never does); the library is then copied to
    ``build_dir/libstewart-<hash>.so``, the hash that of its bytes, because
    ``dlopen`` caches by path: a rebuilt library gets a new name, and a copy
    already loaded in a process is never overwritten.
    """
    generated = Path(generated) if generated is not None else paths.default_generated()
    for src in (generated / "stewart_ctrl_model.c", generated / "stewart.c"):
        if not src.exists():
            raise CompileError(f"{src} not found: run `python -m modelgen generate` first")
    build_dir = Path(build_dir) if build_dir is not None else paths.build_root() / "host"
    build_dir.mkdir(parents=True, exist_ok=True)
    out = build_folder("host", generated, False)
    with locked(out):            # no other process relinks it while it is read
        try:
            configure_and_build(out, "host", generated, False, 2, ["stewart_model"], None)
        except BuildError as exc:
            raise CompileError(str(exc)) from None
        data = (out / MODEL_LIBRARY).read_bytes()
    return _publish(build_dir / f"libstewart-{hashlib.sha256(data).hexdigest()[:16]}.so", data)


def _publish(lib: Path, data: bytes) -> Path:
    """``data`` written to ``lib`` unless it exists (its name names its bytes)."""
    if lib.exists():
        return lib
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=lib.parent)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(tmp, 0o755)
    os.replace(tmp, lib)   # atomic: parallel builders never see a half-written file
    return lib


def fast_source_key(source: str) -> str:
    """The cache key of a ``stewart_fast.c``: the sha256 of its text after the
    file header (the first comment, which names the parameter file): equal
    for every parameter file whose fast estimator is the same code."""
    body = source.split("*/", 1)[1] if source.startswith("/*") else source
    return hashlib.sha256(body.encode("utf-8")).hexdigest()[:16]


def fast_library_file(generated: str | Path | None = None,
                      build_dir: str | Path | None = None) -> Path:
    """Where :func:`fast_library` keeps the fast estimator's library of
    ``generated`` (it may not exist yet)."""
    generated = Path(generated) if generated is not None else paths.default_generated()
    src = generated / read_manifest(generated)["c_fast_source"]
    if not src.exists():
        raise CompileError(f"{src} not found: run `python -m modelgen generate` first")
    build_dir = Path(build_dir) if build_dir is not None else paths.build_root() / "host"
    return build_dir / f"libstewart-fast-{fast_source_key(src.read_text())}.so"


def fast_library(generated: str | Path | None = None, build_dir: str | Path | None = None) -> Path:
    """The shared library of the fast estimator (``stewart_fast.c`` of
    ``generated``, :mod:`modelgen.fast_sample`): ``build_dir/
    libstewart-fast-<key>.so``, the key :func:`fast_source_key`'s. The
    parameters' values are inputs of that code, so a parameter edit leaves it
    the same and finds it built: only a first build (or a platform whose
    Jacobian has other structural zeros) compiles it, as the CMake target
    ``stewart_fast`` of ``generated``'s host build."""
    generated = Path(generated) if generated is not None else paths.default_generated()
    lib = fast_library_file(generated, build_dir)
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    out = build_folder("host", generated, False)
    with locked(out):
        if lib.exists():                 # another process built it meanwhile
            return lib
        try:
            configure_and_build(out, "host", generated, False, 2, ["stewart_fast"], None)
        except BuildError as exc:
            raise CompileError(str(exc)) from None
        return _publish(lib, (out / FAST_LIBRARY).read_bytes())


class CompiledFunction:
    """One generated function with preallocated buffers.

    Call with the inputs (array-likes of the manifest's shapes); returns the
    outputs as new numpy arrays, a column of n as shape (n,), a matrix as
    (rows, cols). One output is returned bare, several as a tuple.
    """

    def __init__(self, lib: ctypes.CDLL, entry: dict):
        self._lib, self._entry = lib, entry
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

    def clone(self) -> "CompiledFunction":
        """The same C function with buffers of its own: for a caller that binds
        inputs or keeps constants in them (another caller's calls then never
        see them)."""
        return CompiledFunction(self._lib, self._entry)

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
    """The generated functions of one ``generated/`` folder, by their short names,
    and its constants (:func:`read_constants`).

    ``CompiledModel().fl_forces(q, qd, u)`` evaluates ``stewart_fl_forces`` in C.
    ``params_sha256`` names the parameter file the folder was generated from.
    ``library`` and ``fast``: the libraries already built (:func:`build_library`,
    :func:`fast_library`; None: built or found now).
    """

    def __init__(self, generated: str | Path | None = None,
                 build_dir: str | Path | None = None, library: str | Path | None = None,
                 fast: str | Path | None = None):
        generated = Path(generated) if generated is not None else paths.default_generated()
        self.generated = generated
        self.manifest = read_manifest(generated)
        self.params_sha256 = self.manifest["params_sha256"]
        self.constants = read_constants(generated)
        self.library_path = Path(library) if library else build_library(generated, build_dir)
        self._lib = ctypes.CDLL(str(self.library_path))
        int_size = getattr(self._lib, "stewart_casadi_int_size")
        if int_size() != ctypes.sizeof(ctypes.c_int):   # casadi_int is int
            raise RuntimeError("generated code was built with an unexpected casadi_int")
        fast_file = self.manifest.get("c_fast_source")     # its own library (fast_library)
        self.fast_library_path = None
        if any(e.get("c_file") == fast_file for e in self.manifest["functions"]):
            self.fast_library_path = Path(fast) if fast else fast_library(generated, build_dir)
            self._fast_lib = ctypes.CDLL(str(self.fast_library_path))
        self.functions = {}
        for entry in self.manifest["functions"]:
            lib = self._fast_lib if entry.get("c_file") == fast_file else self._lib
            f = CompiledFunction(lib, entry)
            self.functions[entry["name"]] = f
            setattr(self, entry["name"], f)

    def check_params(self, params) -> None:
        """Raise :class:`ProvenanceError` unless this code was generated from ``params``."""
        check_provenance(self.params_sha256, params, f"{self.generated.name}/")


def check_provenance(sha256: str, params, what: str) -> None:
    """Raise :class:`ProvenanceError` unless ``sha256`` is that of ``params``' file."""
    if sha256 != params.sha256:
        hint = ("" if params.source_name in ("default_params.toml", "<memory>")
                else f" --params {params.source_name}")
        raise ProvenanceError(
            f"{what} was made from the parameter file with sha256 {sha256[:12]}, not from "
            f"{params.source_name} (sha256 {params.sha256[:12] or 'none'}): regenerate with "
            f"`python -m modelgen generate{hint}` or pass the matching --params/--generated")

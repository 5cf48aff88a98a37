"""The plant as an FMI 2.0 co-simulation FMU, from the generated C (``modelgen fmu``).

An FMU is a zip that MATLAB/Simulink, OpenModelica, Dymola, FMPy and other
simulators load: ``modelDescription.xml`` (every variable: name, value
reference, causality, unit, start), ``binaries/linux64/stewart_plant.so`` (the
FMI 2.0 C functions) and ``sources/`` (the same C, to build the binary of
another platform). The plant's C wrapper is ``templates/fmu/plant_fmu.c``; the
simulation is the generated ``stewart_plant_step`` (one sample time under
forces held over it) and the noise-free sensors ``stewart_measurement``, the
functions the Python and C loops run. The FMI headers are the standard's
(``third_party/fmi2/``, 2-clause BSD, as FMPy ships them).

Variables (value references in this order, :func:`plant_variables`): the leg
forces ``F[1..6]`` (N, inputs), the pose ``q.*`` and its rate ``qd.*`` (m,
rad; m/s, rad/s), the sensors ``s[1..6]`` (m), ``r.*`` (rad) and ``omega.*``
(rad/s) (outputs), and the initial state ``q0.*``, ``qd0.*`` (parameters, the
home pose at rest by default). A communication step must be a whole number of
sample times (``DefaultExperiment stepSize``); any other is refused (fmi2Error).
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

import jinja2

from . import paths
from .cc import CompileError, compiler
from .params import Params
from .version import __version__

PACKAGE_DIR = Path(__file__).resolve().parent
FMI_HEADERS = PACKAGE_DIR / "third_party" / "fmi2"
TEMPLATES = PACKAGE_DIR / "templates" / "fmu"
MODEL_IDENTIFIER = "stewart_plant"
#: the generated files the plant FMU compiles (stewart.h declares the controller's file too)
GENERATED_SOURCES = ("stewart.c",)
GENERATED_HEADERS = ("stewart.h", "stewart_ctrl_model.h", "stewart_fast.h")
#: the wrapper, warning-free; the generated code is CasADi's and compiled as the runtimes do
WRAPPER_FLAGS = ("-O2", "-std=c99", "-fPIC", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror")
GENERATED_FLAGS = ("-O2", "-std=c99", "-fPIC", "-ffp-contract=off")
POSE = ("x", "y", "z", "phi", "theta", "psi")
PLANT_DESCRIPTION = ("Stewart platform plant (Lagrangian dynamics, RK4 over one sample time) "
                     "from the parameter file of sha256 {sha}")
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
RATE_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
#: the units a model description may define, in its order, with their SI base units
UNITS = {"N": 'kg="1" m="1" s="-2"', "m": 'm="1"', "m/s": 'm="1" s="-1"',
         "m/s2": 'm="1" s="-2"', "rad": 'rad="1"', "rad/s": 'rad="1" s="-1"',
         "rad/s2": 'rad="1" s="-2"'}


class FmuError(RuntimeError):
    """The FMU cannot be made: the message says why (bad folder, compiler, platform)."""


@dataclass(frozen=True)
class Variable:
    """One FMI ScalarVariable: a Real (``unit``) or, with ``kind="Integer"``, an Integer."""
    name: str
    causality: str          # input, output or parameter
    unit: str
    description: str
    start: float | None     # inputs and parameters have one; outputs none
    discrete: bool = False  # a Real that changes at the samples only (the controller's)
    kind: str = "Real"

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        return "discrete" if self.discrete or self.kind != "Real" else "continuous"

    @property
    def start_text(self) -> str:
        """The start value as XML and C write it: every digit (repr)."""
        return repr(float(self.start if self.start is not None else 0.0))


def plant_variables(params: Params) -> list[Variable]:
    """Every variable of the plant FMU, in value-reference order (see the module docstring)."""
    v = [Variable(f"F[{i + 1}]", "input", "N", f"force of leg {i + 1}, held over the step", 0.0)
         for i in range(6)]
    v += [Variable(f"q.{n}", "output", u, f"pose: {n}", None) for n, u in zip(POSE, POSE_UNITS)]
    v += [Variable(f"qd.{n}", "output", u, f"pose rate: d{n}/dt", None)
          for n, u in zip(POSE, RATE_UNITS)]
    v += [Variable(f"s[{i + 1}]", "output", "m", f"length of leg {i + 1} (noise-free sensor)",
                   None) for i in range(6)]
    v += [Variable(f"r.{n}", "output", "rad", f"IMU orientation: {n} (noise-free sensor)", None)
          for n in POSE[3:]]
    v += [Variable(f"omega.{n}", "output", "rad/s",
                   f"gyro: platform angular rate about its {n} axis (noise-free sensor)", None)
          for n in ("x", "y", "z")]
    home = [float(x) for x in params.home_pose]
    v += [Variable(f"q0.{n}", "parameter", u, f"initial pose: {n}", home[i])
          for i, (n, u) in enumerate(zip(POSE, POSE_UNITS))]
    v += [Variable(f"qd0.{n}", "parameter", u, f"initial pose rate: d{n}/dt", 0.0)
          for n, u in zip(POSE, RATE_UNITS)]
    return v


def units_of(variables) -> list[tuple[str, str]]:
    """The UnitDefinitions of ``variables``: (name, BaseUnit attributes), UNITS' order."""
    used = {v.unit for v in variables if v.kind == "Real"}
    return [(name, base) for name, base in UNITS.items() if name in used]


def platform_folder() -> str:
    """The FMI 2.0 binaries folder of this machine (only linux64 is built here)."""
    if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64"):
        return "linux64"
    raise FmuError(f"modelgen fmu builds the linux64 binary only, not {sys.platform} "
                   f"{platform.machine()}: the FMU's sources/ would build elsewhere, but no "
                   "binary can be tested here")


def read_generated(generated: Path, params: Params,
                   names=GENERATED_SOURCES + GENERATED_HEADERS) -> dict[str, bytes]:
    """The files ``names`` of the generated folder, checked to be of ``params``."""
    generated = Path(generated)
    manifest = generated / "manifest.json"
    if not manifest.is_file():
        raise FmuError(f"{generated}: no generated code (manifest.json missing): run "
                       "`python -m modelgen generate` first")
    try:
        sha = json.loads(manifest.read_text()).get("params_sha256")
    except (OSError, ValueError) as exc:
        raise FmuError(f"{manifest}: unreadable ({exc})") from None
    if sha != params.sha256:
        raise FmuError(f"{generated} was generated from another parameter file than "
                       f"{params.source_name}: run `python -m modelgen generate` with it")
    files = {}
    for name in names:
        try:
            files[name] = (generated / name).read_bytes()
        except OSError as exc:
            raise FmuError(f"{generated / name}: cannot be read ({exc.strerror})") from None
    return files


def render(name: str, **context) -> str:
    """The template ``templates/fmu/name`` rendered."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)),
                             keep_trailing_newline=True, undefined=jinja2.StrictUndefined,
                             autoescape=name.endswith(".xml.j2"))
    return env.get_template(name).render(**context)


def fmu_files(params: Params, generated: Path) -> dict[str, bytes]:
    """Every file of the plant FMU but its binary, by path in the zip."""
    variables = plant_variables(params)
    sources = read_generated(generated, params)
    sources["plant_fmu.c"] = (TEMPLATES / "plant_fmu.c").read_bytes()
    for header in sorted(FMI_HEADERS.glob("fmi2*.h")):
        sources[header.name] = header.read_bytes()
    vr = {v.name: i for i, v in enumerate(variables)}
    config_context = dict(
        version=__version__, params_sha256=params.sha256, n_real=len(variables),
        vr_f=vr["F[1]"], vr_q=vr["q.x"], vr_y=vr["s[1]"], vr_xi0=vr["q0.x"],
        sample_time=repr(float(params.sample_time)),
        starts=[v.start_text for v in variables])
    # the GUID names this exact code: another parameter file or generator gives another
    digest = hashlib.sha256()
    for name in sorted(sources):
        digest.update(name.encode() + b"\0" + sources[name] + b"\0")
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "stewart-codegen:" + MODEL_IDENTIFIER
                                + ":" + digest.hexdigest())) + "}"
    sources["fmu_config.h"] = render("fmu_config.h.j2", guid=guid, **config_context).encode()
    description = render(
        "modelDescription.xml.j2", guid=guid, version=__version__, identifier=MODEL_IDENTIFIER,
        description=PLANT_DESCRIPTION.format(sha=params.sha256),
        variables=variables, units=units_of(variables), sample_time=float(params.sample_time),
        sources=[n for n in sorted(sources) if n.endswith(".c")],
        outputs=[i + 1 for i, v in enumerate(variables) if v.causality == "output"])
    files = {"modelDescription.xml": description.encode()}
    files.update({f"sources/{n}": b for n, b in sorted(sources.items())})
    return files


def _compile(cc: str, flags, source: Path, obj: Path, include: Path) -> None:
    cmd = [cc, *flags, "-I", str(include), "-c", str(source), "-o", str(obj)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"compiling {source.name} failed ({' '.join(cmd)}):\n"
                           f"{proc.stdout[-3000:]}{proc.stderr[-3000:]}")


def build_binary(files: dict[str, bytes], build: Path, progress=None,
                 identifier: str = MODEL_IDENTIFIER, hand_written=("plant_fmu.c",),
                 link_flags=()) -> bytes:
    """The FMU's shared library ``identifier``.so, compiled from its ``sources/``
    in folder ``build``: the files ``hand_written`` with the warnings as errors
    (WRAPPER_FLAGS), the generated ones as the runtimes compile them.

    Each object is named by the hash of what it is made from, so that a second
    FMU of the same generated code reuses the 34,000-line file's compile;
    ``progress(line)`` hears of each compile before it starts."""
    cc = compiler()
    src = build / "sources"
    src.mkdir(parents=True, exist_ok=True)
    for path, data in files.items():
        if path.startswith("sources/"):
            target = src / path.removeprefix("sources/")
            target.parent.mkdir(parents=True, exist_ok=True)
            if not target.is_file() or target.read_bytes() != data:
                target.write_bytes(data)
    headers = b"".join(files[p] for p in sorted(files) if p.endswith(".h"))
    objects = []
    for path in sorted(p for p in files if p.startswith("sources/") and p.endswith(".c")):
        name = path.removeprefix("sources/")
        flags = WRAPPER_FLAGS if name in hand_written else GENERATED_FLAGS
        key = hashlib.sha256(cc.encode() + repr(flags).encode() + files[path] + headers)
        obj = build / f"{name[:-2]}-{key.hexdigest()[:16]}.o"
        if not obj.is_file():
            if progress is not None:
                lines = files[path].count(b"\n")
                progress(f"compiling {name} ({lines:,} lines"
                         + (", about 20 s" if lines > 10_000 else "") + ")")
            partial = obj.with_suffix(".o.part")
            _compile(cc, flags, src / name, partial, src)
            os.replace(partial, obj)
        objects.append(obj)
    library = build / f"{identifier}.so"
    cmd = [cc, "-shared", "-fvisibility=hidden", *link_flags, *map(str, objects), "-o",
           str(library), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"linking {library.name} failed ({' '.join(cmd)}):\n{proc.stderr[-3000:]}")
    return library.read_bytes()


def write_zip(files: dict[str, bytes], out: Path) -> None:
    """The FMU at ``out``, written whole or not at all (a temporary file renamed):
    entries sorted, dated 1980-01-01, so that the same bytes make the same zip."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp's 0600: an FMU is a file to share
        with os.fdopen(fd, "wb") as handle, zipfile.ZipFile(handle, "w") as archive:
            for name in sorted(files):
                info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
                archive.writestr(info, files[name])
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_out(out: Path) -> Path:
    """``out`` as an FMU's file name (FmuError: a folder, or no .fmu suffix)."""
    out = Path(out)
    if out.is_dir():
        raise FmuError(f"{out} is a folder: give the FMU's file name (e.g. {out / 'plant.fmu'})")
    if out.suffix != ".fmu":
        raise FmuError(f"{out}: an FMU's file name ends in .fmu")
    return out


def package(files: dict[str, bytes], out: Path, progress=None, identifier=MODEL_IDENTIFIER,
            **build_options) -> Path:
    """``files`` with their binary (:func:`build_binary`, in build/fmu/identifier/) as the
    FMU ``out``."""
    folder = platform_folder()
    build = paths.build_root() / "fmu" / identifier
    try:
        binary = build_binary(files, build, progress, identifier, **build_options)
    except OSError as exc:
        raise FmuError(f"{build}: cannot build there ({exc.strerror})") from None
    files[f"binaries/{folder}/{identifier}.so"] = binary
    try:
        write_zip(files, out)
    except OSError as exc:
        raise FmuError(f"{out}: cannot be written ({exc.strerror})") from None
    return out


def build_plant_fmu(params: Params, generated: Path, out: Path, progress=None) -> Path:
    """The plant FMU of ``params`` from the generated code in ``generated``, at
    ``out`` (``progress``: see :func:`build_binary`)."""
    out = check_out(out)
    platform_folder()
    return package(fmu_files(params, generated), out, progress)


"""The import rules (CONTRIBUTING.md, "Layout and import rules"): the contracts
of pyproject.toml's ``[tool.importlinter]`` hold (one way between the layers,
no cycle, the generator knows no runtime; a failure shows import-linter's own
report), no module uses another module's ``_private`` name, and both checks
report a violation planted in a copy of the packages."""
import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("modelgen", "runtime_py")


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    """import-linter on the packages under ``root`` with ``root/pyproject.toml``'s
    contracts, in this interpreter, nothing cached."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(root)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    code = "import sys; from importlinter.cli import lint_imports_command; lint_imports_command()"
    return subprocess.run([sys.executable, "-c", code, "--no-cache", "--no-logo",
                           str(root / "pyproject.toml")],
                          cwd=root, env=env, capture_output=True, text=True, timeout=120)


def test_the_import_contracts_hold():
    run = lint_imports(REPO)
    assert run.returncode == 0, f"lint-imports failed:\n{run.stdout}{run.stderr}"
    assert "0 broken" in run.stdout, run.stdout


def _copy_packages(to: Path) -> None:
    """The Python sources of both packages and pyproject.toml, nothing else."""
    for pkg in PACKAGES:
        shutil.copytree(REPO / pkg, to / pkg,
                        ignore=lambda folder, names: [n for n in names if n == "__pycache__"
                                                      or (Path(folder, n).is_file()
                                                          and not n.endswith(".py"))])
    shutil.copy(REPO / "pyproject.toml", to / "pyproject.toml")


def _plant(path: Path, function: str) -> None:
    path.write_text(path.read_text() + "\n\n" + function)


def test_a_planted_back_import_and_cycle_are_reported(tmp_path):
    """A function-level import from the C runtime's build up to the simulation
    (a layer broken, and a cycle between the packages: sim -> native -> sim) and one from
    the generator into the runtime: import-linter names each, and only the
    contracts they break."""
    _copy_packages(tmp_path)
    _plant(tmp_path / "runtime_py" / "native" / "c_build.py",
           "def planted():\n    from runtime_py.sim.loop import simulate\n    return simulate\n")
    _plant(tmp_path / "modelgen" / "physics.py",
           "def planted():\n    from runtime_py import contracts\n    return contracts\n")
    run = lint_imports(tmp_path)
    out = run.stdout
    assert run.returncode == 1, out + run.stderr
    # broken: the generator's, the cycles', the runtime's layers (twice: native -> sim, and
    # report -> contracts through the generator), native's and sim's layers (through sim)
    assert "Contracts: 11 kept, 5 broken." in out, out
    assert "runtime_py.native is not allowed to import runtime_py.sim" in out, out
    assert "- runtime_py.native.c_build -> runtime_py.sim.loop" in out, out
    assert "No cycles are allowed in runtime_py." in out and ".native -> .sim" in out, out
    assert "modelgen.physics -> runtime_py.contracts" in out, out


# ---- no _private name across modules -----------------------------------------

def _modules(root: Path, packages) -> dict[str, tuple[Path, bool]]:
    """module name -> (file, is a package's __init__)."""
    found = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            found[".".join(parts[:-1] if is_package else parts)] = (f, is_package)
    return found


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_uses(root: Path, packages=PACKAGES) -> list[str]:
    """Every use of another module's _private name in ``packages`` under
    ``root``: ``from M import _x`` and ``M._x`` (M an imported module of the
    packages), as "importer:line: module._x"."""
    modules = _modules(root, packages)
    found = []
    for name, (path, is_package) in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        package = name if is_package else name.rpartition(".")[0]
        aliases = {}                                   # local name -> module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                for a in node.names:
                    if f"{base}.{a.name}" in modules:
                        aliases[a.asname or a.name] = f"{base}.{a.name}"
                    elif base in modules and base != name and _is_private(a.name):
                        found.append(f"{name}:{node.lineno}: {base}.{a.name}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in modules:        # import a.b binds a; import a.b as c binds c
                        top = a.name.split(".")[0]
                        aliases[a.asname or top] = a.name if a.asname else top
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and _is_private(node.attr):
                chain, value = [], node.value
                while isinstance(value, ast.Attribute):
                    chain.append(value.attr)
                    value = value.value
                if isinstance(value, ast.Name) and value.id in aliases:
                    owner = ".".join([aliases[value.id], *reversed(chain)])
                    if owner in modules and owner != name:
                        found.append(f"{name}:{node.lineno}: {owner}.{node.attr}")
    return sorted(found)


def test_no_module_uses_another_modules_private_names():
    assert private_uses(REPO) == []


def test_a_planted_private_use_is_reported(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    for f in ("__init__.py", "sub/__init__.py"):
        (pkg / f).write_text("")
    (pkg / "one.py").write_text("def _secret():\n    return 1\n\n\ndef public():\n"
                                "    return _secret()\n")
    (pkg / "two.py").write_text("from .one import _secret, public\n")
    (pkg / "sub" / "three.py").write_text("from .. import one\nimport pkg.one\n\n\n"
                                          "def f():\n    return one._secret() + pkg.one._secret()\n")
    assert private_uses(tmp_path, ("pkg",)) == [
        "pkg.sub.three:6: pkg.one._secret", "pkg.sub.three:6: pkg.one._secret",
        "pkg.two:1: pkg.one._secret"]


# ---- imports inside functions --------------------------------------------------
# CONTRIBUTING.md, "Layout and import rules": a module imports at its top. A
# function may import only (a) an optional or heavy third-party package
# (LAZY_PACKAGES), (b) in the command line (LAZY_COMMAND_LINE), the project's
# module its command runs, so that ``python -m runtime_py`` starts fast, (c) in
# a package's PEP 562 ``__getattr__`` (LAZY_EXPORTS), the name it exports, and
# (d) what LAZY_SITES lists, each with its reason.

#: (a) package -> why a function imports it when it runs
LAZY_PACKAGES = {
    "matplotlib": "the plots alone (~160 ms), after choosing the Agg backend",
    "mujoco": "optional (pip install mujoco): the MuJoCo plant",
    "control": "python-control and its scipy (over a second): margins, LQR design",
    "scipy": "a subpackage costs 0.2-0.9 s: the fits, the chi-square band, the exact LQR",
    "starlette": "optional, the HMI's web app", "uvicorn": "optional, the HMI's server",
    "websockets": "optional, the HMI's tests and clients", "httpx": "optional, the HMI's tests",
    "asyncssh": "optional, deploy's SSH", "playwright": "optional, the HMI page's tests",
    "dask": "optional, the Monte Carlo study on a cluster", "distributed": "same",
    "fmpy": "optional, the FMU's validation",
}
#: (b) the command line's files: a project import inside a command loads on its run
LAZY_COMMAND_LINE = ("runtime_py/cli/", "modelgen/cli.py")
#: (c) the lazy exports (PEP 562): file -> the function
LAZY_EXPORTS = {"runtime_py/__init__.py": "__getattr__", "modelgen/__init__.py": "__getattr__"}
#: (d) (file, function, imported module) -> why it stays inside the function
LAZY_SITES = {
    ("runtime_py/sim/loop.py", "_PythonLoop.__init__", "runtime_py.reference.controller"):
        "the controller the options choose: a run loads only its own",
    ("runtime_py/sim/loop.py", "_PythonLoop.__init__", "runtime_py.reference.fast"):
        "the controller the options choose (~40 ms, not a C controller's run)",
    ("runtime_py/sim/loop.py", "_CControllerLoop.__init__", "runtime_py.native.c_build"):
        "the controller the options choose: the C library's build, for it alone",
    ("runtime_py/sim/loop.py", "_CControllerLoop.__init__", "runtime_py.native.c_controller"):
        "the controller the options choose (~30 ms, not a Python controller's run)",
    ("runtime_py/sim/plants.py", "ensure_generated", "modelgen.codegen"):
        "the code generator (~60 ms, 40 modules) only when generated/ must be written",
    ("runtime_py/studies/lab.py", "_plant", "runtime_py.sim.plant_mujoco"):
        "imports mujoco (optional): the MuJoCo plant only when asked for",
    # pending review: files other changes are editing
    ("runtime_py/bench/c_loop.py", "plant_instructions", "modelgen.bench"): "pending review",
    ("runtime_py/bench/c_loop.py", "modelgen_model", "modelgen.model"): "pending review",
    ("runtime_py/bench/c_loop.py", "run_benchmark", "runtime_py.native.c_build"): "pending review",
}
#: never walked: the wheel's copy of generated code and the vendored headers
NOT_WALKED = ("modelgen/shipped/", "modelgen/third_party/")


def function_imports(root: Path, packages=PACKAGES) -> list[tuple[str, int, str, str, str]]:
    """Every import inside a function of ``packages`` under ``root``: (file,
    line, the function's qualified name, the module as written (a relative one
    with its dots; ``from m import n`` gives m), the statement)."""
    found = []

    def visit(node, path, scope, in_function):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                visit(child, path, scope + [child.name],
                      in_function or not isinstance(child, ast.ClassDef))
            elif isinstance(child, (ast.Import, ast.ImportFrom)) and in_function:
                modules = ([a.name for a in child.names] if isinstance(child, ast.Import)
                           else ["." * child.level + (child.module or "")])
                found.extend((path, child.lineno, ".".join(scope), m, ast.unparse(child))
                             for m in modules)
            else:
                visit(child, path, scope, in_function)

    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            path = f.relative_to(root).as_posix()
            if not path.startswith(NOT_WALKED):
                visit(ast.parse(f.read_text(), path), path, [], False)
    return found


def _project(module: str) -> bool:
    return module.startswith(".") or module.split(".")[0] in PACKAGES


def lazy_rule(path: str, function: str, module: str) -> str | None:
    """The rule that lets ``function`` of ``path`` import ``module``, or None."""
    if module.split(".")[0] in LAZY_PACKAGES:
        return "package"
    if path.startswith(LAZY_COMMAND_LINE) and _project(module):
        return "command line"
    if LAZY_EXPORTS.get(path) == function:
        return "lazy export"
    if (path, function, module) in LAZY_SITES:
        return "listed"
    return None


def unlisted_function_imports(root: Path, packages=PACKAGES) -> list[str]:
    return [f"{path}:{line}: {function}: {statement}"
            for path, line, function, module, statement in function_imports(root, packages)
            if lazy_rule(path, function, module) is None]


def test_imports_inside_functions_are_listed():
    """A function-level import not allowed above (a standard-library module, a
    project module outside the command line) belongs at its module's top."""
    assert unlisted_function_imports(REPO) == []


def test_every_listed_import_site_exists():
    """No stale entry: each of LAZY_SITES names an import that is there."""
    sites = {(path, function, module) for path, _, function, module, _ in function_imports(REPO)}
    assert sorted(set(LAZY_SITES) - sites) == []


def test_a_planted_function_import_is_reported(tmp_path):
    """A standard-library module and a project module imported inside functions
    outside the command line are named by file and line; the same project
    import in a command function, and a listed package, are not."""
    _copy_packages(tmp_path)
    faults = tmp_path / "runtime_py" / "sim" / "faults.py"
    lines = len(faults.read_text().splitlines())
    _plant(faults, "def planted():\n    import json\n    import matplotlib\n    return json\n")
    _plant(tmp_path / "modelgen" / "physics.py",
           "def planted():\n    from . import paths\n    return paths\n")
    _plant(tmp_path / "runtime_py" / "cli" / "sim.py",
           "def planted():\n    from runtime_py.sim import faults\n    return faults\n")
    physics = len((REPO / "modelgen" / "physics.py").read_text().splitlines())
    assert unlisted_function_imports(tmp_path) == [
        f"modelgen/physics.py:{physics + 4}: planted: from . import paths",
        f"runtime_py/sim/faults.py:{lines + 4}: planted: import json"]

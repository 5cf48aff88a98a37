"""The lengths issue 24 bounds: modules over 600 lines, functions over 80.

    python tests/code_lengths.py [PATH ...] [--module-max N] [--function-max N]

Reads every ``.py`` file under the given folders (default: ``modelgen``,
``runtime_py``) with ``ast`` and prints the modules longer than the module
bound (their line count) and the functions and methods longer than the
function bound (from the ``def`` line to the last line of the body, a nested
function counted in its parent too), longest first, then the totals. The exit
status is 1 if any is over, so it can gate a folder that meets the bounds.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def lengths(path: Path):
    """The module's line count and (qualified name, first line, length) of
    each function in it."""
    text = path.read_text()
    tree = ast.parse(text, str(path))
    functions = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                functions.append((name, child.lineno,
                                  child.end_lineno - child.lineno + 1))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(tree, "")
    return len(text.splitlines()), functions


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", default=["modelgen", "runtime_py"])
    ap.add_argument("--module-max", type=int, default=600)
    ap.add_argument("--function-max", type=int, default=80)
    args = ap.parse_args(argv)
    long_modules, long_functions, n_modules, n_functions = [], [], 0, 0
    for folder in args.paths:
        base = Path(folder)
        files = [base] if base.suffix == ".py" else sorted(base.rglob("*.py"))
        for path in files:
            n, functions = lengths(path)
            n_modules += 1
            n_functions += len(functions)
            if n > args.module_max:
                long_modules.append((n, str(path)))
            long_functions += [(length, f"{path}:{line} {name}")
                               for name, line, length in functions
                               if length > args.function_max]
    print(f"modules over {args.module_max} lines: {len(long_modules)} of {n_modules}")
    for n, name in sorted(long_modules, reverse=True):
        print(f"  {n:5d}  {name}")
    print(f"functions over {args.function_max} lines: {len(long_functions)} of {n_functions}")
    for n, name in sorted(long_functions, reverse=True):
        print(f"  {n:5d}  {name}")
    return 1 if long_modules or long_functions else 0


if __name__ == "__main__":
    sys.exit(main())

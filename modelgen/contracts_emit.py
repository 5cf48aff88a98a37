"""Render :mod:`modelgen.contracts` into C headers and a Python module.

``c_headers()`` gives the three headers every generated folder holds:

- ``stewart_contracts.h``: the controller's status codes, their severity and
  messages, its limits (installed beside the public API header);
- ``stewart_board_contracts.h``: the supervisor's states, events, transitions
  and fault sources; the link's constants, codes, payload structs and their
  little-endian codec;
- ``stewart_sensors.h``: the sensor model (potentiometer, ADC) as inline
  functions of the parameters' constants.

``python_module()`` gives ``runtime_py/contracts.py``, the same definitions
for the Python side (``python -m modelgen generate`` writes it in a checkout,
``check`` compares it).
"""
from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import jinja2

from . import contracts as k
from .version import __version__

PYTHON_MODULE = Path("runtime_py") / "contracts.py"
C_HEADERS = ("stewart_board_contracts.h", "stewart_contracts.h", "stewart_sensors.h")

_env = jinja2.Environment(loader=jinja2.PackageLoader("modelgen", "templates"),
                          undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                          trim_blocks=True, lstrip_blocks=True)


def _wrap(text: str, prefix: str, width: int = 92) -> str:
    """``text`` as comment lines, each starting with ``prefix``."""
    if not text:
        return ""
    return "\n".join(textwrap.wrap(text, width - len(prefix), initial_indent=prefix,
                                   subsequent_indent=prefix, break_on_hyphens=False))


def _c_block(text: str, indent: str = "") -> str:
    """A C block comment of ``text``."""
    lines = _wrap(text, indent + " * ").split("\n")
    if len(lines) == 1 and len(lines[0]) - 3 + 6 <= 92:
        return f"{indent}/* {lines[0][len(indent) + 3:]} */"
    return f"{indent}/*\n" + "\n".join(lines) + f"\n{indent} */"


_env.filters["c_block"] = _c_block
_env.filters["py_doc"] = lambda text, prefix="#: ": _wrap(text, prefix)


def _literal(value) -> str:
    """A lossless literal of a number, the same text in C and Python."""
    if isinstance(value, bool):
        raise TypeError("a contract constant is a number")
    if isinstance(value, int):
        return str(value)
    s = repr(float(value))
    return s if any(c in s for c in ".en") else s + ".0"


# ---- formulas ------------------------------------------------------------------

_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}


def _render(node, lang: str, names: dict[str, str]) -> str:
    """An expression, fully parenthesized, in C or Python (lang "c" or "py")."""
    if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
        a, b = _render(node.left, lang, names), _render(node.right, lang, names)
        return f"({a} {_OPS[type(node.op)]} {b})"
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return f"(-{_render(node.operand, lang, names)})"
    if isinstance(node, ast.Name):
        return names[node.id]
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
        return _literal(node.value)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        args = [_render(a, lang, names) for a in node.args]
        fn = node.func.id
        if fn == "round":
            return f"nearbyint({args[0]})" if lang == "c" else f"np.round({args[0]})"
        if fn == "clip":
            return (f"stewart_clip({', '.join(args)})" if lang == "c"
                    else f"np.clip({', '.join(args)})")
        if fn == "pow2":
            return f"((double)(1L << {args[0]}))" if lang == "c" else f"(2.0 ** {args[0]})"
        other = next(f for f in k.SENSOR_MODELS if f.name == fn)
        if lang == "c":
            return f"stewart_{fn}({', '.join(args)})"
        return f"{fn}({', '.join(args + [p for p, _ in other.params])})"
    raise ValueError(f"a formula may not hold {ast.dump(node)}")


def _formula(f: k.Formula, lang: str) -> dict:
    names = {a: a for a, _ in f.args}
    names.update({p: (f"STEWART_{c}" if lang == "c" else p) for p, c in f.params})
    lets, result = f.expressions()
    out = []
    for name, node in lets:
        out.append((name, _render(node, lang, names)))
        names[name] = name
    return dict(name=f.name, doc=f.doc, args=f.args, params=f.params, lets=out,
                result=_render(result, lang, names))


# ---- contexts ------------------------------------------------------------------

def _status_context() -> dict:
    codes = {s.name: s.code for s in k.STATUSES}
    assert sorted(codes.values()) == list(range(len(codes))), "status codes are 0..n-1"
    assert len(set(k.SEVERITY)) == len(k.SEVERITY) and set(k.SEVERITY) <= set(codes)
    warn_first = next(s for s in k.STATUSES if s.code == k.WARN_FIRST)
    return dict(statuses=k.STATUSES, severity=k.SEVERITY, codes=codes,
                warn_first=warn_first, worked_around=k.WORKED_AROUND)


def _link_context() -> dict:
    messages = []
    for m in (k.LINK_HEADER,) + k.LINK_MESSAGES:
        fields = []
        for f in m.fields:
            c_type, fmt, size = k.WIRE[f.kind]
            count = f.count if isinstance(f.count, int) else k.link_constant(f.count)
            rows = f.rows if isinstance(f.rows, int) else k.link_constant(f.rows)
            c_count = str(f.count) if isinstance(f.count, int) else f"LINK_{f.count}"
            c_rows = str(f.rows) if isinstance(f.rows, int) else f"LINK_{f.rows}"
            n = count * rows
            py_fmt = f"{count}s" if f.kind == "bytes" else (fmt if n == 1 else f"{n}{fmt}")
            if f.kind == "bytes":
                py_default = f"bytes({count})"
            elif n == 1:
                py_default = (f"LINK_{f.default}" if isinstance(f.default, str)
                              else _literal(f.default))
            else:
                cell = _literal(f.default)
                py_default = (f"(({cell},) * {count},) * {rows}" if rows > 1
                              else f"({cell},) * {count}")
            fields.append(dict(name=f.name, kind=f.kind, doc=f.doc, c_type=c_type,
                               size=size, count=count, rows=rows, n=n, c_count=c_count,
                               c_rows=c_rows, py_fmt=py_fmt, py_default=py_default,
                               bits=size * 8))
        messages.append(dict(name=m.name, python=m.python, doc=m.doc, fields=fields,
                             size=k.payload_size(m)))
    header, messages = messages[0], messages[1:]
    shared = header["fields"][:k.LINK_SHARED_FIELDS]
    assert k.link_constant("OVERHEAD") == header["size"] + k.link_constant("TAG_BYTES") + 2
    return dict(header=header, shared_fmt="".join(f["py_fmt"] for f in shared),
                shared_size=sum(f["size"] * f["n"] for f in shared),
                link_constants=k.LINK_CONSTANTS, link_types=k.LINK_TYPES,
                link_commands=k.LINK_COMMANDS, link_scenarios=k.LINK_SCENARIOS,
                link_reasons=k.LINK_REASONS, link_flags=k.LINK_FLAGS, messages=messages,
                payloads=k.LINK_PAYLOADS, sizes={m["name"]: m["size"] for m in messages})


def _context(lang: str) -> dict:
    ctx = dict(version=__version__, literal=_literal, limits=k.CONTROLLER_LIMITS,
               sv_states=k.SV_STATES, sv_events=k.SV_EVENTS, sv_sources=k.SV_FAULT_SOURCES,
               sv_transitions=k.SV_TRANSITIONS,
               formulas=[_formula(f, lang) for f in k.SENSOR_MODELS])
    ctx.update(_status_context())
    ctx.update(_link_context())
    return ctx


def c_headers() -> dict[str, str]:
    """The three contract headers' text, by file name."""
    ctx = _context("c")
    return {name: _env.get_template(name + ".j2").render(**ctx) for name in C_HEADERS}


def python_module() -> str:
    """The text of ``runtime_py/contracts.py``."""
    return _env.get_template("contracts.py.j2").render(**_context("py"))


def python_module_path(root: Path) -> Path:
    return Path(root) / PYTHON_MODULE


def python_module_stale(root: Path) -> bool:
    """Whether the checkout's ``runtime_py/contracts.py`` differs from what the
    definition gives."""
    path = python_module_path(root)
    try:
        return path.read_text(encoding="utf-8") != python_module()
    except OSError:
        return True


def write_python_module(root: Path) -> bool:
    """Write the checkout's ``runtime_py/contracts.py`` if it differs; True if written."""
    if not python_module_stale(root):
        return False
    path = python_module_path(root)
    tmp = path.with_name(path.name + ".new")
    tmp.write_text(python_module(), encoding="utf-8")
    tmp.replace(path)
    return True

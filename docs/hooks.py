"""MkDocs hook: the reference pages made from the sources at build time.

- reference/c-api.md         from runtime_c/include/stewart/*.h (its comments)
- reference/status-codes.md  from the header's stewart_status enum and the
                             board supervisor's fault sources (runtime_c/apps/board/supervisor.h)
- reference/parameters.md    from modelgen/default_params.toml (its comments)
- reference/functions.md     from generated/manifest.json (the generated functions)

Nothing here is copied by hand: change the header, the parameter file or
regenerate, and the next `make docs` shows it. Registered in mkdocs.yml
(`hooks:`); `python docs/hooks.py OUT_DIR` writes the pages without MkDocs.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: the public headers, as installed under <stewart/...>: the API's, and the
#: generated contract's (modelgen/contracts/) that it includes
CONTRACTS_H = REPO / "generated" / "stewart_contracts.h"
HEADERS = sorted((REPO / "runtime_c" / "include" / "stewart").glob("*.h")) + [CONTRACTS_H]
SUPERVISOR_H = REPO / "runtime_c" / "apps" / "board" / "supervisor.h"
PARAMS = REPO / "modelgen" / "default_params.toml"
MANIFEST = REPO / "generated" / "manifest.json"

_COMMENT = re.compile(r"/\*(.*?)\*/", re.S)


def _comment_text(raw: str) -> str:
    """The text of a /* ... */ comment, its leading stars removed, lines kept."""
    lines = []
    for line in raw.split("\n"):
        line = re.sub(r"^\s*\*? ?", "", line, count=1) if lines or line.strip().startswith("*") else line.strip()
        lines.append(line.rstrip())
    while lines and not lines[0].strip():
        lines.pop(0)
    while lines and not lines[-1].strip():
        lines.pop()
    return "\n".join(lines)


def _para(text: str) -> str:
    """A comment as Markdown: indented or aligned lines kept in a text block."""
    out, block = [], []
    for line in text.split("\n"):
        if line.startswith(("  ", "\t")) or re.match(r"^\S+\s{3,}\S", line):
            block.append(line)
            continue
        if block:
            out.append("\n```text\n" + "\n".join(block) + "\n```\n")
            block = []
        out.append(line)
    if block:
        out.append("\n```text\n" + "\n".join(block) + "\n```\n")
    return "\n".join(out).replace("<", "&lt;").replace(">", "&gt;") \
        .replace("```text\n", "```text\n").strip()


def _unescape_blocks(md: str) -> str:
    """Undo the &lt; escaping inside fenced blocks (they are shown verbatim)."""
    def fix(m):
        return m.group(0).replace("&lt;", "<").replace("&gt;", ">")
    return re.sub(r"```text\n.*?```", fix, md, flags=re.S)


def _items(source: str):
    """(comment, declaration) pairs of a header in order; the first is its preamble."""
    pos = 0
    pending = None
    for m in _COMMENT.finditer(source):
        code = source[pos:m.start()]
        if pending is not None or code.strip():
            yield pending, code
        pending = _comment_text(m.group(1))
        pos = m.end()
    yield pending, source[pos:]


def _declarations(code: str) -> list[tuple[str, str]]:
    """(name, C text) of the declarations in a stretch of code."""
    out = []
    for m in re.finditer(r"#define\s+(STEWART_\w+)[^\n]*", code):
        out.append((m.group(1), m.group(0).strip()))
    for m in re.finditer(r"STEWART_API\s+[^;]*?\b(stewart_\w+)\s*\([^;]*\);", code, re.S):
        out.append((m.group(1), re.sub(r"\s+", " ", m.group(0)).replace("( ", "(").strip()))
    m = re.search(r"typedef\s+(?:enum|struct)\s+(\w+)", code)
    if m:
        out.append((m.group(1), None))
    return out


def _enum_members(source: str, name: str) -> list[tuple[str, int, str]]:
    """(member, value, its comment) of `typedef enum name { ... }`."""
    body = re.search(r"typedef enum %s \{(.*?)\} %s;" % (name, name), source, re.S).group(1)
    members, comment = [], ""
    for tok in re.finditer(r"/\*(.*?)\*/|(STEWART_\w+)\s*=\s*(\d+)", body, re.S):
        if tok.group(1) is not None:
            comment = _comment_text(tok.group(1))
        else:
            members.append((tok.group(2), int(tok.group(3)), comment))
            comment = ""
    return members


def c_api_page() -> str:
    parts = ["# C API", "",
             "Generated at build time from the comments of the public header"
             f"{'s' if len(HEADERS) > 1 else ''} "
             + ", ".join(f"`{h.relative_to(REPO).as_posix()}`" for h in HEADERS)
             + " (`docs/hooks.py`). The status codes: [Status codes](status-codes.md); "
             "how to build, install and call the library: `runtime_c/README.md` and "
             "[Design → Controller](../design/controller.md).", ""]
    for header in HEADERS:
        source = header.read_text()
        items = list(_items(source))
        parts += [f"## `<stewart/{header.name}>`", ""]
        first = True
        for comment, code in items:
            if first and comment:
                parts += [_para(comment), ""]
                first = False
                comment = None
            decls, seen = [], set()
            for name, c_text in _declarations(code):
                if c_text == f"#define {name}" or name in seen:   # include guard, #else twin
                    continue
                seen.add(name)
                decls.append((name, c_text))
            enum = re.search(r"typedef enum (\w+) \{", code)
            if enum:
                name = enum.group(1)
                parts += [f"### `{name}`", "", _para(comment or ""), "",
                          "| value | name | meaning |", "|---|---|---|"]
                for member, value, text in _enum_members(source, name):
                    parts.append(f"| {value} | `{member}` | {_cell(text)} |")
                parts.append("")
                continue
            if not decls:
                continue
            names = [n for n, _ in decls]
            title = ", ".join(f"`{n}`" for n in names[:4]) + (" …" if len(names) > 4 else "")
            parts += [f"### {title}", ""]
            c_text = "\n".join(t for _, t in decls if t)
            if c_text:
                parts += ["```c", c_text, "```", ""]
            if comment:
                parts += [_para(comment), ""]
    return _unescape_blocks("\n".join(parts)) + "\n"


def _cell(text: str) -> str:
    return re.sub(r"\s+", " ", text).replace("|", "\\|").replace("<", "&lt;").strip()


def status_page() -> str:
    source = CONTRACTS_H.read_text()
    order = re.search(r"A step's status is the most severe condition of the sample, in this order:"
                      r"\s*\*?\s*([0-9, ]+)", source)
    parts = ["# Status codes", "",
             "Generated at build time (`docs/hooks.py`) from `stewart_status` in "
             "`generated/stewart_contracts.h` (the contract of `modelgen/contracts/`, "
             "installed as `<stewart/stewart_contracts.h>`) and from the supervisor's "
             "fault sources in `runtime_c/apps/board/supervisor.h`.", "",
             "## The controller's status codes", "",
             "Every function of the C library returns one; the Python controller "
             "(`runtime_py/reference/controller.py`) returns the same codes. "
             + (f"A step's status is the most severe condition of the sample, in the order "
                f"{order.group(1).strip().rstrip(',')}; every condition of the step is a bit "
                "(`1 << code`) of `stewart_controller_conditions`." if order else ""), "",
             "| code | name | meaning |", "|---|---|---|"]
    for member, value, text in _enum_members(source, "stewart_status"):
        parts.append(f"| {value} | `{member}` | {_cell(text) or 'success'} |")
    sv = SUPERVISOR_H.read_text()
    block = re.search(r"Fault sources, each to FAULT.*?\n(.*?)\n \* The first fault", sv, re.S)
    parts += ["", "## The board supervisor's fault sources", "",
              "The board program (`stewart_board`) faults with one of these sources "
              "(the `source` of its JSON's `supervisor`; [Design → Supervisor](../design/supervisor.md)); "
              "the states it applies in are in brackets.", "",
              "| source | condition |", "|---|---|"]
    if block:
        rows: list[list[str]] = []
        for line in block.group(1).split("\n"):
            line = re.sub(r"^ \*", "", line)
            m = re.match(r"^   (\S[\w-]*)\s{2,}(.*)$", line)
            if m:
                rows.append([m.group(1), m.group(2).strip()])
            elif rows and line.strip():
                rows[-1][1] += " " + line.strip()
        for src, text in rows:
            parts.append(f"| `{src}` | {_cell(text)} |")
    parts += ["", "## Exit codes", "",
              "The exit codes of the commands: [CLI and exit codes](cli.md#exit-codes)."]
    return "\n".join(parts) + "\n"


def parameters_page() -> str:
    text = PARAMS.read_text().split("\n")
    parts = ["# The parameter file", "",
             "Generated at build time (`docs/hooks.py`) from the comments of "
             "`modelgen/default_params.toml`, the shipped platform. Copy it, edit it and "
             "regenerate ([Guides → Parameters](../guides/parameters.md)).", ""]
    preamble, i = [], 0
    while i < len(text) and text[i].startswith("#"):
        preamble.append(text[i].lstrip("#").strip())
        i += 1
    parts += [" ".join(x for x in preamble if x), ""]
    comment: list[str] = []
    rows: list[tuple[str, str, str]] = []
    table = None

    def flush_table():
        if table is None:
            return
        if rows:
            parts.extend(["| key | shipped value | what it is |", "|---|---|---|"])
            for key, value, doc in rows:
                parts.append(f"| `{table}.{key}` | `{_cell(value)}` | {_cell(doc)} |")
            parts.append("")
        rows.clear()

    while i < len(text):
        line = text[i]
        stripped = line.strip()
        if stripped.startswith("#"):
            comment.append(stripped.lstrip("#").strip())
        elif m := re.match(r"^\[([\w.]+)\]", stripped):
            flush_table()
            table = m.group(1)
            parts += [f"## `[{table}]`", ""]
            if comment:
                parts += [" ".join(comment), ""]
            comment = []
        elif m := re.match(r"^([\w]+)\s*=\s*(.*)$", stripped):
            key, value = m.group(1), m.group(2)
            inline = ""
            depth = value.count("[") - value.count("]")
            while depth > 0 and i + 1 < len(text):
                i += 1
                nxt = text[i].strip()
                value += " " + nxt.split("#")[0].strip()
                depth += nxt.count("[") - nxt.count("]")
            if "#" in value and not value.lstrip().startswith('"'):
                value, inline = value.split("#", 1)
            elif re.match(r'^"[^"]*"\s*#', value):
                value, inline = value.split("#", 1)
            value = value.strip()
            if len(value) > 60:
                value = value[:57] + "…"
            rows.append((key, value, " ".join(comment + [inline.strip()]).strip()))
            comment = []
        # a blank line keeps a pending comment for the next key
        i += 1
    flush_table()
    return "\n".join(parts) + "\n"


def functions_page() -> str:
    m = json.loads(MANIFEST.read_text())
    parts = ["# Generated functions", "",
             "Generated at build time (`docs/hooks.py`) from `generated/manifest.json`: "
             "every function `modelgen generate` emits, the file it is in "
             "(`generated/stewart_ctrl_model.c`, the C controller's, "
             "`generated/stewart_fast.c`, the Python controller's fast estimator, or "
             "`generated/stewart.c`, the others), its inputs and "
             "outputs (dense, column-major) and its operation count. What the files are: "
             "[Generated files](generated-files.md).", "",
             f"Made by modelgen {m['modelgen_version']} with CasADi {m['casadi_version']}.", "",
             "| C function | file | computes | inputs | outputs | operations |",
             "|---|---|---|---|---|---|"]

    def shapes(xs):
        return ", ".join(f"{x['name']} {x['shape'][0]}×{x['shape'][1]}" for x in xs)
    for f in m["functions"]:
        parts.append(f"| `{f['c_name']}` | `{f['c_file']}` | {_cell(f.get('doc', ''))} "
                     f"| {_cell(shapes(f['inputs']))} "
                     f"| {_cell(shapes(f['outputs']))} | {f['operations']} |")
    return "\n".join(parts) + "\n"


def link_layouts_page() -> str:
    """Every link payload's fields, offsets and sizes, from the contract."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from modelgen import contracts as k

    parts = ["# Link layouts", "",
             "Generated at build time (`docs/hooks.py`) from `modelgen/contracts/`, the one "
             "definition the board's codec (`generated/stewart_board_contracts.h`) and the PC's "
             "(`runtime_py/contracts.py`) are generated from. Every field is little-endian, in "
             "the order given, with no padding. What each message does: [The link](../link.md).",
             "", "| type | name | payload |", "|---|---|---|"]
    for name, number in k.LINK_TYPES:
        payload = k.LINK_PAYLOADS[name]
        parts.append(f"| {number} | {name} | [`link_{payload}`](#link_{payload}) |")
    for m in (k.LINK_HEADER,) + k.LINK_MESSAGES:
        parts += ["", f"## `link_{m.name}`", "", f"{m.doc}; {k.payload_size(m)} bytes.", "",
                  "| offset | bytes | type | field | meaning |", "|---|---|---|---|---|"]
        offset = 0
        for f in m.fields:
            size = k.field_size(f)
            shape = "" if f.count == 1 and f.rows == 1 and f.kind != "bytes" else (
                f"[{f.rows}][{f.count}]" if f.rows != 1 else f"[{f.count}]")
            kind = "u8" if f.kind == "bytes" else f.kind
            parts.append(f"| {offset} | {size} | `{kind}{shape}` | `{f.name}` | {_cell(f.doc)} |")
            offset += size
    return "\n".join(parts) + "\n"


PAGES = {
    "reference/c-api.md": c_api_page,
    "reference/link-layouts.md": link_layouts_page,
    "reference/status-codes.md": status_page,
    "reference/parameters.md": parameters_page,
    "reference/functions.md": functions_page,
}


def _contract_tables() -> dict[str, str]:
    """The supervisor's tables, from the contract (markers in the design pages)."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from modelgen import contracts as k

    states = ["| state | outputs |", "|---|---|"]
    states += [f"| {s.text} | {_cell(s.doc)} |" for s in k.SV_STATES]
    events = {e.name: e.text for e in k.SV_EVENTS}
    moves = ["| from | event | to | when |", "|---|---|---|---|"]
    moves += [f"| {a} | {events[e]} | {b} | {_cell(when)} |" for a, e, b, when in k.SV_TRANSITIONS]
    return {"sv-states": "\n".join(states), "sv-transitions": "\n".join(moves)}


def on_page_markdown(markdown, page, config, files):
    """Replace each ``<!-- contract: NAME -->`` marker with its table."""
    if "<!-- contract:" not in markdown:
        return markdown
    tables = _contract_tables()
    return re.sub(r"<!-- contract: ([\w-]+) -->", lambda m: tables[m.group(1)], markdown)


def on_files(files, config):
    """Add the generated pages to the site (MkDocs >= 1.6: File.generated)."""
    from mkdocs.structure.files import File

    for uri, make in PAGES.items():
        existing = files.get_file_from_path(uri)
        if existing is not None:
            files.remove(existing)
        files.append(File.generated(config, uri, content=make()))
    return files


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "build/reference")
    for uri, make in PAGES.items():
        target = out / uri
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(make())
        print(target)

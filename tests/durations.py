"""Each test file's time in a whole run, the order `make test` hands files to
its workers in (longest first: tests/conftest.py).

    python tests/durations.py JUNIT.xml        (make test-durations)

reads a JUnit report of the whole suite (pytest --junitxml) and writes
tests/file_durations.json: {file name: seconds, summed over its tests}. The
figures only order the files; a file not in it goes after those that are.
"""
from __future__ import annotations

import collections
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

OUT = Path(__file__).resolve().parent / "file_durations.json"


def file_durations(junit: Path) -> dict[str, float]:
    per: dict[str, float] = collections.Counter()
    for case in ET.parse(junit).iter("testcase"):
        per[case.get("classname").split(".")[-1] + ".py"] += float(case.get("time") or 0.0)
    return {name: round(t, 1) for name, t in sorted(per.items(), key=lambda kv: -kv[1])}


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not Path(argv[0]).is_file():
        print("usage: python tests/durations.py JUNIT.xml (a report of the whole suite)",
              file=sys.stderr)
        return 2
    try:
        table = file_durations(Path(argv[0]))
    except ET.ParseError as exc:
        print(f"{argv[0]}: not a JUnit report: {exc}", file=sys.stderr)
        return 2
    if not table:
        print(f"{argv[0]}: no test cases in it", file=sys.stderr)
        return 2
    OUT.write_text(json.dumps(table, indent=1) + "\n")
    print(f"{OUT.name}: {len(table)} files, {sum(table.values()):.0f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

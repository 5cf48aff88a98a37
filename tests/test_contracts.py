"""The runtimes' contracts (modelgen/contracts/): generated once, into the C
headers of every generated folder and into runtime_py/contracts.py, and
copied nowhere else.

The committed outputs are regenerated and compared byte for byte; the C
header's values are read back from its text (an independent parse) and
compared with the Python module's; the sensor model's C and Python versions
are compared on the same inputs, against a formula written out here; and the
source tree is searched for a hand copy of any contract name, table or formula.
"""
from __future__ import annotations

import ctypes
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from modelgen import contracts as k
from modelgen import contracts_emit
from runtime_py import contracts as c

REPO = Path(__file__).resolve().parent.parent
GENERATED = REPO / "generated"


def test_the_committed_contracts_are_what_the_definition_gives():
    for name, text in contracts_emit.c_headers().items():
        assert (GENERATED / name).read_text() == text, name
    assert (REPO / contracts_emit.PYTHON_MODULE).read_text() == contracts_emit.python_module()


def _defines(text: str) -> dict[str, str]:
    return dict(re.findall(r"^#define (\w+) (\S+)", text, re.M))


def _enum(text: str, name: str) -> dict[str, int]:
    body = re.search(rf"typedef enum {name} \{{(.*?)\}} {name};", text, re.S).group(1)
    body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
    out, n = {}, -1
    for item in (x.strip() for x in body.split(",")):
        if not item:
            continue
        m = re.fullmatch(r"(\w+)(?:\s*=\s*(\d+))?", item)
        n = int(m.group(2)) if m.group(2) else n + 1
        out[m.group(1)] = n
    return out


def test_the_codes_are_numbered_in_severity_order():
    """A step's status is its most severe condition, which the C step takes as
    the lowest nonzero code: the codes 1.. follow SEVERITY, every error (ERR_*:
    nothing done, or the fallback forces) before every warning (WARN_*: the
    forces computed), WARN_FIRST the first warning."""
    codes = {s.name: s.code for s in k.STATUSES}
    assert codes["OK"] == 0
    assert [codes[name] for name in k.SEVERITY] == list(range(1, len(codes)))
    errors = [v for name, v in codes.items() if name.startswith("ERR_")]
    warnings = [v for name, v in codes.items() if name.startswith("WARN_")]
    assert len(errors) + len(warnings) + 1 == len(codes)
    assert max(errors) < k.WARN_FIRST == min(warnings)
    assert c.SEVERITY == tuple(range(1, len(c.STATUS))) and c.WARN_FIRST == k.WARN_FIRST
    assert c.WORKED_AROUND == tuple(sorted(warnings))


def test_the_c_header_and_the_python_module_agree():
    text = (GENERATED / "stewart_contracts.h").read_text()
    status = _enum(text, "stewart_status")
    assert {name.removeprefix("STEWART_"): v for name, v in status.items()} == c.STATUS
    defines = _defines(text)
    for group in k.CONTROLLER_LIMITS:
        for const in group.constants:
            assert float(defines["STEWART_" + const.name]) == getattr(c, const.name), const.name
    assert status[defines["STEWART_WARN_FIRST"]] == c.WARN_FIRST
    assert int(defines["STEWART_N_STATUS"]) == len(c.STATUS)
    messages = re.search(r"#define STEWART_STATUS_MESSAGES \{(.*?)\n\}", text, re.S).group(1)
    assert re.findall(r'"([^"]*)"', messages) == [c.STATUS_MESSAGES[i] for i in range(len(c.STATUS))]

    board = (GENERATED / "stewart_board_contracts.h").read_text()
    for enum, names in (("sv_state", c.SV_STATES), ("sv_event", c.SV_EVENTS),
                        ("sv_fault_source", c.SV_FAULT_SOURCES)):
        values = _enum(board, enum)
        assert len(values) == len(names) + 1, enum          # and SV_N_*
    for macro, names in (("SV_STATE_NAMES", c.SV_STATES), ("SV_EVENT_NAMES", c.SV_EVENTS),
                         ("SV_SOURCE_NAMES", c.SV_FAULT_SOURCES)):
        body = re.search(rf"#define {macro} \{{(.*?)\}}", board, re.S).group(1)
        assert tuple(re.findall(r'"([^"]+)"', body)) == names, macro
    defines = _defines(board)
    for const in k.LINK_CONSTANTS:
        assert int(defines["LINK_" + const.name].rstrip("u"), 0) == getattr(c, "LINK_" + const.name)
    for t, n in _enum(board, "link_type").items():
        assert getattr(c, t) == n
    for cls in set(c.LINK_PAYLOADS.values()) | {c.Header}:
        name = re.sub(r"(?<!^)([A-Z])", r"_\1", cls.__name__).upper()
        assert int(defines[f"LINK_{name}_SIZE"]) == cls.FMT.size == getattr(c, f"LINK_{name}_SIZE")


def test_the_supervisors_transitions_are_the_tables():
    """Each (from, event) allowed once; every state reachable from INIT, and
    FAULT from every state after INIT; only RESET leaves FAULT."""
    pairs = [(a, e) for a, e, _ in c.SV_TRANSITIONS]
    assert len(set(pairs)) == len(pairs)
    assert {a for a, _, _ in c.SV_TRANSITIONS} | {b for _, _, b in c.SV_TRANSITIONS} == set(c.SV_STATES)
    assert {a for a, e, b in c.SV_TRANSITIONS if b == "FAULT"} == set(c.SV_STATES) - {"FAULT"}
    assert [(e, b) for a, e, b in c.SV_TRANSITIONS if a == "FAULT"] == [("reset", "IDLE")]
    assert {e for _, e, _ in c.SV_TRANSITIONS} == set(c.SV_EVENTS)


def test_a_payloads_pack_and_unpack_are_inverse_and_the_layout_little_endian():
    tm = c.Telemetry(t=1.5, period=-3, state=5, fault=14, status=-1, estimate=tuple(range(12)))
    data = tm.pack()
    assert len(data) == c.LINK_TELEMETRY_SIZE == 492
    assert c.Telemetry.unpack(data) == tm
    assert data[:8] == np.float64(1.5).tobytes()
    assert data[8:16] == (-3).to_bytes(8, "little", signed=True)
    assert data[16:20] == bytes([5, 14, 0, 0]) and data[20:24] == b"\xff\xff\xff\xff"
    chunk = c.TrajChunk(1, 2, 3, 2, 40, tuple(tuple(float(7 * i + j) for j in range(7))
                                              for i in range(c.LINK_TRAJ_CHUNK_ROWS)))
    assert c.TrajChunk.unpack(chunk.pack()) == chunk
    assert chunk.pack()[12:20] == np.float64(0.0).tobytes()
    assert chunk.pack()[12 + 8 * 8:12 + 9 * 8] == np.float64(8.0).tobytes()   # row 1, column 1


def _potentiometer_written_out(s, noise, gain, offset, lo, hi, bits):
    """The board's potentiometer and ADC, from docs/actuators.md: the wiper
    voltage offset + gain s + noise, rounded to the nearest of 2^bits codes
    (ties to even), clipped to the ADC's range, and converted back."""
    lsb = (hi - lo) / 2 ** bits
    v = offset + gain * s + noise
    code = min(max(float(np.round((v - lo) / lsb)), 0.0), 2 ** bits - 1.0)
    return (lo + code * lsb - offset) / gain


@pytest.fixture(scope="module")
def sensors_lib(tmp_path_factory):
    """generated/stewart_sensors.h's functions in a shared library."""
    out = tmp_path_factory.mktemp("sensors")
    src = out / "sensors.c"
    src.write_text('#include "stewart_sensors.h"\n'
                   "double pot(double s, double n) { return stewart_potentiometer_length(s, n); }\n"
                   "double adc(double v) { return stewart_adc_volts(v); }\n")
    lib = out / "libsensors.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
                    "-shared", "-fPIC", f"-I{GENERATED}", str(src), "-o", str(lib), "-lm"],
                   check=True)
    dll = ctypes.CDLL(str(lib))
    for f in (dll.pot, dll.adc):
        f.restype = ctypes.c_double
    dll.pot.argtypes = [ctypes.c_double, ctypes.c_double]
    dll.adc.argtypes = [ctypes.c_double]
    return dll


def test_the_sensor_model_is_the_same_in_c_and_python_and_the_formula(sensors_lib):
    from runtime_py.native.compiled import read_constants
    const = read_constants(GENERATED)
    p = (const["STEWART_POT_GAIN"], const["STEWART_POT_OFFSET"], const["STEWART_ADC_MIN"],
         const["STEWART_ADC_MAX"], int(const["STEWART_ADC_BITS"]))
    rng = np.random.default_rng(1)
    s = np.concatenate([rng.uniform(0.2, 0.55, 400), [0.0, 1.0, 0.3, np.nan]])
    noise = np.concatenate([rng.normal(0, 0.01, 400), [0.0, 0.0, np.inf, 0.0]])
    lsb = (p[3] - p[2]) / 2 ** p[4]
    # readings that fall exactly half-way between two codes: ties to even
    s[:4] = (np.array([10.5, 11.5, 2000.5, 2001.5]) * lsb + p[2] - p[1]) / p[0]
    noise[:4] = 0.0
    py = c.potentiometer_length(s, noise, *p)
    pot = k.sensor_model("potentiometer_length")
    for i in range(s.size):
        want = _potentiometer_written_out(s[i], noise[i], *p)
        got_c = sensors_lib.pot(s[i], noise[i])
        got_def = pot.evaluate(s_true=s[i], noise_volts=noise[i], gain=p[0], offset=p[1],
                               adc_min=p[2], adc_max=p[3], adc_bits=p[4])
        if math.isnan(want):
            assert math.isnan(got_c) and math.isnan(py[i]) and math.isnan(got_def)
        else:
            assert got_c == want == py[i] == got_def, (i, s[i], noise[i])
    assert sensors_lib.adc(-1.0) == p[2] and sensors_lib.adc(99.0) == p[2] + (2 ** p[4] - 1) * lsb
    assert sensors_lib.adc(10.5 * lsb + p[2]) == 10 * lsb + p[2]        # a tie: to even
    assert c.adc_lsb(p[2], p[3], p[4]) == lsb
    assert k.sensor_model("adc_lsb").evaluate(adc_min=p[2], adc_max=p[3], adc_bits=p[4]) == lsb


# ---- no hand copy -------------------------------------------------------------

def _sources():
    """Every hand-written source file the contracts could be copied into."""
    skip = {REPO / "modelgen" / "contracts_emit.py", REPO / contracts_emit.PYTHON_MODULE}
    for top in ("modelgen", "runtime_py", "runtime_c"):
        for path in sorted((REPO / top).rglob("*")):
            if (path.suffix in (".py", ".c", ".h", ".js") and path not in skip
                    and path.parent != REPO / "modelgen" / "contracts"
                    and "third_party" not in path.parts and "vendor" not in path.parts
                    and "templates" not in path.parts and "shipped" not in path.parts):
                yield path


def _copies() -> list[str]:
    limits = [x.name for g in k.CONTROLLER_LIMITS for x in g.constants]
    statuses = [s.name for s in k.STATUSES]
    link = [x.name for x in k.LINK_CONSTANTS]
    patterns = [
        # a Python name of the contract given a number
        re.compile(rf"^\s*(?:{'|'.join(limits + statuses)})\s*=\s*[-\d(]", re.M),
        # a C definition of one
        re.compile(rf"#define STEWART_(?:{'|'.join(limits)})\b"),
        re.compile(rf"\bSTEWART_(?:{'|'.join(statuses)})\s*=\s*\d"),
        re.compile(rf"#define LINK_(?:{'|'.join(link)})\b"),
        re.compile(r"\bLINK_(?:HELLO|TELEMETRY|CMD_POSE|R_STALE|F_TRUTH)\s*=\s*\d"),
        re.compile(r"typedef (?:enum sv_(?:state|event|fault_source)|struct link_(?:"
                   + "|".join(m.name for m in k.LINK_MESSAGES) + r"))\b"),
        re.compile(r"^\s*SV_(?:INIT|SRC_\w+|EV_\w+)\s*[,=]", re.M),
        # a table of names: any three fault sources or events in a row, quoted
        re.compile(r'"(?:self-test|io-read)",\s*"(?:io-read|io-write)",\s*"'),
        re.compile(r'"start-run",\s*"start-homing"'),
        re.compile(r'"INIT",\s*"IDLE",\s*"HOMING"'),
        re.compile(r'"no-hello"|\b6: "unknown"'),
        # a layout's struct format, a size table or the ADC's formula
        re.compile(r'"<(?:BBH8sfHH16s|dqBBBBiI|HBBIQQH|HBBIQ)'),
        re.compile(r"case LINK_\w+: return \d"),
        re.compile(r"1L << STEWART_ADC_BITS|ldexp\(1\.0, STEWART_ADC_BITS\)|2(?:\.0)? \*\* \w*bits"),
    ]
    found = []
    for path in _sources():
        text = path.read_text(errors="replace")
        for pattern in patterns:
            for m in pattern.finditer(text):
                line = text.count("\n", 0, m.start()) + 1
                found.append(f"{path.relative_to(REPO)}:{line}: {m.group(0).strip()}")
    return found


def test_no_contract_is_copied_by_hand():
    assert _copies() == []


def test_the_search_finds_a_copy(tmp_path, monkeypatch):
    """The search is not blind: each kind of copy planted in a file is found."""
    planted = tmp_path / "runtime_py" / "planted.py"
    planted.parent.mkdir()
    planted.write_text('ERR_NUMERIC = 11\nFAULTS = ("none", "self-test", "io-read", "io-write")\n'
                       'FMT = struct.Struct("<HBBIQQH")\nlsb = (hi - lo) / 2 ** bits\n')
    header = tmp_path / "runtime_c" / "planted.h"
    header.parent.mkdir()
    header.write_text("#define STEWART_DRIFT_H 40.0\n#define LINK_VERSION 3\n"
                      "typedef enum sv_state { SV_INIT, SV_IDLE } sv_state;\n")
    monkeypatch.setattr(__import__(__name__), "REPO", tmp_path)
    found = _copies()
    assert len(found) == 7, found

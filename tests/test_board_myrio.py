"""The board program's myrio backend and its configuration.

- the generated ``stewart_board_config.h`` holds the ``[board]`` values
  (pin map, calibration, PWM registers, budgets) of the parameter file;
- ``test_board_io_myrio`` (runtime_c/tests, the backend against the fake of
  NI's C Support for myRIO) passes on the host, under AddressSanitizer/UBSan
  and as an ARM binary under qemu-arm, with the shipped configuration and
  with another one (MSP C channels, signed inputs, a clock divider of 4,
  per-leg calibration, an active-low E-stop): regenerating reconfigures it;
- with ``-DMYRIO_C_SUPPORT_DIR`` CMake builds the backend against the given
  sources (here a stand-in folder laid out like NI's, made of the fake).

Only the test's own targets are built (not the controller library), each in a
build folder of its own: about 20 s from scratch, most of it the regeneration.
"""
from __future__ import annotations

import copy
import re
import shutil
import subprocess
import tomllib
import warnings
from pathlib import Path

import pytest

import modelgen
from modelgen import board as bm
from modelgen import codegen, paths
from runtime_py.native.c_build import SOURCE, toolchain_args

REPO = Path(__file__).resolve().parent.parent
FAKE = SOURCE / "tests" / "fakes" / "myrio"


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}:\n{proc.stdout[-4000:]}{proc.stderr[-4000:]}"
    return proc


def _build(name: str, generated: Path, *, arm=False, sanitize=False, extra=(),
           target="test_board_io_myrio") -> Path:
    if arm:
        for tool in ("arm-linux-gnueabi-gcc", "qemu-arm"):
            if shutil.which(tool) is None:
                pytest.fail(f"{tool} not found: apt-get install gcc-arm-linux-gnueabi qemu-user")
    out = paths.build_root() / "runtime_c" / name
    cmd = ["cmake", "-S", SOURCE, "-B", out, "-DCMAKE_BUILD_TYPE=Release",
           f"-DSTEWART_GENERATED_DIR={generated.resolve()}", *extra]
    if arm:
        cmd += toolchain_args()
    if sanitize:
        cmd += ["-DSTEWART_SANITIZE=ON", "-DSTEWART_OPT_FLAGS=-O1"]
    _run(cmd)
    _run(["cmake", "--build", out, "--target", target, "-j", "2"])
    return out


def _ctest(build_dir: Path) -> str:
    proc = _run(["ctest", "--test-dir", build_dir, "-R", "^test_board_io_myrio$",
                 "--output-on-failure", "-V"])
    assert "100% tests passed, 0 tests failed out of 1" in proc.stdout, proc.stdout
    m = re.search(r"test_board_io_myrio: (\d+) checks, 0 failed", proc.stdout)
    assert m and int(m.group(1)) > 250, proc.stdout
    return proc.stdout


def _header(generated: Path) -> str:
    return (generated / "stewart_board_config.h").read_text()


def _define(text: str, name: str) -> str:
    m = re.search(rf"^#define {name} (\S+)", text, re.M)
    assert m, name
    return m.group(1)


def _array(text: str, name: str) -> list[str]:
    m = re.search(rf"{name}\[6\] = {{ (.*) }};", text)
    assert m, name
    return [v.strip().strip('"') for v in m.group(1).split(",")]


# ---- the generated header ------------------------------------------------------

def test_the_generated_header_holds_the_board_section(params):
    b = params.board
    text = _header(REPO / "generated")
    assert _define(text, "STEWART_BOARD_PARAMS_SHA256") == f'"{params.sha256}"'
    pwm = b.pwm_setting
    assert (pwm.divider, pwm.clock_select, pwm.counter_max, pwm.steps) == (1, 1, 1999, 2000)
    assert pwm.achieved_hz == 20000.0 and pwm.resolution == 0.0005
    assert _define(text, "STEWART_BOARD_PWM_COUNTER_MAX") == "1999"
    assert _define(text, "STEWART_BOARD_PWM_STEPS") == "2000"
    assert _define(text, "STEWART_BOARD_PWM_CLOCK_SELECT") == "1"
    assert float(_define(text, "STEWART_BOARD_PWM_FREQUENCY_ACHIEVED")) == 20000.0
    assert _array(text, "STEWART_BOARD_PWM_NAME") == list(b.pwm)
    assert _array(text, "STEWART_BOARD_IN1_NAME") == list(b.in1)
    assert _array(text, "STEWART_BOARD_POT_NAME") == list(b.pot)
    assert _array(text, "STEWART_BOARD_PWM_CONNECTOR") == ["0", "0", "0", "1", "1", "1"]
    assert _array(text, "STEWART_BOARD_PWM_SYSSELECT_BIT") == ["2", "3", "4", "2", "3", "4"]
    assert [float(v) for v in _array(text, "STEWART_BOARD_POT_GAIN")] == [params.drive.pot_gain] * 6
    assert [float(v) for v in _array(text, "STEWART_BOARD_POT_OFFSET")] == [params.drive.pot_offset] * 6
    assert float(_define(text, "STEWART_BOARD_LOOP_RATE")) == 1 / params.sample_time
    assert _define(text, "STEWART_BOARD_LOOP_PERIOD_NS") == "10000000L"
    assert _define(text, "STEWART_BOARD_RT_PRIORITY") == "70"
    assert _define(text, "STEWART_BOARD_SATURATION_BUDGET_PERIODS") == "50"
    assert _define(text, "STEWART_BOARD_REINIT_BUDGET_PERIODS") == "50"
    assert float(_define(text, "STEWART_BOARD_LEG_MIN_LENGTH")) == params.min_length + b.leg_margin
    assert _define(text, "STEWART_BOARD_IMU_SOURCE") == "0"          # the link
    assert _define(text, "STEWART_BOARD_ESTOP_NAME") == '"A/DIO13"'
    import json
    man = json.loads((REPO / "generated" / "manifest.json").read_text())
    assert man["board_header"] == "stewart_board_config.h"
    assert man["board"]["steps"] == 2000


def test_the_wiring_table_of_the_board_guide_is_the_default_pin_map(params):
    """docs/guides/board.md "Deployment on the myRIO": one row per leg, the MXP
    pins of the shipped [board]."""
    guide = (REPO / "docs" / "guides" / "board.md").read_text()
    assert "\n## Deployment on the myRIO\n" in guide, "the board guide's deployment section is missing"
    section = guide.split("\n## Deployment on the myRIO\n", 1)[1].split("\n## ", 1)[0]
    for i in range(6):
        p = [bm.PINS[getattr(params.board, role)[i]] for role in ("pwm", "in1", "in2", "pot")]
        row = (f"| {i + 1} | {p[0].name} (pin {p[0].header[0]}) | {p[1].name} (pin {p[1].header[0]}) "
               f"| {p[2].name} (pin {p[2].header[0]}) | {p[3].name} (pin {p[3].header[0]}) |")
        assert row in section, row


# ---- the C test against the fake -------------------------------------------------

@pytest.mark.parametrize("variant", ["host", "sanitized", "arm"])
def test_backend_against_the_fake(variant):
    build_dir = _build(f"myrio-fake-{variant}", REPO / "generated", arm=variant == "arm",
                       sanitize=variant == "sanitized")
    _ctest(build_dir)


def _other_board(tmp_path: Path) -> Path:
    """The shipped parameters with another [board]: MSP C channels (signed
    +-10 V inputs), a 250 Hz PWM (clock divider 4), per-leg calibration with a
    reversed potentiometer, an active-low E-stop on MSP (its 40 kOhm pull-down:
    a cut wire reads low, active), a 0.2 s re-initialization
    budget."""
    doc = tomllib.loads(modelgen.params.DEFAULT_PARAMS_PATH.read_text())
    doc["board"] = {
        "pwm": ["C/PWM0", "A/PWM1", "B/PWM2", "C/PWM1", "A/PWM0", "B/PWM0"],
        "in1": ["C/DIO0", "A/DIO2", "B/DIO6", "C/DIO4", "A/DIO0", "B/DIO12"],
        "in2": ["C/DIO1", "A/DIO3", "B/DIO7", "C/DIO5", "A/DIO1", "B/DIO13"],
        "pot": ["C/AI0", "A/AI3", "B/AI1", "C/AI1", "A/AI0", "B/AI3"],
        "pot_gain": [40.0, 24.0, 20.0, -40.0, 25.0, 22.0],
        "pot_offset": [-14.0, -6.4, -5.2, 14.0, -6.75, -5.9],
        "pwm_frequency": 250.0, "estop_pin": "C/DIO6", "estop_active": "low",
        "imu_timeout_periods": 3, "reinit_budget_s": 0.2,
    }
    from test_params import to_toml
    path = tmp_path / "other_board.toml"
    path.write_text(to_toml(doc))
    return path


@pytest.mark.slow
def test_backend_against_the_fake_with_another_configuration(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", modelgen.ParameterWarning)
        p = modelgen.load_params(_other_board(tmp_path))
    s = p.board.pwm_setting
    assert (s.divider, s.clock_select, s.counter_max, s.steps) == (4, 3, 39999, 40000)
    gen = tmp_path / "generated"
    codegen.generate(p, gen)
    text = _header(gen)
    assert _array(text, "STEWART_BOARD_PWM_CONNECTOR") == ["2", "0", "1", "2", "0", "1"]
    assert _array(text, "STEWART_BOARD_PWM_SYSSELECT_BIT") == ["1", "3", "4", "3", "2", "2"]
    assert _array(text, "STEWART_BOARD_POT_MIN_VOLTS")[0] == "-10.0"
    assert _define(text, "STEWART_BOARD_ESTOP_ACTIVE_HIGH") == "0"
    assert _define(text, "STEWART_BOARD_REINIT_BUDGET_PERIODS") == "20"
    out = _build("myrio-fake-other", gen)
    _ctest(out)
    # the supervisor takes the budget from [board]: its test checks 20 periods
    _run(["cmake", "--build", out, "--target", "test_supervisor", "-j", "2"])
    proc = _run(["ctest", "--test-dir", out, "-R", "^test_supervisor$", "--output-on-failure"])
    assert "100% tests passed, 0 tests failed out of 1" in proc.stdout, proc.stdout


@pytest.mark.slow
def test_backend_refuses_an_estop_that_reads_released_when_cut(tmp_path):
    """An active-low E-stop on MXP (its 40 kOhm pull-up: a cut wire reads high,
    "released"): the backend's open() refuses it (the C test's refused branch)."""
    doc = tomllib.loads(modelgen.params.DEFAULT_PARAMS_PATH.read_text())
    doc.setdefault("board", {})["estop_active"] = "low"
    from test_params import to_toml
    path = tmp_path / "low_estop.toml"
    path.write_text(to_toml(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", modelgen.ParameterWarning)
        p = modelgen.load_params(path)
    gen = tmp_path / "generated"
    codegen.generate(p, gen)
    assert _define(_header(gen), "STEWART_BOARD_ESTOP_ACTIVE_HIGH") == "0"
    out = _build("myrio-fake-low-estop", gen)
    proc = _run(["ctest", "--test-dir", out, "-R", "^test_board_io_myrio$", "-V"])
    assert "test_board_io_myrio (E-stop refused): " in proc.stdout and " 0 failed" in proc.stdout, proc.stdout


def ni_standin(root: Path, dio_members: str | None = None) -> Path:
    """A stand-in for NI's C Support for myRIO, laid out like NI's and made of
    the fake: its MyRio.c includes "myRIO.h" as NI's does (the file is MyRio.h)
    and loads a library with dlopen as NI's NiFpga.c does; ``dio_members``
    replaces MyRio_Dio's members (another C Support layout)."""
    ni = root / "C Support for myRIO" / "source"
    (ni / "csupport").mkdir(parents=True)
    for h in ("MyRio.h", "NiFpga.h", "MyRio1900.h", "AIO.h", "DIO.h", "PWM.h", "fake_myrio.h"):
        shutil.copy(FAKE / h, ni / "csupport" / h)
    if dio_members is not None:
        dio = ni / "csupport" / "DIO.h"
        dio.write_text(re.sub(r"typedef struct \{[^}]*\} MyRio_Dio;",
                              "typedef struct {" + dio_members + "} MyRio_Dio;", dio.read_text()))
    (ni / "MyRio.c").write_text(
        '#include "myRIO.h"\n#include <dlfcn.h>\n' + (FAKE / "fake_myrio.c").read_text()
        + '\n__attribute__((constructor)) static void stand_in_load(void)\n'
          '{ void *h = dlopen("libNiFpga.so", RTLD_LAZY); if (h) dlclose(h); }\n')
    for c in ("NiFpga.c", "AIO.c", "DIO.c", "PWM.c"):
        (ni / c).write_text("/* stand-in */\ntypedef int stand_in;\n")
    (ni / "csupport" / "NiFpga_MyRio1900Fpga60.h").write_text("/* stand-in */\n")
    return ni


@pytest.mark.slow
def test_cmake_builds_the_backend_on_given_ni_sources(tmp_path):
    """-DMYRIO_C_SUPPORT_DIR: NI's files are found in the folder (here a stand-in
    laid out like NI's, made of the fake) and the backend compiles on them, as
    they are: NI's "myRIO.h" is the generated shim, which only NI's sources see."""
    ni = ni_standin(tmp_path)
    out = _build("myrio-ni-standin", REPO / "generated", target="board_io_myrio",
                 extra=[f"-DMYRIO_C_SUPPORT_DIR={ni}"])
    assert list(out.glob("libboard_io_myrio.a")) and list(out.glob("libmyrio_c_support.a"))
    shim = out / "myrio_case_shim" / "myRIO.h"
    assert '#include "MyRio.h"' in shim.read_text()
    flags = {p.parent.name: p.read_text() for p in out.glob("**/CMakeFiles/*/flags.make")}
    assert str(shim.parent) in flags["myrio_c_support.dir"]
    assert str(shim.parent) not in flags["board_io_myrio.dir"]
    # without the folder: a clear error naming the missing file
    proc = subprocess.run(["cmake", "-S", str(SOURCE), "-B", str(tmp_path / "b"),
                           f"-DMYRIO_C_SUPPORT_DIR={tmp_path / 'nothing'}"],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "MyRio.c not found" in proc.stderr


def test_cmake_refuses_another_c_support_layout(tmp_path):
    """A 2013 (Fpga10) tree, whose MyRio_Dio is {reg, bit}: one error that says
    what it found, before anything compiles."""
    ni = ni_standin(tmp_path, dio_members=" uint32_t reg; uint8_t bit; ")
    (ni / "csupport" / "NiFpga_MyRio1900Fpga60.h").rename(ni / "csupport" / "NiFpga_MyRio1900Fpga10.h")
    proc = subprocess.run(["cmake", "-S", str(SOURCE), "-B", str(tmp_path / "b"),
                           f"-DSTEWART_GENERATED_DIR={REPO / 'generated'}",
                           f"-DMYRIO_C_SUPPORT_DIR={ni}"], capture_output=True, text=True)
    assert proc.returncode != 0
    err = " ".join(proc.stderr.split())
    assert "unsupported C Support layout" in err and "NiFpga_MyRio1900Fpga10" in err, err
    assert "MyRio_Dio { uint32_t reg; uint8_t bit; }" in err and "no MyRio_Dio.dir" in err, err


# ---- the PWM arithmetic --------------------------------------------------------

@pytest.mark.parametrize("f, divider, steps", [(20000, 1, 2000), (25000, 1, 1600),
                                               (1000, 1, 40000), (610.5, 1, 65520),
                                               (500, 2, 40000), (100, 8, 50000),
                                               (10, 64, 62500)])
def test_pwm_settings(f, divider, steps):
    s = bm.pwm_settings(f)
    assert (s.divider, s.steps, s.counter_max) == (divider, steps, steps - 1)
    assert s.clock_select == bm.PWM_DIVIDERS.index(divider) + 1
    assert abs(s.achieved_hz - f) / f < 0.5 / steps + 1e-12
    assert s.steps <= 65535

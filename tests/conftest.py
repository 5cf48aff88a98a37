"""Shared fixtures: the default platform, its CasADi model and its compiled C.

The generated code is compiled once per run (``build_library`` caches by a
hash of the source), never once per test.
"""
from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

import modelgen
from runtime_py.native.compiled import CompiledModel

REPO = Path(__file__).resolve().parent.parent


def _compiler_cache() -> None:
    """Every CMake folder the suite configures compiles through ccache, the
    runtime's own folders and those a test configures with cmake itself
    (CMAKE_C_COMPILER_LAUNCHER, which CMake reads at a folder's first
    configuration): the cache of ``make run``'s builds (this clone's
    build/ccache), paths under the clone rewritten relative (CCACHE_BASEDIR;
    runtime_py.native.c_build.compiler_cache). A variant's build folder whose
    generated C files differ from another's only in the provenance comment (latency,
    limit, noise variants; runtime_c/CMakeLists.txt compiles copies at the
    same relative path in every folder) reuses that compile instead of 30 s
    of its own. The objects are the compiler's own; without ccache (or with
    a launcher already set) the suite runs the same, only longer."""
    import os

    from runtime_py.native.c_build import compiler_cache
    launcher, env = compiler_cache()
    if launcher is None:
        return
    os.environ.update(CMAKE_C_COMPILER_LAUNCHER=launcher, CCACHE_DIR=env["CCACHE_DIR"],
                      CCACHE_BASEDIR=env["CCACHE_BASEDIR"])


_compiler_cache()
# every command of the suite shows its parameter warnings (tests read them), and
# nothing is written to the user's per-machine record (test_cli_errors tests "once")
os.environ.setdefault("STEWART_PARAM_WARNINGS", "always")


@pytest.fixture
def build_tmp(request):
    """``build_tmp(prefix, under="")``: a new folder ``<build root>/<under>/<prefix>XXXX``,
    removed after the test. A build there (a copy of the sources, a variant's
    folder, the installed package's user cache) has paths relative to the
    clone as the build root's own folders do, so the compiler cache
    (CCACHE_BASEDIR the clone) serves the compiles those made."""
    import shutil
    import tempfile

    from modelgen import paths

    def make(prefix: str, under: str = "") -> Path:
        parent = paths.build_root() / under
        parent.mkdir(parents=True, exist_ok=True)
        folder = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
        request.addfinalizer(lambda: shutil.rmtree(folder, ignore_errors=True))
        return folder
    return make

#: the bound of a test that something happens "soon" (an E-stop reaches FAULT,
#: telemetry arrives): one a loaded machine still meets. The figures themselves
#: are benchmarks (`make hmi-latency`, `make link-attack`), never test bounds.
FUNCTIONAL_S = 1.0


#: the tiers (pyproject.toml registers the markers; `make test-fast` leaves these out):
#: a test is marked by hand (``pytest.mark.qemu``), or here by what it uses: a
#: fixture of that tier, or a parametrization on its build ("myrio", "arm",
#: "sanitized").
TIER_FIXTURES = {"myrio_build": "qemu", "ni_board_arm": "qemu", "ni_board_arm_wired": "qemu",
                 "plant_fmu": "slow",   # tests/test_fmu.py: compiles the generated C (20-35 s)
                 "closed_loop_fmu": "slow",   # tests/test_fmu_closed_loop.py: the same, and the controller
                 "sanitized_build": "sanitize"}
TIER_PARAMETERS = {"myrio": "qemu", "arm": "qemu", "sanitized": "sanitize"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        tiers = {TIER_FIXTURES[f] for f in getattr(item, "fixturenames", ()) if f in TIER_FIXTURES}
        callspec = getattr(item, "callspec", None)
        if callspec is not None:
            tiers |= {TIER_PARAMETERS[v] for v in callspec.params.values()
                      if isinstance(v, str) and v in TIER_PARAMETERS}
        for tier in sorted(tiers):
            item.add_marker(getattr(pytest.mark, tier))
    # the longest files first (LPT order: tests/file_durations.json, a whole
    # run's times, `make test-durations`), each file's tests in their order:
    # `make test`'s workers take a file at a time in this order
    # (--no-loadscope-reorder), so a long file does not start last and leave
    # one worker alone at the end; a file not in the table goes after
    seconds = json.loads((REPO / "tests" / "file_durations.json").read_text())
    first_seen: dict[str, int] = {}
    for item in items:
        first_seen.setdefault(item.path.name, len(first_seen))
    items.sort(key=lambda item: (item.path.name not in seconds,
                                 -seconds.get(item.path.name, 0.0), first_seen[item.path.name]))


@pytest.fixture(scope="session")
def params():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", modelgen.ParameterWarning)
        return modelgen.load_params()


@pytest.fixture(scope="session")
def model(params):
    return modelgen.build_model(params)


@pytest.fixture(scope="session")
def compiled():
    return CompiledModel(REPO / "generated", REPO / "build" / "host")


def compile_variant(params, folder: Path) -> CompiledModel:
    """Generate and compile the code of a parameter variant (``params.replace``)
    into ``folder``: the loop refuses code generated from other parameters."""
    from modelgen.codegen import generate

    generate(params, folder)
    return CompiledModel(folder, REPO / "build" / "host")


@pytest.fixture(scope="session")
def host_build():
    """The C runtime built for the host (CMake; a second build is incremental)."""
    from runtime_py.native.c_build import build
    return build("host")


def need_tools(*tools):
    """Fail (not skip) when a tool the README's set-up installs is missing."""
    import shutil
    for tool in tools:
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} not found: the README's set-up installs it "
                        "(apt-get install gcc-arm-linux-gnueabi qemu-user)")


@pytest.fixture(scope="session")
def myrio_build():
    """The C runtime cross-built for the myRIO (run under qemu-arm)."""
    from runtime_py.native.c_build import build
    need_tools("arm-linux-gnueabi-gcc", "qemu-arm")
    return build("myrio")


@pytest.fixture(scope="session")
def sanitized_build():
    """The host build with AddressSanitizer and UBSan."""
    from runtime_py.native.c_build import build
    return build("host", sanitize=True)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def random_pose(rng, params, spread=1.0):
    """A pose around the home pose whose legs stay well inside their limits."""
    from modelgen.params import leg_lengths_np

    while True:
        dq = spread * rng.uniform([-0.06, -0.06, -0.03, -0.2, -0.2, -0.3],
                                  [0.06, 0.06, 0.09, 0.2, 0.2, 0.3])
        q = params.home_pose + dq
        s = leg_lengths_np(params.base_joints, params.platform_joints, q)
        if np.all(s > params.min_length + 0.005) and np.all(s < params.max_length - 0.005):
            return q


def col(x):
    return np.asarray(x, dtype=float).reshape(-1)


def faulted_readings(ref, params, compiled, specs, seed):
    """The readings (N, 12) of a fault-free closed-loop run of ``ref`` (seed
    ``seed``, the compiled model) with the sensor faults ``specs`` (fault
    specs as --fault takes them) applied afterwards: the same readings for
    every controller that is then stepped on them."""
    from runtime_py.sim.faults import schedule
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions
    clean = simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=seed))
    faults = schedule(list(specs), clean.y.shape[0], params.sample_time)
    y = clean.y.copy()
    for k in range(y.shape[0]):
        faults.sensors(k, y[k], clean.y[k])
    return y


def step_both_runtimes(py, c, ref, y, read=lambda ctrl: ctrl.estimate()):
    """Step the Python controller ``py`` and the C controller ``c`` side by
    side on the readings y (N, 12) against ``ref`` (its first N samples);
    returns status (2, N), conditions (2, N), forces (2, N, 6) and what
    ``read`` gives after each step (2, N, ...; default the estimate, 12),
    row 0 Python, row 1 C."""
    n = y.shape[0]
    st = np.zeros((2, n), dtype=int)
    cond = np.zeros((2, n), dtype=np.int64)
    F = np.zeros((2, n, 6))
    X = None
    for k in range(n):
        for i, ctrl in enumerate((py, c)):
            s, f = ctrl.step(y[k], ref.q_des[k], ref.qd_des[k], ref.qdd_des[k])
            v = np.asarray(read(ctrl), dtype=float)
            if X is None:
                X = np.zeros((2, n) + v.shape)
            st[i, k], F[i, k], X[i, k], cond[i, k] = s, f, v, ctrl.conditions
    return st, cond, F, X


def assert_runtimes_agree(st, cond, F, X):
    """Parity (step_both_runtimes' arrays): the same status and conditions
    every sample, forces and estimates within 1e-9 of each column's scale."""
    np.testing.assert_array_equal(st[0], st[1])
    np.testing.assert_array_equal(cond[0], cond[1])
    for a, b in ((F[0], F[1]), (X[0], X[1])):
        scale = np.maximum(np.abs(b).max(axis=0), 1e-12)
        assert (np.abs(a - b) / scale).max() < 1e-9


#: a stand-in NI source file that wires the fake as the README wires a board:
#: the enable lines' 10 kOhm pull-downs, every potentiometer at the home length,
#: the E-stop's normally-closed contact closed (released); run before main()
#: (appended to the stand-in's MyRio.c)
WIRED_AT_HOME = r"""
#include "MyRio1900.h"
#include "fake_myrio.h"
#include "stewart_board_config.h"
static const uint32_t AI_VAL[3][4] = {{AIA_0VAL, AIA_1VAL, AIA_2VAL, AIA_3VAL},
                                      {AIB_0VAL, AIB_1VAL, AIB_2VAL, AIB_3VAL},
                                      {AIC_0VAL, AIC_1VAL, 0, 0}};
static const uint32_t DIO_IN[5] = {DIOA_70IN, DIOA_158IN, DIOB_70IN, DIOB_158IN, DIOC_70IN};
__attribute__((constructor)) static void wired_at_home(void)
{
    for (int i = 0; i < 6; ++i) {
        const int c = STEWART_BOARD_PWM_CONNECTOR[i], pin = fake_myrio_pwm_pin(c, STEWART_BOARD_PWM_CHANNEL[i]);
        if (pin >= 0) fake_myrio_wire(c, pin, FAKE_WIRE_PULL_DOWN, 10e3);
        fake_myrio_set_volts(AI_VAL[STEWART_BOARD_POT_CONNECTOR[i]][STEWART_BOARD_POT_CHANNEL[i]],
                             STEWART_BOARD_POT_OFFSET[i] + STEWART_BOARD_POT_GAIN[i] * HOME_LEG_LENGTH);
    }
    fake_myrio_set_input(DIO_IN[STEWART_BOARD_ESTOP_CONNECTOR * 2 + (STEWART_BOARD_ESTOP_DIO >= 8)],
                         STEWART_BOARD_ESTOP_DIO % 8, !STEWART_BOARD_ESTOP_ACTIVE_HIGH);
}
"""


def _ni_board_arm(root: Path, name: str, wired: bool) -> Path:
    import shutil
    import subprocess
    from modelgen import paths
    from runtime_py.native.c_build import SOURCE, toolchain_args
    from test_board_myrio import ni_standin

    need_tools("arm-linux-gnueabi-gcc", "qemu-arm")
    ni = ni_standin(root)
    if wired:
        shutil.copy(REPO / "generated" / "stewart_board_config.h", ni / "csupport")
        from modelgen.params import leg_lengths_np
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", modelgen.ParameterWarning)
            p = modelgen.load_params()
        home = float(leg_lengths_np(p.base_joints, p.platform_joints, p.home_pose)[0])
        # in MyRio.c: an archive member nothing references (AIO.c here) is not linked
        myrio_c = ni / "MyRio.c"
        myrio_c.write_text(myrio_c.read_text() + f"\n#define HOME_LEG_LENGTH {home!r}\n"
                           + WIRED_AT_HOME)
    out = paths.build_root() / "runtime_c" / name
    for cmd in (["cmake", "-S", SOURCE, "-B", out, "-DCMAKE_BUILD_TYPE=Release",
                 f"-DSTEWART_GENERATED_DIR={(REPO / 'generated').resolve()}",
                 f"-DMYRIO_C_SUPPORT_DIR={ni}", *toolchain_args()],
                ["cmake", "--build", out, "--target", "stewart_board", "-j", "2"]):
        proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out / "board" / "stewart_board"


@pytest.fixture(scope="session")
def ni_board_arm(tmp_path_factory):
    """stewart_board for the myRIO (the toolchain's zig, NI Linux RT's glibc) with
    the myrio backend on a stand-in of NI's sources made of the fake
    (test_board_myrio.ni_standin): nothing wired, every input at its rest."""
    return _ni_board_arm(tmp_path_factory.mktemp("ni"), "myrio-ni-standin-arm", wired=False)


@pytest.fixture(scope="session")
def ni_board_arm_wired(tmp_path_factory):
    """The same, its fake wired as the README wires a board, at home (WIRED_AT_HOME)."""
    return _ni_board_arm(tmp_path_factory.mktemp("ni-wired"), "myrio-ni-standin-arm-wired",
                         wired=True)

"""The C runtime: its own unit tests (ctest) on the host, under the sanitizers
and for the myRIO under qemu-arm; replay parity with the Python runtime; the
ARM build's attributes; the C controller inside the Python closed loop.

Each build is made once per run (CMake rebuilds only what changed). Parity is
measured as max |C - Python| / max |Python| per column of F and xi_hat;
measured on this machine (pytest -s prints it): host and ARM both at most
about 3e-12 (the 1e-9 bound leaves room for other compilers and C libraries).
"""
from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from runtime_py.sim import scenarios
from runtime_py.contracts import WARN_MEASUREMENT_NONFINITE
from runtime_py.native.c_build import build
from runtime_py.native.c_controller import CController
from runtime_py.native.compiled import ProvenanceError
from runtime_py.report.metrics import metrics
from runtime_py.report.timeseries import read_timeseries, write_timeseries
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

PARITY_TOLERANCE = 1e-9
REPO_GENERATED = Path(__file__).resolve().parent.parent / "generated"
ARM_SYSROOT = "/usr/arm-linux-gnueabi"


def _ctest(build_dir):
    return subprocess.run(["ctest", "--test-dir", str(build_dir), "--output-on-failure"],
                          capture_output=True, text=True)


@pytest.mark.parametrize("which", ["host", "sanitized", "myrio"])
def test_ctest_unit_tests_pass(which, request):
    build_dir = request.getfixturevalue({"host": "host_build", "sanitized": "sanitized_build",
                                         "myrio": "myrio_build"}[which])
    proc = _ctest(build_dir)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # test_linalg, test_controller, hover_example, the C loop's test_sim, the
    # board program's test_supervisor, test_board_io_myrio, test_link and the
    # link MAC's test_link_mac (RFC 4231)
    assert "100% tests passed, 0 tests failed out of 8" in proc.stdout


# ---- replay parity ----------------------------------------------------------

@pytest.fixture(scope="session")
def written_logs(params, compiled, tmp_path_factory):
    """Python-runtime logs as `sim` writes them (provenance line first): full
    step and dancing (default mode), and the first 2.5 s of step in the
    paper's mode (it goes unstable later, docs/guides/simulation.md)."""
    out = tmp_path_factory.mktemp("logs")
    backend = CompiledBackend(compiled)
    runs = {}
    for name, paper in (("step", False), ("dancing", False), ("step", True)):
        ref = scenarios.load(name, params.sample_time)
        if paper:
            n = int(round(2.5 / params.sample_time)) + 1
            ref = dataclasses.replace(ref, t=ref.t[:n], q_des=ref.q_des[:n],
                                      qd_des=ref.qd_des[:n], qdd_des=ref.qdd_des[:n])
        result = simulate(ref, params, backend, SimOptions(paper=paper, seed=0))
        key = name + ("-paper" if paper else "")
        runs[key] = write_timeseries(result, out / f"{key}.csv", params)
    return runs


@pytest.fixture(scope="session")
def logs(written_logs, tmp_path_factory):
    """The same logs without their provenance line (as a log of an older version)."""
    out = tmp_path_factory.mktemp("bare")
    runs = {}
    for key, log in written_logs.items():
        lines = Path(log).read_text().splitlines(keepends=True)
        assert lines[0].startswith("# stewart-codegen provenance:")
        runs[key] = out / f"{key}.csv"
        runs[key].write_text("".join(lines[1:]))
    return runs


#: the verdict line of stewart_replay
VERDICT = re.compile(r"replay: (PASS|FAIL) max relative difference F (\S+), xi_hat (\S+) "
                     r"\(tolerance (\S+)\)\n")


def _provenance_line(params, **changes):
    """The provenance comment the Python runtime writes before the header row."""
    items = {"version": "0.1.0", "params_sha256": params.sha256, "mode": "default", "seed": "0",
             "noise_scale": "1", "controller": "python", "fl_at_true_state": "0",
             "feedforward": "1", "velocity_reference": "paper"}
    items.update(changes)
    return ("# stewart-codegen provenance: "
            + " ".join(f"{k}={v}" for k, v in items.items() if v is not None) + "\n")


@pytest.fixture(scope="session")
def logs_with_provenance(written_logs):
    """The logs with the provenance line the Python runtime writes."""
    return written_logs


def _replay(binary, log, paper, emulator=()):
    with open(log) as fh:
        proc = subprocess.run([*emulator, str(binary)] + (["--paper"] if paper else []),
                              stdin=fh, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc


def _verdict(stderr):
    """(PASS or FAIL, max relative difference of F, of xi_hat, tolerance)."""
    m = VERDICT.search(stderr)
    assert m, stderr
    return m.group(1), float(m.group(2)), float(m.group(3)), float(m.group(4))


def _parity(log, replay_stdout):
    ref = read_timeseries(log)
    lines = replay_stdout.strip().splitlines()
    assert lines[0] == ",".join(["t"] + [f"F_{i}" for i in range(6)]
                                + [f"xi_hat_{i}" for i in range(12)])
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    assert data.shape == (ref["t"].size, 19)
    np.testing.assert_array_equal(data[:, 0], ref["t"])
    worst = 0.0
    for a, b in ((data[:, 1:7], ref["F"]), (data[:, 7:19], ref["xi_hat"])):
        scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
        worst = max(worst, float((np.abs(a - b) / scale).max()))
    return worst


def _check_replay(proc, log, label):
    """Every step STEWART_OK, and the tool's own verdict: PASS, with the figures
    this test computes from its output."""
    assert VERDICT.fullmatch(proc.stderr), proc.stderr     # nothing else on stderr
    verdict, rel_f, rel_xi, tol = _verdict(proc.stderr)
    worst = _parity(log, proc.stdout)
    print(f"\n{label}: max relative difference to the Python runtime {worst:.2e}")
    assert worst < PARITY_TOLERANCE
    assert verdict == "PASS" and tol == PARITY_TOLERANCE
    assert max(rel_f, rel_xi) == pytest.approx(worst, rel=0.06)   # printed with 2 digits


@pytest.mark.parametrize("key", ["step", "dancing", "step-paper"])
def test_host_replay_matches_python_runtime(key, logs, logs_with_provenance, host_build):
    proc = _replay(host_build / "stewart_replay", logs_with_provenance[key],
                   key.endswith("paper"))
    _check_replay(proc, logs[key], f"host replay of {key}")


@pytest.mark.parametrize("key", ["step", "dancing", "step-paper"])
def test_arm_replay_under_qemu_matches_python_runtime(key, logs, logs_with_provenance,
                                                      myrio_build):
    proc = _replay(myrio_build / "stewart_replay", logs_with_provenance[key],
                   key.endswith("paper"), emulator=("qemu-arm", "-L", ARM_SYSROOT))
    _check_replay(proc, logs[key], f"qemu-arm replay of {key}")


def test_sanitized_replay_is_clean(logs, logs_with_provenance, sanitized_build):
    proc = _replay(sanitized_build / "stewart_replay", logs_with_provenance["dancing"], False)
    _check_replay(proc, logs["dancing"], "sanitized replay of dancing")


# ---- replay provenance and verdict --------------------------------------------

def _replay_with(exe, params, log, *args, **provenance):
    text = _provenance_line(params, **provenance) + Path(log).read_text()
    return subprocess.run([str(exe), *args], input=text, capture_output=True, text=True)


def test_replay_refuses_a_log_of_other_parameters(params, logs, host_build):
    exe = host_build / "stewart_replay"
    other = "0" * 64
    proc = _replay_with(exe, params, logs["step"], params_sha256=other)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1                    # one line
    assert other in proc.stderr and params.sha256 in proc.stderr
    assert _replay_with(exe, params, logs["step"]).returncode == 0      # the same, right sha


def test_replay_refuses_a_log_of_another_mode(params, logs, host_build):
    exe = host_build / "stewart_replay"
    proc = _replay_with(exe, params, logs["step"], "--paper")       # log: default mode
    assert proc.returncode == 2
    assert "the log was run in mode default, the replay is in mode paper" in proc.stderr
    proc = _replay_with(exe, params, logs["step-paper"], mode="paper", feedforward="0")
    assert proc.returncode == 2 and "(add --paper)" in proc.stderr
    proc = _replay_with(exe, params, logs["step-paper"], "--paper", mode="paper",
                        feedforward="0")
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize("setting", [{"fl_at_true_state": "1"}, {"feedforward": "0"},
                                     {"velocity_reference": "zero"}])
def test_replay_refuses_controller_settings_it_does_not_have(setting, params, logs, host_build):
    proc = _replay_with(host_build / "stewart_replay", params, logs["step"], **setting)
    assert proc.returncode == 2 and proc.stdout == ""
    (key, value), = setting.items()
    assert (f"cannot replay: the log's controller settings ({key}={value}) are not the C "
            "controller's") in proc.stderr


def test_replay_accepts_any_key_order_and_unknown_keys(params, logs, host_build):
    line = _provenance_line(params, future_key="x").split(": ", 1)[1].split()
    text = ("# stewart-codegen provenance: " + " ".join(reversed(line)) + "\n"
            + Path(logs["step"]).read_text())
    proc = subprocess.run([str(host_build / "stewart_replay")], input=text,
                          capture_output=True, text=True)
    assert proc.returncode == 0 and _verdict(proc.stderr)[0] == "PASS", proc.stderr
    bad = "# stewart-codegen provenance: mode\n" + Path(logs["step"]).read_text()
    proc = subprocess.run([str(host_build / "stewart_replay")], input=bad,
                          capture_output=True, text=True)
    assert proc.returncode == 1 and "'mode' is not key=value" in proc.stderr


def test_replay_without_provenance_warns_and_goes_on(logs, host_build):
    proc = _replay(host_build / "stewart_replay", logs["step"], False)
    warning, verdict = proc.stderr.splitlines()
    assert warning.startswith("stewart_replay: warning: the log has no provenance line: "
                              "cannot check that its parameters")
    assert "mode" in warning
    assert verdict.startswith("replay: PASS")
    assert _parity(logs["step"], proc.stdout) < PARITY_TOLERANCE


def test_replay_fails_on_a_tampered_force_column(params, logs, host_build, tmp_path):
    """One force of one row off by 1 mN: the verdict is FAIL, exit status 1;
    the output is still complete."""
    lines = Path(logs["step"]).read_text().splitlines(keepends=True)
    c = lines[0].strip().split(",").index("F_3")
    fields = lines[300].rstrip("\n").split(",")
    fields[c] = repr(float(fields[c]) + 1e-3)
    lines[300] = ",".join(fields) + "\n"
    tampered = tmp_path / "tampered.csv"
    tampered.write_text("".join(lines))
    exe = host_build / "stewart_replay"
    proc = _replay_with(exe, params, tampered)
    assert proc.returncode == 1
    verdict, rel_f, rel_xi, _ = _verdict(proc.stderr)
    assert verdict == "FAIL" and rel_f > 1e-6 and rel_xi < PARITY_TOLERANCE
    assert len(proc.stdout.splitlines()) == len(lines)
    # a tolerance above the difference passes it; a bad tolerance is a usage error
    assert _replay_with(exe, params, tampered, "--tolerance", "1e-3").returncode == 0
    assert _replay_with(exe, params, tampered, "--tolerance", "-1").returncode == 2


# ---- replay input errors ------------------------------------------------------

def _replay_text(binary, text, *args):
    return subprocess.run([str(binary), *args], input=text, capture_output=True, text=True)


def _header_and_rows(log, n):
    with open(log) as fh:
        return [next(fh) for _ in range(n + 1)]


def test_replay_names_the_bad_line(logs, host_build):
    exe = host_build / "stewart_replay"
    lines = _header_and_rows(logs["step"], 4)
    fields = lines[3].rstrip("\n").split(",")
    fields[lines[0].strip().split(",").index("y_5")] = "abc"
    bad = lines[:3] + [",".join(fields) + "\n"] + lines[4:]
    proc = _replay_text(exe, "".join(bad))
    assert proc.returncode == 1
    assert "line 4: column 'y_5' is not a number: 'abc'" in proc.stderr

    short = lines[:2] + [",".join(lines[2].split(",")[:10]) + "\n"]
    proc = _replay_text(exe, "".join(short))
    assert proc.returncode == 1 and "line 3: 10 fields, the header has 61" in proc.stderr

    gap = lines[:2] + [lines[3]]                      # skips a sample
    proc = _replay_text(exe, "".join(gap))
    assert proc.returncode == 1 and "line 3: t advances by 0.02 s" in proc.stderr

    header = lines[0].replace("qd_des_2,", "qd_des_x,")
    proc = _replay_text(exe, header + "".join(lines[1:]))
    assert proc.returncode == 1 and "missing column 'qd_des_2'" in proc.stderr

    assert _replay_text(exe, "").returncode == 1
    proc = _replay_text(exe, "".join(lines), "--frobnicate")
    assert proc.returncode == 2 and "unknown argument '--frobnicate'" in proc.stderr


def test_replay_reports_rejected_measurements(logs, host_build):
    lines = _header_and_rows(logs["step"], 3)
    cols = lines[0].strip().split(",")
    fields = lines[2].rstrip("\n").split(",")
    fields[cols.index("y_4")] = "nan"
    text = "".join([lines[0], lines[1], ",".join(fields) + "\n", lines[3]])
    proc = _replay_text(host_build / "stewart_replay", text)
    assert proc.returncode == 1           # the replay's estimate now differs from the log's
    assert (f"line 3 (t = 0.01 s): status {WARN_MEASUREMENT_NONFINITE}: a measurement channel "
            "is NaN or infinite: that channel dropped") in proc.stderr
    assert "1 of 3 steps did not return STEWART_OK" in proc.stderr
    assert _verdict(proc.stderr)[0] == "FAIL"
    rows = [list(map(float, ln.split(","))) for ln in proc.stdout.strip().splitlines()[1:]]
    assert len(rows) == 3 and np.all(np.isfinite(rows))
    # the other eleven channels were used: the forces are fresh and close to the log's
    assert rows[1][1:7] != rows[0][1:7]
    log_F = [float(v) for v in lines[2].rstrip("\n").split(",")[cols.index("F_0"):cols.index("F_0") + 6]]
    assert np.abs(np.array(rows[1][1:7]) - log_F).max() < 0.05


# ---- the ARM build ----------------------------------------------------------

def test_arm_binaries_are_cortex_a9_vfpv3_softfp(myrio_build):
    """readelf -A: ARMv7-A application profile with the multiprocessing
    extension (Cortex-A9 MPCore: -mcpu=cortex-a9; a generic ARMv7-A or a
    Cortex-A8 build lacks it), VFPv3 with 32 D-registers, and no
    Tag_ABI_VFP_args, i.e. floating-point arguments in core registers (softfp).
    binutils names the CPU by its architecture ("7-A") once GCC's .arch follows
    its .cpu directive."""
    readelf = shutil.which("arm-linux-gnueabi-readelf") or "readelf"
    for binary in (myrio_build / "libstewart_controller.so", myrio_build / "stewart_replay"):
        attrs = subprocess.run([readelf, "-A", str(binary)], capture_output=True, text=True).stdout
        assert "Tag_CPU_arch: v7" in attrs
        assert "Tag_CPU_arch_profile: Application" in attrs
        assert "Tag_MPextension_use: Allowed" in attrs
        assert "Tag_FP_arch: VFPv3\n" in attrs                # not VFPv3-D16
        assert "Tag_ABI_VFP_args" not in attrs                 # softfp: base AAPCS
        header = subprocess.run([readelf, "-h", str(binary)], capture_output=True, text=True).stdout
        assert "Machine:                           ARM" in header
        assert "soft-float ABI" in header


def test_arm_library_needs_only_an_old_glibc(myrio_build):
    """The .so loads on any NI Linux Real-Time image: it binds no glibc symbol
    version newer than 2.17 (measured: GLIBC_2.4 only)."""
    objdump = shutil.which("arm-linux-gnueabi-objdump") or "objdump"
    dyn = subprocess.run([objdump, "-T", str(myrio_build / "libstewart_controller.so")],
                         capture_output=True, text=True, check=True).stdout
    versions = {tuple(int(v) for v in m.split(".")) for m in re.findall(r"GLIBC_([\d.]+)", dyn)}
    assert versions and max(versions) <= (2, 17), sorted(versions)


# ---- the C controller in the Python closed loop ---------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", ["step", "dancing"])
def test_closed_loop_with_c_controller_reaches_same_metrics(name, params, compiled, host_build):
    ref = scenarios.load(name, params.sample_time)
    backend = CompiledBackend(compiled)
    py = simulate(ref, params, backend, SimOptions(seed=3))
    c = simulate(ref, params, backend, SimOptions(seed=3, controller="c"))
    assert c.backend.endswith("C controller")
    m_py, m_c = metrics(py, params), metrics(c, params)
    for key in ("e_t_final", "e_l_final", "e_t_rms", "e_t_last1s_rms"):
        assert m_c[key] == pytest.approx(m_py[key], rel=1e-9), key
    assert np.abs(c.xi - py.xi).max() < 1e-9
    print(f"\n{name}: C controller e_t_final {m_c['e_t_final']:.6f}, "
          f"max |xi_C - xi_py| {np.abs(c.xi - py.xi).max():.1e}")


def test_c_controller_refuses_options_it_does_not_have(params, compiled):
    ref = scenarios.load("step", params.sample_time)
    with pytest.raises(ValueError, match="saturate=False"):
        simulate(ref, params, CompiledBackend(compiled),
                 SimOptions(controller="c", saturate=False))
    with pytest.raises(ValueError, match="controller must be"):
        simulate(ref, params, CompiledBackend(compiled), SimOptions(controller="rust"))


def test_ctypes_binding_reads_and_checks_the_parameters_hash(params, host_build):
    lib = host_build / "libstewart_controller.so"
    ctrl = CController("default", lib, expected_sha256=params.sha256)
    assert ctrl.params_sha256 == params.sha256
    other = "f" * 64
    with pytest.raises(ProvenanceError) as err:
        CController("default", lib, expected_sha256=other)
    assert other in str(err.value) and params.sha256 in str(err.value)
    assert isinstance(err.value, ValueError)


def test_ctypes_binding_reports_status_and_keeps_forces_finite(params, compiled, host_build):
    ctrl = CController("default", host_build / "libstewart_controller.so")
    assert ctrl.api_version == 7
    xi = np.concatenate([params.home_pose, np.zeros(6)])
    y = compiled.measurement(xi)
    z6 = np.zeros(6)
    status, forces = ctrl.step(y, params.home_pose, z6, z6)
    assert status == 0
    good = forces.copy()
    y_bad = y.copy()
    y_bad[0] = np.inf
    status, forces = ctrl.step(y_bad, params.home_pose, z6, z6)
    assert status == WARN_MEASUREMENT_NONFINITE and "NaN or infinite" in ctrl.status_message(status)
    np.testing.assert_allclose(forces, good, rtol=1e-6)      # computed from the other channels
    assert np.all(np.isfinite(ctrl.covariance()))
    counts = ctrl.counters()
    assert counts[1, 0] == 1 and counts[0, 0] == 0 and counts[0, 1] == 1
    assert ctrl.reinitializations == 0 and ctrl.disturbance().shape == (6,)
    with pytest.raises(ValueError, match="mode must be"):
        CController("fast", host_build / "libstewart_controller.so")


#: what gcc's start-up files (crtstuff) put into every shared library
_CRT_OBJECTS = {"completed.0", "__dso_handle", "__TMC_END__"}


@pytest.mark.parametrize("which", ["host", "myrio"])
def test_library_allocates_nothing_and_has_no_mutable_globals(which, request):
    """No heap function is linked, and no object of the project lives in a
    writable section (.data or .bss; .data.rel.ro is read-only once loaded)."""
    build_dir = request.getfixturevalue(f"{which}_build")
    prefix = "arm-linux-gnueabi-" if which == "myrio" else ""
    lib = str(build_dir / "libstewart_controller.so")
    undefined = subprocess.run([f"{prefix}nm", "-D", "--undefined-only", lib],
                               capture_output=True, text=True, check=True).stdout
    names = {ln.split()[-1].split("@")[0] for ln in undefined.splitlines() if ln.strip()}
    assert not names & {"malloc", "calloc", "realloc", "free", "aligned_alloc",
                        "posix_memalign", "alloca"}, sorted(names)
    table = subprocess.run([f"{prefix}objdump", "-t", lib], capture_output=True, text=True,
                           check=True).stdout
    writable = {f[-1] for f in (ln.split() for ln in table.splitlines())
                if len(f) >= 5 and "O" in f[1:3] and f[-3] in (".data", ".bss")}
    assert writable <= _CRT_OBJECTS, sorted(writable - _CRT_OBJECTS)


@pytest.mark.slow
def test_parameter_change_reaches_the_c_controller(params, tmp_path, build_tmp):
    """Regenerate with 0.072 kg more platform mass (0.6 kg: the heavier platform
    of `make run` and the installed package's tests, whose compile of the same
    model the suite's compiler cache shares), rebuild the C runtime on that
    folder, and hover: by statics the legs' vertical force components must
    carry exactly 0.072 kg x g more (the legs themselves are unchanged)."""
    import warnings

    from modelgen import codegen
    from modelgen.params import load_params

    def hover_forces(generated, out=None):
        out = build("host", generated, out=out, targets=["stewart_hover_example"])
        line = subprocess.run([str(out / "stewart_hover_example")], capture_output=True,
                              text=True, check=True).stdout.splitlines()[0]
        return np.array([float(v) for v in line.split(":")[1].split()])

    path = tmp_path / "heavier.toml"
    path.write_text((REPO_GENERATED.parent / "modelgen" / "default_params.toml").read_text()
                    .replace("mass = 0.528", "mass = 0.6"))
    with warnings.catch_warnings():     # the inertia's triangle inequality, warned as given
        warnings.simplefilter("ignore")
        heavier = load_params(path)
    extra = heavier.platform_mass - params.platform_mass
    assert extra == pytest.approx(0.072)
    codegen.generate(heavier, tmp_path / "gen")
    f0 = hover_forces(REPO_GENERATED)
    # its build folder among the build root's (removed after), as the others'
    f1 = hover_forces(tmp_path / "gen", build_tmp("host-heavier-", "runtime_c"))
    t = params.home_pose[:3]
    legs = t + params.platform_joints - params.base_joints     # home pose is level
    n_z = legs[:, 2] / np.linalg.norm(legs, axis=1)
    # the example prints 6 decimals
    assert np.sum((f1 - f0) * n_z) == pytest.approx(extra * params.gravity, abs=6e-6 * 6)

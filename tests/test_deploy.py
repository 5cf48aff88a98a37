"""`runtime_py deploy` (runtime_py/pc/deploy.py) against a real OpenSSH server.

The test starts Debian's sshd on 127.0.0.1 on a port of its own, with a host
key, a client key and a configuration made in a temporary folder (nothing of
the system's SSH configuration is read or touched); ``--root`` puts the
board's paths in a folder, ``--remote-prefix`` runs the ARM program under
qemu-arm. The board's NI files (the bitfile, NI-RIO's libNiFpga.so) are
stand-ins laid out where NI Linux Real-Time has them.

Programs deployed: small static ARM stand-ins whose ``--self-test`` passes or
fails (the failure paths), and the board program itself built for the myRIO
against a stand-in of NI's sources made of the fake (the end-to-end run).
"""
from __future__ import annotations

import getpass
import os
import re
import shutil
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from runtime_py.pc.link import auth as link_auth
from runtime_py.pc import deploy as dp

REPO = Path(__file__).resolve().parent.parent
SYSROOT = "/usr/arm-linux-gnueabi"
QEMU = f"qemu-arm -L {SYSROOT}"
SSHD = "/usr/sbin/sshd"

STANDIN = r"""
#include <stdio.h>
#include <string.h>
/* a stand-in for stewart_board: --self-test prints a table and exits SELF_TEST_RC */
int main(int argc, char **argv) {
    int self_test = 0;
    for (int i = 1; i < argc; i++) if (!strcmp(argv[i], "--self-test")) self_test = 1;
    if (!self_test) { fprintf(stderr, "stand-in: only --self-test\n"); return 2; }
    printf("stand-in self-test (%s):", VARIANT);
    for (int i = 1; i < argc; i++) printf(" %s", argv[i]);
    printf("\n");
    return SELF_TEST_RC;
}
"""


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "runtime_py", "deploy", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=timeout)


@pytest.fixture(scope="module")
def arm_programs(tmp_path_factory):
    """Static ARM stand-ins (no glibc symbol versions at all): pass, fail; and
    a dynamic one linked by Debian's toolchain (it needs GLIBC_2.34)."""
    if shutil.which("arm-linux-gnueabi-gcc") is None:
        pytest.fail("arm-linux-gnueabi-gcc not found: apt-get install gcc-arm-linux-gnueabi")
    d = tmp_path_factory.mktemp("arm")
    src = d / "standin.c"
    src.write_text(STANDIN)
    out = {}
    for name, rc, flags in (("pass", 0, ["-static"]), ("fail", 1, ["-static"]),
                            ("debian", 0, ["-pthread"])):
        exe = d / name / "stewart_board"
        exe.parent.mkdir()
        subprocess.run(["arm-linux-gnueabi-gcc", "-std=c99", "-O1", *flags,
                        f"-DSELF_TEST_RC={rc}", f'-DVARIANT="{name}"', str(src), "-o", str(exe)],
                       check=True)
        out[name] = exe
    # the Debian-linked one: pthread_create@GLIBC_2.34 like any program it links
    (d / "thread.c").write_text("#include <pthread.h>\nstatic void *f(void *a) { return a; }\n"
                                "int main(void) { pthread_t t; pthread_create(&t, 0, f, 0); "
                                "return pthread_join(t, 0); }\n")
    subprocess.run(["arm-linux-gnueabi-gcc", "-pthread", str(d / "thread.c"), "-o",
                    str(out["debian"])], check=True)
    return out


@pytest.fixture
def key(tmp_path):
    return link_auth.write_key(tmp_path / "link.key")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def sshd(tmp_path_factory):
    """An OpenSSH server of the test's own on 127.0.0.1: (port, client key, known_hosts)."""
    if not Path(SSHD).exists():
        pytest.fail(f"{SSHD} not found: apt-get install openssh-server")
    d = tmp_path_factory.mktemp("sshd")
    for name in ("host_key", "client_key"):
        subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(d / name)],
                       check=True)
    shutil.copy(d / "client_key.pub", d / "authorized_keys")
    port = _free_port()
    (d / "sshd_config").write_text(
        f"Port {port}\nListenAddress 127.0.0.1\nHostKey {d / 'host_key'}\n"
        f"PidFile {d / 'sshd.pid'}\nAuthorizedKeysFile {d / 'authorized_keys'}\n"
        "PasswordAuthentication no\nKbdInteractiveAuthentication no\nPubkeyAuthentication yes\n"
        "UsePAM no\nStrictModes no\nPermitRootLogin prohibit-password\n"
        "Subsystem sftp internal-sftp\n")
    # sshd run as root wants its privilege separation folder; made (and removed) if missing
    privsep = Path("/run/sshd")
    made = os.geteuid() == 0 and not privsep.exists()
    if made:
        privsep.mkdir(mode=0o755)
    proc = subprocess.Popen([SSHD, "-D", "-e", "-f", str(d / "sshd_config")],
                            stdout=subprocess.DEVNULL, stderr=open(d / "sshd.log", "w"))
    deadline = time.monotonic() + 10
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                pytest.fail("sshd did not start: " + (d / "sshd.log").read_text()[-2000:])
            time.sleep(0.05)
    host_key = (d / "host_key.pub").read_text().split()
    (d / "known_hosts").write_text(f"[127.0.0.1]:{port} {host_key[0]} {host_key[1]}\n")
    yield port, d / "client_key", d / "known_hosts"
    proc.terminate()
    proc.wait(timeout=10)
    if made:
        shutil.rmtree(privsep, ignore_errors=True)


def _board_root(tmp_path, ni_rio="libNiFpga.so.18.0.0", bitfile=dp.DEFAULT_BITFILE) -> Path:
    """A folder laid out as a myRIO's: NI's bitfile folder and NI-RIO's library."""
    root = tmp_path / "board"
    (root / dp.BITFILE_DIR.lstrip("/")).mkdir(parents=True)
    if bitfile:
        (root / dp.BITFILE_DIR.lstrip("/") / bitfile).write_bytes(b"<bitfile/>")
    lib = root / dp.NI_LIB_DIR.lstrip("/")
    lib.mkdir(parents=True)
    if ni_rio:
        (lib / ni_rio).write_bytes(b"\x7fELF")
        (lib / "libNiFpga.so").symlink_to(ni_rio)
    return root


def _deploy(sshd, root, program, key, *extra, library=None):
    port, client_key, known_hosts = sshd
    args = ["--host", "127.0.0.1", "--port", port, "--user", getpass.getuser(),
            "--identity", client_key, "--known-hosts", known_hosts, "--root", root,
            "--remote-prefix", QEMU, "--program", program, "--key", key, *extra]
    args += ["--library", library] if library else ["--no-library"]
    return _cli(*args)


# ---- what is refused before any connection -----------------------------------------

def test_dry_run_prints_every_step_and_connects_to_nothing(arm_programs, key):
    proc = _cli("--host", "board.invalid", "--program", arm_programs["pass"], "--no-library",
                "--key", key, "--dry-run")
    assert proc.returncode == 0, proc.stderr
    steps = [line.split(":")[1].strip() for line in proc.stdout.splitlines()
             if line.startswith("dry run: ")]
    assert steps[0] == "connect" and "self-test" in steps and steps[-1] == "register"
    for what in ("program", "key", "configuration", "init script"):
        assert any(line.startswith(f"dry run: stage: {what} ") for line in proc.stdout.splitlines())
        assert any(line.startswith("dry run: install: ") and line.endswith(
            {"program": "/home/admin/stewart/stewart_board", "key": dp.KEY_PATH,
             "configuration": dp.CONF_PATH, "init script": dp.INIT_SCRIPT}[what])
            for line in proc.stdout.splitlines())
    # the staged program is the one self-tested, before it replaces anything
    assert re.search(r"self-test: \S*/home/admin/stewart/\.stewart_board\.deploy-[0-9a-f]+ "
                     r"--self-test --io myrio", proc.stdout), proc.stdout
    # staging precedes the self-test, which precedes every install
    order = [s for s in steps if s in ("stage", "self-test", "install")]
    assert order.index("self-test") > max(i for i, s in enumerate(order) if s == "stage")
    assert order.index("self-test") < min(i for i, s in enumerate(order) if s == "install")


def test_an_x86_program_is_refused_naming_what_it_is(key):
    proc = _cli("--host", "board.invalid", "--program", sys.executable, "--no-library",
                "--key", key, "--dry-run")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "x86-64, not the myRIO's 32-bit ARM" in proc.stderr
    assert [line.startswith("error: ") for line in proc.stderr.splitlines()
            if not line.startswith("warning: ")] == [True]


def test_a_program_that_needs_a_newer_glibc_is_refused(arm_programs, key):
    proc = _cli("--host", "board.invalid", "--program", arm_programs["debian"], "--no-library",
                "--key", key, "--dry-run")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "needs GLIBC_2.34, NI Linux Real-Time has 2.24" in proc.stderr


@pytest.mark.slow
def test_a_key_readable_by_others_or_missing_is_refused(arm_programs, key, tmp_path):
    os.chmod(key, 0o644)
    proc = _cli("--host", "board.invalid", "--program", arm_programs["pass"], "--no-library",
                "--key", key, "--dry-run")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and str(key) in proc.stderr
    proc = _cli("--host", "board.invalid", "--program", arm_programs["pass"], "--no-library",
                "--key", tmp_path / "none.key", "--dry-run")
    assert proc.returncode == 2 and "none.key" in proc.stderr


@pytest.mark.parametrize("args, message", [
    (["--port", "0"], "--port 0: not a TCP port"),
    (["--timeout", "-1"], "--timeout -1: must be > 0 s"),
    (["--dir", "stewart"], "--dir stewart: the board's folder must be an absolute path"),
])
def test_bad_options_are_one_line_and_exit_2(arm_programs, key, args, message):
    proc = _cli("--host", "board.invalid", "--program", arm_programs["pass"], "--no-library",
                "--key", key, "--dry-run", *args)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_ni_rio_version_is_the_highest_versioned_library():
    assert dp.ni_rio_version("libNiFpga.so\nlibNiFpga.so.17.0.0\nlibNiFpga.so.18.5.0\n") == (18, 5, 0)
    assert dp.ni_rio_version("libNiFpga.so\n") is None
    assert dp.ni_rio_version("") is None


# ---- against the SSH server ---------------------------------------------------------

def test_an_unknown_host_key_is_refused(sshd, arm_programs, key, tmp_path):
    port, client_key, _ = sshd
    empty = tmp_path / "known_hosts"
    empty.write_text("")
    proc = _cli("--host", "127.0.0.1", "--port", port, "--user", getpass.getuser(),
                "--identity", client_key, "--known-hosts", empty, "--root", _board_root(tmp_path),
                "--remote-prefix", QEMU, "--program", arm_programs["pass"], "--no-library",
                "--key", key)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "its host key is not known" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "board" / "etc").exists()          # nothing copied


@pytest.mark.slow
def test_a_deploy_installs_every_file_with_its_mode(sshd, arm_programs, key, tmp_path):
    root = _board_root(tmp_path)
    lib = tmp_path / "libstewart_controller.so"
    shutil.copy(arm_programs["pass"], lib)           # any ARM file stands for the library here
    proc = _deploy(sshd, root, arm_programs["pass"], key, library=lib)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "self-test: PASS" in proc.stdout
    assert "stand-in self-test (pass): --self-test --io myrio" in proc.stdout
    board = lambda p: root / p.lstrip("/")             # noqa: E731
    program = board("/home/admin/stewart/stewart_board")
    assert program.read_bytes() == arm_programs["pass"].read_bytes()
    assert board("/home/admin/stewart/libstewart_controller.so.7").read_bytes() == lib.read_bytes()
    assert board(dp.KEY_PATH).read_bytes() == key.read_bytes()
    assert stat.S_IMODE(board(dp.KEY_PATH).stat().st_mode) == 0o600
    assert stat.S_IMODE(program.stat().st_mode) == 0o755
    conf = board(dp.CONF_PATH).read_text()
    assert f"--key {board(dp.KEY_PATH)}" in conf and dp.DEFAULT_BOARD_ARGS in conf
    script = board(dp.INIT_SCRIPT)
    assert os.access(script, os.X_OK) and str(program) in script.read_text()
    # the init script parses, and says the program is not running
    status = subprocess.run(["sh", str(script), "status"], capture_output=True, text=True)
    assert status.returncode == 3 and status.stdout.strip() == "stopped"
    assert not list(root.rglob("*.deploy-*"))                 # no staged file left
    assert "skipped" not in proc.stdout and "update-rc.d" not in proc.stdout   # --root: not run


@pytest.mark.qemu
def test_a_failed_self_test_replaces_nothing(sshd, arm_programs, key, tmp_path):
    root = _board_root(tmp_path)
    assert _deploy(sshd, root, arm_programs["pass"], key).returncode == 0
    installed = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    other = link_auth.write_key(tmp_path / "other.key")
    proc = _deploy(sshd, root, arm_programs["fail"], other)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "self-test: FAIL (exit 1): nothing replaced" in proc.stdout
    assert "stand-in self-test (fail)" in proc.stdout
    after = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    assert after == installed                                  # not a byte changed, none left


@pytest.mark.slow
@pytest.mark.parametrize("layout, message", [
    ({"bitfile": None}, "is not on the board: copy NI's NiFpga_MyRio1900Fpga60.lvbitx"),
    ({"ni_rio": None}, "NI-RIO not found on the board"),
    ({"ni_rio": "libNiFpga.so.17.0.0"}, "NI-RIO 17.0.0 on the board: the personality needs 18.0"),
])
def test_a_board_without_nis_files_is_refused_before_a_copy(sshd, arm_programs, key, tmp_path,
                                                             layout, message):
    root = _board_root(tmp_path, **layout)
    proc = _deploy(sshd, root, arm_programs["pass"], key)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert not (root / "etc").exists() and not (root / "home").exists()


def test_the_real_board_is_armv7_unless_emulated(sshd, arm_programs, key, tmp_path):
    """Without --remote-prefix the board must be ARMv7: this test's x86 server is not."""
    port, client_key, known_hosts = sshd
    proc = _cli("--host", "127.0.0.1", "--port", port, "--user", getpass.getuser(),
                "--identity", client_key, "--known-hosts", known_hosts,
                "--root", _board_root(tmp_path), "--program", arm_programs["pass"],
                "--no-library", "--key", key)
    assert proc.returncode == 3 and "not ARMv7: is HOST the myRIO?" in proc.stderr


# ---- end to end: the board program itself -----------------------------------------

def _files(root: Path) -> dict:
    return {p.relative_to(root): p.read_bytes() for p in root.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_the_board_program_deploys_and_passes_its_self_test(sshd, ni_board_arm_wired,
                                                              myrio_build, key, tmp_path):
    """The board program built for NI Linux RT (zig, glibc 2.24) on a stand-in of
    NI's sources made of the fake, wired as docs/guides/board.md wires a board (the legs at
    home, the E-stop released), deployed with the library and self-tested under
    qemu-arm on the 'board': installed. Prints the deployment's time (issue 22:
    under 60 s from the built files)."""
    root = _board_root(tmp_path)
    t0 = time.monotonic()
    proc = _deploy(sshd, root, ni_board_arm_wired, key,
                   library=myrio_build / "libstewart_controller.so")
    print(f"\ndeploy and self-test of the board program: {time.monotonic() - t0:.1f} s")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines() if re.match(r"^  \| [1-6] ", line)]
    assert len(rows) == 6 and all(r[-1] == "ok" for r in rows), proc.stdout
    assert "self-test: PASS" in proc.stdout
    program = root / "home/admin/stewart/stewart_board"
    assert program.read_bytes() == ni_board_arm_wired.read_bytes()
    assert (root / "home/admin/stewart/libstewart_controller.so.7").read_bytes() == \
        (myrio_build / "libstewart_controller.so").read_bytes()


@pytest.mark.slow
def test_an_unwired_board_fails_its_self_test_and_nothing_is_installed(sshd, ni_board_arm, key,
                                                                       tmp_path):
    """The same program on the fake as it comes (nothing wired: the potentiometers
    read 0 V, the MXP E-stop input floats high: active): the self-test's table says
    every leg OFF and the E-stop ACTIVE and exits 6 (the E-stop's code), deploy
    exits 1 and the board holds only NI's files."""
    root = _board_root(tmp_path)
    before = _files(root)
    proc = _deploy(sshd, root, ni_board_arm, key)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "self-test: FAIL (exit 6): nothing replaced" in proc.stdout
    assert re.search(r"estop A/DIO13 +expected released .* read ACTIVE +OFF", proc.stdout)
    rows = [line.split() for line in proc.stdout.splitlines() if re.match(r"^  \| [1-6] ", line)]
    assert len(rows) == 6 and all(r[-1] == "OFF" for r in rows), proc.stdout
    assert _files(root) == before


@pytest.mark.slow
def test_a_deploy_says_nothing_but_its_steps(sshd, arm_programs, key, tmp_path):
    """No library warnings on stderr: a user reads every line as a problem."""
    proc = _deploy(sshd, _board_root(tmp_path), arm_programs["pass"], key)
    assert proc.returncode == 0, proc.stderr
    assert [line for line in proc.stderr.splitlines()
            if not line.startswith("warning: default_params.toml")] == []


@pytest.mark.slow
def test_a_failed_copy_leaves_no_staged_file(sshd, arm_programs, key, tmp_path):
    """The board's /etc is a file (a folder cannot be made): exit 3 naming the
    step, and the program staged before it is removed again."""
    root = _board_root(tmp_path)
    (root / "etc").write_text("not a folder")
    proc = _deploy(sshd, root, arm_programs["pass"], key)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert "staging:" in proc.stderr and "Traceback" not in proc.stderr
    assert "staged: program" in proc.stdout                 # one was staged, then removed
    assert not list(root.rglob("*.deploy-*"))

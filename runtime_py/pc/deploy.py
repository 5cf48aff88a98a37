"""The board program onto a myRIO in one command, over SSH (asyncssh).

    runtime_py deploy --host HOST [--user admin] [--dry-run] ...

The steps, in order, each printed as it runs (``--dry-run`` prints them and
does nothing, connects to nothing):

1. **here**: the program and the library are 32-bit ARM ELF files built for
   glibc 2.24 or older (NI Linux Real-Time's); the key file is a valid link
   key (mode 600, 64 hex digits).
2. **connect**: SSH with the user's ``known_hosts`` (or ``--known-hosts``):
   a board whose host key is not known is refused, never trusted on first
   use silently (``ssh admin@HOST`` once accepts it).
3. **the board**: an ARMv7 machine (unless ``--remote-prefix`` runs the
   program through an emulator), the FPGA personality's bitfile in
   ``/var/local/natinst/bitfiles/``, NI-RIO's ``libNiFpga.so`` of version
   18.0 or later (the 2015+ personality needs it).
4. **stop** the board program if its init script runs it (the FPGA is busy
   while it does).
5. **stage**: every file uploaded beside its place under a temporary name
   (the key created with mode 600 from its first byte).
6. **self-test** the staged program (``stewart_board --self-test``), its
   output printed.
7. **install**: only if the self-test passed, each staged file renamed over
   its place (atomic, one file at a time), the init script registered with
   ``update-rc.d``. If the self-test failed nothing is replaced: the staged
   files are removed and a board program that was running is started again.

``--root DIR`` puts every remote path under DIR (a test's folder on an
ordinary SSH server: nothing of the system is touched, ``update-rc.d`` is not
run); ``--remote-prefix CMD`` runs the remote program through CMD (a test's
``qemu-arm -L SYSROOT``). Exit codes: 0 deployed and self-tested; 1 the
self-test failed (nothing replaced); 2 bad input (a missing or wrong file, a
bad option); 3 could not deploy (no connection, an unknown host key, refused
login, a check of the board failed, a copy failed).
"""
from __future__ import annotations

import asyncio
import re
import secrets
import shlex
import shutil
import struct
import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path, PurePosixPath

from modelgen import paths
from runtime_py.pc.link import auth as link_auth

#: where things go on the board (NI Linux Real-Time; docs/first-power-up.md)
BITFILE_DIR = "/var/local/natinst/bitfiles"
NI_LIB_DIR = "/usr/local/natinst/lib"
KEY_PATH = "/etc/stewart/link.key"
CONF_PATH = "/etc/stewart/board.conf"
INIT_SCRIPT = "/etc/init.d/stewart-board"
PIDFILE = "/var/run/stewart-board.pid"
#: the default FPGA personality's bitfile (NiFpga_MyRio1900Fpga60.h compiled in)
DEFAULT_BITFILE = "NiFpga_MyRio1900Fpga60.lvbitx"
#: NI-RIO's first version with the 2015+ (Fpga60) personality's support
MIN_NI_RIO = (18, 0)
#: NI Linux Real-Time's glibc on the myRIO: a program must not need a newer symbol
MAX_GLIBC = (2, 24)
DEFAULT_BOARD_ARGS = "--io myrio --scenario step --link 0.0.0.0:5600"

EM_ARM = 40
_ELF_MACHINES = {3: "x86 (32-bit)", 40: "ARM", 62: "x86-64", 183: "AArch64"}


def _asyncssh():
    """asyncssh, imported without the warnings cryptography gives about DSA
    (which asyncssh still supports and deploy never uses)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import asyncssh
    return asyncssh


class DeployError(Exception):
    """The deployment could not go on (exit 3); the message says which step and why."""


class InputError(Exception):
    """A bad input file or option (exit 2)."""


# ---- the local files ------------------------------------------------------------

def elf_machine(path: Path) -> str:
    """'ARM' for a 32-bit little-endian ARM ELF file, else InputError naming what it is."""
    head = Path(path).read_bytes()[:20]
    if head[:4] != b"\x7fELF":
        raise InputError(f"{path}: not an ELF program or library")
    bits, endian = head[4], head[5]
    machine = struct.unpack_from("<H" if endian == 1 else ">H", head, 18)[0]
    if machine != EM_ARM or bits != 1 or endian != 1:
        name = _ELF_MACHINES.get(machine, f"machine {machine}")
        raise InputError(f"{path}: built for {name}, not the myRIO's 32-bit ARM "
                         "(build it with the myrio toolchain)")
    return "ARM"


def glibc_versions(path: Path) -> list[tuple[int, ...]]:
    """The GLIBC_x.y symbol versions ``path`` needs (its .gnu.version_r, through
    ``readelf -V``, binutils')."""
    readelf = shutil.which("readelf") or shutil.which("arm-linux-gnueabi-readelf")
    if readelf is None:
        raise InputError("readelf not found (binutils): cannot check the glibc the program needs")
    out = subprocess.run([readelf, "-V", "-W", str(path)], capture_output=True, text=True).stdout
    needed = set()
    for m in re.finditer(r"Name: GLIBC_(\d+(?:\.\d+)*)", out):
        needed.add(tuple(int(x) for x in m.group(1).split(".")))
    return sorted(needed)


def check_local(program: Path, library: Path | None, key: Path) -> list[str]:
    """Step 1: the lines it prints; InputError on a file that cannot go to the board."""
    lines = []
    for what, path in (("program", program), ("library", library)):
        if path is None:
            continue
        if not Path(path).is_file():
            raise InputError(f"{path}: no such file (the {what}; build it for the myrio "
                             "target first, docs/first-power-up.md)")
        elf_machine(path)
        versions = glibc_versions(path)
        too_new = [v for v in versions if v > MAX_GLIBC]
        if too_new:
            worst = ".".join(map(str, max(too_new)))
            raise InputError(f"{path}: needs GLIBC_{worst}, NI Linux Real-Time has 2.24 "
                             "(build with the myrio toolchain's zig or NI's compiler)")
        newest = ".".join(map(str, max(versions))) if versions else "none"
        lines.append(f"{what} {path}: ARM, glibc symbols up to {newest}")
    try:
        link_auth.read_key(key)
    except link_auth.KeyError_ as exc:
        raise InputError(str(exc)) from None
    lines.append(f"key {key}: a link key (mode 600)")
    return lines


# ---- the plan -------------------------------------------------------------------

@cache
def controller_api_version() -> int:
    """The C controller's API version, its soname's (STEWART_CONTROLLER_API_VERSION
    of the C runtime's header)."""
    header = paths.runtime_c_source() / "include" / "stewart" / "stewart_controller.h"
    return int(re.search(r"^#define STEWART_CONTROLLER_API_VERSION (\d+)$", header.read_text(),
                         re.M).group(1))


@dataclass
class Target:
    """Where the files go on the board, and how its programs run."""
    directory: str = "/home/admin/stewart"
    root: str = "/"
    remote_prefix: str = ""
    bitfile: str = DEFAULT_BITFILE
    board_args: str = DEFAULT_BOARD_ARGS

    def path(self, p: str) -> str:
        """A board path under ``root`` (``root`` is "/" on a real board)."""
        if self.root in ("", "/"):
            return p
        return str(PurePosixPath(self.root) / p.lstrip("/"))

    @property
    def program(self) -> str:
        return self.path(f"{self.directory}/stewart_board")

    @property
    def library(self) -> str:
        return self.path(f"{self.directory}/libstewart_controller.so.{controller_api_version()}")


@dataclass
class Upload:
    """One file to stage and install: local bytes, its place, its mode."""
    what: str
    data: bytes
    dest: str
    mode: int
    staged: str = field(default="")


def init_script(t: Target) -> str:
    """/etc/init.d/stewart-board (SysV, as NI Linux Real-Time's images start
    their services): starts the program with /etc/stewart/board.conf's arguments."""
    return f"""#!/bin/sh
# stewart_board at boot (written by runtime_py deploy). stop: SIGTERM, zero duty.
### BEGIN INIT INFO
# Provides:          stewart-board
# Required-Start:    $network $local_fs
# Required-Stop:     $network $local_fs
# Default-Start:     2 3 4 5
# Default-Stop:      0 1 6
# Short-Description: the Stewart platform's board program
### END INIT INFO
CONF={shlex.quote(t.path(CONF_PATH))}
PIDFILE={shlex.quote(t.path(PIDFILE))}
[ -r "$CONF" ] && . "$CONF"
case "$1" in
  start) start-stop-daemon --start --background --make-pidfile --pidfile "$PIDFILE" \\
           --exec {shlex.quote(t.program)} -- $STEWART_BOARD_ARGS ;;
  stop)  start-stop-daemon --stop --signal TERM --retry 5 --pidfile "$PIDFILE" ;;
  restart) "$0" stop; "$0" start ;;
  status) [ -f "$PIDFILE" ] && kill -0 "$(cat "$PIDFILE")" 2>/dev/null && echo running && exit 0
          echo stopped; exit 3 ;;
  *) echo "usage: $0 start|stop|restart|status"; exit 1 ;;
esac
"""


def board_conf(t: Target, params_sha256: str) -> str:
    """/etc/stewart/board.conf: the program's arguments (sourced by the init script)."""
    args = f"{t.board_args} --key {t.path(KEY_PATH)}"
    return ("# the board program's arguments (written by runtime_py deploy)\n"
            f"# parameters sha256 {params_sha256}\n"
            f"STEWART_BOARD_ARGS={shlex.quote(args)}\n")


def uploads(t: Target, program: Path, library: Path | None, key: Path,
            params_sha256: str) -> list[Upload]:
    out = [Upload("program", Path(program).read_bytes(), t.program, 0o755)]
    if library is not None:
        out.append(Upload("library", Path(library).read_bytes(), t.library, 0o755))
    out += [Upload("key", Path(key).read_bytes(), t.path(KEY_PATH), 0o600),
            Upload("configuration", board_conf(t, params_sha256).encode(), t.path(CONF_PATH), 0o644),
            Upload("init script", init_script(t).encode(), t.path(INIT_SCRIPT), 0o755)]
    nonce = secrets.token_hex(4)
    for u in out:
        p = PurePosixPath(u.dest)
        u.staged = str(p.with_name(f".{p.name}.deploy-{nonce}"))
    return out


def self_test_command(t: Target, staged_program: str) -> str:
    prefix = t.remote_prefix.strip()
    return (prefix + " " if prefix else "") + f"{shlex.quote(staged_program)} --self-test --io myrio"


def plan_lines(host: str, user: str, t: Target, ups: list[Upload]) -> list[str]:
    """Every step a deployment takes, as --dry-run prints it."""
    lines = [f"connect: ssh {user}@{host} (host key from known_hosts)",
             "check: uname -m is armv7*" + (" (skipped: --remote-prefix)" if t.remote_prefix else ""),
             f"check: {t.path(BITFILE_DIR)}/{t.bitfile} exists",
             f"check: NI-RIO {MIN_NI_RIO[0]}.{MIN_NI_RIO[1]} or later "
             f"({t.path(NI_LIB_DIR)}/libNiFpga.so.*)",
             f"stop: {t.path(INIT_SCRIPT)} stop (if it runs the program)"]
    for u in ups:
        lines.append(f"stage: {u.what} ({len(u.data)} bytes, mode {u.mode:o}) -> {u.staged}")
    lines.append(f"self-test: {self_test_command(t, ups[0].staged)}")
    for u in ups:
        lines.append(f"install: {u.staged} -> {u.dest}")
    lines.append("register: update-rc.d stewart-board defaults"
                 + (" (skipped: --root)" if t.root not in ("", "/") else ""))
    return lines


# ---- the board ------------------------------------------------------------------

def ni_rio_version(listing: str) -> tuple[int, ...] | None:
    """The highest version in ``ls`` lines of libNiFpga.so.X.Y.Z files; None if
    only unversioned names (or none) are there."""
    best = None
    for m in re.finditer(r"libNiFpga\.so\.(\d+(?:\.\d+)*)", listing):
        v = tuple(int(x) for x in m.group(1).split("."))
        best = v if best is None or v > best else best
    return best


async def _run(conn, command: str, what: str, check: bool = True):
    result = await conn.run(command, check=False)
    if check and result.exit_status != 0:
        detail = (result.stderr or result.stdout or "").strip().splitlines()
        raise DeployError(f"{what}: `{command}` exited {result.exit_status}"
                          + (f": {detail[-1]}" if detail else ""))
    return result


async def check_board(conn, t: Target, say) -> None:
    """Step 3 (DeployError on a board this program cannot run on)."""
    if not t.remote_prefix:
        machine = (await _run(conn, "uname -m", "the board's machine")).stdout.strip()
        if not machine.startswith("armv7"):
            raise DeployError(f"the board is {machine or 'unknown'}, not ARMv7: is HOST the myRIO?")
        say(f"board: {machine}")
    bitfile = f"{t.path(BITFILE_DIR)}/{t.bitfile}"
    r = await _run(conn, f"test -f {shlex.quote(bitfile)}", "the bitfile", check=False)
    if r.exit_status != 0:
        raise DeployError(f"the bitfile {bitfile} is not on the board: copy NI's "
                          f"{t.bitfile} there (docs/first-power-up.md, \"Bitfile\")")
    say(f"board: bitfile {bitfile}")
    r = await _run(conn, f"ls -1 {shlex.quote(t.path(NI_LIB_DIR))}", "NI-RIO", check=False)
    version = ni_rio_version(r.stdout or "")
    if version is None:
        raise DeployError(f"NI-RIO not found on the board (no libNiFpga.so.* in "
                          f"{t.path(NI_LIB_DIR)}): install NI-RIO {MIN_NI_RIO[0]}.{MIN_NI_RIO[1]} "
                          "or later (NI MAX, the board's software)")
    if version[:2] < MIN_NI_RIO:
        raise DeployError(f"NI-RIO {'.'.join(map(str, version))} on the board: the personality "
                          f"needs {MIN_NI_RIO[0]}.{MIN_NI_RIO[1]} or later")
    say(f"board: NI-RIO {'.'.join(map(str, version))}")


async def _stage(conn, sftp, ups: list[Upload], say) -> None:
    asyncssh = _asyncssh()
    for u in ups:
        parent = str(PurePosixPath(u.dest).parent)
        await _run(conn, f"mkdir -p {shlex.quote(parent)}", f"the folder of the {u.what}")
        # created with its mode: a key is never readable by others, not for an instant
        async with sftp.open(u.staged, "wb", asyncssh.SFTPAttrs(permissions=u.mode)) as fh:
            await fh.write(u.data)
        await sftp.chmod(u.staged, u.mode)
        say(f"staged: {u.what} -> {u.staged}")


async def _remove(conn, ups: list[Upload]) -> None:
    await conn.run("rm -f " + " ".join(shlex.quote(u.staged) for u in ups), check=False)


async def deploy(host: str, user: str, t: Target, ups: list[Upload], *, port: int = 22,
                 known_hosts: Path | None = None, identity: Path | None = None,
                 timeout: float = 15.0, say=print) -> int:
    """Steps 2-7 (step 1 is :func:`check_local`). Returns 0 or 1 (the self-test's
    verdict); DeployError when it cannot go on."""
    asyncssh = _asyncssh()
    options = dict(port=port, username=user, connect_timeout=timeout,
                   known_hosts=str(known_hosts) if known_hosts else ())
    if identity is not None:
        options["client_keys"] = [str(identity)]
    try:
        conn = await asyncssh.connect(host, **options)
    except asyncssh.HostKeyNotVerifiable as exc:
        raise DeployError(f"{host}: its host key is not known ({exc.reason}): connect once with "
                          f"`ssh {user}@{host}` and check its fingerprint, or give --known-hosts") from None
    except asyncssh.PermissionDenied:
        raise DeployError(f"{user}@{host}: login refused (give --identity KEY, or install "
                          "your public key on the board)") from None
    except (OSError, asyncio.TimeoutError, asyncssh.Error) as exc:
        raise DeployError(f"{host}:{port}: cannot connect ({exc or type(exc).__name__})") from None
    async with conn:
        say(f"connected: {user}@{host}:{port}")
        await check_board(conn, t, say)
        script = t.path(INIT_SCRIPT)
        status = await _run(conn, f"test -x {shlex.quote(script)} && {shlex.quote(script)} status",
                            "status", check=False)
        was_running = status.exit_status == 0
        if was_running:
            await _run(conn, f"{shlex.quote(script)} stop", "stopping the board program")
            say("stopped: the running board program")
        async with conn.start_sftp_client() as sftp:
            try:
                await _stage(conn, sftp, ups, say)
            except (asyncssh.SFTPError, OSError, DeployError) as exc:
                # nothing half-staged stays, and what was running runs again
                await _remove(conn, ups)
                if was_running:
                    await _run(conn, f"{shlex.quote(script)} start", "restarting", check=False)
                raise DeployError(f"staging: {exc}") from None
            test = await _run(conn, self_test_command(t, ups[0].staged), "self-test", check=False)
            for line in (test.stdout + test.stderr).rstrip().splitlines():
                say(f"  | {line}")
            if test.exit_status != 0:
                await _remove(conn, ups)
                if was_running:
                    await _run(conn, f"{shlex.quote(script)} start", "restarting", check=False)
                say(f"self-test: FAIL (exit {test.exit_status}): nothing replaced"
                    + ("; the old board program runs again" if was_running else ""))
                return 1
            say("self-test: PASS")
            for u in ups:
                try:
                    await sftp.posix_rename(u.staged, u.dest)
                except asyncssh.SFTPError:   # a server without the extension: mv is rename(2)
                    await _run(conn, f"mv -f {shlex.quote(u.staged)} {shlex.quote(u.dest)}",
                               f"installing the {u.what}")
                say(f"installed: {u.what} {u.dest}")
        if t.root in ("", "/"):
            r = await _run(conn, "command -v update-rc.d >/dev/null && update-rc.d stewart-board "
                                 "defaults", "registering the init script", check=False)
            say("registered: update-rc.d stewart-board defaults" if r.exit_status == 0 else
                "warning: update-rc.d not found: start the program at boot by hand "
                "(docs/first-power-up.md)")
        say(f"deployed: start it with `{script} start` (or reboot)")
    return 0


def main(args, params_sha256: str) -> int:
    """``runtime_py deploy``: see the module's docstring. InputError on bad input
    (the caller's exit 2)."""

    t = Target(directory=args.dir, root=args.root, remote_prefix=args.remote_prefix or "",
               bitfile=args.bitfile, board_args=args.board_args)
    if not t.directory.startswith("/"):
        raise InputError(f"--dir {args.dir}: the board's folder must be an absolute path")
    if not args.host.strip() or args.host.startswith("-"):
        raise InputError(f"--host {args.host!r}: not a host name or address")
    key = args.key or link_auth.default_key_path()
    library = None if args.no_library else args.library
    try:
        for line in check_local(args.program, library, key):
            print(f"local: {line}")
        ups = uploads(t, args.program, library, key, params_sha256)
    except OSError as exc:
        raise InputError(f"{exc.filename}: {exc.strerror}") from None
    if args.dry_run:
        for line in plan_lines(args.host, args.user, t, ups):
            print(f"dry run: {line}")
        return 0
    try:
        _asyncssh()
    except ImportError:
        raise InputError("asyncssh is not installed: pip install asyncssh "
                         "(the package's deploy extra)") from None
    try:
        return asyncio.run(deploy(args.host, args.user, t, ups, port=args.port,
                                  known_hosts=args.known_hosts, identity=args.identity,
                                  timeout=args.timeout))
    except DeployError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("error: interrupted: the deployment may be partial (files already installed "
              "stay, staged ones are named .NAME.deploy-*): run it again", file=sys.stderr)
        return 130

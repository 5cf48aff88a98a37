"""``animate``, ``keygen``, ``deploy`` and ``hmi`` (issue 12, section 2): the PC side."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from modelgen import paths
from modelgen.cli_common import load_command_params, port_or_any

from runtime_py.cli_common import UsageError


# ---- issue 12, section 2: the animation and the operator HMI -----------------------
def cmd_animate(args) -> int:
    from runtime_py.pc.animate import animate
    from runtime_py.report.timeseries import read_timeseries

    params = load_command_params(args.params)
    if args.fps < 1:
        raise UsageError(f"--fps must be >= 1, not {args.fps}")
    if args.stride is not None and args.stride < 1:
        raise UsageError(f"--stride must be >= 1, not {args.stride}")
    out = args.out or args.log.with_name(args.log.stem + ".gif")
    try:
        prov = read_timeseries(args.log)["provenance"] or {}
        if prov.get("params_sha256") not in (None, params.sha256):
            print(f"warning: {args.log.name} was made with parameters {prov['params_sha256'][:12]}, "
                  f"drawn with {params.sha256[:12]} (give --params)", file=sys.stderr)
        path, n = animate(args.log, out, params, fps=args.fps, stride=args.stride)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"wrote {path} ({n} frames at {args.fps} fps)")
    return 0


def cmd_keygen(args) -> int:
    """``keygen [FILE]``: a new link key (docs/link.md, "Keys")."""
    from runtime_py.pc.link import auth as link_auth
    path = args.file or link_auth.default_key_path()
    try:
        written = link_auth.write_key(path, force=args.force)
    except link_auth.KeyError_ as exc:
        raise UsageError(str(exc)) from None
    print(f"wrote the link key {written} (mode 600): copy it to the board's configuration "
          f"folder (docs/link.md, \"Keys\") and to every PC that commands the board")
    return 0


def cmd_deploy(args) -> int:
    """``deploy --host HOST``: the board program onto a myRIO over SSH (runtime_py/pc/deploy.py)."""
    from runtime_py.pc import deploy
    if not 1 <= args.port <= 65535:
        raise UsageError(f"--port {args.port}: not a TCP port (1-65535)")
    if args.timeout <= 0:
        raise UsageError(f"--timeout {args.timeout:g}: must be > 0 s")
    params = load_command_params(args.params)
    try:
        return deploy.main(args, params.sha256)
    except deploy.InputError as exc:
        raise UsageError(str(exc)) from None


def cmd_hmi(args) -> int:
    if args.sim:
        raise UsageError("--sim was removed: the page runs on the board program's host build "
                         "(--sil, the default)")
    from runtime_py.pc.hmi.server import main as hmi_main
    return hmi_main(args)


def add_pc_parsers(sub) -> None:
    an = sub.add_parser("animate", help="a timeseries.csv as a 3D animation (GIF, MP4 with "
                                        "ffmpeg) with the pose error and leg forces")
    an.add_argument("log", type=Path, help="a timeseries.csv (sim, board-sil or board log)")
    an.add_argument("--out", type=Path, default=None,
                    help="the animation, .gif or .mp4 (default <LOG>.gif beside the log)")
    an.add_argument("--fps", type=int, default=20, help="frames per second (default 20)")
    an.add_argument("--stride", type=int, default=None, metavar="K",
                    help="samples per frame (default: real time at --fps)")
    an.add_argument("--params", type=Path, default=None,
                    help="parameter file (default: the shipped one)")
    kg = sub.add_parser("keygen", help="a new key for the authenticated link (a file, mode 600)")
    kg.add_argument("file", nargs="?", type=Path, default=None,
                    help="where (default: ~/.config/stewart/link.key, or $XDG_CONFIG_HOME's)")
    kg.add_argument("--force", action="store_true", help="replace an existing key file")
    from runtime_py.pc.deploy import DEFAULT_BITFILE, DEFAULT_BOARD_ARGS
    dp = sub.add_parser("deploy", help="the board program, its key and its start at boot onto a "
                                       "myRIO over SSH, then its self-test (docs/first-power-up.md)")
    dp.add_argument("--host", required=True, help="the board's name or address")
    dp.add_argument("--user", default="admin", help="the SSH user (default admin, NI Linux "
                                                    "Real-Time's administrator)")
    dp.add_argument("--port", type=int, default=22, help="the SSH port (default 22)")
    dp.add_argument("--identity", type=Path, default=None, metavar="FILE",
                    help="the SSH private key (default: your SSH agent and ~/.ssh's keys)")
    dp.add_argument("--known-hosts", type=Path, default=None, metavar="FILE",
                    help="the known hosts file (default ~/.ssh/known_hosts): an unknown host "
                         "key is refused")
    dp.add_argument("--program", type=Path,
                    default=paths.build_root() / "runtime_c" / "myrio-board" / "board" / "stewart_board",
                    help="the board program, built for the myRIO with NI's sources "
                         "(default build/runtime_c/myrio-board/board/stewart_board)")
    dp.add_argument("--library", type=Path,
                    default=paths.build_root() / "runtime_c" / "myrio" / "libstewart_controller.so",
                    help="the controller library for LabVIEW or C callers (default: make run's "
                         "myRIO build)")
    dp.add_argument("--no-library", action="store_true", help="do not copy the library")
    dp.add_argument("--key", type=Path, default=None,
                    help="the link key (default ~/.config/stewart/link.key; runtime_py keygen)")
    dp.add_argument("--dir", default="/home/admin/stewart",
                    help="the board's folder for the program and library (default /home/admin/stewart)")
    dp.add_argument("--board-args", default=DEFAULT_BOARD_ARGS, metavar="ARGS",
                    help=f"the program's arguments at boot (default \"{DEFAULT_BOARD_ARGS}\"; "
                         "--key is added)")
    dp.add_argument("--bitfile", default=DEFAULT_BITFILE,
                    help=f"the FPGA personality's bitfile expected on the board (default {DEFAULT_BITFILE})")
    dp.add_argument("--root", default="/", metavar="DIR",
                    help="every board path under DIR (tests on an ordinary SSH server; "
                         "update-rc.d is then not run)")
    dp.add_argument("--remote-prefix", default="", metavar="CMD",
                    help="run the board program through CMD (tests: qemu-arm -L SYSROOT)")
    dp.add_argument("--timeout", type=float, default=15.0, help="the SSH connect timeout, s")
    dp.add_argument("--params", type=Path, default=None,
                    help="the parameter file the program was generated from (recorded in "
                         "board.conf; default: the shipped one)")
    dp.add_argument("--dry-run", action="store_true", help="print every step, do nothing")
    hm = sub.add_parser("hmi", help="the operator HMI in the browser (local web server)")
    where = hm.add_mutually_exclusive_group()
    where.add_argument("--board", default=None, metavar="HOST:PORT",
                       help="the board program over the UDP link (docs/link.md)")
    where.add_argument("--sil", action="store_true",
                       help="the default: start the host build of stewart_board (--io sim) "
                            "on a free port and connect to it over the link")
    # removed (the page runs on the board program's host build): one line, exit 2
    hm.add_argument("--sim", action="store_true", help=argparse.SUPPRESS)
    hm.add_argument("--key", type=Path, default=None,
                    help="the board's link key file (--board; default ~/.config/stewart/link.key)")
    hm.add_argument("--port", type=port_or_any, default=8712, help="HTTP port (default 8712; 0: any)")
    hm.add_argument("--bind", default="127.0.0.1", metavar="HOST",
                    help="the address to listen on (default 127.0.0.1, this machine only); "
                         "another is warned about: the token in the printed URL is all that "
                         "guards it (docs/hmi.md)")
    hm.add_argument("--no-browser", action="store_true", help="do not open a browser")
    hm.add_argument("--params", type=Path, default=None,
                    help="parameter file (default: the shipped one); generated/ must match it")
    hm.add_argument("--generated", type=Path, default=paths.default_generated(),
                    help="folder of the generated code (default: generated/ of the checkout)")


#: the commands of this group (dispatched by runtime_py.cli.main)
COMMANDS = {"animate": cmd_animate, "deploy": cmd_deploy, "hmi": cmd_hmi, "keygen": cmd_keygen}

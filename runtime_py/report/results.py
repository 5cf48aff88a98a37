"""``python -m runtime_py.report.results [--only NAME ...] [--out DIR] [--quick]``
(``make results``): run the commands behind every table of measured figures in the
docs and write them as ``docs/results/*.md``.

Each page is one section below (a name, the commands it runs, how their output is
rendered) and carries a stamp: the date (UTC), the commit (``-dirty`` when the tree
has changes outside the results folder), the machine (CPU model, core count), the
load average when the page's run started, how long it took, and every command, in
the repository-relative form a user types. Nothing is typed by hand: a table is
either a command's own Markdown (``--markdown``), its text output in a fenced block,
or made from its ``--json``.

A page is written only when every one of its commands succeeded, atomically (a
temporary file renamed over the old page), so a failed or interrupted run leaves
the page it had. ``index.md`` is rewritten on every run from the stamps read back
from the pages on disk, so ``--only`` keeps the other pages' stamps.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from modelgen import paths

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
STAMP_MARK = "results-stamp:"
#: the longest one command may take (s) before its page counts as failed
COMMAND_TIMEOUT = float(os.environ.get("STEWART_RESULTS_TIMEOUT", 3600))
#: the checkout the commands run in (installed from a wheel: the current folder)
ROOT = paths.CHECKOUT or Path.cwd()
TMP_NAME = "OUT"   # how the run's temporary folder is shown in commands and outputs


class CommandFailed(Exception):
    """One of a page's commands exited with a code it may not have (or timed out)."""

    def __init__(self, command: str, code, detail: str = ""):
        super().__init__(f"`{command}` exited {code}")
        self.command, self.code, self.detail = command, code, detail


@dataclass
class Run:
    command: str
    code: int
    stdout: str


@dataclass
class Context:
    """What a section's function gets: ``run`` a command, and the page's Markdown parts."""
    tmp: Path
    quick: bool = False
    python: str = sys.executable
    root: Path = ROOT
    commands: list = field(default_factory=list)
    parts: list = field(default_factory=list)

    # --- running --------------------------------------------------------------------------
    def show(self, text: str) -> str:
        """``text`` without this machine's folders: the run's temporary folder is OUT,
        the checkout is the current folder."""
        text = text.replace(str(self.tmp), TMP_NAME)
        text = text.replace(str(self.root) + os.sep, "").replace(str(self.root), ".")
        return re.sub(re.escape(tempfile.gettempdir()) + r"/[^\s,;:'\")]+", "<temporary file>", text)

    def run(self, argv: list, ok=(0,), timeout: float | None = None) -> Run:
        """``python ARGV...`` in the checkout; its stdout (this machine's folders replaced).
        An exit code not in ``ok`` raises :class:`CommandFailed`."""
        argv = [str(a) for a in argv]
        shown = "python " + " ".join(shlex.quote(self.show(a)) for a in argv)
        self.commands.append(shown)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(self.root)] + (
            [env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        try:
            proc = subprocess.run([self.python, *argv], cwd=self.root, env=env, text=True,
                                  stdin=subprocess.DEVNULL, capture_output=True,
                                  timeout=timeout or COMMAND_TIMEOUT)
        except subprocess.TimeoutExpired:
            raise CommandFailed(shown, f"nothing: timed out after {timeout or COMMAND_TIMEOUT:g} s") \
                from None
        if proc.returncode not in ok:
            last = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
            raise CommandFailed(shown, proc.returncode, self.show(last[-1]) if last else "")
        return Run(shown, proc.returncode, self.show(proc.stdout))

    # --- rendering --------------------------------------------------------------------------
    def add(self, text: str) -> None:
        self.parts.append(text.rstrip("\n") + "\n")

    def heading(self, text: str) -> None:
        self.add(f"## {text}")

    def text(self, run: Run) -> None:
        """The command's output as it printed it."""
        self.add(f"`{run.command}`" + (f" (exit {run.code})" if run.code else "") + ":")
        self.add(fence(run.stdout))

    def markdown(self, run: Run) -> None:
        """The command's Markdown tables as tables, its other lines in fenced blocks."""
        self.add(f"`{run.command}`" + (f" (exit {run.code})" if run.code else "") + ":")
        block, is_table = [], None
        for line in run.stdout.rstrip("\n").splitlines() + [None]:
            kind = None if line is None else line.lstrip().startswith("|")
            if block and (kind != is_table or line is None):
                text = "\n".join(block)
                if is_table:
                    self.add("\n".join(escape_bars(ln) for ln in block))
                elif text.strip():
                    self.add(fence(text))
                block = []
            if line is not None:
                block.append(line)
                is_table = kind

    def table(self, header: list, rows: list) -> None:
        out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
        self.add("\n".join(out))


def escape_bars(line: str) -> str:
    """A table row with the bars inside its cells (``peak |de_t|``) escaped: a cell
    separator has a space (or the line's end) on both sides."""
    if re.fullmatch(r"\s*\|(\s*:?-+:?\s*\|)+\s*", line):
        return line
    line = line.strip()
    out = []
    for i, ch in enumerate(line):
        sep = ((i == 0 or line[i - 1] == " ") and (i == len(line) - 1 or line[i + 1] == " "))
        out.append("\\|" if ch == "|" and not sep and (i == 0 or line[i - 1] != "\\") else ch)
    return "".join(out)


def fence(text: str) -> str:
    return "```\n" + text.rstrip("\n") + "\n```"


def fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@dataclass
class Section:
    name: str            # the page: NAME.md
    title: str
    about: str           # one line: what the page holds
    build: Callable[[Context], None]


# ---- the sections ----------------------------------------------------------------------------

SIM_KEYS = ("e_t_final", "e_l_final", "e_t_rms", "e_l_rms", "e_t_last1s_rms", "e_l_last1s_rms")


def sim_metrics(ctx: Context, scenario: str, options: list) -> dict:
    """``sim SCENARIO OPTIONS --json``; its metrics (a run that stops, exit 3, has "stopped")."""
    n = len(ctx.commands)
    js = ctx.tmp / f"sim-{n}.json"
    run = ctx.run(["-m", "runtime_py", "sim", scenario, *options, "--no-plots",
                   "--out", ctx.tmp / f"sim-{n}", "--json", js], ok=(0, 3))
    m = json.loads(js.read_text()) if js.is_file() else None
    if m is None or (run.code == 3 and "stopped" not in m):
        raise CommandFailed(run.command, run.code, "no metrics written")
    return m


def sim_table(ctx: Context, runs: list, keys=SIM_KEYS, extra=()) -> None:
    """One row per (scenario, options): the metrics of ``sim --json``."""
    rows = []
    for scenario, options in runs:
        m = sim_metrics(ctx, scenario, options)
        label = f"`sim {scenario}{' ' if options else ''}{' '.join(options)}`"
        if "stopped" in m:
            rows.append([label, f"stops: {m['stopped']}"] + [""] * (len(keys) + len(extra) - 1))
        else:
            rows.append([label] + [fmt(m.get(k)) for k in keys] + [fmt(m.get(k)) for k in extra])
    ctx.table(["run", *keys, *extra], rows)


def section_paper(ctx: Context) -> None:
    ctx.heading("Loop stability at hover, thresholds, closed-form references")
    ctx.text(ctx.run(["-m", "runtime_py", "analyze", "--no-plots"]))
    ctx.heading("The default loop's delay margin against the simulated breaking delay")
    for scenario in ("step", "dancing"):
        ctx.text(ctx.run(["-m", "runtime_py", "analyze", "--margins-only", "--no-plots",
                          "--scenario", scenario, "--breaking-delay"]))
    ctx.heading("The scenarios by mode (seed 0)")
    modes = [[], ["--paper"], ["--paper", "--noise-scale", "0"], ["--paper", "--fl-at-true-state"],
             ["--paper", "--fl-at-true-state", "--noise-scale", "0"]]
    if ctx.quick:
        modes = modes[:2]
    sim_table(ctx, [(s, m) for m in modes for s in ("step", "dancing")],
              extra=("realtime_factor",))
    if ctx.quick:
        return
    ctx.heading("The paper's dancing e_t under the two readings of q̇_des")
    sim_table(ctx, [("dancing", ["--paper", "--fl-at-true-state", "--noise-scale", "0",
                                 "--velocity-reference", v]) for v in ("paper", "zero")],
              keys=("e_t_final", "e_t_rms"))
    ctx.heading("The paper's e_l against the noise scale X (`--paper --fl-at-true-state`)")
    sim_table(ctx, [(s, ["--paper", "--fl-at-true-state", "--noise-scale", x])
                    for x in ("0", "0.07", "0.23", "0.6", "1") for s in ("step", "dancing")],
              keys=("e_l_final", "e_l_last1s_rms", "e_t_final"))
    ctx.heading("Closed loop on MuJoCo against the generated plant")
    sim_table(ctx, [(s, p) for s in ("step", "dancing")
                    for p in (["--plant", "mujoco"], [])],
              keys=("e_t_final", "e_l_final", "e_t_last1s_rms", "sim_wall_s", "realtime_factor"))


def _study_per_scenario(ctx: Context, title: str, study: str, *options: str) -> None:
    """``runtime_py study STUDY --scenario S OPTIONS --markdown`` for step and
    dancing, each under the heading ``title.format(S)``."""
    for scenario in ("step", "dancing"):
        ctx.heading(title.format(scenario))
        ctx.markdown(ctx.run(["-m", "runtime_py", "study", study, "--scenario", scenario,
                              *options, "--markdown"]))


def section_faults(ctx: Context) -> None:
    if ctx.quick:
        ctx.heading("Faults (the first 3 s of step)")
        ctx.markdown(ctx.run(["-m", "runtime_py", "study", "faults", "--duration", "3",
                              "--markdown"]))
        return
    _study_per_scenario(ctx, "Faults, {}, C controller", "faults", "--controller", "c")
    ctx.heading("Stuck channels")
    ctx.markdown(ctx.run(["-m", "runtime_py", "study", "stuck", "--markdown"]))
    _study_per_scenario(ctx, "Plant mismatch, {}", "mismatch")
    ctx.heading("The lab (docs/lab.md): each case on its scenario and plant")
    ctx.markdown(ctx.run(["-m", "runtime_py", "study", "lab", "--markdown"]))


def section_monte_carlo(ctx: Context) -> None:
    runs, cons = ("4", "2") if ctx.quick else ("200", "30")
    short = ["--duration", "5"] if ctx.quick else []
    ctx.heading(f"mc step, {runs} runs")
    ctx.text(ctx.run(["-m", "runtime_py", "mc", "step", "--runs", runs, "--workers", "2",
                      *short, "--no-plots", "--out", ctx.tmp / "mc-step"]))
    ctx.heading(f"mc step, {runs} runs, platform mass ±30 %, leg 4 at 0.8 of its force")
    ctx.text(ctx.run(["-m", "runtime_py", "mc", "step", "--runs", runs, "--workers", "2",
                      "--vary", "platform.mass=0.3", "--fault", "force-loss,leg=4,value=0.8",
                      *short, "--no-plots", "--out", ctx.tmp / "mc-vary"]))
    ctx.heading(f"mc consistency, {cons} runs (exit 1: FAIL, outside its bands)")
    ctx.text(ctx.run(["-m", "runtime_py", "mc", "consistency", "--runs", cons, "--workers", "2",
                      *short, "--no-plots", "--out", ctx.tmp / "mc-consistency"], ok=(0, 1)))
    ctx.heading(f"mc step on 1 and 2 workers (`make mc-bench`), {runs} runs")
    ctx.text(ctx.run(["-m", "runtime_py.studies.bench", "--runs", runs, *short]))


def section_drive(ctx: Context) -> None:
    for scenario in ("step", "dancing"):
        ctx.heading(f"Leg demand and the P16 variants, {scenario}")
        ctx.text(ctx.run(["-m", "runtime_py", "legs", scenario]))
        if ctx.quick:
            return
    # the C controller: the one the board runs (the Python one gives the same
    # rows, tests/test_leg_effectiveness.py checks the paper's rows' parity)
    _study_per_scenario(ctx, "Laws and drive stages on P16 legs, {}", "drive",
                        "--controller", "c")
    ctx.heading("The drive model's checks, measured (the figures the tests print)")
    run = ctx.run(["-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "tests/test_drive.py"])
    ctx.text(run)


def section_identification(ctx: Context) -> None:
    t = ctx.tmp
    if not ctx.quick:
        ctx.heading("Identifying a leg's drive (synthetic logs of tests/test_identify.py)")
        ctx.markdown(ctx.run(["tests/identify_figures.py"]))
    ctx.heading("Kinematic calibration (docs/calibration.md): encoder 1 reading 3 mm long")
    ctx.text(ctx.run(["-m", "runtime_py", "excite", "--kinematic", "--out", t / "exc.csv"]))
    ctx.run(["-m", "runtime_py", "sim", t / "exc.csv", "--loop", "c", "--no-plots", "--fault",
             "imu-bias,channel=s1,value=0.003,d=1000", "--out", t / "run"])
    ctx.text(ctx.run(["-m", "runtime_py", "calibrate", t / "run" / "timeseries.csv",
                      "--out", t / "cal.toml"]))
    if ctx.quick:
        return
    defaults = ctx.root / "modelgen" / "default_params.toml"
    (t / "calibrated.toml").write_text(defaults.read_text() + "\n" + (t / "cal.toml").read_text())
    ctx.add(f"`{TMP_NAME}/calibrated.toml` is modelgen/default_params.toml followed by "
            f"`{TMP_NAME}/cal.toml`.")
    ctx.run(["-m", "modelgen", "generate", "--params", t / "calibrated.toml",
             "--out", t / "gen-cal"])
    fault = ["--fault", "imu-bias,channel=s1,value=0.003,d=60"]
    rows = []
    for label, extra in (("encoder 1 reading 3 mm long", []),
                         ("the same, the IMU out for 20-30 s",
                          ["--fault", "imu-dropout,t=20,d=10"])):
        before = sim_metrics(ctx, "step", ["--loop", "c", *fault, *extra])
        after = sim_metrics(ctx, "step", ["--loop", "c", "--params", t / "calibrated.toml",
                                          "--generated", t / "gen-cal", *fault, *extra])
        rows.append([label] + [fmt(before.get(k)) for k in ("e_t_final", "e_t_last1s_rms")]
                    + [fmt(after.get(k)) for k in ("e_t_final", "e_t_last1s_rms")])
    ctx.heading("\"step\" before and after calibration")
    ctx.table(["run", "before: e_t final", "before: e_t last 1 s RMS", "after: e_t final",
               "after: e_t last 1 s RMS"], rows)


def section_speed(ctx: Context) -> None:
    if ctx.quick:
        ctx.heading("The closed loop in C, its plant's instructions and sub-steps")
        ctx.text(ctx.run(["-m", "runtime_py", "bench-loop", "--repeats", "1"]))
        return
    ctx.heading("Generation, compile times, operation counts, host time per call")
    ctx.text(ctx.run(["-m", "modelgen", "bench"]))
    ctx.heading("Real-time factor: compiled C against CasADi's virtual machine")
    ctx.text(ctx.run(["-m", "runtime_py", "bench"]))
    ctx.heading("One step of the C controller: host time, x86-64 and ARM instructions")
    ctx.text(ctx.run(["-m", "runtime_py", "bench-c"]))
    ctx.heading("The ARM step by function")
    ctx.text(ctx.run(["-m", "runtime_py", "bench-c", "--arm-profile"]))
    ctx.heading("The closed loop in C, its plant's instructions and sub-steps")
    ctx.text(ctx.run(["-m", "runtime_py", "bench-loop"]))
    ctx.heading("Edit to result: a parameter change, regenerated, every build, the first sim")
    ctx.text(ctx.run(["-m", "runtime_py.bench.edit", "--all"]))


def section_latency(ctx: Context) -> None:
    q = ctx.quick
    ctx.heading("The board program's loop latency (100 Hz and 1 kHz, with and without "
                "SCHED_FIFO)")
    ctx.text(ctx.run(["-m", "runtime_py", "board-bench", *(["--seconds", "1"] if q else [])]))
    ctx.heading("The HMI over the link: telemetry latency to the drawn page, E-stop times")
    ctx.text(ctx.run(["tests/hmi_latency.py", *(["--seconds", "2", "--repeats", "1"] if q else [])]))
    ctx.heading("E-stop latency without and under a flood of forged datagrams")
    ctx.text(ctx.run(["tests/link_attack.py", *(["--repeats", "2"] if q else [])]))


def section_board(ctx: Context) -> None:
    runs = [("step", "ideal"), ("dancing", "ideal"), ("step", "p16"), ("dancing", "p16")]
    variants = [[], ["--controller", "python"], ["--target", "myrio"]]
    if ctx.quick:
        runs, variants = runs[:1], variants[:1]
    for scenario, legs in runs:
        ctx.heading(f"{scenario}, {'ideal' if legs == 'ideal' else 'P16 (servo)'} legs")
        for i, v in enumerate(variants):
            ctx.text(ctx.run(["-m", "runtime_py", "board-sil", scenario, "--actuators", legs, *v,
                              *(["--duration", "2"] if ctx.quick else []),
                              "--out", ctx.tmp / f"board-{scenario}-{legs}-{i}"], ok=(0, 1)))


SECTIONS = [
    Section("paper", "The paper's scenarios and figures, by command",
            "sim step/dancing in each mode (metrics from --json), analyze's thresholds and "
            "margins (the delay margin against the simulated breaking delay), "
            "the noise-scale and MuJoCo tables", section_paper),
    Section("faults", "Faults, stuck channels, plant mismatch, the lab",
            "study faults (step, dancing), stuck, mismatch (step, dancing), lab", section_faults),
    Section("monte-carlo", "Monte Carlo studies",
            "mc step (nominal; varied mass and a weak leg), mc consistency, mc on 1 and 2 "
            "workers", section_monte_carlo),
    Section("drive", "Real legs: demand, P16 variants, drive stages",
            "legs step/dancing, study drive (step, dancing), the drive model's measured checks",
            section_drive),
    Section("identification", "Identification and calibration",
            "the drive fit of tests/identify_figures.py; excite, calibrate and the loop before "
            "and after", section_identification),
    Section("speed", "Speed", "modelgen bench, runtime_py bench, bench-c (and --arm-profile), "
            "bench-loop, the edit-to-result time (bench.edit)", section_speed),
    Section("latency", "Latency", "board-bench, the HMI's telemetry latency and E-stop, "
            "E-stop under a flood", section_latency),
    Section("board", "The board program against the Python simulation",
            "board-sil on four runs: host against the C and the Python controller, myRIO "
            "build under qemu-arm", section_board),
]


# ---- stamps, pages, the index --------------------------------------------------------------

def machine() -> str:
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "processor\t: arm")):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def commit(root: Path, out: Path) -> str:
    """``git rev-parse --short HEAD``, ``-dirty`` with changes outside ``out``."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, check=True).stdout.strip()
        spec = ["--", "."]
        try:
            spec.append(":(exclude)" + out.resolve().relative_to(root.resolve()).as_posix())
        except ValueError:
            pass
        dirty = subprocess.run(["git", "status", "--porcelain", *spec], cwd=root, text=True,
                               capture_output=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return head + ("-dirty" if dirty else "")


def utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def read_stamp(page: Path) -> dict | None:
    """The stamp a page carries on its first line (None: no page, or not one of ours)."""
    try:
        first = page.read_text().split("\n", 1)[0]
    except OSError:
        return None
    m = re.match(r"<!-- " + re.escape(STAMP_MARK) + r" (\{.*\}) -->$", first)
    if not m:
        return None
    try:
        return json.loads(m.group(1))
    except ValueError:
        return None


def stamp_text(s: dict) -> str:
    return (f"Produced {s['date']} from commit `{s['commit']}` on {s['machine']}, load average "
            f"{s['load']} at the start, in {s['seconds']:.0f} s, by `{s['generator']}`"
            + (" (`--quick`: the smallest sizes, not the figures of record)" if s["quick"] else "")
            + ". Every figure below is these commands' output.")


def render_page(section: Section, stamp: dict, parts: list) -> str:
    head = [f"<!-- {STAMP_MARK} {json.dumps(stamp, sort_keys=True, ensure_ascii=False)} -->",
            f"# {section.title}", "", stamp_text(stamp), "", "Commands, in order:", ""]
    head += [f"- `{c}`" for c in stamp["commands"]]
    return "\n".join(head) + "\n\n" + "\n".join(parts)


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)     # as open() would make it, not mkstemp's 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def render_index(sections: list, out: Path, failed: dict, now: str) -> str:
    rows = []
    for sec in sections:
        s = read_stamp(out / f"{sec.name}.md")
        note = ""
        if sec.name in failed:
            note = f"the run of {now} failed (`{failed[sec.name][0]}` exited {failed[sec.name][1]})" \
                   + ("; this page is the one before it" if s else "")
        if s is None:
            rows.append([sec.name, sec.about, "not produced yet", "", "", "", "", note])
            continue
        rows.append([f"[{sec.title}]({sec.name}.md)", sec.about, s["date"], f"`{s['commit']}`",
                     f"{s['seconds']:.0f} s", s["load"], s["machine"]
                     + (" (--quick)" if s.get("quick") else ""), note])
    lines = ["# Results", "",
             "Every table of measured figures in the docs, regenerated by `make results` "
             "(`python -m runtime_py.report.results`; `--only NAME ...` for some pages). "
             "Each page carries its own stamp: when, from which commit, on which machine, "
             "under which load, and the exact commands.", "",
             "| page | holds | produced (UTC) | commit | took | load average at start "
             "| machine | note |", "|---|---|---|---|---|---|---|---|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", "Not rerun here: the mutant tables (`make mutants`, which rebuilds what each "
              "mutant touches), the MuJoCo agreement checks (`tests/test_mujoco_plant.py` "
              "asserts its bounds and prints no figures), the walk-rate sweep of docs/lab.md "
              "(a generated controller per rate), and the before/after columns that compare "
              "code no longer in the tree.", ""]
    return "\n".join(lines)


def produce(section: Section, out: Path, quick: bool, generator: str, rev: str,
            python: str = sys.executable) -> tuple[bool, object]:
    """Run one section; write its page. (True, seconds) or (False, CommandFailed)."""
    load = " / ".join(f"{v:.2f}" for v in os.getloadavg())
    date, t0 = utc_now(), time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix=f"results-{section.name}-"))
    ctx = Context(tmp=tmp, quick=quick, python=python)
    try:
        section.build(ctx)
    except CommandFailed as exc:
        return False, exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    seconds = time.monotonic() - t0
    stamp = {"page": section.name, "date": date, "commit": rev, "machine": machine(),
             "load": load, "seconds": round(seconds, 1), "commands": ctx.commands,
             "generator": generator, "quick": quick}
    write_atomic(out / f"{section.name}.md", render_page(section, stamp, ctx.parts))
    return True, seconds


class _Parser(argparse.ArgumentParser):
    def error(self, message):   # one line, exit 2
        print(f"results: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def main(argv=None) -> int:
    ap = _Parser(prog="python -m runtime_py.report.results", description=__doc__.splitlines()[0],
                 formatter_class=argparse.RawDescriptionHelpFormatter,
                 epilog="pages: " + ", ".join(s.name for s in SECTIONS) + "\n\nexit codes: "
                 "0 every page asked for was written; 1 a page's command failed (that page is "
                 "left as it was, the others are written); 2 bad input (an unknown page, "
                 "an option); 130 interrupted")
    ap.add_argument("--only", nargs="+", metavar="NAME", default=None,
                    help="only these pages (the index keeps the others' stamps)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results",
                    help="the pages' folder (default docs/results of the checkout)")
    ap.add_argument("--quick", action="store_true",
                    help="the smallest sizes (a check that every command runs, not figures "
                         "of record)")
    args = ap.parse_args(argv)
    names = [s.name for s in SECTIONS]
    if args.only:
        unknown = [n for n in args.only if n.removesuffix(".md") not in names]
        if unknown:
            print(f"results: --only: no page {', '.join(unknown)} (pages: {', '.join(names)})",
                  file=sys.stderr)
            return EXIT_USAGE
    if args.out.exists() and not args.out.is_dir():
        print(f"results: --out {args.out}: exists and is not a folder", file=sys.stderr)
        return EXIT_USAGE
    wanted = [n.removesuffix(".md") for n in args.only] if args.only else names
    chosen = [s for s in SECTIONS if s.name in wanted]
    rev = commit(ROOT, args.out)
    failed = {}

    def terminated(signum, frame):   # kill PID: as Ctrl-C, the temporary folders removed
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, terminated)
    try:
        for sec in chosen:
            generator = "python -m runtime_py.report.results --only " + sec.name \
                + (" --quick" if args.quick else "")
            print(f"results: {sec.name}.md ...", flush=True)
            ok, what = produce(sec, args.out, args.quick, generator, rev)
            if ok:
                print(f"results: {sec.name}.md written ({what:.0f} s)", flush=True)
            else:
                failed[sec.name] = (what.command, what.code)
                print(f"results: {sec.name}.md not written: `{what.command}` exited {what.code}"
                      + (f" ({what.detail})" if what.detail else ""), file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("results: interrupted; the pages not finished are left as they were",
              file=sys.stderr, flush=True)
        return 130
    finally:
        write_atomic(args.out / "index.md", render_index(SECTIONS, args.out, failed, utc_now()))
    return EXIT_FAILED if failed else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

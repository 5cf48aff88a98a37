"""``python -m runtime_py bench-c``: the speed of one full control step (EKF
predict and update, FL-LQR) of the C runtime, against the Python runtime's step,
measured in one run.

Figures printed:
- host: median time per step of ``stewart_bench`` (batches of 100 steps);
- instructions per step: ``valgrind --tool=callgrind`` on the host binary
  (also with ``--no-disturbance``: the same step with the disturbance estimate
  off, the 12-state instantiation of the same kernels, which issue 13's
  targets were set for), and on the (static) ARM binary by counting the guest instructions qemu-arm
  executes (``-d in_asm,exec,nochain``: each translated block's size times its
  runs), taking the difference of a 300- and a 100-step run, split by symbol
  into the project's code and the C library (Debian's armel libm is soft-float,
  so its sin/cos cost far more here than with NI Linux RT's VFP libm);
- an estimate for the myRIO's 667 MHz Cortex-A9 from the ARM count, for
  1 to 2 cycles per instruction (stated assumption: the A9's VFPv3 issues a
  double multiply every other cycle and stalls on divides and square roots,
  so scalar double code runs between those bounds);
- the Python runtime's controller step (generated ``ekf_step`` and
  ``fl_lqr_control`` called through ctypes from the loop of ``sim.py``) and the
  C step called through ctypes, on the same logged measurements.
"""
from __future__ import annotations

import bisect
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from runtime_py.native.c_build import GCC_ARM, build
from runtime_py.native.c_build import build_dir as c_build_dir
from runtime_py.native.c_controller import CController
from runtime_py.reference.controller import PythonController
from runtime_py.sim import scenarios
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

A9_CLOCK_HZ = 667e6
#: issue 13's targets for one step: host time, x86-64 instructions (callgrind, the
#: whole step), ARM instructions in the controller and generated code (C library apart)
TARGET_HOST_S = 2e-6
TARGET_X86 = 25_000
TARGET_ARM_OWN = 35_000


def _verdict(value, target) -> str:
    return "met" if value <= target else "NOT met"


def host_step_times(bench, repeats=3, steps=20000):
    """Median, p10, p90 (s) of each of ``repeats`` runs of ``stewart_bench``."""
    runs = []
    for _ in range(repeats):
        out = subprocess.run([str(bench), "--steps", str(steps)], capture_output=True,
                             text=True, check=True).stdout
        med, p10, p90 = (float(v) * 1e-6 for v in
                         re.search(r"median ([\d.]+) us\s+p10 ([\d.]+) us\s+p90 ([\d.]+) us",
                                   out).groups())
        runs.append((med, p10, p90))
    return runs


def callgrind_instructions(bench, steps=1000, args=()):
    """Instructions per step inside stewart_controller_step (``args``: more options of
    ``stewart_bench``), or None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run(["valgrind", "--tool=callgrind",
                               f"--callgrind-out-file={os.path.join(tmp, 'cg.out')}",
                               "--toggle-collect=stewart_controller_step", str(bench),
                               "--steps", str(steps), *args], capture_output=True, text=True,
                              check=True)
    collected = int(re.search(r"Collected : (\d+)", proc.stderr).group(1))
    return collected / steps


def _function_table(nm, binary):
    """Sorted entry addresses of the functions of a binary, and each one's names."""
    out = subprocess.run([nm, "--defined-only", str(binary)], capture_output=True, text=True,
                         check=True).stdout
    funcs = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in "tTwW":
            funcs.setdefault(int(parts[0], 16), set()).add(parts[2])
    addrs = sorted(funcs)
    return addrs, [funcs[a] for a in addrs]


def _qemu_blocks(bench, steps, args=()):
    """The translated blocks qemu-arm runs for ``steps`` steps of ``bench``
    (``-d in_asm,exec,nochain``): ({block start: its instructions' addresses},
    {block start: times run})."""

    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "qemu.log")
        subprocess.run(["qemu-arm", "-d", "in_asm,exec,nochain", "-D", log,
                        str(bench), "--steps", str(steps), *args], check=True,
                       stdout=subprocess.DEVNULL)
        blocks, start, runs = {}, None, collections.Counter()
        with open(log) as fh:
            for line in fh:
                if line.startswith("IN:"):
                    start = None
                elif line.startswith("0x") and ":" in line[:12]:
                    pc = int(line[2:line.index(":")], 16)
                    if start is None:
                        start = pc
                        blocks[start] = []
                    blocks[start].append(pc)
                elif line.startswith("Trace"):
                    runs[int(line.split("[")[1].split("/")[1], 16)] += 1
    return blocks, runs


def _qemu_guest_instructions(bench, steps, addrs, own_addrs, trig_entries, args=()):
    """Guest instructions qemu-arm executes for ``steps`` steps, split into the
    project's code (``own_addrs``: entry addresses of its functions) and the
    rest (C library, libgcc); plus the calls of sin/cos/sincos."""

    blocks, runs = _qemu_blocks(bench, steps, args)
    own = other = trig = 0
    for pc, n_runs in runs.items():
        n = n_runs * len(blocks.get(pc, ()))
        entry = addrs[max(0, bisect.bisect_right(addrs, pc) - 1)]
        if entry in own_addrs:
            own += n
        else:
            other += n
        trig += n_runs * (pc in trig_entries)
    return own, other, trig


def arm_instructions(build_dir, args=()):
    """ARM instructions per step of the static ARM ``stewart_bench`` (``args``:
    more of its options): the difference of a 300- and a 100-step run, as
    (controller code, C library, sin/cos/sincos calls) per step; None without
    qemu-arm."""
    if shutil.which("qemu-arm") is None:
        return None
    nm = shutil.which("arm-linux-gnueabi-nm") or "nm"
    bench = build_dir / "stewart_bench"
    addrs, names = _function_table(nm, bench)
    own_names = set().union(*_function_table(nm, build_dir / "libstewart_controller.a")[1])
    own_names |= {"main", "now_s", "noise", "cmp", "reference_at"}     # the benchmark's own
    own_addrs = {a for a, n in zip(addrs, names) if n & own_names}
    trig_entries = {a for a, n in zip(addrs, names) if n & {"sin", "cos", "sincos"}}
    a = _qemu_guest_instructions(bench, 100, addrs, own_addrs, trig_entries, args)
    b = _qemu_guest_instructions(bench, 300, addrs, own_addrs, trig_entries, args)
    return tuple((y - x) / 200 for x, y in zip(a, b))


def _inline_owners(addr2line, binary, pcs):
    """For each address, the innermost function of its inline chain that is not
    a linear-algebra kernel (``sl_*``, forced inline into its caller), as
    ``addr2line -a -f -i`` reads the debug information."""
    out = subprocess.run([addr2line, "-a", "-f", "-i", "-e", str(binary),
                          *(hex(pc) for pc in pcs)], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    chains, i = [], 0
    while i < len(out):
        if out[i].startswith("0x"):
            chains.append([])
            i += 1
            continue
        chains[-1].append(out[i])
        i += 2                                          # function, then file:line
    return [next((f for f in ch if not f.startswith("sl_")), ch[-1] if ch else "??")
            for ch in chains]


def arm_profile(build_dir, args=()):
    """ARM instructions per step of ``stewart_bench`` in ``build_dir`` (built with
    ``-g``, :func:`arm_profile_build`), by the function that runs them (kernels
    inlined into a function count as that function's; code without debug
    information as the function whose symbol holds it): [(name, instructions,
    the controller's (True) or the C library's (False))], largest first; the
    difference of a 300- and a 100-step run, as :func:`arm_instructions`."""

    nm = shutil.which("arm-linux-gnueabi-nm") or "nm"
    addr2line = shutil.which("arm-linux-gnueabi-addr2line") or "addr2line"
    bench = build_dir / "stewart_bench"
    addrs, names = _function_table(nm, bench)
    own_names = set().union(*_function_table(nm, build_dir / "libstewart_controller.a")[1])
    own_names |= {"main", "now_s", "noise", "cmp", "reference_at"}
    own_addrs = {a for a, n in zip(addrs, names) if n & own_names}
    per_pc = collections.Counter()
    for steps, sign in ((300, 1), (100, -1)):
        blocks, runs = _qemu_blocks(bench, steps, args)
        for start, n_runs in runs.items():
            for pc in blocks.get(start, ()):
                per_pc[pc] += sign * n_runs
    pcs = sorted(pc for pc, n in per_pc.items() if n > 0)
    table = collections.defaultdict(float)
    for pc, owner in zip(pcs, _inline_owners(addr2line, bench, pcs)):
        i = max(0, bisect.bisect_right(addrs, pc) - 1)
        if owner == "??":        # no debug information (the generated code): the symbol
            owner = min(names[i])
        table[(owner, addrs[i] in own_addrs)] += per_pc[pc] / 200
    return sorted(((name, n, own) for (name, own), n in table.items()),
                  key=lambda row: -row[1])


def arm_release_build(generated, targets=None):
    """The myRIO build whose ARM instructions bench-c counts: Debian gcc's
    (``GCC_ARM``), whose static ``stewart_bench`` splits by symbol (zig's, the
    one for the board, links glibc dynamically); its folder."""
    return build("myrio", generated=generated, extra=GCC_ARM, targets=targets,
                 out=c_build_dir("myrio-gcc", generated))


def arm_profile_build(generated):
    """The same build with debug information on the code written by hand
    (``STEWART_HAND_CODE_FLAGS=-g``; -g changes no instruction): its inline
    chains attribute the controller's instructions to the functions the
    kernels are inlined into. The generated code compiles with the release
    build's flags exactly (one compile for both through ccache), so its
    instructions count for the function whose symbol holds them."""
    return build("myrio", generated=generated, targets=["stewart_bench"],
                 extra=GCC_ARM + ["-DSTEWART_HAND_CODE_FLAGS=-g"],
                 out=c_build_dir("myrio-gcc-g", generated))


def print_arm_profile(compiled) -> int:
    """``bench-c --arm-profile``: the ARM step's instructions by function."""

    if shutil.which("qemu-arm") is None:
        print("bench-c --arm-profile: qemu-arm not found (apt-get install qemu-user)",
              file=sys.stderr)
        return 2
    rows = arm_profile(arm_profile_build(compiled.generated))
    own = sum(n for _, n, mine in rows if mine)
    print("ARM instructions per step by function (qemu-arm; the myRIO build, the same "
          "code, with -g on the code written by hand; linear-algebra kernels counted in "
          "the function they are inlined into)")
    print(f"  controller and generated code: {own:,.0f}; C library: "
          f"{sum(n for _, n, mine in rows if not mine):,.0f}")
    for name, n, mine in rows:
        if n >= 0.005 * own:
            print(f"  {n:9,.0f}  {100 * n / own:5.1f} %  {name}"
                  + ("" if mine else "  (C library)"))
    return 0


def link_arm_instructions(build_dir):
    """ARM instructions per 492-byte TELEMETRY of the myRIO build's
    ``board/stewart_bench_link`` (qemu-arm, the difference of a 300- and a
    100-datagram run): (encode and tag, the whole of encode + decode +
    authenticate), C library included (the MAC calls none)."""
    bench = build_dir / "board" / "stewart_bench_link"
    out = []
    for extra in (("--encode-only",), ()):
        n = []
        for steps in (100, 300):
            blocks, runs = _qemu_blocks(bench, steps, extra)
            n.append(sum(r * len(blocks.get(pc, ())) for pc, r in runs.items()))
        out.append((n[1] - n[0]) / 200)
    return tuple(out)


def _median_per_step(fn, n, batch=100, rounds=5):
    per = []
    for _ in range(rounds):
        for b0 in range(0, n - batch + 1, batch):
            t0 = time.perf_counter()
            fn(b0, b0 + batch)
            per.append((time.perf_counter() - t0) / batch)
    return float(np.median(per))


def python_step_times(params, compiled):
    """Median time per step (s): the Python runtime's controller step and the C
    step through ctypes, on the measurements of a logged 'step' run."""
    ref = scenarios.step(params.sample_time)
    log = simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=0))
    n = min(2000, log.t.size)
    y, q, qd, qdd = log.y[:n], log.q_des[:n], log.qd_des[:n], log.qdd_des[:n]
    py = PythonController(CompiledBackend(compiled))

    def python_steps(k0, k1):          # the Python runtime's controller, without the plant
        for k in range(k0, k1):
            py.step(y[k], q[k], qd[k], qdd[k])

    python_steps(0, 1)                 # forward-kinematics start outside the timing
    c = CController("default")

    def c_steps(k0, k1):
        for k in range(k0, k1):
            c.step(y[k], q[k], qd[k], qdd[k])
            c.estimate()

    c_steps(0, 1)                       # forward-kinematics start outside the timing
    return _median_per_step(python_steps, n), _median_per_step(c_steps, n)


def run_benchmark(params, compiled) -> int:
    host = build("host", generated=compiled.generated)     # the folder of --generated
    bench = host / "stewart_bench"
    runs = host_step_times(bench)
    medians = sorted(r[0] for r in runs)
    c_host = medians[len(medians) // 2]
    print("one control step (EKF predict + update, FL-LQR), default mode")
    for i, (med, p10, p90) in enumerate(runs):
        print(f"  host run {i + 1}: median {med * 1e6:.2f} us  (p10 {p10 * 1e6:.2f}, "
              f"p90 {p90 * 1e6:.2f})")
    print(f"  host, median of runs: {c_host * 1e6:.2f} us per step "
          f"(target {TARGET_HOST_S * 1e6:.0f} us: {_verdict(c_host, TARGET_HOST_S)})")
    x86 = callgrind_instructions(bench)
    print(f"  callgrind, host x86-64: "
          + (f"{x86:,.0f} instructions per step (target {TARGET_X86:,}: "
             f"{_verdict(x86, TARGET_X86)})" if x86 else "valgrind not found"))
    if x86:
        x86_12 = callgrind_instructions(bench, args=("--no-disturbance",))
        print(f"  callgrind, the same step with the disturbance estimate off (12 states, the "
              f"same kernels; stewart_bench --no-disturbance): {x86_12:,.0f} instructions "
              f"per step (target {TARGET_X86:,}: {_verdict(x86_12, TARGET_X86)})")
    try:
        # Debian gcc's build: its static stewart_bench splits by symbol (zig's,
        # the one for the board, links glibc dynamically)
        myrio = arm_release_build(compiled.generated)
        arm = arm_instructions(myrio)
    except Exception as exc:                   # no cross compiler: say so, keep the rest
        arm, why = None, str(exc).splitlines()[0]
    else:
        why = "qemu-arm not found"
    if arm:
        own, libc, trig = arm
        total = own + libc
        print(f"  qemu-arm, Cortex-A9 build (Debian gcc, static): {total:,.0f} ARM instructions per step: "
              f"{own:,.0f} in the controller and generated code (target {TARGET_ARM_OWN:,}: "
              f"{_verdict(own, TARGET_ARM_OWN)}), {libc:,.0f} in the C library "
              f"({trig:.0f} sin/cos/sincos calls; Debian's armel libm used here is soft-float, "
              f"NI Linux RT's uses the VFP)")
        print(f"  myRIO estimate at 667 MHz, 1-2 cycles per instruction: controller code "
              f"{own / A9_CLOCK_HZ * 1e6:.0f}-{2 * own / A9_CLOCK_HZ * 1e6:.0f} us, all of it "
              f"(soft-float libm included) at most {2 * total / A9_CLOCK_HZ * 1e6:.0f} us per "
              f"step ({100 * 2 * total / A9_CLOCK_HZ / 1e-3:.0f}% of a 1 kHz period)")
        enc, both = link_arm_instructions(myrio)
        print(f"  qemu-arm, the link's MAC (docs/link.md): a 492-byte TELEMETRY encoded and "
              f"tagged {enc:,.0f} ARM instructions ({enc / A9_CLOCK_HZ * 1e6:.0f}-"
              f"{2 * enc / A9_CLOCK_HZ * 1e6:.0f} us, at most "
              f"{100 * 2 * enc / A9_CLOCK_HZ / 1e-2:.2f} % of a 10 ms period); with its "
              f"decoding and authentication {both:,.0f}")
        own_12 = arm_instructions(myrio, ("--no-disturbance",))[0]
        print(f"  qemu-arm, the same step with the disturbance estimate off (12 states): "
              f"{own_12:,.0f} in the controller and generated code (target {TARGET_ARM_OWN:,}: "
              f"{_verdict(own_12, TARGET_ARM_OWN)})")
    else:
        print(f"  ARM instruction count unavailable: {why}")
    py_step, c_ctypes = python_step_times(params, compiled)
    print(f"  Python runtime's step (generated ekf_step + fl_lqr_control via ctypes): "
          f"{py_step * 1e6:.2f} us")
    print(f"  C step called from Python through ctypes: {c_ctypes * 1e6:.2f} us")
    print(f"  ratio Python runtime step / C step: {py_step / c_host:.1f}x "
          f"(through ctypes: {py_step / c_ctypes:.1f}x)")
    return 0

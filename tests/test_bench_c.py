"""``bench-c``'s ARM counts: the profile by function (``--arm-profile``) and the
step's total agree though they attribute differently (each instruction through
the -g build's inline chains, against each translated block by the symbol it
starts in, on the release build)."""
from __future__ import annotations

import shutil

import pytest

from modelgen import paths
from runtime_py.bench import c_step as bench_c

pytestmark = [pytest.mark.qemu, pytest.mark.skipif(shutil.which("qemu-arm") is None
                                or shutil.which("arm-linux-gnueabi-gcc") is None,
                                reason="needs qemu-arm and arm-linux-gnueabi-gcc")]


@pytest.mark.slow
def test_the_profile_adds_up_to_the_steps_count():
    generated = paths.default_generated()
    # bench-c's builds: Debian gcc's, static (runtime_py/bench/c_step.py)
    release = bench_c.arm_release_build(generated, targets=["stewart_bench"])
    profile = bench_c.arm_profile_build(generated)
    # the generated code compiles with the release build's flags exactly (one
    # compile for both through ccache), the code written by hand with -g
    def flags(folder, target):
        text = (folder / "CMakeFiles" / f"{target}.dir" / "flags.make").read_text()
        return next(line for line in text.splitlines() if line.startswith("C_FLAGS"))
    for target in ("stewart_controller_generated_objects", "stewart_generated_objects"):
        assert flags(profile, target) == flags(release, target), target
    assert " -g " in flags(profile, "stewart_objects") + " "
    assert " -g " not in flags(release, "stewart_objects") + " "
    own, libc, _ = bench_c.arm_instructions(release)
    rows = bench_c.arm_profile(profile)
    own_rows = {name: n for name, n, mine in rows if mine}
    # -g changes no instruction: the same totals, to the instruction
    assert abs(sum(own_rows.values()) - own) < 1.0
    # the C library's share also holds the benchmark's printf of its own timings
    # (amortized over the steps: __printf_fp_l, __mpn_*), whose instructions follow
    # the printed values, i.e. the wall clock: 15,072-15,077 a step on one fresh
    # build; sin, cos and memcpy are the same in both
    assert abs(sum(n for _, n, mine in rows if not mine) - libc) < 0.002 * libc
    # the kernels are counted in the functions they are inlined into, never as sl_*
    assert not any(name.startswith("sl_") for name in own_rows)
    largest = max(own_rows, key=own_rows.get)
    assert largest in ("update_channels", "predict_covariance", "ekf_cycle")
    assert own_rows.get("update_channels", 0) > 0.1 * own

"""The HMI's figures over the link (issue 12), not part of `make test`:

    make hmi-latency          # or: .venv/bin/python tests/hmi_latency.py [--seconds S] [--repeats N]

`runtime_py hmi --sil` as the tests run it (the SIL board, stewart_board --io
sim, over the UDP link; the HMI server; Debian's chromium under Playwright),
then per window of S seconds: the telemetry rate at the page and the latency
from the board's send (the datagram's timestamp, on this machine's clock
through the link's clock estimate) to the page's arrival and to the end of the
frame that draws it (plots and 3D view); then N E-stops (the Escape key) timed
to the board's first FAULT telemetry, each followed by a reset.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_hmi_browser as B  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with B.Session() as s:
        link = s.source.link
        print(f"source: {s.js('hmi.info.source')}")
        medians = []
        for i in range(args.repeats):
            s.js("hmi.latencies.length = 0; hmi.arrivalLatencies.length = 0; hmi.frameMs.length = 0")
            f0 = s.js("hmi.frames")
            time.sleep(args.seconds)
            st = s.js("hmi.stats()")
            fps = (s.js("hmi.frames") - f0) / args.seconds
            medians.append(st["latency_median_ms"])
            print(f"window {i + 1}: {st['rate_hz']} Hz at the page, board send -> drawn median "
                  f"{st['latency_median_ms']:.1f} ms, p95 {st['latency_p95_ms']:.1f} ms "
                  f"({st['samples']} samples); -> arrival median {st['arrival_median_ms']:.1f} ms; "
                  f"frame {st['frame_median_ms']:.1f} ms of script at {fps:.0f} frames/s; "
                  f"clock offset {link.stats.clock_offset_us / 1e3:.2f} ms, "
                  f"heartbeat rtt {link.stats.rtt_ms:.1f} ms")
        stops = []
        for i in range(args.repeats):
            s.wait_state("RUN", 30000)
            time.sleep(0.5)
            t_press = time.monotonic()
            s.page.keyboard.press("Escape")
            while link.last.state_name != "FAULT" and time.monotonic() - t_press < 2:
                time.sleep(0.0005)
            t_board = link.to_local_us(link.last.board_t_us) / 1e6
            stops.append((t_board - t_press) * 1e3)
            s.reset()
        print(f"latency board send -> drawn: median of the windows' medians "
              f"{statistics.median(medians):.1f} ms")
        print("E-stop key -> board FAULT: " + ", ".join(f"{v:.1f}" for v in stops) + " ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

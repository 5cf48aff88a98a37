"""The link under attack, figures (issue 21), not part of `make test`:

    make link-attack          # or: .venv/bin/python tests/link_attack.py [--repeats N] [--rate R]

The SIL board (stewart_board --io sim --link, its own key) with the operator
connected (runtime_py.pc.link.client.BoardLink): N E-stops timed from the call to the
first FAULT telemetry, each followed by a reset, without a flood, then under
R forged datagrams/s in the operator's session (a wrong tag: each costs the
board a MAC), forged POSEs and then forged E-stops (which compete with the real
one for the period's E-stop budget). Prints the medians and the board's counters.
"""
from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_link import _Board, _until  # noqa: E402
from test_link_attacks import _flood, estop_latencies  # noqa: E402

from runtime_py.pc.link import codec as L  # noqa: E402
from runtime_py.native.c_build import build  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--rate", type=float, default=5000.0, help="forged datagrams per second")
    args = ap.parse_args()
    board = _Board(build("host") / "board" / "stewart_board", "--link-timeout", "50",
                   "--miss-budget", "-1")

    async def run():
        # under a flood, a RESET competes with the forgeries for the period's 16
        # slots: retried long enough
        link = board.link(retry_s=0.02, retries=500)
        await link.connect("127.0.0.1", board.port)
        await _until(link, lambda t: t.state_name == "RUN", 15)
        rows = [("no flood", await estop_latencies(link, args.repeats), None)]
        for name, cmd in (("forged POSEs", L.CMD_POSE), ("forged E-stops", L.CMD_ESTOP)):
            stop = threading.Event()
            before = (link.last.rx_bad_mac, link.last.rx_dropped)
            t = threading.Thread(target=_flood, args=(board.port, link._session, args.rate, 600,
                                                      stop, cmd))
            t.start()
            try:
                lat = await estop_latencies(link, args.repeats)
            finally:
                stop.set()
                t.join()
            rows.append((f"{args.rate:.0f}/s {name}", lat,
                         (link.last.rx_bad_mac - before[0], link.last.rx_dropped - before[1])))
        await link.close()
        return rows

    try:
        rows = asyncio.run(run())
    finally:
        board.stop()
    print(f"E-stop -> FAULT telemetry (SIL board on this host, median of {args.repeats}; "
          "issue 21: <= 20 ms under 5000/s)")
    for name, lat, counters in rows:
        ms = sorted(x * 1e3 for x in lat)
        print(f"  {name:24s} median {statistics.median(ms):6.1f} ms  (min {ms[0]:.1f}, max {ms[-1]:.1f})"
              + (f"  board: bad MAC {counters[0]}, dropped {counters[1]}" if counters else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

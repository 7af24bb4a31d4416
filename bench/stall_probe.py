"""Machine stall probe: the baseline a control loop's deadline misses are read against.

A separate process at the highest priority it may take sleeps 1 ms in a loop and records how
late each wake-up is. A wake-up late by more than half a control period cannot be the
control code's doing: the machine itself (other processes at equal priority, or the
hypervisor pausing the virtual CPUs) held it off. `bench/bench_soak.py` runs it beside the
soak and prints its figures in the same table.

    python -m bench.stall_probe --duration-s 10 --late-ms 5     # prints one JSON line
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from glove.realtime import raise_priority


def probe(duration_s: float, late_ms: float, nice: int = -20) -> dict[str, float | int | bool]:
    raised = raise_priority(nice)
    late_s, sleep_s = late_ms / 1e3, 1e-3
    n = stalls = 0
    worst = 0.0
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        t = time.monotonic()
        time.sleep(sleep_s)
        over = time.monotonic() - t - sleep_s
        n += 1
        stalls += over > late_s
        worst = max(worst, over)
    return {"wakeups": n, "stalls": stalls, "max_late_ms": worst * 1e3, "raised": raised,
            "nice": nice if raised else 0}


class StallProbe:
    """Runs `probe` in a child process for `duration_s`; `result()` waits for its figures."""

    def __init__(self, duration_s: float, late_ms: float) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "bench.stall_probe", "--duration-s", str(duration_s),
             "--late-ms", str(late_ms)], stdout=subprocess.PIPE, text=True)

    def result(self, timeout_s: float = 30.0) -> dict[str, float | int | bool]:
        out, _ = self._proc.communicate(timeout=timeout_s)
        if self._proc.returncode != 0:
            raise RuntimeError(f"stall probe exited with {self._proc.returncode}")
        return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--late-ms", type=float, default=5.0,
                    help="a wake-up later than this is a stall (half a 100 Hz period)")
    args = ap.parse_args(argv)
    if not (0 < args.duration_s <= 3600 and 0 < args.late_ms <= 1000):
        ap.error("--duration-s must be in (0, 3600] and --late-ms in (0, 1000]")
    print(json.dumps(probe(args.duration_s, args.late_ms)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

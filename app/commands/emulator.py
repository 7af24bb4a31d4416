"""`exoglove emulator`: run the firmware core against the plant model behind a pseudo-terminal.

Prints the port to connect to (and keeps an optional stable symlink to it), then the
emulator's events (armed, watchdog, released, stall, ...) until Ctrl-C. To the app it looks
like a Teensy on /dev/ttyACM0; in another terminal:

  exoglove serve --glove /tmp/exoglove-emulator

(the --link path, or the printed port; `exoglove serve --glove emulator` starts an emulator
of its own instead). The wire protocol it speaks: firmware/PROTOCOL.md.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class EmulatorCmdConfig:
    seed: int
    object_at: float
    telemetry_hz: int | None
    link: Path | None
    duration_s: float | None


def register(subparsers: argparse._SubParsersAction) -> None:
    ps = subparsers.add_parser(
        "emulator", help="run the emulated glove (firmware core + plant) behind a pty",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ps.add_argument("--seed", type=int, default=1, help="plant randomness (hidden calibration)")
    ps.add_argument("--object-at", type=float, default=0.6,
                    help="finger contact at this fraction of each stroke range (default 0.6)")
    ps.add_argument("--telemetry-hz", type=int, default=None,
                    help="initial telemetry rate (default: the firmware's 10 Hz)")
    ps.add_argument("--link", default="/tmp/exoglove-emulator",
                    help="symlink kept pointing at the current pty (default /tmp/exoglove-"
                         "emulator; '' for none)")
    ps.add_argument("--duration-s", type=float, default=None,
                    help="exit after this long (default: run until Ctrl-C)")
    ps.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    link = Path(args.link) if args.link else None
    cfg = EmulatorCmdConfig(seed=args.seed, object_at=args.object_at,
                            telemetry_hz=args.telemetry_hz, link=link,
                            duration_s=args.duration_s)
    return run_emulator(cfg)


def run_emulator(cfg: EmulatorCmdConfig) -> int:
    """Build the emulator if needed, launch it, print its port and then its events."""
    from firmware.emulator_process import EmulatorConfig, EmulatorProcess

    if cfg.duration_s is not None and not (math.isfinite(cfg.duration_s)
                                           and cfg.duration_s > 0):
        raise ValueError(f"--duration-s must be a positive number of seconds, got "
                         f"{cfg.duration_s}")
    if not 0.05 < cfg.object_at <= 1.5:
        raise ValueError(f"--object-at must be in (0.05, 1.5], got {cfg.object_at}")
    # SIGTERM ends the command like Ctrl-C, so the emulator process is stopped too.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    emu = EmulatorProcess(EmulatorConfig(seed=cfg.seed, object_at=cfg.object_at,
                                         telemetry_hz=cfg.telemetry_hz, link=cfg.link))
    port = emu.start()
    print(f"emulated glove on {port}" + (f" (link {cfg.link})" if cfg.link else ""), flush=True)
    shown = 1
    deadline = None if cfg.duration_s is None else time.monotonic() + cfg.duration_s
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.1)
            for ev in emu.events[shown:]:
                ev = {k: v for k, v in ev.items() if k != "host_time_s"}
                print(json.dumps(ev), flush=True)
            shown = len(emu.events)
    finally:
        emu.stop()
    return 0

"""`exoglove emulator`: run the glove's firmware core behind a pseudo-terminal, against a plant.

With --object NAME (a Table 3 object) the plant is the simulated hand holding that object,
at real time: MuJoCo loads the actuators the firmware drives, a grasp run on this glove
lifts or drops the object, and the physics judges it (held or not, slip). Each grasp task
a host runs places its own object. Without --object the plant is the spring-damper finger
of the calibration benches (the finger meets an object at --object-at of its stroke).

Prints the port to connect to (and keeps an optional stable symlink to it), then the
emulator's events (armed, watchdog, released, stall, placed, outcome, timing, ...) until
Ctrl-C. To the app it looks like a Teensy on /dev/ttyACM0; in another terminal:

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

from glove.grasps import GRASP_TYPES

SPRING_OBJECT_AT = 0.6


@dataclass(frozen=True)
class EmulatorCmdConfig:
    seed: int
    object_at: float | None          # spring plant only (None: its default)
    telemetry_hz: int | None         # spring plant only
    link: Path | None
    duration_s: float | None
    object: str | None = None        # a Table 3 object: the physics plant
    grasp: str | None = None         # its grasp type (None: the object's)
    hand: Path | None = None         # physics plant: the patient's hand file (hidden truth)


def register(subparsers: argparse._SubParsersAction) -> None:
    from sim.objects import OBJECT_NAMES

    ps = subparsers.add_parser(
        "emulator", help="run the emulated glove (firmware core + plant) behind a pty",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ps.add_argument("--object", choices=OBJECT_NAMES, default=None,
                    help="a Table 3 object in the simulated hand: the physics plant (default: "
                         "the spring plant of the calibration benches)")
    ps.add_argument("--grasp", choices=GRASP_TYPES, default=None,
                    help="grasp type with --object (default: the object's Table 3 grasp)")
    ps.add_argument("--hand", default=None, metavar="FILE.toml",
                    help="with --object: the simulated hand is this patient (TOML with the "
                         "PatientProfile fields: mcp/pip/dip_stiffness_nm_per_rad, "
                         "joint_damping_nms_per_rad), hidden from the host (default: the "
                         "simulation's default hand)")
    ps.add_argument("--seed", type=int, default=1,
                    help="the glove unit: the actuator model's hidden calibration truth")
    ps.add_argument("--object-at", type=float, default=None,
                    help=f"spring plant: finger contact at this fraction of each stroke range "
                         f"(default {SPRING_OBJECT_AT})")
    ps.add_argument("--telemetry-hz", type=int, default=None,
                    help="spring plant: initial telemetry rate (default: the firmware's 10 Hz)")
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
                            duration_s=args.duration_s, object=args.object, grasp=args.grasp,
                            hand=Path(args.hand) if args.hand else None)
    return run_emulator(cfg)


def emulator_config(cfg: EmulatorCmdConfig):  # noqa: ANN201 - EmulatorConfig, imported late
    """The emulator process' settings; ValueError naming the option that does not fit."""
    from firmware.emulator_process import EmulatorConfig

    if cfg.object is None:
        if cfg.grasp is not None:
            raise ValueError("--grasp needs --object (the physics plant)")
        if cfg.hand is not None:
            raise ValueError("--hand needs --object (the physics plant: the spring plant has "
                             "no hand)")
        object_at = SPRING_OBJECT_AT if cfg.object_at is None else cfg.object_at
        if not 0.05 < object_at <= 1.5:  # also refuses NaN
            raise ValueError(f"--object-at must be in (0.05, 1.5], got {object_at}")
        return EmulatorConfig(seed=cfg.seed, object_at=object_at,
                              telemetry_hz=cfg.telemetry_hz, link=cfg.link)
    from sim.objects import check_grasp, object_spec

    spec = object_spec(cfg.object)
    check_grasp(spec.name, cfg.grasp or spec.grasp)   # names the grasp Table 3 allows
    for flag, value in (("--object-at", cfg.object_at), ("--telemetry-hz", cfg.telemetry_hz)):
        if value is not None:
            raise ValueError(f"{flag} is the spring plant's: leave it out with --object")
    if cfg.hand is not None:
        from sim.hand_profile import load_hand_profile

        load_hand_profile(cfg.hand)   # refused here, naming the field, before the launch
    return EmulatorConfig(seed=cfg.seed, link=cfg.link, object=spec.name, grasp=cfg.grasp,
                          hand=cfg.hand)


def run_emulator(cfg: EmulatorCmdConfig) -> int:
    """Build the emulator if needed, launch it, print its port and then its events."""
    from firmware.emulator_process import EmulatorProcess

    if cfg.duration_s is not None and not (math.isfinite(cfg.duration_s)
                                           and cfg.duration_s > 0):
        raise ValueError(f"--duration-s must be a positive number of seconds, got "
                         f"{cfg.duration_s}")
    if cfg.telemetry_hz is not None and cfg.object is None:
        from glove.protocol import SPEC

        if not 1 <= cfg.telemetry_hz <= SPEC.telemetry_hz_max:
            raise ValueError(f"--telemetry-hz must be in 1..{SPEC.telemetry_hz_max}, got "
                             f"{cfg.telemetry_hz}")
    emu_cfg = emulator_config(cfg)
    # SIGTERM ends the command like Ctrl-C, so the emulator process is stopped too.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    emu = EmulatorProcess(emu_cfg)
    port = emu.start()
    plant = f"{cfg.object} in the simulated hand" if cfg.object else "spring plant"
    if cfg.hand is not None:
        plant += f" (the hand of {cfg.hand})"
    print(f"emulated glove on {port}" + (f" (link {cfg.link})" if cfg.link else "")
          + f", {plant}", flush=True)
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

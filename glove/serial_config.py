"""Where a glove may be plugged in, and how `SerialDevice` talks to it (its link settings)."""

from __future__ import annotations

import glob
import os
from collections.abc import Mapping
from dataclasses import dataclass, field

from serial.tools import list_ports as _list_ports

from glove import protocol as p
from glove.device import DeviceKind
from glove.limits import default_limits

TEENSY_USB_VID = 0x16C0  # PJRC


@dataclass(frozen=True)
class PortInfo:
    """A serial port that may hold a glove."""

    device: str
    description: str
    is_teensy: bool


def list_ports(extra_globs: tuple[str, ...] = ("/dev/ttyACM*", "/tmp/exoglove-*")
               ) -> list[PortInfo]:
    """Candidate ports, Teensy boards (USB VID 0x16C0) first, then ACM devices and emulators."""
    seen: dict[str, PortInfo] = {}
    for info in _list_ports.comports():
        teensy = info.vid == TEENSY_USB_VID
        seen[info.device] = PortInfo(info.device, info.description or "", teensy)
    for pattern in extra_globs:
        for path in sorted(glob.glob(pattern)):
            if path.endswith(".tmp") or not os.path.exists(path):  # half-made or dangling link
                continue
            seen.setdefault(path, PortInfo(path, "emulator or ACM device", False))
    return sorted(seen.values(), key=lambda x: (not x.is_teensy, x.device))


@dataclass(frozen=True)
class SerialConfig:
    port: str
    telemetry_hz: int = field(default_factory=lambda: int(default_limits().telemetry_hz))
    """The device's telemetry rate (the paper's 10 Hz), up to the spec's telemetry_hz_max."""
    kind: DeviceKind = "hardware"
    hello_timeout_s: float = 2.0
    reply_timeout_s: float = 1.0
    write_timeout_s: float = 0.25
    silence_timeout_s: float = 0.5  # no telemetry for this long: link lost
    keepalive_s: float = 0.1        # heartbeat after this long without COMMAND/HEARTBEAT ...
    keepalive_hold_s: float = 0.5   # ... but only this long after the last step(): a hung
    #                                 runner still lets the firmware watchdog release
    # reset(): wait this long for the fingers to open. A homing of the closed thumb rotation
    # may take the firmware its whole stroke at the release speed plus 2 s (4 + 2 s) before
    # it gives up, then its ease (0.5 s) and opening (0.2 s); a closed thumb homed and opened
    # in 5.2 s on the core's rig.
    release_timeout_s: float = 8.0
    # Boot id each device identity reported at its last connection (kept by whoever opens
    # the port again): a different one now means the firmware restarted in between.
    known_boot_ids: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 1 <= self.telemetry_hz <= p.SPEC.telemetry_hz_max:
            raise ValueError(f"telemetry_hz must be 1..{p.SPEC.telemetry_hz_max}, "
                             f"got {self.telemetry_hz}")
        if self.silence_timeout_s <= 2.0 / self.telemetry_hz:
            raise ValueError(f"silence_timeout_s must exceed two telemetry periods "
                             f"({2.0 / self.telemetry_hz:.3f} s), got {self.silence_timeout_s}")

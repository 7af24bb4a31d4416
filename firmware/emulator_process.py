"""Launch and control the emulator executable (`exo_emulator`) from Python.

The emulator prints one JSON line per event on stdout; the first is `ready` with the
pseudo-terminal's path. `EmulatorProcess` reads them on a thread, so tests and the bench can
wait for events (watchdog, released, stall, ...) and pull the virtual cable (unplug/replug).

Fault injection goes out of band, on the emulator's stdin (`--control-stdin`), as a bench
fixture would be wired: the host's serial link is left alone. `reset_firmware`,
`stall_telemetry`, `jam` and `pin_sensor` each wait for the emulator's `injected` event.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware.build import emulator_path
from glove.protocol import SPEC, SimKind
from glove.realtime import raise_priority

N_AXES = 6
FSR_TARGET_FIRST = 6  # SENSOR_PIN targets: 0-5 current sense per actuator, 6-7 the FSRs


@dataclass(frozen=True)
class EmulatorConfig:
    seed: int = 1
    object_at: float = 0.6          # finger contact at this fraction of each stroke range
    telemetry_hz: int | None = None  # None: the firmware default (glove_params, 10 Hz)
    link: Path | None = None        # symlink kept pointing at the current pseudo-terminal
    device_id: str = "EXOGLOVE-EMU-001"
    reveal_truth: bool = False      # tests only: emit the hidden calibration truth (`truth`)

    def __post_init__(self) -> None:
        hz_max = SPEC.telemetry_hz_max
        if self.telemetry_hz is not None and not 1 <= self.telemetry_hz <= hz_max:
            raise ValueError(f"telemetry_hz must be in 1..{hz_max}, got {self.telemetry_hz}")
        if not (math.isfinite(self.object_at) and 0.05 < self.object_at <= 1.5):
            raise ValueError(f"object_at must be in (0.05, 1.5], got {self.object_at}")
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"seed must be in 0..{2**32 - 1}, got {self.seed}")

    def argv(self) -> list[str]:
        args = ["--seed", str(self.seed), "--object-at", str(self.object_at),
                "--device-id", self.device_id, "--control-stdin"]
        if self.telemetry_hz is not None:
            args += ["--telemetry-hz", str(self.telemetry_hz)]
        if self.link is not None:
            args += ["--link", str(self.link)]
        if self.reveal_truth:
            args.append("--reveal-truth")
        return args


@dataclass
class EmulatorProcess:
    config: EmulatorConfig = field(default_factory=EmulatorConfig)
    events: list[dict[str, Any]] = field(default_factory=list)
    _proc: subprocess.Popen[str] | None = None
    _cond: threading.Condition = field(default_factory=threading.Condition)

    def start(self, timeout_s: float = 10.0) -> str:
        """Build if needed, launch, and return the pseudo-terminal path once it is ready."""
        exe = emulator_path()
        self._proc = subprocess.Popen([str(exe), *self.config.argv()], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True, bufsize=1)
        raise_priority(pid=self._proc.pid)  # it stands in for a microcontroller of its own
        threading.Thread(target=self._read_events, daemon=True, name="emulator-events").start()
        return self.wait_for("ready", timeout_s=timeout_s)["port"]

    def _read_events(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for line in self._proc.stdout:
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                continue
            ev["host_time_s"] = time.monotonic()
            with self._cond:
                self.events.append(ev)
                self._cond.notify_all()

    def wait_for(self, name: str, timeout_s: float = 5.0, after: int = 0) -> dict[str, Any]:
        """The first event called `name` at index >= after; raises TimeoutError."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for ev in self.events[after:]:
                    if ev["event"] == name:
                        return ev
                left = deadline - time.monotonic()
                if left <= 0 or (self._proc is not None and self._proc.poll() is not None):
                    raise TimeoutError(f"emulator event {name!r} not seen in {timeout_s} s")
                self._cond.wait(min(left, 0.1))

    @property
    def port(self) -> str:
        readies = [e for e in self.events if e["event"] == "ready"]
        if not readies:
            raise RuntimeError("emulator not started")
        return readies[-1]["port"]

    def truth(self) -> dict[str, Any]:
        """The plant's hidden calibration truth (tests only; needs `reveal_truth=True`)."""
        if not self.config.reveal_truth:
            raise RuntimeError("start the emulator with EmulatorConfig(reveal_truth=True)")
        return self.wait_for("truth", timeout_s=1.0)

    def unplug(self) -> None:
        """Pull the virtual cable: the emulator closes its pseudo-terminal."""
        self._signal(signal.SIGUSR1)

    def replug(self, timeout_s: float = 5.0) -> str:
        """Plug a new pseudo-terminal in; returns its path."""
        n = len(self.events)
        self._signal(signal.SIGUSR2)
        return self.wait_for("ready", timeout_s=timeout_s, after=n)["port"]

    # --- fault injection (out of band, on stdin) -------------------------------------------
    # SimKind members by name: the protocol's enums are built from protocol.json at import.
    def inject(self, kind: int, target: int = 0, value: float = 0.0,
               timeout_s: float = 5.0) -> dict[str, Any]:
        """Apply a SimKind setting out of band; returns the emulator's `injected` event.
        Raises ValueError if the emulator refused it."""
        if self._proc is None or self._proc.poll() is not None or self._proc.stdin is None:
            raise RuntimeError("emulator is not running")
        n = len(self.events)
        self._proc.stdin.write(f"sim {int(kind)} {int(target)} {float(value)!r}\n")
        self._proc.stdin.flush()
        ev = self.wait_for("injected", timeout_s=timeout_s, after=n)
        if not ev["ok"]:
            raise ValueError(f"emulator refused injection kind {kind} target {target} "
                             f"value {value}")
        return ev

    def reset_firmware(self, link_gap_s: float = 0.0) -> dict[str, Any]:
        """Restart the firmware core (new boot id, disarmed, RESET until a HELLO). With
        link_gap_s > 0 the link also drops for that long, as a native-USB board re-enumerates.
        Returns the `reset` event (detail_us holds the new boot id)."""
        n = len(self.events)
        self.inject(SimKind["RESET_FIRMWARE"], 0, link_gap_s)
        return self.wait_for("reset", after=n)

    def stall_telemetry(self, seconds: float) -> None:
        """No TELEMETRY frames for `seconds` (0 ends a stall); the link stays up."""
        self.inject(SimKind["TELEMETRY_STALL_S"], 0, seconds)

    def jam(self, axis: int, jammed: bool = True) -> None:
        """Seize (or free) an actuator's lead screw where it is."""
        if not 0 <= axis < N_AXES:
            raise ValueError(f"axis must be 0..{N_AXES - 1}, got {axis}")
        self.inject(SimKind["JAM"], axis, 1.0 if jammed else 0.0)

    def pin_sensor(self, target: int, pinned: bool = True) -> None:
        """Pin a current sense (0-5) or FSR (6-7: thumb, index) reading at ADC full scale."""
        if not 0 <= target < FSR_TARGET_FIRST + 2:
            raise ValueError(f"target must be 0..{FSR_TARGET_FIRST + 1}, got {target}")
        self.inject(SimKind["SENSOR_PIN"], target, 1.0 if pinned else 0.0)

    def events_named(self, name: str, after: int = 0) -> list[dict[str, Any]]:
        with self._cond:
            return [e for e in self.events[after:] if e["event"] == name]

    def _signal(self, sig: int) -> None:
        if self._proc is None or self._proc.poll() is not None:
            raise RuntimeError("emulator is not running")
        os.kill(self._proc.pid, sig)

    def stop(self) -> None:
        if self._proc is None:
            return
        if self._proc.stdin is not None:
            try:
                self._proc.stdin.close()
            except OSError:
                pass
        if self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._proc = None

    def __enter__(self) -> EmulatorProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

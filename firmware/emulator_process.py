"""Launch and control an emulated glove from Python: the spring-plant emulator (`exo_emulator`,
the calibration benches' plant) or, with `EmulatorConfig.object`, the physics emulator
(`python -m sim.emulator`: the simulated hand and that object as the plant).

Both print one JSON line per event on stdout; the first is `ready` with the
pseudo-terminal's path. `EmulatorProcess` reads them on a thread, so tests and the bench can
wait for events (watchdog, released, stall, ...) and pull the virtual cable (unplug/replug).
The physics emulator's 10 Hz `scene` lines are kept as the latest only (`latest("scene")`),
not in `events`.

Fault injection goes out of band, on the emulator's stdin (`--control-stdin`), as a bench
fixture would be wired: the host's serial link is left alone. `reset_firmware`,
`stall_telemetry`, `jam` and `pin_sensor` each wait for the emulator's `injected` event;
on the physics emulator `place` puts a task's object in the hand, `clear` takes it out (the
relaxed hand alone) and `poison` blows its physics up (a test hook). Nothing here imports the simulation: it runs in its own process.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware.build import emulator_path
from glove.device import GraspTask
from glove.protocol import SPEC, SimKind
from glove.realtime import raise_priority

N_AXES = 6
FSR_TARGET_FIRST = 6  # SENSOR_PIN targets: 0-5 current sense per actuator, 6-7 the FSRs
_LATEST_ONLY = frozenset({"scene"})  # high-rate lines: kept as the latest of their kind only


@dataclass(frozen=True)
class EmulatorConfig:
    """seed: the glove unit (the actuator model's hidden constants). object: a Table 3 object
    name for the physics emulator (None: the spring plant, with object_at, telemetry_hz and
    reveal_truth, which only it has); grasp: its grasp type (None: the object's). hand: a
    hand file (`sim.hand_profile`, PatientProfile fields) for the physics emulator's hand, its
    hidden truth (None: the simulation's default hand). drive: the plant's drive, whether a
    load drives the motor back ("back-drivable") or not ("self-locking", the real gear): the
    physics emulator's `sim.model.SimCfg.drive`, the spring plant's `--drive` (None: each
    one's default, back-drivable)."""

    seed: int = 1
    object_at: float = 0.6          # spring plant: finger contact at this fraction of stroke
    telemetry_hz: int | None = None  # None: the firmware default (glove_params, 10 Hz)
    link: Path | None = None        # symlink kept pointing at the current pseudo-terminal
    device_id: str = "EXOGLOVE-EMU-001"
    reveal_truth: bool = False      # tests only: emit the hidden calibration truth (`truth`)
    object: str | None = None
    grasp: str | None = None
    hand: Path | None = None
    drive: str | None = None

    def __post_init__(self) -> None:
        hz_max = SPEC.telemetry_hz_max
        if self.telemetry_hz is not None and not 1 <= self.telemetry_hz <= hz_max:
            raise ValueError(f"telemetry_hz must be in 1..{hz_max}, got {self.telemetry_hz}")
        if not (math.isfinite(self.object_at) and 0.05 < self.object_at <= 1.5):
            raise ValueError(f"object_at must be in (0.05, 1.5], got {self.object_at}")
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"seed must be in 0..{2**32 - 1}, got {self.seed}")
        if self.object is None and self.grasp is not None:
            raise ValueError("grasp needs an object (the physics emulator)")
        if self.object is None and self.hand is not None:
            raise ValueError("hand needs an object (the physics emulator: the spring plant "
                             "has no hand)")
        if self.object is not None and (self.telemetry_hz is not None or self.reveal_truth):
            raise ValueError("telemetry_hz and reveal_truth are the spring plant's; with an "
                             "object (the physics emulator) leave them unset")

    @property
    def physics(self) -> bool:
        """The physics emulator (an object in the simulated hand), not the spring plant."""
        return self.object is not None

    def command(self) -> list[str]:
        """The emulator's command line (the spring plant's executable is built if needed)."""
        if self.object is not None:
            return [sys.executable, "-m", "sim.emulator", *self.argv()]
        return [str(emulator_path()), *self.argv()]

    def argv(self) -> list[str]:
        if self.object is not None:
            args = ["--object", self.object, "--seed", str(self.seed),
                    "--device-id", self.device_id, "--control-stdin"]
            if self.grasp is not None:
                args += ["--grasp", self.grasp]
            if self.hand is not None:
                args += ["--hand", str(self.hand)]
            if self.drive is not None:
                args += ["--drive", self.drive]
            if self.link is not None:
                args += ["--link", str(self.link)]
            return args
        args = ["--seed", str(self.seed), "--object-at", str(self.object_at),
                "--device-id", self.device_id, "--control-stdin"]
        if self.drive is not None:
            args += ["--drive", self.drive]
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
    _latest: dict[str, dict[str, Any]] = field(default_factory=dict)
    _counts: dict[str, int] = field(default_factory=dict)
    _stdin_lock: threading.Lock = field(default_factory=threading.Lock)
    _reader: threading.Thread | None = None

    def start(self, timeout_s: float | None = None) -> str:
        """Build if needed, launch, and return the pseudo-terminal path once it is ready
        (timeout_s None: 10 s, 60 s for the physics emulator, which loads MuJoCo first)."""
        if timeout_s is None:
            timeout_s = 60.0 if self.config.physics else 10.0
        self._proc = subprocess.Popen(self.config.command(), stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True, bufsize=1)
        raise_priority(pid=self._proc.pid)  # it stands in for a microcontroller of its own
        self._reader = threading.Thread(target=self._read_events, daemon=True,
                                        name="emulator-events")
        self._reader.start()
        return self.wait_for("ready", timeout_s=timeout_s)["port"]

    def _read_events(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for line in self._proc.stdout:
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                continue
            if not isinstance(ev, dict) or "event" not in ev:
                continue
            ev["host_time_s"] = time.monotonic()
            name = str(ev["event"])
            with self._cond:
                if name not in _LATEST_ONLY:
                    self.events.append(ev)
                self._latest[name] = ev
                self._counts[name] = self._counts.get(name, 0) + 1
                self._cond.notify_all()

    def wait_for(self, name: str, timeout_s: float = 5.0, after: int = 0) -> dict[str, Any]:
        """The first event called `name` at index >= after; raises TimeoutError."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for ev in self.events[after:]:
                    if ev["event"] == name:
                        return ev
                self._cond_wait(name, deadline, timeout_s)

    def _cond_wait(self, name: str, deadline: float, timeout_s: float) -> None:
        """Wait a little for the next event (the condition held); raises TimeoutError once
        past the deadline or when the emulator has exited."""
        left = deadline - time.monotonic()
        exited = self._proc is not None and self._proc.poll() is not None
        if left <= 0 or exited:
            why = (f"the emulator exited (code {self._proc.returncode})"
                   if exited and self._proc is not None else f"not seen in {timeout_s} s")
            raise TimeoutError(f"emulator event {name!r}: {why}")
        self._cond.wait(min(left, 0.1))

    def latest(self, name: str) -> dict[str, Any] | None:
        """The last event called `name` (None before one)."""
        with self._cond:
            return self._latest.get(name)

    def count(self, name: str) -> int:
        """How many events called `name` arrived so far."""
        with self._cond:
            return self._counts.get(name, 0)

    def wait_newer(self, name: str, count: int, timeout_s: float = 5.0) -> dict[str, Any]:
        """The latest `name` event once more than `count` of them arrived (see `count`)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._counts.get(name, 0) <= count:
                self._cond_wait(name, deadline, timeout_s)
            return self._latest[name]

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
        n = len(self.events)
        self._write_line(f"sim {int(kind)} {int(target)} {float(value)!r}")
        ev = self.wait_for("injected", timeout_s=timeout_s, after=n)
        if not ev["ok"]:
            raise ValueError(f"emulator refused injection kind {kind} target {target} "
                             f"value {value}")
        return ev

    def _write_line(self, line: str) -> None:
        proc = self._proc
        if proc is None or proc.poll() is not None or proc.stdin is None:
            raise RuntimeError("emulator is not running")
        with self._stdin_lock:
            proc.stdin.write(line + "\n")
            proc.stdin.flush()

    # --- the physics emulator's plant ---------------------------------------------------------
    def place(self, task: GraspTask, timeout_s: float = 5.0) -> dict[str, Any]:
        """Put the task's object in the simulated hand, drawn from task.seed as the simulation
        draws it (a seed of None: a fresh random one); the firmware keeps running. Returns
        the `placed` event; ValueError if the emulator refused the task (an unknown object,
        a grasp that does not fit it)."""
        self._physics_only("place")
        seed = secrets.randbits(63) if task.seed is None else int(task.seed)
        if seed < 0:
            raise ValueError(f"task seed must be >= 0, got {seed}")
        for word in (task.grasp, task.object_name):
            if not word or any(c.isspace() for c in word):
                raise ValueError(f"grasp and object must be single words, got {word!r}")
        n = len(self.events)
        self._write_line(f"task {task.grasp} {task.object_name} {seed}")
        ev = self.wait_for("placed", timeout_s=timeout_s, after=n)
        if not ev["ok"]:
            raise ValueError(f"the emulator refused the task: {ev['error']}")
        return ev

    def clear(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """Take the object out of the simulated hand (the relaxed hand alone, for hand
        identification); the firmware keeps running. Returns the `placed` event."""
        self._physics_only("clear")
        n = len(self.events)
        self._write_line("clear")
        return self.wait_for("placed", timeout_s=timeout_s, after=n)

    def poison(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """Test hook: the physics blows up (NaN) at its next step. Returns `poisoned`; the
        emulator then reports `plant_fault` and the firmware releases."""
        self._physics_only("poison")
        n = len(self.events)
        self._write_line("nan")
        return self.wait_for("poisoned", timeout_s=timeout_s, after=n)

    def timing(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """The physics emulator's loop record now: control ticks, overruns (ticks served a
        full tick or more late), the largest lateness, time given up after a stall."""
        self._physics_only("timing")
        n = len(self.events)
        self._write_line("timing")
        return self.wait_for("timing", timeout_s=timeout_s, after=n)

    def _physics_only(self, what: str) -> None:
        if not self.config.physics:
            raise RuntimeError(f"{what} needs the physics emulator (EmulatorConfig.object)")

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
        if self._reader is not None:
            self._reader.join(timeout=2.0)   # the last lines (its final `timing`) are in
        self._proc = None

    def __enter__(self) -> EmulatorProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

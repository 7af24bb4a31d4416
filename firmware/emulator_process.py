"""Launch and control the emulator executable (`exo_emulator`) from Python.

The emulator prints one JSON line per event on stdout; the first is `ready` with the
pseudo-terminal's path. `EmulatorProcess` reads them on a thread, so tests and the bench can
wait for events (watchdog, released, stall, ...) and pull the virtual cable (unplug/replug).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware.build import emulator_path


@dataclass(frozen=True)
class EmulatorConfig:
    seed: int = 1
    object_at: float = 0.6          # finger contact at this fraction of each stroke range
    telemetry_hz: int | None = None  # None: the firmware default (glove_params, 10 Hz)
    link: Path | None = None        # symlink kept pointing at the current pseudo-terminal
    device_id: str = "EXOGLOVE-EMU-001"
    reveal_truth: bool = False      # tests only: emit the hidden calibration truth (`truth`)

    def argv(self) -> list[str]:
        args = ["--seed", str(self.seed), "--object-at", str(self.object_at),
                "--device-id", self.device_id]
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
        self._proc = subprocess.Popen([str(exe), *self.config.argv()], stdout=subprocess.PIPE,
                                      text=True, bufsize=1)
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

    def _signal(self, sig: int) -> None:
        if self._proc is None or self._proc.poll() is not None:
            raise RuntimeError("emulator is not running")
        os.kill(self._proc.pid, sig)

    def stop(self) -> None:
        if self._proc is None:
            return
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

"""`exoglove emulator`: builds and launches the emulated glove; a SerialDevice on its link path
sees a glove like any other."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from glove.device import Fault
from glove.serial_device import SerialConfig, SerialDevice


def test_emulator_command_serves_a_glove_on_its_link():
    link = Path(f"/tmp/exoglove-cli-{os.getpid()}")
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "emulator", "--link", str(link),
                             "--duration-s", "20"], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.startswith("emulated glove on /dev/pts/"), first
        deadline = time.monotonic() + 5
        while not link.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        with SerialDevice(SerialConfig(str(link), kind="emulator")) as dev:
            assert dev.info.identity.startswith("EXOGLOVE-EMU")
            assert dev.observation().faults & Fault.NOT_ARMED
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert not link.exists()


def test_the_serve_command_the_help_suggests_parses():
    """`exoglove emulator --help` names a `serve` command line: the real parser takes it."""
    import re
    import shlex

    from app.cli import build_parser
    from app.commands import emulator

    doc = emulator.__doc__ or ""
    lines = [m.group(1) for m in re.finditer(r"^\s*exoglove (serve [^\n`]*)$", doc, re.M)]
    assert lines, doc
    for line in lines:
        args = build_parser().parse_args(shlex.split(line))  # exits 2 on an unknown option
        assert args.command == "serve" and args.glove == "/tmp/exoglove-emulator"


def test_either_emulator_takes_a_drive_and_refuses_one_it_does_not_know():
    from firmware.emulator_process import EmulatorConfig, EmulatorProcess
    from sim.emulator import EmulatorCfg

    cfg = EmulatorConfig(object="glue_jar", drive="self-locking")
    assert cfg.argv()[-2:] == ["--drive", "self-locking"]
    assert "--drive" not in EmulatorConfig(object="glue_jar").argv()
    spring = EmulatorConfig(drive="self-locking").argv()
    assert spring[spring.index("--drive") + 1] == "self-locking"
    assert "--drive" not in EmulatorConfig().argv()
    with pytest.raises(ValueError, match="drive must be one of"):
        EmulatorCfg(drive="worm")
    with EmulatorProcess(EmulatorConfig(drive="self-locking")) as emu:
        assert emu.port
    bad = subprocess.run([*EmulatorConfig().command(), "--drive", "worm"],
                         capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2
    assert "--drive must be back-drivable or self-locking, got worm" in bad.stderr

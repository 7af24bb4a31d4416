"""Benchmark: the hand identification on the glove's two drives (README, the known gap in how
the hand is modelled).

Run: `python -m bench.bench_hand_identification [--hands flaccid,stiff] [--drives ...]`.

Each identification is the product's procedure (`glove.calibration_hand.HandProcedure`,
its default plan, the uncalibrated glove's force-scale uncertainty as `exoglove calibrate`
has it) against a physics emulator with a known hand (`sim.emulator --hand`), as
`tests/test_hand_identification.py` runs it: the hands are that test's flaccid, moderate
and stiff hands and its MCP-heavy one. The emulator's drive is back-drivable (the model the
product's figures use) or self-locking (the real 1000:1 gear and lead screw, `SimCfg.drive`).
The table shows each joint group's stiffness against the truth (the tests allow ±15 % on MCP,
PIP and DIP, the MCP-heavy hand's DIP only within its interval), the model the fit chose,
the damping (truth 0.002 N·m·s/rad) and the warnings a therapist would read.

The sweeps run at real time: one identification takes one to three minutes, two at a time.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.calibration_hand import NOMINAL_TABLE_SCALE_SD, CallbackHandRig, HandProcedure
from glove.calibration_hand_fit import HandIdentification
from glove.calibration_steps import InputKind
from glove.serial_device import SerialConfig, SerialDevice
from sim.hand_profile import REFERENCE_HANDS, write_hand_profile
from sim.model import DRIVE_MODELS


@dataclass(frozen=True)
class Row:
    hand: str
    drive: str
    ident: HandIdentification      # failed: its reason is the row
    wall_s: float


def identify(hand: str, drive: str, tmp: Path) -> Row:
    """One identification on a fresh emulator."""
    t0 = time.monotonic()
    path = write_hand_profile(tmp / f"{hand}-{drive}.toml", REFERENCE_HANDS[hand])
    cfg = EmulatorConfig(object="glue_jar", hand=path, drive=drive)
    with EmulatorProcess(cfg) as emu, \
            SerialDevice(SerialConfig(emu.port, kind="emulator")) as dev:
        proc = HandProcedure(dev, CallbackHandRig(emu.clear),
                             force_scale_rel_sd=NOMINAL_TABLE_SCALE_SD)
        while not proc.state.finished:
            proc.advance(True if proc.state.expects.kind is InputKind.CONFIRM else None)
        res = proc.result()
    return Row(hand, drive, res, time.monotonic() - t0)


def table(rows: list[Row]) -> str:
    head = ("| hand | drive | model | MCP vs truth [95 %] | PIP | DIP | damping (N·m·s/rad) "
            "| warnings | wall |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        if r.ident.status != "identified":
            lines.append(f"| {r.hand} | {r.drive} | {r.ident.status}: {r.ident.reason} "
                         f"| — | — | — | — | — | {r.wall_s:.0f} s |")
            continue
        truth, est = REFERENCE_HANDS[r.hand], r.ident.hand
        errs = [est[j].value / getattr(truth, f"{j}_stiffness_nm_per_rad") - 1
                for j in ("mcp", "pip", "dip")]
        lo, hi = est["mcp"].lo, est["mcp"].hi
        k = truth.mcp_stiffness_nm_per_rad
        d = est["damping"]
        lines.append(f"| {r.hand} | {r.drive} | {r.ident.model} | {errs[0]:+.1%} "
                     f"[{lo / k - 1:+.0%}, {hi / k - 1:+.0%}] | {errs[1]:+.1%} | {errs[2]:+.1%} "
                     f"| {d.value:+.4f} [{d.lo:+.4f}, {d.hi:+.4f}] | {len(r.ident.warnings)} "
                     f"| {r.wall_s:.0f} s |")
    return "\n".join(lines)


def _names(text: str, allowed: tuple[str, ...], what: str) -> tuple[str, ...]:
    names = tuple(n for n in text.split(",") if n)
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise SystemExit(f"--{what}: expected a comma-separated list of "
                         f"{', '.join(allowed)}, got {text!r}")
    return names


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hands", default=",".join(REFERENCE_HANDS))
    p.add_argument("--drives", default=",".join(DRIVE_MODELS))
    a = p.parse_args()
    hands = _names(a.hands, tuple(REFERENCE_HANDS), "hands")
    drives = _names(a.drives, DRIVE_MODELS, "drives")
    load0, t0 = os.getloadavg(), time.monotonic()
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(max_workers=2) as pool:
        futures = [pool.submit(identify, h, d, Path(tmp)) for h in hands for d in drives]
        rows = [f.result() for f in futures]
    print(f"hand identification on each drive (the default plan); load avg "
          f"{load0[0]:.2f} on {os.cpu_count()} CPUs")
    print(table(rows))
    print(f"truth: each hand's MCP (tests/test_hand_identification.py), damping 0.002; "
          f"wall {time.monotonic() - t0:.0f} s, load avg at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

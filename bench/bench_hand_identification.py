"""Benchmark: the hand identification on the glove's two drives (README, the known gap in how
the hand is modelled).

Run: `python -m bench.bench_hand_identification [--hands flaccid,stiff] [--drives ...]
[--finger-rest-deg MCP,IP [--fit-about-straight]]`.

Each identification is the product's procedure (`glove.calibration_hand.HandProcedure`,
its default plan, the uncalibrated glove's force-scale uncertainty as `exoglove calibrate`
has it) against a physics emulator with a known hand (`sim.emulator --hand`), as
`tests/test_hand_identification.py` runs it: the hands are that test's flaccid, moderate
and stiff hands and its MCP-heavy one. The emulator's drive is back-drivable (the model the
product's figures use) or self-locking (the real 1000:1 gear and lead screw, `SimCfg.drive`).
The table shows each joint group's stiffness against the truth (the tests allow ±15 % on MCP,
PIP and DIP, the MCP-heavy hand's DIP only within its interval), the model the fit chose,
the damping (truth 0.002 N·m·s/rad) and the warnings a therapist would read.

`--finger-rest-deg` rests each hand's fingers there (the truth's `finger_mcp_rest_rad`,
`finger_ip_rest_rad`; default 0,0) and answers the procedure's rest steps with it, as a
goniometer would; `--fit-about-straight` answers 0 instead (a rest nobody measured).

The sweeps run at real time: one identification takes one to three minutes, two at a time.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from app.commands.calibrate import parse_rest_deg
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.calibration_hand import NOMINAL_TABLE_SCALE_SD, CallbackHandRig, HandProcedure
from glove.calibration_hand_fit import HandIdentification
from glove.calibration_steps import unattended_answer
from glove.serial_device import SerialConfig, SerialDevice
from sim.hand_profile import REFERENCE_HANDS, write_hand_profile
from sim.model import DRIVE_MODELS, PatientProfile


@dataclass(frozen=True)
class Row:
    hand: str
    drive: str
    ident: HandIdentification      # failed: its reason is the row
    wall_s: float


def rested(hand: str, rest_rad: tuple[float, float]) -> PatientProfile:
    """A reference hand with its fingers' springs at rest at rest_rad (MCP; PIP and DIP)."""
    return replace(REFERENCE_HANDS[hand], finger_mcp_rest_rad=rest_rad[0],
                   finger_ip_rest_rad=rest_rad[1])


def identify(hand: str, drive: str, tmp: Path, rest_rad: tuple[float, float] = (0.0, 0.0),
             answered_rad: tuple[float, float] = (0.0, 0.0)) -> Row:
    """One identification on a fresh emulator whose hand rests at rest_rad, the rest steps
    answered with answered_rad."""
    t0 = time.monotonic()
    path = write_hand_profile(tmp / f"{hand}-{drive}.toml", rested(hand, rest_rad))
    cfg = EmulatorConfig(object="glue_jar", hand=path, drive=drive)
    with EmulatorProcess(cfg) as emu, \
            SerialDevice(SerialConfig(emu.port, kind="emulator")) as dev:
        proc = HandProcedure(dev, CallbackHandRig(emu.clear),
                             force_scale_rel_sd=NOMINAL_TABLE_SCALE_SD,
                             finger_rest_rad=answered_rad)
        while not proc.state.finished:
            proc.advance(unattended_answer(proc.state.expects))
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
    p.add_argument("--finger-rest-deg", default="0,0", metavar="MCP,IP")
    p.add_argument("--fit-about-straight", action="store_true")
    a = p.parse_args()
    hands = _names(a.hands, tuple(REFERENCE_HANDS), "hands")
    drives = _names(a.drives, DRIVE_MODELS, "drives")
    try:
        rest_deg = parse_rest_deg(a.finger_rest_deg)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    rest = (math.radians(rest_deg[0]), math.radians(rest_deg[1]))
    answered = (0.0, 0.0) if a.fit_about_straight else rest
    load0, t0 = os.getloadavg(), time.monotonic()
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(max_workers=2) as pool:
        futures = [pool.submit(identify, h, d, Path(tmp), rest, answered)
                   for h in hands for d in drives]
        rows = [f.result() for f in futures]
    print(f"hand identification on each drive (the default plan), the fingers resting at "
          f"MCP {rest_deg[0]:g}°, PIP/DIP {rest_deg[1]:g}°, answered "
          f"{'0°' if a.fit_about_straight else 'as they rest'}; load avg "
          f"{load0[0]:.2f} on {os.cpu_count()} CPUs")
    print(table(rows))
    print(f"truth: each hand's MCP (tests/test_hand_identification.py), damping 0.002; "
          f"wall {time.monotonic() - t0:.0f} s, load avg at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

"""A patient's hand as a file: `sim.model.PatientProfile` (passive joint stiffness and damping,
and where the fingers' springs rest) read from and written to TOML.

    # truth.toml: a stiff hand (Modified Ashworth 2-3)
    mcp_stiffness_nm_per_rad = 0.5
    pip_stiffness_nm_per_rad = 0.333
    dip_stiffness_nm_per_rad = 0.167
    joint_damping_nms_per_rad = 0.002
    finger_mcp_rest_rad = 0.89   # the fingers' MCP rest flexed 51°, where their springs pull
    finger_ip_rest_rad = 0.52    # PIP and DIP at 30°

The fields are PatientProfile's, by name; every one must be there (a hand file says what
hand it is, it does not lean on defaults that may change; a file without the two rest angles
was written before they were fields, and rests at 0 rad), finite and >= 0 (a rest angle at
most 90°). A missing, unknown, non-numeric, negative or non-finite field is refused with a
`HandProfileError` naming the field, the file and the value expected. The physics emulator takes one as its
true hand (`exoglove emulator --hand FILE.toml`), and hand identification reports its
estimate in the same fields.

A grasp task carries the hand to simulate in its options (`hand_options`, the same fields):
the app's preview of a patient with an identified hand asks for it that way, so the hand
travels with the request to the runner's thread, which owns the simulated glove.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from sim.model import PatientProfile

FIELDS: tuple[str, ...] = tuple(f.name for f in fields(PatientProfile))
UNITS: dict[str, str] = {
    "mcp_stiffness_nm_per_rad": "N·m/rad",
    "pip_stiffness_nm_per_rad": "N·m/rad",
    "dip_stiffness_nm_per_rad": "N·m/rad",
    "joint_damping_nms_per_rad": "N·m·s/rad",
    "finger_mcp_rest_rad": "rad",
    "finger_ip_rest_rad": "rad",
}


REFERENCE_HANDS: dict[str, PatientProfile] = {
    # MCP 0.03 N·m/rad: flaccid or healthy (the simulation's default hand).
    "flaccid": PatientProfile(0.03, 0.02, 0.01, 0.002),
    "moderate": PatientProfile(0.1, 0.2 / 3, 0.1 / 3, 0.002),
    # MCP 0.5 N·m/rad: Modified Ashworth 2-3 (0.52-0.64, Front. Bioeng. Biotechnol. 2020).
    "stiff": PatientProfile(0.5, 1.0 / 3, 0.5 / 3, 0.002),
    # PIP and DIP a fifth and a tenth of MCP: out of the reference proportion.
    "mcp-heavy": PatientProfile(0.15, 0.03, 0.015, 0.002),
}
"""Known hands the hand identification is measured on (its tests and
`bench.bench_hand_identification`), 17x apart in MCP stiffness."""


REST_WRITTEN_WITHOUT: dict[str, float] = {"finger_mcp_rest_rad": 0.0, "finger_ip_rest_rad": 0.0}
"""The rest angles of a hand file written before they were fields: its springs rested at full
extension (what the model was then, whatever PatientProfile's defaults become)."""


class HandProfileError(ValueError):
    """A hand file that is not a valid PatientProfile (the message names the field)."""


def parse_hand_profile(raw: dict[str, Any], source: str = "hand profile") -> PatientProfile:
    """The PatientProfile a parsed TOML table describes; HandProfileError naming the field
    that is missing, unknown, not a number, negative or non-finite."""
    unknown = sorted(set(raw) - set(FIELDS))
    if unknown:
        raise HandProfileError(f"{source}: unknown field {unknown[0]!r}; the fields are "
                               f"{', '.join(FIELDS)}")
    values: dict[str, float] = {}
    if not set(REST_WRITTEN_WITHOUT) & set(raw):   # written before the rest angles
        raw = {**raw, **REST_WRITTEN_WITHOUT}
    for name in FIELDS:
        if name not in raw:
            raise HandProfileError(f"{source}: missing field {name!r} (a number >= 0 in "
                                   f"{UNITS[name]})")
        v = raw[name]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise HandProfileError(f"{source}: {name} must be a number >= 0 in {UNITS[name]}, "
                                   f"got {v!r}")
        x = float(v)
        if not math.isfinite(x) or x < 0:
            raise HandProfileError(f"{source}: {name} must be finite and >= 0 "
                                   f"({UNITS[name]}), got {v!r}")
        values[name] = x
    profile = PatientProfile(**values)
    try:
        profile.validate()
    except ValueError as exc:  # a rest angle flexed beyond 90°
        raise HandProfileError(f"{source}: {exc}") from exc
    return profile


def load_hand_profile(path: str | Path) -> PatientProfile:
    """Read a hand file (TOML); HandProfileError naming the file and the field at fault."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise HandProfileError(f"{p}: cannot read the hand file ({exc.strerror})") from exc
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise HandProfileError(f"{p}: not valid TOML ({exc})") from exc
    return parse_hand_profile(raw, str(p))


def hand_profile_toml(profile: PatientProfile, comment: str = "") -> str:
    """The TOML text of a profile (loads back to an equal one)."""
    profile.validate()
    lines = [f"# {line}" for line in comment.splitlines()]
    lines += [f"{name} = {getattr(profile, name)!r}  # {UNITS[name]}" for name in FIELDS]
    return "\n".join(lines) + "\n"


def write_hand_profile(path: str | Path, profile: PatientProfile, comment: str = "") -> Path:
    p = Path(path)
    p.write_text(hand_profile_toml(profile, comment), encoding="utf-8")
    return p


def hand_options(profile: PatientProfile) -> dict[str, float]:
    """A profile as grasp-task options (`glove.device.GraspTask.options`)."""
    profile.validate()
    return {name: float(getattr(profile, name)) for name in FIELDS}


def hand_from_options(options: dict[str, float], source: str = "task options"
                      ) -> PatientProfile | None:
    """The hand a task's options ask for; None where they name none (the device's own hand).
    HandProfileError naming the field where they name some fields but not all, or a value
    that is negative, non-finite or not a number."""
    given = {k: v for k, v in options.items() if k in FIELDS}
    return parse_hand_profile(given, source) if given else None

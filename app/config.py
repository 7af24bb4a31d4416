"""The app's settings: one frozen dataclass, the single home of every default.

`exoglove serve` builds its options from the fields that carry a `cli(...)` marker
(app/commands/serve.py), so a default is written here and nowhere else. This module is light
(no viser, MuJoCo or torch) so the command line can read it without starting anything.
"""

from __future__ import annotations

import getpass
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from glove.limits import TRIAL_S
from sessions.store import DEFAULT_DB_PATH


def normalize_origin(origin: str) -> str:
    """`scheme://host[:port]`, lower case; ValueError naming the field if it is not one."""
    parts = urlsplit(origin.strip())
    if parts.scheme not in ("http", "https") or not parts.netloc \
            or parts.path not in ("", "/") or parts.query or parts.fragment \
            or "@" in parts.netloc:
        raise ValueError(f"allowed_origins (--allow-origin) must look like "
                         f"https://host[:port] with no path, got {origin!r}")
    return f"{parts.scheme}://{parts.netloc.lower()}"

CLI_FLAG = "cli_flag"
CLI_HELP = "cli_help"


def cli(flag: str, help: str) -> dict[str, Any]:
    """Field metadata: expose this field as `exoglove serve FLAG` with `help`."""
    return {CLI_FLAG: flag, CLI_HELP: help}


def login_name() -> str:
    """Who runs this process, for records made outside the app (CLI calibration, export):
    the login name, else its user id's account, else the user id; never a made-up name (a
    service or cron job has no USER, and "therapist" was recorded as who exported)."""
    try:
        return getpass.getuser()
    except (KeyError, OSError):  # no login name and no account for the user id
        return f"uid {os.getuid()}"


@dataclass(frozen=True)
class AppConfig:
    host: str = field(default="127.0.0.1", metadata=cli(
        "--host", "address to listen on (127.0.0.1: this machine only)"))
    port: int = field(default=8080, metadata=cli("--port", "port (moves up if taken)"))
    params_path: str | None = field(default=None, metadata=cli(
        "--params", "glove parameter file (TOML)"))
    db_path: str = field(default=str(DEFAULT_DB_PATH.expanduser()), metadata=cli(
        "--db", "session database file (SQLite; $EXOGLOVE_DB if set)"))
    glove: str | None = field(default=None, metadata=cli(
        "--glove", "connect a glove at start: 'emulator' or a serial port such as "
                   "/dev/ttyACM0 (it never moves until a grasp is started)"))
    access_code: str | None = field(default=None, repr=False)   # serve: --access-code-file
    allowed_origins: tuple[str, ...] = field(default=(), metadata=cli(
        "--allow-origin", "another origin browsers may open the app from, e.g. a reverse "
                          "proxy's https://glove.clinic.example (repeatable; the app's own "
                          "http://127.0.0.1:PORT is always allowed)"))
    operator: str = field(default_factory=login_name, metadata=cli(
        "--operator", "who is named on what the station does while nobody signed in is in "
                      "control (the glove it connects at start, --demo); a signed-in "
                      "operator is named by their account (the login name by default)"))
    demo: bool = False          # serve --demo: simulation only, a throw-away database, no sign-in
    idle_sign_out_s: float = field(default=15 * 60.0, metadata=cli(
        "--idle-sign-out-seconds", "a browser nobody has used this long is signed out "
                                   "(never while its grasp or calibration moves the glove)"))
    trial_duration_s: float = field(default=TRIAL_S, metadata=cli(
        "--trial-seconds", "length of one grasp (the environment's episode, 4 s)"))
    glove_trial_duration_s: float | None = None   # on the glove; None: trial_duration_s
    export_dir: str = str(Path("~/exoglove-exports").expanduser())
    policy_path: str | None = field(default=None, metadata=cli(
        "--policy", "policy checkpoint (default: the shipped one; 'scripted' for the "
                    "scripted controller)"))
    realtime: bool = True                 # pace the runners to wall time (tests: False)
    emulator_hand: str | None = field(default=None, metadata=cli(
        "--emulator-hand", "the emulated glove's hand, its hidden truth: a hand file (TOML, "
                           "the fields of sim.hand_profile); the default hand if not given"))

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        if not 1 <= self.port <= 65535:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if not self.host:
            raise ValueError("host must not be empty")
        if not 0.5 <= self.trial_duration_s <= 60.0:
            raise ValueError(f"trial_duration_s must be in [0.5, 60], got {self.trial_duration_s}")
        g = self.glove_trial_duration_s
        if g is not None and not (math.isfinite(g) and 0.5 <= g <= 60.0):
            raise ValueError(f"glove_trial_duration_s must be in [0.5, 60] or None, got {g}")
        for origin in self.allowed_origins:
            normalize_origin(origin)
        if not self.operator.strip() or len(self.operator) > 64:
            raise ValueError("operator must be 1-64 characters")
        if not (math.isfinite(self.idle_sign_out_s) and 1.0 <= self.idle_sign_out_s <= 86400.0):
            raise ValueError(f"idle_sign_out_s must be in [1, 86400] seconds, got "
                             f"{self.idle_sign_out_s}")
        if self.demo and self.glove:
            raise ValueError("demo runs the simulation only: leave out glove (--glove)")
        if self.emulator_hand is not None:
            from sim.hand_profile import load_hand_profile

            load_hand_profile(self.emulator_hand)    # names the file and the field at fault

"""The app's state as immutable snapshots: the loop thread replaces it, views render it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Literal

from policy.runner import TrialResult

Source = Literal["sim", "glove"]


@dataclass(frozen=True)
class GloveStatus:
    """The physical glove path (emulator or hardware); the simulation is always there."""

    kind: Literal["none", "emulator", "hardware"] = "none"
    port: str | None = None
    connected: bool = False
    identity: str = ""
    firmware: str = ""
    detail: str = "not connected"


@dataclass(frozen=True)
class CalibrationStatus:
    """The connected glove's stored calibrations, as every panel shows them: built from the
    store each time one is saved or a glove connects (app/stored_calibrations.py), so the
    top bar and the Glove tab say the same thing at once (`calibration_words`)."""

    label: str = "none"             # what is calibrated, plain words: "actuator force v1"
    created_at: float | None = None  # epoch seconds of the oldest one a grasp uses
    valid: bool = False             # everything a grasp on the glove needs is calibrated
    missing: tuple[str, ...] = ()   # what a grasp on the glove still needs, plain words
    table_md: str = ""              # the Glove tab's table of the active calibrations


@dataclass(frozen=True)
class TrialStatus:
    phase: Literal["idle", "running", "stopping"] = "idle"
    source: Source | None = None
    grasp: str = ""
    object_name: str = ""
    trial_id: int | None = None
    started_at: float = 0.0
    hand: str = ""          # a preview: which hand it runs on, plain words (app/words.py)


@dataclass(frozen=True)
class ProtocolStatus:
    """The exercise protocol on the glove, as every browser shows it."""

    phase: Literal["idle", "grasping", "resting", "ended"] = "idle"
    run_id: int | None = None
    grasp: str = ""
    object_name: str = ""
    set_number: int = 0          # the set and repetition under way, or next after a rest
    repetition: int = 0
    sets: int = 0
    repetitions: int = 0
    done: int = 0                # repetitions that ran their course
    resume_at: float = 0.0       # time.monotonic() s: when a rest ends
    rest_left_s: int = 0         # whole seconds of the rest left, as the browsers show it
    words: str = ""              # how it ended, plain words (phase "ended")

    @property
    def active(self) -> bool:
        return self.phase in ("grasping", "resting")


@dataclass(frozen=True)
class Alarm:
    id: int
    message: str
    since: float = field(default_factory=time.time)
    event_id: int | None = None


@dataclass(frozen=True)
class AppState:
    patient: str | None = None
    session_id: int | None = None
    session_on: tuple[Source, str] | None = None  # (source, device identity) of the open one
    glove: GloveStatus = field(default_factory=GloveStatus)
    calibration: CalibrationStatus = field(default_factory=CalibrationStatus)
    controller: int | None = None           # client id holding control
    controller_name: str | None = None      # who signed in there (None: --demo, or nobody)
    trial: TrialStatus = field(default_factory=TrialStatus)
    protocol: ProtocolStatus = field(default_factory=ProtocolStatus)
    result: TrialResult | None = None
    result_source: Source | None = None
    result_hand: str = ""                   # the result's preview: which hand it ran on
    alarms: tuple[Alarm, ...] = ()
    policy: str = ""
    message: str = ""                       # last refusal or notice, in plain words

    @property
    def grasping(self) -> bool:
        """A grasp runs, or an exercise protocol is under way (a rest included): nothing
        that changes the patient, the glove or its calibration may start."""
        return self.trial.phase != "idle" or self.protocol.active

    def with_(self, **changes: object) -> AppState:
        return replace(self, **changes)  # type: ignore[arg-type]


def age_words(created_at: float | None, now: float | None = None) -> str:
    if created_at is None:
        return "never"
    s = max(0.0, (now or time.time()) - created_at)
    if s < 90:
        return f"{int(s)} s old"
    if s < 5400:
        return f"{int(s // 60)} min old"
    if s < 172800:
        return f"{s / 3600:.1f} h old"
    return f"{int(s // 86400)} days old"


def calibration_words(cal: CalibrationStatus, glove: GloveStatus,
                      now: float | None = None) -> str:
    """The top bar's calibration line: true for the glove connected now."""
    if glove.kind == "none":
        return "no glove connected"
    if cal.valid:
        return f"ready for grasps ({cal.label}, {age_words(cal.created_at, now)})"
    if cal.label != "none":
        return (f"{cal.label} saved; still needed before a grasp on the glove: "
                f"{', '.join(cal.missing)}")
    return "none yet: calibrate the glove in the Glove tab"


NO_GLOVE_CALIBRATION_WORDS = "Connect the glove to see its calibration."
DEMO_CALIBRATION_WORDS = "The demo has no glove, so it has no calibration to show."


def calibration_panel_words(cal: CalibrationStatus, glove: GloveStatus, demo: bool = False
                            ) -> str:
    """The Glove tab's calibration summary and table, from the same status (`demo`: the
    simulation-only app, where no glove can be connected)."""
    if glove.kind == "none":
        return DEMO_CALIBRATION_WORDS if demo else NO_GLOVE_CALIBRATION_WORDS
    if cal.valid:
        head = "**This glove is calibrated and ready for grasps.**"
    elif cal.label != "none":
        head = (f"**Not ready for grasps yet.** Still needed: {', '.join(cal.missing)}.")
    else:
        head = "This glove has no calibration yet: run the procedures below."
    return head + ("\n\n" + cal.table_md if cal.table_md else "")

"""Requests the UI puts on the app's queue. Callbacks build one of these and return."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Request:
    client_id: int


@dataclass(frozen=True)
class ClientJoined(Request):
    handle: object = field(default=None, compare=False, repr=False)   # viser ClientHandle


@dataclass(frozen=True)
class ClientLeft(Request):
    pass


@dataclass(frozen=True)
class Unlock(Request):
    """The prompt's answer: the access code (where the station needs one) and the sign-in
    (where accounts are required: everywhere but --demo)."""

    code: str = field(default="", repr=False)     # never printed or logged
    name: str = ""
    secret: str = field(default="", repr=False)   # never printed or logged


@dataclass(frozen=True)
class SignOut(Request):
    pass


@dataclass(frozen=True)
class ForgedInput(Request):
    """A browser sent input the page could not have sent (app/panels/base.py)."""

    what: str = ""


@dataclass(frozen=True)
class TakeControl(Request):
    pass


@dataclass(frozen=True)
class Stop(Request):
    """Any browser may stop, with or without control or the access code: the Stop bar's
    press (app/stop_bar.py) has already stopped everything; this request logs it."""

    address: str = ""     # the browser's IP address, as the server saw it
    how: str = ""         # "button" or "key" (the Esc key)


@dataclass(frozen=True)
class SelectPatient(Request):
    code: str = ""


@dataclass(frozen=True)
class CreatePatient(Request):
    code: str = ""
    hand_side: str = "right"
    notes: str = ""
    force_limits: tuple[float, ...] = ()


@dataclass(frozen=True)
class UpdatePatientLimits(Request):
    force_limits: tuple[float, ...] = ()
    notes: str | None = None


@dataclass(frozen=True)
class ArchivePatient(Request):
    """Archive the current patient (`archived` True) or restore them (False)."""

    archived: bool = True


@dataclass(frozen=True)
class ListPatients(Request):
    """A browser asks for its patient list again (its "Show archived" box changed)."""


@dataclass(frozen=True)
class ChooseGrasp(Request):
    grasp: str = ""


@dataclass(frozen=True)
class StartsMotion(Request):
    """A request that starts a grasp (a preview or the glove). A Stop pressed after it was
    made, while it waited in the app's queue, cancels it: Stop skips the queue, so without
    this the start would run after the Stop (`Runners.stopped_since`)."""

    made_at: float = field(default_factory=time.monotonic, compare=False, repr=False)
    """`time.monotonic()` when the browser's callback made it."""


@dataclass(frozen=True)
class Preview(StartsMotion):
    grasp: str = ""
    object_name: str = ""


@dataclass(frozen=True)
class RunOnGlove(StartsMotion):
    grasp: str = ""
    object_name: str = ""
    confirmed: bool = False


@dataclass(frozen=True)
class StartProtocol(StartsMotion):
    """Run an exercise protocol on the glove (`sessions.store_protocols.ExerciseProtocol`)."""

    grasp: str = ""
    object_name: str = ""
    repetitions: int = 0
    sets: int = 0
    hold_s: float = 0.0
    rest_s: float = 0.0
    rest_between_sets_s: float = 0.0
    confirmed: bool = False


@dataclass(frozen=True)
class ConnectGlove(Request):
    port: str = ""            # a serial port path, or "emulator" to start one


@dataclass(frozen=True)
class DisconnectGlove(Request):
    pass


@dataclass(frozen=True)
class AcknowledgeAlarm(Request):
    alarm_id: int = 0


@dataclass(frozen=True)
class ShowTrial(Request):
    trial_id: int = 0


@dataclass(frozen=True)
class ReplayAt(Request):
    trial_id: int = 0
    t_s: float = 0.0


@dataclass(frozen=True)
class ShowSessionEvents(Request):
    """List a session's events and alarms in the Review tab."""

    session_id: int = 0


@dataclass(frozen=True)
class ShowLive(Request):
    """Give this browser's 3D view back to the live glove (after a replay or the Model
    tab's sliders)."""


@dataclass(frozen=True)
class ExportPatient(Request):
    pass


@dataclass(frozen=True)
class ProgressReport(Request):
    """Send this browser the current patient's progress report (an HTML page)."""


@dataclass(frozen=True)
class PoseFromSliders(Request):
    strokes_mm: tuple[float, ...] = ()
    cmc_rad: float = 0.0


@dataclass(frozen=True)
class CalibrationAction(Request):
    action: str = ""          # start, next, cancel, save
    procedure: str = ""       # current-force, current-torque, fsr
    target: str = ""          # digit, thumb_cmc, or FSR sensor
    value: float | None = None


@dataclass(frozen=True)
class RecordVerdict(Request):
    """The therapist's verdict on an ended glove trial (sessions: trial_verdicts)."""

    trial_id: int = 0
    outcome: str = ""              # held, partly, dropped
    pain: int | None = None        # 0-10, None where not asked
    fatigue: int | None = None
    note: str = ""

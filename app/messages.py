"""Messages the app posts to its own queue, beside the browsers' Requests (app/requests.py).

Threads other than the loop never change the app: the ticker, the grasp runners and the
calibration worker each post one of these, and the loop hands it to its handler through the
same table as the requests (app/app.py, `ExoGloveApp.dispatch`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from app.calibration_session import CalibrationUpdate
from app.state import Source

TICK_S = 0.25   # how often the glove link is checked


@dataclass(frozen=True)
class Tick:
    """Posted every TICK_S by the ticker thread: time to check the glove link."""


@dataclass(frozen=True)
class RunnerMessage:
    """What a GraspRunner emitted: a RunnerSample, RunnerEvent or TrialResult."""

    source: Source
    item: object


@dataclass(frozen=True)
class CalibrationProgress:
    """The calibration worker finished a step (or failed one)."""

    update: CalibrationUpdate


@dataclass(frozen=True)
class SecurityNotice:
    """Something refused at the door (a foreign Origin or Host, a wrong access code, a
    forged GUI message): stored in the security log. `detail` never holds a code."""

    kind: str
    source: str
    detail: str


@dataclass(frozen=True)
class ShuttingDown:
    """Posted by `ExoGloveApp.stop` once the runners are closed: end what is under way
    (an exercise protocol at rest) as stopped by the shutdown, not left running."""


@dataclass(frozen=True)
class Barrier:
    """Set `done` once every message queued before this one has been handled (tests)."""

    done: threading.Event = field(compare=False)


Message = (Tick | RunnerMessage | CalibrationProgress | SecurityNotice | ShuttingDown
           | Barrier)

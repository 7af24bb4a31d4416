"""Review queries: a patient's sessions and trials, a trial's samples as arrays, trends."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glove.device import ACTUATORS, FINGERTIP_SENSORS, ActuatorSetpoint, Command, Mode
from glove.limits import FORCE_UNITS as FORCE_UNITS  # units of the per-actuator arrays
from glove.limits import POSITION_UNITS as POSITION_UNITS
from glove.limits import SPEED_UNITS as SPEED_UNITS
from sessions import validate as v
from sessions.errors import NotFoundError
from sessions.records import Event, Session, Trial
from sessions.schema import (
    US_PER_S,
    measured_col,
    mode_col,
    planned_col,
    planned_position_col,
    position_col,
    speed_col,
    tip_col,
)
from sessions.store import SessionStore


@dataclass(frozen=True)
class TrialSummary:
    trial: Trial
    n_samples: int
    n_events: int
    verdict: str | None = None
    """The therapist's verdict on a glove trial ("held", "partly", "dropped"), if any."""


@dataclass(frozen=True)
class SessionSummary:
    session: Session
    glove_identity: str
    trials: tuple[TrialSummary, ...]

    @property
    def n_success(self) -> int:
        return sum(1 for t in self.trials if t.trial.success)

    @property
    def n_judged(self) -> int:
        """Trials the therapist gave a verdict (how a glove trial is judged)."""
        return sum(1 for t in self.trials if t.verdict is not None)

    @property
    def n_held(self) -> int:
        """Trials the therapist judged held."""
        return sum(1 for t in self.trials if t.verdict == "held")


@dataclass(frozen=True)
class TrialSamples:
    """A trial's samples as arrays, ready to plot planned against measured force (Fig. 10).

    Per-actuator arrays have shape (n, 6) in ACTUATORS order; units in FORCE_UNITS etc.
    planned is NaN where the actuator was not in FORCE mode (or no command was sent),
    planned_position NaN where it was not in POSITION mode (and in trials recorded before
    schema version 10, which kept no position setpoints); mode holds `glove.device.Mode`
    values, -1 where no command was sent.
    """

    trial_id: int
    t_s: np.ndarray
    position: np.ndarray
    planned: np.ndarray
    measured: np.ndarray
    speed: np.ndarray
    mode: np.ndarray
    fingertip_force_n: np.ndarray
    faults: np.ndarray
    planned_position: np.ndarray
    actuators: tuple[str, ...] = ACTUATORS
    fingertip_sensors: tuple[str, ...] = FINGERTIP_SENSORS

    @property
    def t_rel_s(self) -> np.ndarray:
        """Time since the trial's first sample (which `t_s` already counts from)."""
        return self.t_s - self.t_s[0] if len(self.t_s) else self.t_s

    @property
    def t_us(self) -> np.ndarray:
        """The stored trial time, integer microseconds (`t_s` is exactly t_us / 1e6)."""
        return np.rint(self.t_s * US_PER_S).astype(np.int64)

    def __len__(self) -> int:
        return len(self.t_s)

    def commands(self) -> list[Command | None]:
        """The command sent at each sample (None where none was), rebuilt from the stored
        modes and setpoints, to send again. A POSITION setpoint that was not stored (a trial
        from before schema version 10) is refused: without it the replay would be a guess."""
        out: list[Command | None] = []
        for i in range(len(self)):
            if (self.mode[i] < 0).any():
                out.append(None)
                continue
            sps = []
            for j, m in enumerate(self.mode[i]):
                mode = Mode(int(m))
                value = (self.planned[i, j] if mode is Mode.FORCE
                         else self.planned_position[i, j] if mode is Mode.POSITION else 0.0)
                if not np.isfinite(value):
                    raise ValueError(f"trial {self.trial_id}, sample {i}: no stored "
                                     f"{mode.name} setpoint for {self.actuators[j]}")
                sps.append(ActuatorSetpoint(mode, float(value)))
            out.append(Command(tuple(sps)))
        return out


@dataclass(frozen=True)
class TrendPoint:
    """One patient's results for one grasp type in one session.

    n_trials counts the trials that ended (completed, stopped, interrupted); a stopped or
    interrupted trial counts as not successful, and a void one (`is_void`) not at all.
    n_success is the device's own judgement (the simulation's or the emulator's physics; a
    real glove judges none). On the glove the therapist's verdicts count: n_judged trials
    have one, n_held were held, n_partly partly held. device_kind tells previews ("sim")
    from trials on a glove. Peak forces are means over the ended trials.
    """

    session_id: int
    started_at: str
    device_kind: str
    grasp_type: str
    n_trials: int
    n_success: int
    n_judged: int
    n_held: int
    n_partly: int
    mean_peak_force_n: float | None
    max_peak_force_n: float | None
    mean_peak_torque_nm: float | None

    @property
    def success_rate(self) -> float:
        return self.n_success / self.n_trials if self.n_trials else float("nan")

    @property
    def held_rate(self) -> float:
        """Held, of the trials the therapist judged (NaN if none)."""
        return self.n_held / self.n_judged if self.n_judged else float("nan")


def patient_sessions(store: SessionStore, patient_code: str) -> list[SessionSummary]:
    """A patient's sessions, oldest first, each with its trials and their results."""
    patient = store.get_patient(patient_code)
    with store.reading() as db:
        sessions = [Session.from_row(r) for r in db.query(
            "SELECT * FROM sessions WHERE patient_id = ? ORDER BY started_at, id", (patient.id,))]
        gloves = {r["id"]: r["identity"] for r in db.query("SELECT id, identity FROM gloves")}
        trials: dict[int, list[TrialSummary]] = {s.id: [] for s in sessions}
        for r in db.query(
                "SELECT t.*, (SELECT COUNT(*) FROM samples WHERE trial_id = t.id) AS n_samples,"
                " (SELECT COUNT(*) FROM events WHERE trial_id = t.id) AS n_events,"
                " (SELECT outcome FROM trial_verdicts WHERE trial_id = t.id) AS verdict"
                " FROM trials t JOIN sessions s ON s.id = t.session_id"
                " WHERE s.patient_id = ? ORDER BY t.started_at, t.id", (patient.id,)):
            trials[r["session_id"]].append(
                TrialSummary(Trial.from_row(r), r["n_samples"], r["n_events"], r["verdict"]))
    return [SessionSummary(s, gloves[s.glove_id], tuple(trials[s.id])) for s in sessions]


_SAMPLE_SELECT = ", ".join([
    "t_s", *map(position_col, ACTUATORS), *map(planned_col, ACTUATORS),
    *map(measured_col, ACTUATORS), *map(speed_col, ACTUATORS),
    *(f"COALESCE({mode_col(a)}, -1)" for a in ACTUATORS), *map(tip_col, FINGERTIP_SENSORS),
    "faults", *map(planned_position_col, ACTUATORS)])


def trial_samples(store: SessionStore, trial_id: int, *, after_t_s: float | None = None
                  ) -> TrialSamples:
    """A trial's samples in time order (only those after `after_t_s`, for a live plot)."""
    trial_id = v.record_id("trial id", trial_id)
    with store.reading() as db:
        if next(db.query("SELECT 1 FROM trials WHERE id = ?", (trial_id,)), None) is None:
            raise NotFoundError(f"trial {trial_id} not found")
        sql = f"SELECT {_SAMPLE_SELECT} FROM samples WHERE trial_id = ?"
        params: list[float] = [trial_id]
        if after_t_s is not None:
            sql += " AND t_s > ?"
            params.append(v.number("after_t_s", after_t_s))
        rows = db.conn.execute(sql + " ORDER BY t_us, id", params).fetchall()
    n_act = len(ACTUATORS)
    a = np.array(rows, dtype=np.float64).reshape(len(rows), 1 + 6 * n_act + 3)
    block = [a[:, 1 + i * n_act: 1 + (i + 1) * n_act] for i in range(5)]
    tail = 1 + 5 * n_act
    return TrialSamples(
        trial_id=trial_id, t_s=a[:, 0].copy(), position=block[0].copy(),
        planned=block[1].copy(), measured=block[2].copy(), speed=block[3].copy(),
        mode=block[4].astype(np.int8), fingertip_force_n=a[:, tail:tail + 2].copy(),
        faults=a[:, tail + 2].astype(np.int64), planned_position=a[:, tail + 3:].copy())


VOID_STOP_PREFIX = "plant_fault:"
"""How a trial's stop reason starts where its simulated physics blew up (`policy.runner`
writes "<kind>: <detail>"): a void trial, which judges neither the grasp nor the glove."""


def is_void(stop_reason: str) -> bool:
    """A stored trial's stop reason says its simulated physics blew up (`VOID_STOP_PREFIX`)."""
    return stop_reason.startswith(VOID_STOP_PREFIX)


def patient_trends(store: SessionStore, patient_code: str) -> list[TrendPoint]:
    """Success, the therapist's verdicts and peak force per grasp type per session, oldest
    session first."""
    patient = store.get_patient(patient_code)
    with store.reading() as db:
        rows = list(db.query(
            "SELECT s.id AS session_id, s.started_at, s.device_kind, t.grasp_type,"
            " COUNT(*) AS n_trials, SUM(COALESCE(t.success, 0)) AS n_success,"
            " COUNT(v.trial_id) AS n_judged,"
            " SUM(CASE WHEN v.outcome = 'held' THEN 1 ELSE 0 END) AS n_held,"
            " SUM(CASE WHEN v.outcome = 'partly' THEN 1 ELSE 0 END) AS n_partly,"
            " AVG(t.peak_force_n) AS mean_peak_force_n, MAX(t.peak_force_n) AS max_peak_force_n,"
            " AVG(t.peak_torque_nm) AS mean_peak_torque_nm"
            " FROM trials t JOIN sessions s ON s.id = t.session_id"
            " LEFT JOIN trial_verdicts v ON v.trial_id = t.id"
            " WHERE s.patient_id = ? AND t.status != 'running'"
            " AND instr(COALESCE(t.stop_reason, ''), ?) != 1"
            " GROUP BY s.id, t.grasp_type ORDER BY s.started_at, s.id, t.grasp_type",
            (patient.id, VOID_STOP_PREFIX)))
    return [TrendPoint(**r) for r in rows]


@dataclass(frozen=True)
class SessionEvent:
    """One of a session's events (safety stop, fault, alarm, lost link, operator action...)
    with the trial it happened in, if any: its grasp type and object."""

    event: Event
    grasp_type: str | None
    object_name: str | None


STATION_EVENTS_SHOWN = 200
"""How many of the station's own events (the newest) the Review tab lists."""


def station_events(store: SessionStore, limit: int = STATION_EVENTS_SHOWN
                   ) -> list[SessionEvent]:
    """The station's own events (`SessionStore.station_events`: outside any session), the
    newest `limit` of them, in the order they happened."""
    limit = v.integer("limit", limit, lo=1)
    return [SessionEvent(e, None, None) for e in store.station_events()[-limit:]]


def session_events(store: SessionStore, session_id: int) -> list[SessionEvent]:
    """A session's events in the order they happened, each with its trial's grasp and
    object; who acknowledged an alarm, and when, is on the event."""
    session_id = v.record_id("session id", session_id)
    with store.reading() as db:
        if next(db.query("SELECT 1 FROM sessions WHERE id = ?", (session_id,)), None) is None:
            raise NotFoundError(f"session {session_id} not found")
        rows = list(db.query(
            "SELECT e.*, t.grasp_type AS trial_grasp, t.object_name AS trial_object"
            " FROM events e LEFT JOIN trials t ON t.id = e.trial_id"
            " WHERE e.session_id = ? ORDER BY e.created_at, e.id", (session_id,)))
    return [SessionEvent(Event.from_row(r), r["trial_grasp"], r["trial_object"]) for r in rows]

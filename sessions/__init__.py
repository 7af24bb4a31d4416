"""ExoGlove sessions layer: the SQLite store, the crash-safe recorder, review and export.

    store = SessionStore(path)                       # opens, migrates, recovers
    store.create_patient("P-0042", "right", force_limits={"index": 9.0})
    glove = store.register_glove(info.identity, info.firmware_version)
    session = store.start_session("P-0042", glove.identity, operator="t1",
                                  device_kind=info.kind)
    rec = Recorder(store)                            # one per process, the single writer
    trial = rec.start_trial(session.id, "tip", "small box", policy_name="ddpg",
                            policy_version="1.0")
    rec.record(trial.id, obs, command=cmd)           # from the control loop, never blocks
    rec.log_event(session.id, "safety_stop", "over force", trial_id=trial.id)
    rec.end_trial(trial.id, status="completed", success=True).result()
    store.end_session(session.id)

Review: `patient_sessions`, `trial_samples`, `patient_trends`; export: `export`; read-only
browsing in a web browser: `python -m sessions.browse` (Datasette, `exoglove[browse]`).
"""

from sessions.errors import NotFoundError, SchemaError, SessionStoreError
from sessions.export import export
from sessions.recorder import Recorder, RecorderStats
from sessions.records import (
    Calibration,
    Event,
    Glove,
    Patient,
    PatientChange,
    SecurityEvent,
    Session,
    Trial,
)
from sessions.review import (
    SessionSummary,
    TrendPoint,
    TrialSamples,
    TrialSummary,
    patient_sessions,
    patient_trends,
    trial_samples,
)
from sessions.schema import SAMPLE_COLUMNS, SCHEMA_VERSION
from sessions.store import DEFAULT_DB_PATH, SessionStore

__all__ = [
    "DEFAULT_DB_PATH", "SAMPLE_COLUMNS", "SCHEMA_VERSION", "Calibration", "Event", "Glove",
    "NotFoundError", "Patient", "PatientChange", "Recorder", "RecorderStats", "SchemaError", "SecurityEvent",
    "Session",
    "SessionStore", "SessionStoreError", "SessionSummary", "Trial", "TrialSamples",
    "TrialSummary", "TrendPoint", "export", "patient_sessions", "patient_trends",
    "trial_samples",
]

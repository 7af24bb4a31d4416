"""ExoGlove sessions layer: the SQLite store, the crash-safe recorder, review and export."""

from sessions.errors import NotFoundError, SchemaError, SessionStoreError
from sessions.export import export
from sessions.recorder import Recorder, RecorderStats
from sessions.records import Calibration, Event, Glove, Patient, Session, Trial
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
    "NotFoundError", "Patient", "Recorder", "RecorderStats", "SchemaError", "Session",
    "SessionStore", "SessionStoreError", "SessionSummary", "Trial", "TrialSamples",
    "TrialSummary", "TrendPoint", "export", "patient_sessions", "patient_trends",
    "trial_samples",
]

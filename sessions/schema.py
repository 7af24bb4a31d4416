"""Schema of the session store and its migrations, versioned by `PRAGMA user_version`.

Each migration moves the database from version N-1 to N inside one transaction. A new
database runs them all from 0; an older file runs the ones it lacks. Never edit a shipped
migration: append a new one.

Units are in column names (SI): `_m` metres of stroke, `_rad` radians, `_n` newtons,
`_nm` newton-metres, `_m_s` and `_rad_s` speeds, `_s` seconds, `_frac` fraction of range.
Wall-clock times (`*_at`) are ISO 8601 UTC text; `t_s` is device time in seconds.
"""

from __future__ import annotations

from collections.abc import Callable

import sqlite_utils

from glove.device import ACTUATORS, FINGERTIP_SENSORS
from glove.grasps import GRASP_TYPES
from sessions.errors import SchemaError

THUMB_CMC = "thumb_cmc"


def _unit(actuator: str, linear: str, rotary: str) -> str:
    return rotary if actuator == THUMB_CMC else linear


def position_col(a: str) -> str:
    return f"{a}_position_{_unit(a, 'm', 'rad')}"


def planned_col(a: str) -> str:
    return f"{a}_planned_{_unit(a, 'force_n', 'torque_nm')}"


def measured_col(a: str) -> str:
    return f"{a}_{_unit(a, 'force_n', 'torque_nm')}"


def speed_col(a: str) -> str:
    return f"{a}_speed_{_unit(a, 'm_s', 'rad_s')}"


def mode_col(a: str) -> str:
    return f"{a}_mode"


def limit_col(a: str) -> str:
    return f"{a}_{_unit(a, 'force_max_n', 'torque_max_nm')}"


def range_col(a: str) -> str:
    return f"{a}_range_max_frac"


def tip_col(sensor: str) -> str:
    return f"{sensor}_tip_force_n"


# Sample columns after trial_id, in the order the recorder writes them.
SAMPLE_COLUMNS: tuple[str, ...] = (
    "t_s",
    *(position_col(a) for a in ACTUATORS),
    *(planned_col(a) for a in ACTUATORS),
    *(measured_col(a) for a in ACTUATORS),
    *(speed_col(a) for a in ACTUATORS),
    *(mode_col(a) for a in ACTUATORS),
    *(tip_col(s) for s in FINGERTIP_SENSORS),
    "faults",
)

NULLABLE_SAMPLE_COLUMNS: frozenset[str] = frozenset(
    [planned_col(a) for a in ACTUATORS] + [mode_col(a) for a in ACTUATORS])

DEVICE_KINDS: tuple[str, ...] = ("sim", "emulator", "hardware")
HAND_SIDES: tuple[str, ...] = ("left", "right")
TRIAL_STATUSES: tuple[str, ...] = ("running", "completed", "stopped", "interrupted")
CALIBRATION_KINDS: tuple[str, ...] = ("current_force", "current_torque", "fsr")
EVENT_KINDS: tuple[str, ...] = ("safety_stop", "fault", "operator_action", "link_lost",
                                "samples_dropped", "interrupted", "note")


def _in(values: tuple[str, ...]) -> str:
    return "(" + ", ".join(f"'{v}'" for v in values) + ")"


def _sample_type(column: str) -> str:
    """Planned force and mode are NULL where the sample carried no command."""
    if column in NULLABLE_SAMPLE_COLUMNS:
        return "INTEGER" if column.endswith("_mode") else "REAL"
    return "INTEGER NOT NULL" if column == "faults" else "REAL NOT NULL"


def _v1_base(db: sqlite_utils.Database) -> None:
    """Base tables: patients, gloves, calibrations, sessions, trials, samples, events."""
    limits = ",\n".join(
        f"  {limit_col(a)} REAL NOT NULL CHECK ({limit_col(a)} > 0)" for a in ACTUATORS)
    ranges = ",\n".join(
        f"  {range_col(a)} REAL NOT NULL DEFAULT 1.0 CHECK ({range_col(a)} BETWEEN 0 AND 1)"
        for a in ACTUATORS)
    sample_cols = ",\n".join(f"  {c} {_sample_type(c)}" for c in SAMPLE_COLUMNS)
    db.executescript(f"""
CREATE TABLE patients (
  id INTEGER PRIMARY KEY,
  code TEXT NOT NULL UNIQUE,
  hand_side TEXT NOT NULL CHECK (hand_side IN {_in(HAND_SIDES)}),
  notes TEXT NOT NULL DEFAULT '',
{limits},
{ranges},
  created_at TEXT NOT NULL,
  updated_at TEXT NOT NULL
);
CREATE TABLE gloves (
  id INTEGER PRIMARY KEY,
  identity TEXT NOT NULL UNIQUE,
  firmware_version TEXT NOT NULL,
  created_at TEXT NOT NULL
);
CREATE TABLE calibrations (
  id INTEGER PRIMARY KEY,
  glove_id INTEGER NOT NULL REFERENCES gloves(id),
  kind TEXT NOT NULL CHECK (kind IN {_in(CALIBRATION_KINDS)}),
  version INTEGER NOT NULL CHECK (version >= 1),
  coefficients_json TEXT NOT NULL,
  mape_pct REAL CHECK (mape_pct >= 0),
  max_error REAL CHECK (max_error >= 0),
  error_unit TEXT NOT NULL,
  n_fit INTEGER,
  n_validate INTEGER,
  operator TEXT NOT NULL,
  active INTEGER NOT NULL DEFAULT 1 CHECK (active IN (0, 1)),
  created_at TEXT NOT NULL,
  UNIQUE (glove_id, kind, version)
);
CREATE UNIQUE INDEX calibrations_one_active ON calibrations(glove_id, kind) WHERE active = 1;
CREATE TABLE sessions (
  id INTEGER PRIMARY KEY,
  patient_id INTEGER NOT NULL REFERENCES patients(id),
  glove_id INTEGER NOT NULL REFERENCES gloves(id),
  operator TEXT NOT NULL,
  device_kind TEXT NOT NULL CHECK (device_kind IN {_in(DEVICE_KINDS)}),
  firmware_version TEXT NOT NULL,
  notes TEXT NOT NULL DEFAULT '',
  started_at TEXT NOT NULL,
  ended_at TEXT,
  end_reason TEXT CHECK (end_reason IN ('completed', 'interrupted'))
);
CREATE TABLE session_calibrations (
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  calibration_id INTEGER NOT NULL REFERENCES calibrations(id),
  PRIMARY KEY (session_id, calibration_id)
);
CREATE TABLE trials (
  id INTEGER PRIMARY KEY,
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  grasp_type TEXT NOT NULL CHECK (grasp_type IN {_in(GRASP_TYPES)}),
  object_name TEXT NOT NULL,
  policy_name TEXT NOT NULL,
  policy_version TEXT NOT NULL,
  seed INTEGER,
  status TEXT NOT NULL DEFAULT 'running' CHECK (status IN {_in(TRIAL_STATUSES)}),
  success INTEGER CHECK (success IN (0, 1)),
  peak_force_n REAL,
  peak_torque_nm REAL,
  slip_m REAL,
  duration_s REAL,
  samples_dropped INTEGER NOT NULL DEFAULT 0,
  stop_reason TEXT NOT NULL DEFAULT '',
  started_at TEXT NOT NULL,
  ended_at TEXT
);
CREATE TABLE samples (
  id INTEGER PRIMARY KEY,
  trial_id INTEGER NOT NULL REFERENCES trials(id),
{sample_cols}
);
CREATE INDEX samples_trial_t ON samples(trial_id, t_s);
CREATE TABLE events (
  id INTEGER PRIMARY KEY,
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  trial_id INTEGER REFERENCES trials(id),
  t_s REAL,
  kind TEXT NOT NULL CHECK (kind IN {_in(EVENT_KINDS)}),
  detail TEXT NOT NULL DEFAULT '',
  faults INTEGER,
  created_at TEXT NOT NULL
);
""")


def _v2_review(db: sqlite_utils.Database) -> None:
    """Indexes for the review queries; events can be acknowledged by a reviewer."""
    db.executescript("""
CREATE INDEX sessions_patient_started ON sessions(patient_id, started_at);
CREATE INDEX trials_session ON trials(session_id, started_at);
CREATE INDEX trials_status ON trials(status);
CREATE INDEX events_session ON events(session_id, created_at);
CREATE INDEX events_trial ON events(trial_id);
CREATE INDEX calibrations_glove ON calibrations(glove_id, kind, version);
ALTER TABLE events ADD COLUMN acknowledged INTEGER NOT NULL DEFAULT 0
  CHECK (acknowledged IN (0, 1));
ALTER TABLE events ADD COLUMN acknowledged_by TEXT;
ALTER TABLE events ADD COLUMN acknowledged_at TEXT;
""")


def _v3_patient_audit(db: sqlite_utils.Database) -> None:
    """Who changed a patient's limits, hand side or notes, when, from what to what."""
    db.executescript("""
CREATE TABLE patient_changes (
  id INTEGER PRIMARY KEY,
  patient_id INTEGER NOT NULL REFERENCES patients(id),
  field TEXT NOT NULL,
  old_value TEXT,
  new_value TEXT,
  changed_by TEXT NOT NULL,
  changed_at TEXT NOT NULL
);
CREATE INDEX patient_changes_patient ON patient_changes(patient_id, changed_at);
""")


Migration = Callable[[sqlite_utils.Database], None]

# MIGRATIONS[i] moves a database from version i to version i + 1.
MIGRATIONS: tuple[Migration, ...] = (_v1_base, _v2_review, _v3_patient_audit)
SCHEMA_VERSION = len(MIGRATIONS)


def schema_version(db: sqlite_utils.Database) -> int:
    return int(next(db.query("PRAGMA user_version"))["user_version"])


def migrate(db: sqlite_utils.Database, target: int = SCHEMA_VERSION) -> list[int]:
    """Apply the migrations a database lacks, up to `target`; return the versions applied.

    Each step runs in its own transaction together with its `user_version` bump, so a crash
    mid-migration leaves the previous version intact.
    """
    if not 0 <= target <= SCHEMA_VERSION:
        raise ValueError(f"target schema version must be in [0, {SCHEMA_VERSION}], got {target}")
    current = schema_version(db)
    if current > SCHEMA_VERSION:
        raise SchemaError(f"database schema version {current} is newer than this software "
                          f"supports ({SCHEMA_VERSION}); upgrade exoglove")
    applied = []
    for version in range(current + 1, target + 1):
        db.conn.execute("BEGIN IMMEDIATE")
        try:
            if schema_version(db) >= version:  # another process migrated meanwhile
                db.conn.execute("COMMIT")
                continue
            MIGRATIONS[version - 1](db)
            db.conn.execute(f"PRAGMA user_version = {int(version)}")
            db.conn.execute("COMMIT")
        except BaseException:
            if db.conn.in_transaction:
                db.conn.execute("ROLLBACK")
            raise
        applied.append(version)
    return applied

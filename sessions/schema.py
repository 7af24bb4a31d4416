"""Schema of the session store and its migrations, versioned by `PRAGMA user_version`.

Each migration moves the database from version N-1 to N inside one transaction. A new
database runs them all from 0; an older file runs the ones it lacks. Never edit a shipped
migration: append a new one.

Units are in column names (SI): `_m` metres of stroke, `_rad` radians, `_n` newtons,
`_nm` newton-metres, `_m_s` and `_rad_s` speeds, `_s` seconds, `_us` microseconds, `_frac`
fraction of range. Wall-clock times (`*_at`) are ISO 8601 UTC text.

Sample time is exact: `samples.t_us` is an integer, the trial time in microseconds since the
trial's first sample (which is at 0); `samples.t_s` is computed from it (`t_us / 1e6`, the
double nearest the decimal, so 0.1 reads back as 0.1, never 0.10000000000000007), and
`trials.device_t0_us` is the device clock at that first sample. Absent values are NULL, never
a placeholder string ('', 'n/a'); the `modes` and `faults` tables name the integers of
`glove.device.Mode` and `glove.device.Fault` for a plain SQL client.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping

import sqlite_utils

from glove.device import ACTUATORS, FINGERTIP_SENSORS, Fault, Mode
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


def planned_position_col(a: str) -> str:
    return f"{a}_planned_position_{_unit(a, 'm', 'rad')}"


def position_rms_col(a: str) -> str:
    return f"{a}_position_rms_{_unit(a, 'm', 'rad')}"


def force_rms_col(a: str) -> str:
    return f"{a}_force_rms_{_unit(a, 'n', 'nm')}"


def mode_col(a: str) -> str:
    return f"{a}_mode"


def limit_col(a: str) -> str:
    return f"{a}_{_unit(a, 'force_max_n', 'torque_max_nm')}"


def range_col(a: str) -> str:
    return f"{a}_range_max_frac"


def tip_col(sensor: str) -> str:
    return f"{sensor}_tip_force_n"


# Sample columns after the time, as version 1 created them.
SAMPLE_DATA_COLUMNS: tuple[str, ...] = (
    *(position_col(a) for a in ACTUATORS),
    *(planned_col(a) for a in ACTUATORS),
    *(measured_col(a) for a in ACTUATORS),
    *(speed_col(a) for a in ACTUATORS),
    *(mode_col(a) for a in ACTUATORS),
    *(tip_col(s) for s in FINGERTIP_SENSORS),
    "faults",
)
# Added by version 10: the POSITION setpoints, so a trial's commands can be replayed.
PLANNED_POSITION_COLUMNS: tuple[str, ...] = tuple(planned_position_col(a) for a in ACTUATORS)
# Sample columns after trial_id, in the order the recorder writes them (`t_s` is computed).
SAMPLE_COLUMNS: tuple[str, ...] = ("t_us", *SAMPLE_DATA_COLUMNS, *PLANNED_POSITION_COLUMNS)
US_PER_S = 1_000_000


def to_us(t_s: float) -> int:
    """Seconds to the nearest integer microsecond (device clocks tick in microseconds)."""
    return round(t_s * US_PER_S)

NULLABLE_SAMPLE_COLUMNS: frozenset[str] = frozenset(
    [planned_col(a) for a in ACTUATORS] + [mode_col(a) for a in ACTUATORS])

DEVICE_KINDS: tuple[str, ...] = ("sim", "emulator", "hardware")
HAND_SIDES: tuple[str, ...] = ("left", "right")
TRIAL_STATUSES: tuple[str, ...] = ("running", "completed", "stopped", "interrupted")
CALIBRATION_KINDS: tuple[str, ...] = ("current_force", "current_torque", "fsr")
EVENT_KINDS: tuple[str, ...] = ("safety_stop", "fault", "operator_action", "link_lost",
                                "samples_dropped", "interrupted", "note")
# What the web front door refused (app/web_guard.py, app/access.py, app/view.py): stored
# apart from `events`, which belong to a session, because an attack comes before any session.
SECURITY_EVENT_KINDS: tuple[str, ...] = ("origin_refused", "host_refused", "code_failed",
                                         "code_locked_out", "forged_message", "sign_in_failed",
                                         "sign_in_locked_out", "signed_in", "signed_out",
                                         "role_refused")
SECURITY_EVENT_KINDS_V5 = SECURITY_EVENT_KINDS[:5]
OPERATOR_ROLES: tuple[str, ...] = ("therapist", "engineer")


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
    sample_cols = ",\n".join(f"  {c} {_sample_type(c)}" for c in ("t_s", *SAMPLE_DATA_COLUMNS))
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


def _rebuild(db: sqlite_utils.Database, table: str, edits: Mapping[str, str],
             select: Mapping[str, str] | None = None) -> None:
    """Re-create `table` with its stored definition edited (each `edits` key must occur once)
    and copy its rows, keeping ids; `select` gives SQL for new or changed columns (over the
    old row). SQLite cannot drop NOT NULL or change a column in place; this is its
    documented "create new, copy, drop old, rename new" procedure (foreign keys are off
    during migrations, and rows referencing this table keep their ids)."""
    sql = next(db.query("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = ?",
                        (table,)))["sql"]
    for old, new in edits.items():
        if sql.count(old) != 1:
            raise SchemaError(f"migrating {table}: expected {old!r} once in its definition")
        sql = sql.replace(old, new)
    indexes = [r["sql"] for r in db.query(
        "SELECT sql FROM sqlite_master WHERE type = 'index' AND tbl_name = ? AND sql IS NOT NULL",
        (table,))]
    # Views are dropped and made again around it: renaming the new table is refused while a
    # view names the dropped one.
    views = [(r["name"], r["sql"]) for r in db.query(
        "SELECT name, sql FROM sqlite_master WHERE type = 'view' ORDER BY rowid")]
    for name, _ in views:
        db.execute(f"DROP VIEW {name}")
    # A table renamed before (a rebuild's own last step) has its name quoted in sqlite_master.
    head = re.compile(rf'CREATE TABLE\s+"?{table}"?\s*\(')
    if not head.match(sql):
        raise SchemaError(f"migrating {table}: its definition does not start as expected")
    db.execute(head.sub(f"CREATE TABLE {table}_new (", sql, count=1))
    new_cols = [r["name"] for r in db.query(f"PRAGMA table_info({table}_new)")]
    exprs = {c: c for c in new_cols} | dict(select or {})
    db.execute(f"INSERT INTO {table}_new ({', '.join(new_cols)})"
               f" SELECT {', '.join(exprs[c] for c in new_cols)} FROM {table} AS old")
    db.execute(f"DROP TABLE {table}")
    db.execute(f"ALTER TABLE {table}_new RENAME TO {table}")
    for index_sql in indexes:
        db.execute(index_sql)
    for _, view_sql in views:
        db.execute(view_sql)


def _nullable_text(column: str, default: bool = True) -> dict[str, str]:
    """Edit a `NOT NULL [DEFAULT '']` text column to NULL-when-absent (empty is refused)."""
    old = f"{column} TEXT NOT NULL DEFAULT ''," if default else f"{column} TEXT NOT NULL,"
    return {old: f"{column} TEXT CHECK ({column} <> ''),"}


def _v4_exact_time_nulls_lookups(db: sqlite_utils.Database) -> None:
    """Exact sample time in integer microseconds from the trial's first sample (was summed
    device-time floats); NULL for absent text and for a simulated glove's firmware version
    (were '' and 'n/a', which CSV readers turn into NaN); `modes` and `faults` name the
    integers in samples and events; views decode them."""
    _rebuild(db, "gloves", _nullable_text("firmware_version", default=False),
             {"firmware_version": "NULLIF(NULLIF(old.firmware_version, 'n/a'), '')"})
    _rebuild(db, "patients", _nullable_text("notes"), {"notes": "NULLIF(old.notes, '')"})
    _rebuild(db, "sessions",
             {**_nullable_text("firmware_version", default=False), **_nullable_text("notes")},
             {"firmware_version": "NULLIF(NULLIF(old.firmware_version, 'n/a'), '')",
              "notes": "NULLIF(old.notes, '')"})
    _rebuild(db, "trials", _nullable_text("stop_reason"),
             {"stop_reason": "NULLIF(old.stop_reason, '')"})
    _rebuild(db, "events", _nullable_text("detail"), {"detail": "NULLIF(old.detail, '')"})
    db.execute("UPDATE patient_changes SET old_value = NULLIF(old_value, ''),"
               " new_value = NULLIF(new_value, '') WHERE field = 'notes'")
    db.execute("ALTER TABLE trials ADD COLUMN device_t0_us INTEGER")
    db.execute("UPDATE trials SET device_t0_us = (SELECT CAST(ROUND(MIN(t_s) * 1e6) AS INTEGER)"
               " FROM samples WHERE samples.trial_id = trials.id)")
    db.execute("DROP INDEX samples_trial_t")
    _rebuild(db, "samples",
             {"  t_s REAL NOT NULL,": "  t_us INTEGER NOT NULL,\n"
                                      "  t_s REAL GENERATED ALWAYS AS (t_us / 1000000.0) VIRTUAL,"},
             {"t_us": "CAST(ROUND(old.t_s * 1e6) AS INTEGER) - (SELECT device_t0_us FROM trials"
                      " WHERE trials.id = old.trial_id)"})
    db.executescript(f"""
CREATE INDEX samples_trial_t ON samples(trial_id, t_us);
CREATE TABLE modes (
  value INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE
);
CREATE TABLE faults (
  bit INTEGER PRIMARY KEY CHECK (bit > 0 AND (bit & (bit - 1)) = 0),
  name TEXT NOT NULL UNIQUE
);
CREATE VIEW sample_faults AS
  SELECT s.id AS sample_id, s.trial_id, s.t_s, f.bit, f.name AS fault
  FROM samples s JOIN faults f ON (s.faults & f.bit) != 0;
CREATE VIEW event_faults AS
  SELECT e.id AS event_id, e.session_id, e.trial_id, e.kind, f.bit, f.name AS fault
  FROM events e JOIN faults f ON (e.faults & f.bit) != 0;
CREATE VIEW samples_named AS
  SELECT s.*,
{_mode_names_sql("s")},
    (SELECT group_concat(name, '|') FROM (SELECT name FROM faults
       WHERE (s.faults & bit) != 0 ORDER BY bit)) AS fault_names
  FROM samples s;
""")


def _mode_names_sql(alias: str) -> str:
    return ",\n".join(f"    (SELECT name FROM modes WHERE value = {alias}.{mode_col(a)})"
                       f" AS {mode_col(a)}_name" for a in ACTUATORS)


Migration = Callable[[sqlite_utils.Database], None]

# MIGRATIONS[i] moves a database from version i to version i + 1.
def _v5_security_events(db: sqlite_utils.Database) -> None:
    """Refused web requests, failed access codes and forged GUI messages: where from
    (`source`, the peer address), what (`kind`), and a detail that never holds a code."""
    db.executescript(f"""
CREATE TABLE security_events (
  id INTEGER PRIMARY KEY,
  kind TEXT NOT NULL CHECK (kind IN {_in(SECURITY_EVENT_KINDS_V5)}),
  source TEXT,
  detail TEXT,
  created_at TEXT NOT NULL
);
CREATE INDEX security_events_kind ON security_events(kind, created_at);
""")


VERDICT_OUTCOMES = ("held", "partly", "dropped")


def _v6_trial_verdicts(db: sqlite_utils.Database) -> None:
    """The therapist's verdict on a trial on the glove, which only the therapist can judge:
    the object held, partly held or dropped, pain and fatigue 0-10 if asked (NULL if not),
    a note; who gave it and when. One per trial: a new verdict replaces the last."""
    db.executescript(f"""
CREATE TABLE trial_verdicts (
  trial_id INTEGER PRIMARY KEY REFERENCES trials(id),
  outcome TEXT NOT NULL CHECK (outcome IN {_in(VERDICT_OUTCOMES)}),
  pain INTEGER CHECK (pain BETWEEN 0 AND 10),
  fatigue INTEGER CHECK (fatigue BETWEEN 0 AND 10),
  note TEXT CHECK (note <> ''),
  judged_by TEXT NOT NULL,
  judged_at TEXT NOT NULL
);
""")


PROTOCOL_STATUSES = ("running", "completed", "stopped", "interrupted")


def _v7_exercise_protocols(db: sqlite_utils.Database) -> None:
    """Exercise protocols (`sessions.store_protocols`): what the therapist set (repetitions,
    sets, hold and rest for one grasp and object), who started it, how it ended; and which
    trial was which repetition, so every repetition stays a trial with its samples."""
    db.executescript(f"""
CREATE TABLE protocol_runs (
  id INTEGER PRIMARY KEY,
  session_id INTEGER NOT NULL REFERENCES sessions(id),
  grasp_type TEXT NOT NULL CHECK (grasp_type IN {_in(GRASP_TYPES)}),
  object_name TEXT NOT NULL,
  repetitions INTEGER NOT NULL CHECK (repetitions >= 1),
  sets INTEGER NOT NULL CHECK (sets >= 1),
  hold_s REAL NOT NULL CHECK (hold_s > 0),
  rest_s REAL NOT NULL CHECK (rest_s >= 0),
  rest_between_sets_s REAL NOT NULL CHECK (rest_between_sets_s >= 0),
  started_by TEXT NOT NULL,
  started_at TEXT NOT NULL,
  ended_at TEXT,
  status TEXT NOT NULL DEFAULT 'running' CHECK (status IN {_in(PROTOCOL_STATUSES)}),
  end_reason TEXT
);
CREATE TABLE protocol_repetitions (
  trial_id INTEGER PRIMARY KEY REFERENCES trials(id),
  protocol_run_id INTEGER NOT NULL REFERENCES protocol_runs(id),
  set_number INTEGER NOT NULL CHECK (set_number >= 1),
  repetition INTEGER NOT NULL CHECK (repetition >= 1),
  UNIQUE (protocol_run_id, set_number, repetition)
);
""")


HAND_STATUSES = ("identified", "failed", "cancelled")
"""A stored hand identification's status (`glove.calibration_hand_fit.STATUSES`)."""
HAND_MODELS = ("proportional", "separate")
HAND_PROFILE_FIELDS: tuple[str, ...] = ("mcp_stiffness_nm_per_rad", "pip_stiffness_nm_per_rad",
                                        "dip_stiffness_nm_per_rad", "joint_damping_nms_per_rad")
"""The estimate's columns: `sim.model.PatientProfile`'s fitted fields, by name (a test keeps
them equal; `sessions` cannot import `sim`)."""
HAND_REST_FIELDS: tuple[str, ...] = ("finger_mcp_rest_rad", "finger_ip_rest_rad")
"""PatientProfile's rest angles of the fingers' springs: given to the fit (measured by the
therapist), not fitted, so without an interval."""
HAND_REST_MAX_RAD = 1.5707963267948966
"""90°: the most a finger's rest may be flexed (`sim.model.REST_MAX_RAD`)."""


def interval_cols(field: str) -> tuple[str, str]:
    """The 95 % interval's columns of a profile field, its unit kept last:
    mcp_stiffness_nm_per_rad -> mcp_stiffness_lo_nm_per_rad, mcp_stiffness_hi_nm_per_rad."""
    quantity, unit = field.split("_n", 1)
    return f"{quantity}_lo_n{unit}", f"{quantity}_hi_n{unit}"


def _v8_hand_identifications(db: sqlite_utils.Database) -> None:
    """A patient's identified hand (issue 19): each run of the hand-stiffness procedure as a
    version per patient, with the glove (and its firmware) it was measured on, who ran it and
    when. An identified one holds the estimate (PatientProfile's fields, >= 0) and its
    interval; a failed or cancelled one holds why (`reason`, the glove's `faults`) and no
    estimate. `identification_json` is the whole result (`HandIdentification.to_dict`: each
    digit's fit, its plot, the diagnostics). At most one per patient is active: the hand the
    preview uses. A trial names the hand its simulation ran on (`trials.hand_id`; NULL: the
    default hand, or a trial on the glove, whose hand is the patient's own)."""
    cols, checks = [], []
    for f in HAND_PROFILE_FIELDS:
        lo, hi = interval_cols(f)
        cols.append(f"  {f} REAL CHECK ({f} >= 0),\n  {lo} REAL,\n  {hi} REAL,")
        checks.append(f"  CHECK ({lo} <= {f} AND {f} <= {hi}),")
    estimate, intervals = "\n".join(cols), "\n".join(checks)
    db.executescript(f"""
CREATE TABLE hand_identifications (
  id INTEGER PRIMARY KEY,
  patient_id INTEGER NOT NULL REFERENCES patients(id),
  glove_id INTEGER NOT NULL REFERENCES gloves(id),
  firmware_version TEXT CHECK (firmware_version <> ''),
  version INTEGER NOT NULL CHECK (version >= 1),
  status TEXT NOT NULL CHECK (status IN {_in(HAND_STATUSES)}),
  model TEXT CHECK (model IN {_in(HAND_MODELS)}),
{estimate}
  confidence REAL NOT NULL CHECK (confidence > 0 AND confidence < 1),
  reason TEXT CHECK (reason <> ''),
  faults INTEGER NOT NULL DEFAULT 0 CHECK (faults >= 0),
  identification_json TEXT NOT NULL,
  operator TEXT NOT NULL,
  active INTEGER NOT NULL DEFAULT 0 CHECK (active IN (0, 1)),
  created_at TEXT NOT NULL,
  CHECK ((status = 'identified') = (model IS NOT NULL AND {HAND_PROFILE_FIELDS[0]} IS NOT NULL)),
  CHECK (status = 'identified' OR (active = 0 AND reason IS NOT NULL)),
{intervals}
  UNIQUE (patient_id, version)
);
CREATE UNIQUE INDEX hand_identifications_one_active ON hand_identifications(patient_id)
  WHERE active = 1;
CREATE INDEX hand_identifications_patient ON hand_identifications(patient_id, version);
ALTER TABLE trials ADD COLUMN hand_id INTEGER REFERENCES hand_identifications(id);
""")


def _v9_patient_archive(db: sqlite_utils.Database) -> None:
    """A patient can be archived (discharged, say): every record is kept, the patient leaves
    the app's list and no grasp runs until restored. NULL: active. Who archived or restored,
    and when, is a `patient_changes` row like any other change."""
    db.execute("ALTER TABLE patients ADD COLUMN archived_at TEXT")


def _v10_replay_divergence(db: sqlite_utils.Database) -> None:
    """What replaying a glove trial in the simulation needs, and what it found (issue 19).
    A sample keeps its POSITION setpoints (`*_planned_position_*`, NULL unless the actuator
    was in POSITION mode; FORCE setpoints are `*_planned_*` since version 1), so the trial's
    commands can be sent again. `trial_divergences` holds, per glove trial, the RMS
    difference per actuator between the glove's measured position and force and the
    simulation's replay of the same commands on the patient's identified hand (`hand_id`;
    NULL: the default hand), over `n_samples` periods: a change in the hand or a worn glove
    shows as a growing figure."""
    for c in PLANNED_POSITION_COLUMNS:
        db.execute(f"ALTER TABLE samples ADD COLUMN {c} REAL")
    figures = "\n".join(f"  {c} REAL NOT NULL CHECK ({c} >= 0),"
                        for a in ACTUATORS for c in (position_rms_col(a), force_rms_col(a)))
    db.executescript(f"""
CREATE TABLE trial_divergences (
  trial_id INTEGER PRIMARY KEY REFERENCES trials(id),
  hand_id INTEGER REFERENCES hand_identifications(id),
  n_samples INTEGER NOT NULL CHECK (n_samples > 0),
{figures}
  created_at TEXT NOT NULL
);
""")


def _v11_named_operators(db: sqlite_utils.Database) -> None:
    """Named operators (issue 21): each therapist and engineer has an account, its secret
    kept only as a scrypt hash (`sessions.store_operators`); a disabled account keeps its
    name on what it did. Every trial and event names who was signed in and in control
    (NULL: recorded before this version, or by the machine alone, like dropped samples);
    sessions, calibrations, hands, verdicts, protocols and patient changes named them
    already. Sign-ins, sign-outs and refused roles join the security log."""
    _rebuild(db, "security_events",
             {f"CHECK (kind IN {_in(SECURITY_EVENT_KINDS_V5)})":
              f"CHECK (kind IN {_in(SECURITY_EVENT_KINDS)})"})
    db.executescript(f"""
CREATE TABLE operators (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL UNIQUE COLLATE NOCASE CHECK (length(name) BETWEEN 1 AND 64),
  role TEXT NOT NULL CHECK (role IN {_in(OPERATOR_ROLES)}),
  secret_hash TEXT NOT NULL CHECK (secret_hash LIKE 'scrypt$%'),
  created_at TEXT NOT NULL,
  disabled_at TEXT
);
ALTER TABLE trials ADD COLUMN operator TEXT CHECK (operator <> '');
ALTER TABLE events ADD COLUMN operator TEXT CHECK (operator <> '');
""")


def _v12_station_events(db: sqlite_utils.Database) -> None:
    """The station's own events, outside any session (`session_id` NULL): a cable pulled, a
    Stop pressed, a calibration or hand identification begun while no session is open
    (sessions open with a patient's first grasp). Before, they were only printed to the
    console log, and an alarm among them could not be acknowledged on the record."""
    _rebuild(db, "events", {"session_id INTEGER NOT NULL REFERENCES sessions(id)":
                            "session_id INTEGER REFERENCES sessions(id)"})


def _v13_hand_rest_angles(db: sqlite_utils.Database) -> None:
    """Where the identified hand's fingers rest (rad: the MCP, and the PIP and DIP), which the
    fit took their springs' stiffness about (`HandIdentification.finger_rest_rad`). Every
    identification stored before was fitted about full extension, 0 rad, which the default
    keeps exact."""
    db.executescript("".join(
        f"ALTER TABLE hand_identifications ADD COLUMN {f} REAL NOT NULL DEFAULT 0"
        f" CHECK ({f} >= 0 AND {f} <= {HAND_REST_MAX_RAD!r});\n" for f in HAND_REST_FIELDS))


MIGRATIONS: tuple[Migration, ...] = (_v1_base, _v2_review, _v3_patient_audit,
                                     _v4_exact_time_nulls_lookups, _v5_security_events,
                                     _v6_trial_verdicts, _v7_exercise_protocols,
                                     _v8_hand_identifications, _v9_patient_archive,
                                     _v10_replay_divergence, _v11_named_operators,
                                     _v12_station_events, _v13_hand_rest_angles)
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
    # Off while tables are rebuilt (it cannot change inside a transaction); every step checks
    # the foreign keys itself before it commits.
    fk_on = bool(next(db.query("PRAGMA foreign_keys"))["foreign_keys"])
    db.conn.execute("PRAGMA foreign_keys = OFF")
    try:
        for version in range(current + 1, target + 1):
            if _migrate_step(db, version):
                applied.append(version)
        if schema_version(db) >= LOOKUPS_VERSION:
            sync_lookups(db)
    finally:
        db.conn.execute(f"PRAGMA foreign_keys = {'ON' if fk_on else 'OFF'}")
    return applied


def _migrate_step(db: sqlite_utils.Database, version: int) -> bool:
    """One migration and its version bump in one transaction; False if already applied."""
    db.conn.execute("BEGIN IMMEDIATE")
    try:
        if schema_version(db) >= version:  # another process migrated meanwhile
            db.conn.execute("COMMIT")
            return False
        MIGRATIONS[version - 1](db)
        broken = list(db.query("PRAGMA foreign_key_check"))
        if broken:
            raise SchemaError(f"migration to version {version} broke foreign keys: {broken[:3]}")
        db.conn.execute(f"PRAGMA user_version = {int(version)}")
        db.conn.execute("COMMIT")
    except BaseException:
        if db.conn.in_transaction:
            db.conn.execute("ROLLBACK")
        raise
    return True


LOOKUPS_VERSION = 4
"""The schema version that added the `modes` and `faults` tables."""


def lookup_rows() -> dict[str, list[tuple[int, str]]]:
    """The `modes` and `faults` tables' rows, from `glove.device.Mode` and `Fault`."""
    flags = sorted(int(f) for f in Fault if int(f).bit_count() == 1)
    return {"modes": sorted((int(m), m.name) for m in Mode),
            "faults": [(bit, Fault(bit).name or "") for bit in flags]}


def sync_lookups(db: sqlite_utils.Database) -> None:
    """Make `modes` and `faults` hold exactly the enums' members (written only if they
    differ, so opening a store does not write every time)."""
    key = {"modes": "value", "faults": "bit"}
    wanted = lookup_rows()
    stored = {t: [(r[key[t]], r["name"]) for r in db.query(f"SELECT * FROM {t} ORDER BY 1")]
              for t in wanted}
    if stored == wanted:
        return
    db.conn.execute("BEGIN IMMEDIATE")
    try:
        for table, rows in wanted.items():
            db.execute(f"DELETE FROM {table}")
            db.conn.executemany(f"INSERT INTO {table} ({key[table]}, name) VALUES (?, ?)", rows)
        db.conn.execute("COMMIT")
    except BaseException:
        if db.conn.in_transaction:
            db.conn.execute("ROLLBACK")
        raise

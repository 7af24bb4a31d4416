"""Export a session or a patient to CSV (or Parquet, with pyarrow) for review and research.

One file per table (patients, patient_changes, gloves, calibrations, sessions, session_calibrations, trials,
trial_verdicts, samples, events), with the database's column names, which carry their units
(`index_force_n`, `thumb_cmc_torque_nm`, `t_s`, ...). `columns.csv` lists every column's
unit and `export.json` the scope, schema version and row counts. Samples also get
`fault_names`, the decoded fault flags. Sample time `t_s` is exact (`t_us` / 1e6, see
`sessions.schema`), and absent values are empty fields (NULL), so `pandas.read_csv` with its
defaults reads NaN exactly where the database holds NULL.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import sqlite_utils

from glove.device import Fault
from sessions import validate as v
from sessions.db import utc_now
from sessions.private_files import private_dir, private_file
from sessions.schema import SCHEMA_VERSION
from sessions.store import SessionStore

ExportFormat = Literal["csv", "parquet"]
TABLES: tuple[str, ...] = ("patients", "patient_changes", "gloves", "calibrations", "sessions",
                           "session_calibrations", "trials", "trial_verdicts", "samples",
                           "events", "protocol_runs", "protocol_repetitions",
                           "hand_identifications", "trial_divergences")
BATCH_ROWS = 50_000
REDACTED = "(redacted)"

# Column-name suffix to unit, longest suffix first.
_UNITS: tuple[tuple[str, str], ...] = (
    ("_nms_per_rad", "N·m·s/rad"), ("_nm_per_rad", "N·m/rad"),
    ("_torque_max_nm", "N·m"), ("_force_max_n", "N"), ("_rad_s", "rad/s"), ("_m_s", "m/s"),
    ("_nm", "N·m"), ("_n", "N"), ("_rad", "rad"), ("_frac", "fraction (0-1)"),
    ("_pct", "%"), ("_us", "µs"), ("_s", "s"), ("_m", "m"), ("_at", "ISO 8601 UTC"),
    ("_mode", "glove.device.Mode (0 off, 1 force, 2 position, 3 release)"),
)
_SPECIAL_UNITS = {"faults": "glove.device.Fault bit flags", "max_error": "see error_unit",
                  "fault_names": "glove.device.Fault names, '|'-separated (UNKNOWN_0x...: bits"
                                 " it does not name)"}


def column_unit(column: str) -> str:
    if column in _SPECIAL_UNITS:
        return _SPECIAL_UNITS[column]
    return next((u for suffix, u in _UNITS if column.endswith(suffix)), "")


def fault_names(bits: int | None) -> str:
    """The names of the fault flags set in `bits`, '|'-separated; bits no `Fault` names (a
    newer firmware's) end it as UNKNOWN_0x..., never silently dropped."""
    if not bits:
        return ""
    names = [f.name or "" for f in Fault if f and f & bits]
    unknown = int(bits) & ~sum(int(f) for f in Fault)
    return "|".join([*names, *([f"UNKNOWN_{unknown:#x}"] if unknown else [])])


def have_parquet() -> bool:
    return importlib.util.find_spec("pyarrow") is not None


@dataclass(frozen=True)
class Scope:
    """Which rows to export: one session, or all sessions of one patient."""

    kind: Literal["session", "patient"]
    session_sql: str          # a subquery of the session ids in scope
    patient_sql: str          # a subquery of the patient ids in scope
    params: tuple[Any, ...]   # one parameter, used by both subqueries
    label: str


def session_scope(store: SessionStore, session_id: int) -> Scope:
    session = store.get_session(session_id)
    return Scope("session", "SELECT id FROM sessions WHERE id = ?",
                 "SELECT patient_id FROM sessions WHERE id = ?", (session.id,),
                 f"session {session.id}")


def patient_scope(store: SessionStore, patient_code: str) -> Scope:
    patient = store.get_patient(patient_code)
    return Scope("patient", "SELECT id FROM sessions WHERE patient_id = ?",
                 "SELECT id FROM patients WHERE id = ?", (patient.id,),
                 f"patient {patient.code}")


def _where(table: str, scope: Scope) -> str:
    s, p = scope.session_sql, scope.patient_sql
    return {
        "patients": f"id IN ({p})",
        "patient_changes": f"patient_id IN ({p})",
        "hand_identifications": f"patient_id IN ({p})",
        "gloves": f"id IN (SELECT glove_id FROM sessions WHERE id IN ({s}))",
        "calibrations": "id IN (SELECT calibration_id FROM session_calibrations"
                        f" WHERE session_id IN ({s}))",
        "sessions": f"id IN ({s})",
        "session_calibrations": f"session_id IN ({s})",
        "trials": f"session_id IN ({s})",
        "samples": f"trial_id IN (SELECT id FROM trials WHERE session_id IN ({s}))",
        "trial_verdicts": f"trial_id IN (SELECT id FROM trials WHERE session_id IN ({s}))",
        "trial_divergences": f"trial_id IN (SELECT id FROM trials WHERE session_id IN ({s}))",
        "events": f"session_id IN ({s})",
        "protocol_runs": f"session_id IN ({s})",
        "protocol_repetitions": "protocol_run_id IN (SELECT id FROM protocol_runs"
                                f" WHERE session_id IN ({s}))",
    }[table]


def _columns(db: sqlite_utils.Database, table: str) -> list[tuple[str, str]]:
    """(name, declared type) of a table's columns (generated ones too, as `SELECT *`
    returns them), plus the derived ones export adds."""
    cols = [(r["name"], r["type"]) for r in db.query(f"PRAGMA table_xinfo({table})")
            if r["hidden"] in (0, 2, 3)]
    if table == "samples":
        cols.append(("fault_names", "TEXT"))
    return cols


def _redact(table: str, columns: list[str], row: list[Any]) -> None:
    """Blank free-text notes (which might name someone) for an export that leaves the clinic."""
    if table in ("patients", "sessions"):
        row[columns.index("notes")] = ""
    elif table == "trial_verdicts":
        row[columns.index("note")] = ""
    elif table == "patient_changes" and row[columns.index("field")] == "notes":
        row[columns.index("old_value")] = row[columns.index("new_value")] = REDACTED
    elif table == "events" and row[columns.index("kind")] == "note":
        row[columns.index("detail")] = REDACTED   # a note's text is free text too


def _rows(db: sqlite_utils.Database, table: str, scope: Scope, *, include_notes: bool = True
          ) -> Iterator[list[Any]]:
    order = {"samples": "trial_id, t_us, id", "trial_verdicts": "trial_id",
             "trial_divergences": "trial_id",
             "protocol_repetitions": "trial_id",
             "session_calibrations": "session_id, calibration_id"}.get(table, "id")
    cur = db.conn.execute(f"SELECT * FROM {table} WHERE {_where(table, scope)} ORDER BY {order}",
                          scope.params)
    columns = [d[0] for d in cur.description]
    faults_at = columns.index("faults") if table == "samples" else -1
    while batch := cur.fetchmany(BATCH_ROWS):
        for row in batch:
            out = list(row)
            if not include_notes:
                _redact(table, columns, out)
            if faults_at >= 0:
                out.append(fault_names(row[faults_at]))
            yield out


def _write_csv(path: Path, header: Sequence[str], rows: Iterator[list[Any]]) -> int:
    n = 0
    with private_file(path).open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:  # floats are written with repr: they read back exactly
            w.writerow(row)
            n += 1
    return n


def _write_parquet(path: Path, columns: Sequence[tuple[str, str]],
                   rows: Iterator[list[Any]]) -> int:
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {"INTEGER": pa.int64(), "REAL": pa.float64(), "TEXT": pa.string()}
    schema = pa.schema([pa.field(name, types.get(t.upper(), pa.string()),
                                 metadata={"unit": column_unit(name)})
                        for name, t in columns])
    n = 0
    with pq.ParquetWriter(private_file(path), schema) as writer:
        batch: list[list[Any]] = []
        for row in rows:
            batch.append(row)
            if len(batch) >= BATCH_ROWS:
                writer.write_table(pa.Table.from_pylist(
                    [dict(zip(schema.names, r, strict=True)) for r in batch], schema=schema))
                n, batch = n + len(batch), []
        writer.write_table(pa.Table.from_pylist(
            [dict(zip(schema.names, r, strict=True)) for r in batch], schema=schema))
        n += len(batch)
    return n


def export(store: SessionStore, out_dir: str | Path, *, session_id: int | None = None,
           patient_code: str | None = None, fmt: ExportFormat = "csv",
           include_notes: bool = True, exported_by: str) -> dict[str, Path]:
    """Write one file per table for a session or a patient into out_dir; returns the files
    by table (plus "columns" and "manifest", which names who exported them: `exported_by`).
    Exactly one of session_id, patient_code.
    include_notes=False blanks the free-text notes of patients and sessions (and their
    change history), of trial verdicts and of note events, for data that leaves the
    clinic."""
    if (session_id is None) == (patient_code is None):
        raise v.fail("export scope", "give exactly one of a session id or a patient code")
    fmt = v.choice("format", fmt, ("csv", "parquet"))  # type: ignore[assignment]
    exported_by = v.text("exported_by", exported_by)
    if fmt == "parquet" and not have_parquet():
        raise v.fail("format", "parquet export needs pyarrow: pip install 'exoglove[parquet]'")
    scope = (session_scope(store, session_id) if session_id is not None
             else patient_scope(store, patient_code))  # type: ignore[arg-type]
    out = Path(out_dir).expanduser()
    other = "parquet" if fmt == "csv" else "csv"
    if stale := sorted(t for t in TABLES if (out / f"{t}.{other}").exists()):
        # This export rewrites its own format's files; the other format's would stay
        # beside them, another patient's maybe, under this export's manifest.
        raise v.fail("export folder", f"{out} holds an earlier {other} export "
                                      f"({stale[0]}.{other}, ...): choose another folder, "
                                      "or remove those files first")
    names = [f"{t}.{fmt}" for t in TABLES] + ["columns.csv", "export.json"]
    if odd := [n for n in names if (out / n).exists() and not (out / n).is_file()]:
        raise v.fail("export folder", f"{out / odd[0]} is not a file: choose another folder")
    out = private_dir(out)   # 0700; every file in it 0600
    # Written whole beside the folder's files first, then moved in: a failed export (a read
    # error, a full disk) leaves an earlier export there as it was, never a mix of the two.
    staging = Path(tempfile.mkdtemp(prefix=".export-", dir=out))
    try:
        staged = _write_all(store, staging, scope, fmt, include_notes, exported_by)
        (out / "export.json").unlink(missing_ok=True)   # no manifest over a part-moved folder
        files = {key: out / path.name for key, path in staged.items()}
        for key, path in staged.items():   # the manifest last
            os.replace(path, files[key])
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return files


def _write_all(store: SessionStore, out: Path, scope: Scope, fmt: ExportFormat,
               include_notes: bool, exported_by: str) -> dict[str, Path]:
    """Every table's file, then columns.csv and the manifest, into `out`."""
    files: dict[str, Path] = {}
    counts: dict[str, int] = {}
    units: list[tuple[str, str, str]] = []
    with store.reading() as db:  # one snapshot: tables agree with each other
        for table in TABLES:
            cols = _columns(db, table)
            units += [(table, name, column_unit(name)) for name, _ in cols]
            path = out / f"{table}.{fmt}"
            rows = _rows(db, table, scope, include_notes=include_notes)
            counts[table] = (_write_csv(path, [c for c, _ in cols], rows) if fmt == "csv"
                             else _write_parquet(path, cols, rows))
            files[table] = path
    files["columns"] = out / "columns.csv"
    _write_csv(files["columns"], ["table", "column", "unit"], iter(map(list, units)))
    files["manifest"] = out / "export.json"
    private_file(files["manifest"]).write_text(json.dumps({
        "scope": scope.label, "format": fmt, "exported_at": utc_now(),
        "exported_by": exported_by,
        "notes_included": include_notes,
        "schema_version": SCHEMA_VERSION, "rows": counts}, indent=2) + "\n", encoding="utf-8")
    return files

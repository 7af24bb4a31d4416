"""Browse a session database read-only in a web browser, with Datasette.

    python -m sessions.browse --db ~/.local/share/exoglove/sessions.db   # then open the URL

Datasette (`pip install 'exoglove[browse]'`) serves every table and view as HTML, JSON and
CSV, with SQL queries (SELECT only). It is started with `--immutable`: SQLite opens the file
with `immutable=1` (read-only, no locks) and Datasette refuses every write. Column
descriptions carry the units of `sessions.export.column_unit`.

Immutable mode must not meet a file that changes. A database another process has open (the
app recording) has an unmerged `-wal` file; browse refuses it unless `--snapshot` is given,
which serves a consistent copy taken with SQLite's backup API instead.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sqlite3
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

from sessions.db import DEFAULT_DB_PATH
from sessions.export import column_unit

DEFAULT_PORT = 8001
TABLE_DESCRIPTIONS = {
    "patients": "Pseudonymous patients and their per-actuator force and range limits.",
    "patient_changes": "Who changed a patient's limits, hand side or notes, when, from what.",
    "gloves": "Gloves by identity; firmware_version is NULL for the simulation.",
    "calibrations": "Fitted calibrations, versioned per glove and kind; one active per kind.",
    "sessions": "A patient's sitting on a glove.",
    "session_calibrations": "The calibrations each session used.",
    "trials": "Grasp attempts; device_t0_us is the device clock at the first sample.",
    "samples": "One row per control period; t_us (exact, integer) and t_s count from the "
               "trial's first sample.",
    "events": "Safety stops, faults, operator actions, lost links, dropped samples.",
    "modes": "Names of the *_mode integers (glove.device.Mode).",
    "faults": "Names of the faults bit flags (glove.device.Fault).",
    "sample_faults": "One row per fault flag raised in a sample.",
    "event_faults": "One row per fault flag of an event.",
    "samples_named": "Samples with mode and fault names decoded.",
    "security_events": "Refused web requests, wrong access codes, lock-outs and forged "
                       "messages (never a code), with the source address.",
    "trial_verdicts": "The therapist's verdict on a glove trial: held, partly or dropped, "
                      "pain and fatigue 0-10 if asked, a note; one per trial.",
    "protocol_runs": "Exercise protocols as prescribed (repetitions, sets, hold and rest for "
                     "one grasp and object), who started each and how it ended.",
    "protocol_repetitions": "Which trial was which repetition of which set of a protocol run.",
    "hand_identifications": "A patient's identified hand, a version per run: joint stiffness "
                            "and damping with their 95 % intervals, or why the run failed; "
                            "one active per patient (the hand previews use).",
    "operators": "Therapists' and engineers' accounts: name, role, when made or disabled; "
                 "secret_hash is a scrypt hash, never the secret.",
    "trial_divergences": "Per glove trial, how far the glove's measured position and force "
                         "departed from the simulation's replay of the same commands on the "
                         "patient's identified hand (RMS per actuator).",
}


def wal_pending(db_path: Path) -> bool:
    """True if the database has a non-empty write-ahead log (another process has it open,
    or one crashed before merging it)."""
    wal = Path(f"{db_path}-wal")
    return wal.is_file() and wal.stat().st_size > 0


def metadata(db_path: Path) -> dict[str, Any]:
    """Datasette metadata: a title and, per table, a description and its columns' units."""
    conn = sqlite3.connect(f"file:{quote(str(db_path.resolve()))}?immutable=1", uri=True)
    try:
        names = [r[0] for r in conn.execute(
            "SELECT name FROM sqlite_master WHERE type IN ('table', 'view')"
            " AND name NOT LIKE 'sqlite_%' ORDER BY name")]
        tables: dict[str, Any] = {}
        for name in names:
            cols = [r[1] for r in conn.execute(f"PRAGMA table_xinfo({name})")]
            units = {c: column_unit(c) for c in cols if column_unit(c)}
            tables[name] = {"description": TABLE_DESCRIPTIONS.get(name, ""),
                            "columns": units}
    finally:
        conn.close()
    return {"title": "ExoGlove sessions (read-only)",
            "description": "Absent values are NULL. Units are in the column names and "
                           "descriptions; see sessions/schema.py.",
            "databases": {db_path.stem: {"tables": tables}}}


@contextlib.contextmanager
def served_file(db_path: Path, snapshot: bool) -> Iterator[Path]:
    """The file to serve: the database itself, or (snapshot) a consistent copy of it."""
    if not snapshot:
        if wal_pending(db_path):
            raise SystemExit(f"{db_path}: another process has it open (its -wal file is not "
                             "empty); close it first, or pass --snapshot to browse a copy")
        yield db_path
        return
    with tempfile.TemporaryDirectory(prefix="exoglove-browse-") as tmp:
        copy = Path(tmp) / db_path.name
        src = sqlite3.connect(f"file:{quote(str(db_path.resolve()))}?mode=ro", uri=True)
        dst = sqlite3.connect(copy)
        try:
            src.backup(dst)
        finally:
            dst.close()
            src.close()
        yield copy


def datasette_args(db_path: Path, metadata_path: Path, *, host: str, port: int
                   ) -> list[str]:
    """`datasette` command-line arguments that serve `db_path` immutable with metadata."""
    return ["serve", "--immutable", str(db_path), "--metadata", str(metadata_path),
            "--host", host, "--port", str(port), "--setting", "sql_time_limit_ms", "5000"]


def serve(db_path: Path, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
          snapshot: bool = False) -> int:
    """Serve the database read-only until interrupted (in this process, so stopping it
    stops the server and removes any snapshot)."""
    try:
        from datasette.cli import cli  # optional: the browse extra
    except ImportError:
        print("browsing needs Datasette: pip install 'exoglove[browse]'", file=sys.stderr)
        return 2
    with served_file(db_path, snapshot) as served, \
            tempfile.TemporaryDirectory(prefix="exoglove-browse-") as tmp:
        meta = Path(tmp) / "metadata.json"
        meta.write_text(json.dumps(metadata(served), indent=2), encoding="utf-8")
        print(f"browsing {served} read-only at http://{host}:{port}/", flush=True)
        try:
            cli.main(datasette_args(served, meta, host=host, port=port),
                     prog_name="datasette", standalone_mode=False)
        except KeyboardInterrupt:
            pass
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sessions.browse", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", type=Path, default=DEFAULT_DB_PATH.expanduser())
    ap.add_argument("--host", default="127.0.0.1",
                    help="address to listen on (default: this machine only)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT)
    ap.add_argument("--snapshot", action="store_true",
                    help="serve a consistent copy (for a database the app has open)")
    args = ap.parse_args(argv)
    db_path = args.db.expanduser()
    if not db_path.is_file():
        print(f"{db_path}: no session database there", file=sys.stderr)
        return 2
    return serve(db_path, host=args.host, port=args.port, snapshot=args.snapshot)


if __name__ == "__main__":
    sys.exit(main())

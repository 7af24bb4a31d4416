"""`exoglove export`: write a session or a patient's sessions to CSV or Parquet."""

from __future__ import annotations

import argparse
import json

from app.config import login_name
from sessions.export import export, have_parquet
from sessions.store import DEFAULT_DB_PATH, SessionStore


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export", help="export a session or a patient to CSV or Parquet",
        description="Export one session, or every session of one patient, as one file per "
                    "table; column names carry units (index_force_n, t_s, ...).")
    p.add_argument("--db", default=str(DEFAULT_DB_PATH),
                   help=f"session database (default: {DEFAULT_DB_PATH}, or $EXOGLOVE_DB)")
    scope = p.add_mutually_exclusive_group(required=True)
    scope.add_argument("--session", type=int, metavar="ID", help="one session, by id")
    scope.add_argument("--patient", metavar="CODE", help="every session of a patient")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the files")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv",
                   help="file format (parquet needs pyarrow"
                        f"{'' if have_parquet() else ', not installed'})")
    p.add_argument("--no-notes", action="store_true",
                   help="blank free-text patient and session notes (for data leaving the clinic)")
    p.add_argument("--operator", default=None, metavar="NAME",
                   help="who exports, named in the export's manifest (the login name by "
                        "default)")
    p.set_defaults(func=run_export)


def run_export(args: argparse.Namespace) -> int:
    with SessionStore(args.db, readonly=True) as store:
        files = export(store, args.out, session_id=args.session, patient_code=args.patient,
                       fmt=args.format, include_notes=not args.no_notes,
                       exported_by=args.operator or login_name())
    rows = json.loads(files["manifest"].read_text(encoding="utf-8"))["rows"]
    for table, path in files.items():
        print(f"{path}" + (f"  ({rows[table]} rows)" if table in rows else ""))
    return 0

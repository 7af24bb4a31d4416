"""`exoglove operator`: the station's accounts (therapists and engineers) in the session
database. Whoever runs it needs write access to the database file, which only the service
account has (sessions.private_files), so this is the one way in that needs no account.

    exoglove operator add "A. Engineer" --role engineer     # asks for the password twice
    exoglove operator add "T. Therapist" --role therapist --secret-file pw.txt
    exoglove operator list
    exoglove operator set-secret "T. Therapist"
    exoglove operator disable "T. Therapist"

A password is read from a file (its first line) or typed at a prompt that does not echo it;
never from the command line, where other users and the shell's history would see it.
"""

from __future__ import annotations

import argparse
import getpass
import sys
from pathlib import Path

from sessions.errors import SessionStoreError
from sessions.private_files import private_dir
from sessions.schema import OPERATOR_ROLES
from sessions.store import DEFAULT_DB_PATH, SessionStore


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("operator", help="add, list or disable operator accounts",
                              description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--db", default=str(DEFAULT_DB_PATH),
                   help=f"session database (default: {DEFAULT_DB_PATH}, or $EXOGLOVE_DB)")
    verbs = p.add_subparsers(dest="verb", required=True, metavar="VERB")
    add = verbs.add_parser("add", help="a new account")
    add.add_argument("name")
    add.add_argument("--role", required=True, choices=OPERATOR_ROLES,
                     help="engineers may also calibrate the glove")
    add.add_argument("--secret-file", metavar="FILE",
                     help="read the password from FILE's first line (else it is asked for)")
    verbs.add_parser("list", help="the accounts and their roles")
    change = verbs.add_parser("set-secret", help="a new password for an account")
    change.add_argument("name")
    change.add_argument("--secret-file", metavar="FILE")
    off = verbs.add_parser("disable", help="the account can no longer sign in")
    off.add_argument("name")
    p.set_defaults(func=run_operator)


def _secret(path: str | None) -> str:
    if path:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
        if not lines or not lines[0]:
            raise SessionStoreError(f"secret: {path} has no password on its first line")
        return lines[0]
    if not sys.stdin.isatty():
        raise SessionStoreError("secret: no terminal to ask on; give --secret-file FILE")
    first = getpass.getpass("Password: ")
    if getpass.getpass("Password again: ") != first:
        raise SessionStoreError("secret: the two passwords differ")
    return first


def run_operator(args: argparse.Namespace) -> int:
    try:
        private_dir(Path(args.db).expanduser().parent)
        with SessionStore(args.db) as store:
            if args.verb == "add":
                op = store.add_operator(args.name, args.role, _secret(args.secret_file))
                print(f"added {op.name} ({op.role})")
            elif args.verb == "set-secret":
                op = store.set_operator_secret(args.name, _secret(args.secret_file))
                print(f"new password for {op.name}")
            elif args.verb == "disable":
                op = store.disable_operator(args.name)
                print(f"disabled {op.name}: it can no longer sign in")
            else:
                ops = store.operators(include_disabled=True)
                for op in ops:
                    off = f"  disabled {op.disabled_at}" if op.disabled_at else ""
                    print(f"{op.name}\t{op.role}\tsince {op.created_at}{off}")
                if not ops:
                    print("no accounts: add one with exoglove operator add NAME --role "
                          "engineer")
    except SessionStoreError as exc:
        print(f"exoglove operator: {exc}", file=sys.stderr)
        return 2
    return 0

"""`exoglove serve`: the browser app (simulated glove by default)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the browser app",
                       description="Serve the ExoGlove app. On 127.0.0.1 (the default) only "
                                   "this machine can open it; any other --host needs an "
                                   "access code (see README, 'Serving on a network').")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (moves up if taken)")
    p.add_argument("--db", default=str(Path("~/.local/share/exoglove/sessions.db").expanduser()),
                   help="session database file (SQLite)")
    p.add_argument("--glove", default=None,
                   help="connect a glove at start: 'emulator' or a serial port such as "
                        "/dev/ttyACM0 (it never moves until a grasp is started)")
    p.add_argument("--access-code-file", default=None,
                   help="file holding the access code (or set EXOGLOVE_ACCESS_CODE)")
    p.add_argument("--operator", default=os.environ.get("USER", "therapist"),
                   help="operator name recorded with sessions")
    p.add_argument("--params", default=None, help="glove parameter file (TOML)")
    p.add_argument("--policy", default=None, help="policy checkpoint (default: the shipped one)")
    p.add_argument("--trial-seconds", type=float, default=4.0, help="length of one grasp")
    p.set_defaults(func=_run)


def _access_code(path: str | None) -> str | None:
    if path:
        code = Path(path).read_text(encoding="utf-8").strip()
        if not code:
            raise ValueError(f"--access-code-file {path} is empty")
        return code
    return os.environ.get("EXOGLOVE_ACCESS_CODE") or None


def _run(args: argparse.Namespace) -> int:
    from app.app import AppConfig, run_app  # heavy (viser, MuJoCo, torch): only when serving

    run_app(AppConfig(host=args.host, port=args.port, db_path=args.db, glove=args.glove,
                      access_code=_access_code(args.access_code_file), operator=args.operator,
                      params_path=args.params, policy_path=args.policy,
                      trial_duration_s=args.trial_seconds))
    return 0

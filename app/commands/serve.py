"""`exoglove serve`: the browser app (simulated glove by default)."""

from __future__ import annotations

import argparse

from app.app import AppConfig, run_app


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the browser app")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (moves up if taken)")
    p.add_argument("--params", default=None, help="glove parameter file (TOML)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    run_app(AppConfig(host=args.host, port=args.port, params_path=args.params))
    return 0

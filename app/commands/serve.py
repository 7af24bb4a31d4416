"""`exoglove serve`: the browser app (simulated glove by default).

Its options are built from `AppConfig`'s fields that carry a `cli(...)` marker
(app/config.py), so each default is written once, there. The access code is the one option
that is not a field as such: it is read from a file or $EXOGLOVE_ACCESS_CODE, never typed.
"""

from __future__ import annotations

import argparse
import os
import types
import typing
from dataclasses import MISSING, Field, fields
from pathlib import Path
from typing import Any

from app.config import CLI_FLAG, CLI_HELP, AppConfig

_PARSERS: dict[type, type] = {str: str, int: int, float: float}


def _cli_fields() -> list[Field[Any]]:
    return [f for f in fields(AppConfig) if CLI_FLAG in f.metadata]


def _parse_type(annotation: object, name: str) -> type:
    """The argparse type of a field annotated T or T | None (T: str, int or float)."""
    if isinstance(annotation, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        annotation = args[0] if len(args) == 1 else None
    if not isinstance(annotation, type) or annotation not in _PARSERS:
        raise TypeError(f"AppConfig.{name}: no command-line type for {annotation!r}")
    return _PARSERS[annotation]


def _default(f: Field[Any]) -> object:
    if f.default_factory is not MISSING:
        return f.default_factory()
    return None if f.default is MISSING else f.default


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the browser app",
                       description="Serve the ExoGlove app. On 127.0.0.1 (the default) only "
                                   "this machine can open it; any other --host needs an "
                                   "access code (see README, 'Serving on a network').")
    hints = typing.get_type_hints(AppConfig)
    for f in _cli_fields():
        default = _default(f)
        shown = "" if default is None else f" (default: {default})"
        flag = f.metadata[CLI_FLAG]
        if hints[f.name] == tuple[str, ...]:   # repeatable: each use adds one
            p.add_argument(flag, dest=f.name, action="append", default=None, type=str,
                           metavar=flag.removeprefix("--").replace("-", "_").upper(),
                           help=f.metadata[CLI_HELP])
            continue
        p.add_argument(flag, dest=f.name, default=default,
                       metavar=flag.removeprefix("--").replace("-", "_").upper(),
                       type=_parse_type(hints[f.name], f.name),
                       help=f.metadata[CLI_HELP] + shown)
    p.add_argument("--access-code-file", default=None,
                   help="file holding the access code (or set EXOGLOVE_ACCESS_CODE)")
    p.add_argument("--demo", action="store_true",
                   help="simulation only, on a throw-away database deleted at exit, with no "
                        "sign-in: to show the app, never for a patient")
    p.set_defaults(func=_run)


def _access_code(path: str | None) -> str | None:
    if path:
        code = Path(path).read_text(encoding="utf-8").strip()
        if not code:
            raise ValueError(f"--access-code-file {path} is empty")
        return code
    return os.environ.get("EXOGLOVE_ACCESS_CODE") or None


def _value(f: Field[Any], args: argparse.Namespace) -> Any:
    """The parsed option; a repeatable one as a tuple (its default if never given)."""
    value = getattr(args, f.name)
    if isinstance(_default(f), tuple):
        return _default(f) if value is None else tuple(value)
    return value


def config_from_args(args: argparse.Namespace) -> AppConfig:
    """The AppConfig the parsed options describe."""
    values = {f.name: _value(f, args) for f in _cli_fields()}
    return AppConfig(**values, access_code=_access_code(args.access_code_file),
                     demo=bool(getattr(args, "demo", False)))


def _run(args: argparse.Namespace) -> int:
    from app.wiring import run_app  # heavy (viser, MuJoCo, torch): only when serving

    run_app(config_from_args(args))
    return 0

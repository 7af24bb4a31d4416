"""Builds the app once from its settings: parameters, access gate, store, recorder, devices
(with the policy) and the viser server behind its web guard, then the app around them.

The one place that wires the parts (`exoglove serve` calls `run_app`; tests and benches call
`build_app`). If a part cannot be built (a bad database path, parameter file or policy), the
ones built before it are closed again and the error names what was wrong.
"""

from __future__ import annotations

import signal
import tempfile
import threading
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path

from app.access import AccessGate
from app.app import ExoGloveApp
from app.config import AppConfig
from app.core import Parts
from app.devices import DeviceHub
from app.server import start_server
from app.stop_bar import StopDoor
from app.web_guard import GuardPolicy, WebGuard
from glove.limits import limits_of
from glove.params import default_params, load_params
from glove.realtime import tune_interpreter_for_latency
from sessions.private_files import private_dir
from sessions.recorder import Recorder
from sessions.store import SessionStore


def build_parts(cfg: AppConfig) -> Parts:
    """Validate `cfg` and build the app's collaborators (starts the recorder and server)."""
    cfg.validate()
    params = load_params(cfg.params_path) if cfg.params_path else default_params()
    gate = AccessGate.for_host(cfg.host, cfg.access_code)
    guard = WebGuard(GuardPolicy(cfg.host, cfg.allowed_origins))
    door = StopDoor()
    with ExitStack() as undo:
        private_dir(Path(cfg.db_path).expanduser().parent)
        store = SessionStore(cfg.db_path, limits=limits_of(params))
        undo.callback(store.close)
        recorder = Recorder(store)
        undo.callback(recorder.close)
        hub = DeviceHub(params, cfg.policy_path, cfg.emulator_hand)
        undo.callback(hub.close)
        server = start_server(cfg.host, cfg.port, guard, door)
        undo.pop_all()
    return Parts(cfg, params, gate, store, recorder, hub, server, guard, door)


def build_app(cfg: AppConfig) -> ExoGloveApp:
    """The app on freshly built parts; call `.start()` to run it, `.stop()` to end it."""
    return ExoGloveApp(build_parts(cfg))


class NoOperators(RuntimeError):
    """Nobody could sign in: the database holds no operator account."""


def run_app(cfg: AppConfig) -> None:
    """Serve until interrupted (Ctrl+C), then stop everything in order. --demo serves on a
    throw-away database (deleted at exit); otherwise someone must be able to sign in."""
    cfg.validate()
    if cfg.demo:
        with tempfile.TemporaryDirectory(prefix="exoglove-demo-") as tmp:
            _serve(replace(cfg, db_path=str(Path(tmp) / "demo.db"),
                           export_dir=str(Path(tmp) / "exports")))
        return
    _serve(cfg)


def _exit_on_signal(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


def _serve(cfg: AppConfig) -> None:
    app = build_app(cfg)
    if not cfg.demo and not app.store.operators():
        app.stop()
        raise NoOperators(
            f"{cfg.db_path} has no operator account, so nobody could sign in. Add one "
            f"first: exoglove operator add NAME --role engineer --db {cfg.db_path} (or "
            "serve --demo to show the app on the simulation)")
    tune_interpreter_for_latency()
    # A service manager stops with SIGTERM: stop in order (the glove opened, the store and
    # a demo's throw-away database closed and deleted), as for Ctrl+C.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    # Inside the try from the start: a signal that lands right after the announcement (a
    # service manager, a test) still stops in order. Outside it, the app was never stopped
    # and a second SIGTERM, during the interpreter's exit, killed the process.
    try:
        app.start()
        print(f"ExoGlove running at http://{cfg.host}:{app.port}  (Ctrl+C to stop)",
              flush=True)
        threading.Event().wait()
    finally:
        # Stopping in order takes seconds: a second Ctrl+C or SIGTERM must not cut it short.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        app.stop()

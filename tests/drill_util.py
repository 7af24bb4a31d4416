"""Helpers for the safety drills: an app on the emulated glove, a running glove trial, and
what the store logged. Requests are submitted as internal ones (client_id -1), which is how
the app itself starts a glove given on the command line."""

from __future__ import annotations

import datetime as dt
import itertools
import os
from dataclasses import dataclass, field
from pathlib import Path

from app import requests as rq
from app.app import ExoGloveApp
from app.config import AppConfig
from app.wiring import build_app
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from policy.runner import RunnerSample
from sessions.records import Event
from tests.browser_util import wait_until, with_operators

EMULATOR_ID = EmulatorConfig().device_id
PATIENT = "P-0901"


def _entry(target: int, y_max: float) -> dict[str, object]:
    """A stored table entry holding the firmware's nominal line (stall current -> force)."""
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return {"model": "linear", "table_target": target, "table_x": [0.0, 0.75],
            "table_y": [0.0, y_max], "mape_pct": 10.0, "max_error": 0.5, "n_fit": 135,
            "n_validate": 90, "calibrated_at": now, "source": "safety drill stand-in"}


def store_nominal_calibration(store, identity: str = EMULATOR_ID) -> None:
    """Stand-in calibration records (RunOnGlove needs force and torque ones): the middle
    finger's current->force, shared by the linear digits, and the thumb CMC's torque."""
    store.register_glove(identity, "1.0.0")
    store.add_calibration(identity, "current_force", {"actuators": {"middle": _entry(2, 25.0)}},
                          operator="drill", mape_pct=10.0, n_fit=135, n_validate=90)
    store.add_calibration(identity, "current_torque",
                          {"actuators": {"thumb_cmc": _entry(5, 0.6)}}, operator="drill",
                          mape_pct=10.0, n_fit=135, n_validate=90)
_ports = itertools.count(8400 + (os.getpid() % 50) * 10)


def free_port() -> int:
    return next(_ports)


def make_app(tmp_path: Path, **cfg: object) -> ExoGloveApp:
    kw: dict[str, object] = {"port": free_port(), "db_path": str(tmp_path / "sessions.db"),
                             "export_dir": str(tmp_path / "exports"), "policy_path": "scripted",
                             "trial_duration_s": 12.0}
    kw.update(cfg)
    return with_operators(build_app(AppConfig(**kw))).start()  # type: ignore[arg-type]


def handle(app: ExoGloveApp, req: object) -> str:
    """Submit `req`, wait until the app has handled it, and return the message it shows."""
    app.submit(req)
    assert app.wait_idle(20.0), "the app stopped handling requests"
    return app.state.message


def start_emulator(tmp_path: Path, **cfg: object) -> EmulatorProcess:
    emu = EmulatorProcess(EmulatorConfig(**cfg))  # type: ignore[arg-type]
    emu.start()
    return emu


@dataclass
class GloveTrial:
    """A glove trial started through the app's requests, with the samples it produced."""

    app: ExoGloveApp
    samples: list[RunnerSample] = field(default_factory=list)

    @property
    def emulator(self) -> EmulatorProcess:
        emu = self.app.hub.emulator
        assert isinstance(emu, EmulatorProcess)
        return emu

    def events(self) -> list[Event]:
        sid = self.app.state.session_id
        assert sid is not None
        return self.app.store.events(session_id=sid)

    def kinds(self) -> list[str]:
        return [e.kind for e in self.events()]


def prepare_patient_and_calibration(app: ExoGloveApp, identity: str = EMULATOR_ID) -> None:
    app.submit(rq.CreatePatient(client_id=-1, code=PATIENT))
    assert app.wait_idle()
    assert app.state.patient == PATIENT, app.state.message
    store_nominal_calibration(app.store, identity)


def connect_glove(app: ExoGloveApp, port: str) -> None:
    app.submit(rq.ConnectGlove(client_id=-1, port=port))
    assert app.wait_idle(30.0)
    wait_until(lambda: app.state.glove.connected, timeout_s=20, what="glove connected")
    assert app.state.calibration.valid, app.state.calibration


def start_glove_trial(app: ExoGloveApp, port: str, grasp: str = "cylinder",
                      object_name: str = "glue_jar", min_samples: int = 5) -> GloveTrial:
    """Patient, calibration, connect, confirmed run; returns once the glove is moving."""
    prepare_patient_and_calibration(app)
    connect_glove(app, port)
    trial = GloveTrial(app)
    assert app.glove_runner is not None
    app.glove_runner.add_listener(
        lambda item: trial.samples.append(item) if isinstance(item, RunnerSample) else None)
    app.submit(rq.RunOnGlove(client_id=-1, grasp=grasp, object_name=object_name,
                             confirmed=True))
    wait_until(lambda: app.state.trial.phase == "running" and app.state.trial.source == "glove",
               timeout_s=15, what=f"glove trial running ({app.state.message})")
    wait_until(lambda: len(trial.samples) >= min_samples, timeout_s=15, what="glove moving")
    return trial


def wait_trial_ended(app: ExoGloveApp, timeout_s: float = 15.0) -> None:
    wait_until(lambda: app.state.trial.phase == "idle" and app.state.result is not None,
               timeout_s=timeout_s, what="trial ended")
    assert app.wait_idle()


def protocol_request(repetitions: int, hold_s: float, rest_s: float, **kw: object
                     ) -> rq.StartProtocol:
    """An internal, confirmed StartProtocol of the cylinder grasp of the glue jar."""
    base: dict[str, object] = {"client_id": -1, "grasp": "cylinder", "object_name": "glue_jar",
                               "repetitions": repetitions, "sets": 1, "hold_s": hold_s,
                               "rest_s": rest_s, "rest_between_sets_s": 30.0,
                               "confirmed": True}
    base.update(kw)
    return rq.StartProtocol(**base)  # type: ignore[arg-type]

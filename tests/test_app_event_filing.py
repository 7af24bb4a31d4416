"""Which session a record goes into. A session is one patient on one device: a second glove
gets its own session, and an event about the glove (its link, its calibration) is filed in
the open session only if that session is on this glove; otherwise it is the station's own.
Before, a second glove's trials went into the first glove's session, and a cable pulled
during a simulation preview was filed under the preview's trial (real parts: the app's loop,
the firmware emulator behind pseudo-terminals, SQLite)."""

from __future__ import annotations

import pytest

from app import requests as rq
from tests.browser_util import wait_until
from tests.drill_util import (
    PATIENT,
    connect_glove,
    handle,
    make_app,
    start_emulator,
    store_nominal_calibration,
)


@pytest.fixture()
def app(tmp_path):
    a = make_app(tmp_path, operator="dr-filing", realtime=True)
    assert handle(a, rq.CreatePatient(client_id=-1, code=PATIENT)) == f"Patient {PATIENT} created."
    yield a
    a.stop()


def _one_glove_trial(app) -> int:
    """A confirmed grasp on the connected glove, stopped once it runs; its trial id."""
    app.submit(rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar",
                             confirmed=True))
    wait_until(lambda: app.state.trial.phase == "running" and app.state.trial.source == "glove",
               timeout_s=20, what=f"glove trial running ({app.state.message})")
    trial = app.core.event_trial_id
    assert trial is not None
    app.stop_alarms.stop_now("127.0.0.1", "button")
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=20, what="trial stopped")
    assert app.wait_idle()
    return trial


def test_a_second_glove_gets_its_own_session(app, tmp_path):
    first = start_emulator(tmp_path, device_id="EXOGLOVE-EMU-A", link=tmp_path / "glove-a")
    second = start_emulator(tmp_path, device_id="EXOGLOVE-EMU-B", link=tmp_path / "glove-b")
    try:
        trials = []
        for emu in (first, second):
            store_nominal_calibration(app.store, emu.config.device_id)
            connect_glove(app, str(emu.config.link))
            trials.append(_one_glove_trial(app))
        a, b = (app.store.get_trial(t) for t in trials)
        assert a.session_id != b.session_id
        gloves = [app.store.get_session(t.session_id).glove_id for t in (a, b)]
        ids = {r["id"]: r["identity"] for r in app.store.db.query(
            "SELECT id, identity FROM gloves")}
        assert [ids[g] for g in gloves] == ["EXOGLOVE-EMU-A", "EXOGLOVE-EMU-B"]
    finally:
        handle(app, rq.DisconnectGlove(client_id=-1))
        first.stop()
        second.stop()


def test_a_cable_pulled_during_a_preview_is_not_filed_under_the_preview(app, tmp_path):
    emu = start_emulator(tmp_path, link=tmp_path / "glove")
    try:
        store_nominal_calibration(app.store, emu.config.device_id)
        connect_glove(app, str(emu.config.link))
        handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
        wait_until(lambda: app.runners.sim.counters.periods > 3, timeout_s=30,
                   what="the preview running")
        preview_session = app.state.session_id
        emu.unplug()
        wait_until(lambda: any(a for a in app.state.alarms), timeout_s=10,
                   what="the link-lost alarm")
        app.stop_alarms.stop_now("127.0.0.1", "button")
        wait_until(lambda: app.state.trial.phase == "idle", timeout_s=20, what="preview ended")
        app.core.recorder.flush()
        filed = [e.kind for e in app.store.events(session_id=preview_session)]
        assert "link_lost" not in filed, filed
        (lost,) = [e for e in app.store.station_events() if e.kind == "link_lost"]
        assert lost.trial_id is None and lost.id == app.state.alarms[0].event_id
        # The glove's connection is no preview event either.
        assert not any("glove connected" in e.detail
                       for e in app.store.events(session_id=preview_session))
    finally:
        emu.stop()

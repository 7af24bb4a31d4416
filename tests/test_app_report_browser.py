"""The per-patient progress report in real Chromium: "Progress report (printable page)" in
the Review tab downloads one self-contained HTML page; opened in Chromium it shows, per
grasp and object, the trends over the sessions' dates (verdicts, pain and fatigue, hold and
peak force on the glove; success in simulation, apart), in plain words and local dates, with
figures that match the store. Screenshots in test-artifacts/."""

from __future__ import annotations

import re
import sqlite3

import pytest

from app import requests as rq
from app.config import AppConfig
from app.wiring import build_app
from app.words import local_time_words
from glove.device import ACTUATORS, LINEAR, Mode
from sessions.schema import measured_col, mode_col
from sessions.store import SessionStore
from sessions.synthetic import observation, write_samples
from tests.browser_util import assert_plain_words, open_app, wait_until, with_operators

pytestmark = [pytest.mark.browser, pytest.mark.slow]

PATIENT = "P-1001"
# Three sessions on the emulated glove, a week apart: the cylinder grasp of the glue jar,
# judged held / partly / dropped, getting better; and the tip grasp of the small box.
GLOVE_VERDICTS = {
    "2026-11-26T09:00:00.000000Z": {("cylinder", "glue_jar"): ["dropped", "partly", "dropped"],
                                    ("tip", "small_box"): ["partly"]},
    "2026-12-03T09:00:00.000000Z": {("cylinder", "glue_jar"): ["partly", "held", "dropped"]},
    "2026-12-10T14:30:00.000000Z": {("cylinder", "glue_jar"): ["held", "held", "partly"],
                                    ("tip", "small_box"): ["held"]},
}
PAIN = [3, 2, None]           # per trial of a group, in order; None: not asked
JAR = ("cylinder", "glue_jar")
SIM_DAY = "2026-12-10T14:00:00.000000Z"
SIM_SUCCESS = [True, False, True, True]   # four previews of the glue jar


def _trial(store: SessionStore, session_id: int, grasp: str, obj: str, k: int) -> int:
    trial = store.start_trial(session_id, grasp, obj, policy_name="ddpg", policy_version="1",
                              seed=k)
    write_samples(store, trial.id, (observation(i / 10, grasp=grasp) for i in range(30)))
    return trial.id


@pytest.fixture()
def history(tmp_path) -> dict:
    """The patient's stored history (real store, real SQLite), its sessions dated as above."""
    db = tmp_path / "s.db"
    store = SessionStore(db)
    store.create_patient(PATIENT, "left")
    store.register_glove("bench-glove", "1.0.0")
    dates: dict[int, str] = {}
    for day, groups in GLOVE_VERDICTS.items():
        session = store.start_session(PATIENT, "bench-glove", operator="dr-r",
                                      device_kind="emulator")
        dates[session.id] = day
        for (grasp, obj), verdicts in groups.items():
            for k, outcome in enumerate(verdicts):
                tid = _trial(store, session.id, grasp, obj, k)
                store.end_trial(tid, status="completed", peak_force_n=6.0 + k)
                store.record_verdict(tid, outcome, judged_by="dr-r", pain=PAIN[k % 3],
                                     fatigue=k)
        store.end_session(session.id)
    session = store.start_session(PATIENT, "bench-glove", operator="dr-r", device_kind="sim")
    dates[session.id] = SIM_DAY
    for k, ok in enumerate(SIM_SUCCESS):
        tid = _trial(store, session.id, "cylinder", "glue_jar", k)
        store.end_trial(tid, status="completed", success=ok, peak_force_n=7.0)
    store.end_session(session.id)
    store.close()
    with sqlite3.connect(db) as conn:
        conn.executemany("UPDATE sessions SET started_at = ? WHERE id = ?",
                         [(day, sid) for sid, day in dates.items()])
    return {"db": db, "dates": dates}


@pytest.fixture()
def app(history, tmp_path):
    a = with_operators(build_app(AppConfig(port=8395, db_path=str(history["db"]), policy_path="scripted",
                                           operator="dr-report", export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def _hold_force_sql(db, session_id: int, grasp: str, obj: str) -> float:
    """Hold force straight from the samples table: per trial, the mean measured force of the
    linear digits in FORCE mode over the last second; then the mean over the trials."""
    lin = [ACTUATORS[i] for i in LINEAR]
    per_trial = []
    with sqlite3.connect(db) as conn:
        ids = [r[0] for r in conn.execute(
            "SELECT id FROM trials WHERE session_id = ? AND grasp_type = ? AND object_name = ?",
            (session_id, grasp, obj))]
        for tid in ids:
            total, n = 0.0, 0
            for a in lin:
                s, c = conn.execute(
                    f"SELECT SUM({measured_col(a)}), COUNT(*) FROM samples WHERE trial_id = ?"
                    f" AND {mode_col(a)} = ? AND t_s >= (SELECT MAX(t_s) FROM samples"
                    " WHERE trial_id = ?) - 1.0", (tid, int(Mode.FORCE), tid)).fetchone()
                total, n = total + (s or 0.0), n + c
            per_trial.append(total / n)
    return sum(per_trial) / len(per_trial)


def _rows(section) -> list[list[str]]:
    return [[c.strip() for c in r.locator("td").all_inner_texts()]
            for r in section.locator("tr").all() if r.locator("td").count()]


def test_the_progress_report_downloads_and_renders(app, history, chromium, artifacts_dir,
                                                   tmp_path):
    page = open_app(chromium, app.port, width=1100, height=900)
    wait_until(lambda: len(app.views) == 1, what="the browser's view")
    app.submit(rq.SelectPatient(next(iter(app.views)), code=PATIENT))
    page.get_by_text(f"Patient: {PATIENT}").first.wait_for(timeout=15_000)
    page.get_by_role("tab", name="Review").click()
    with page.expect_download(timeout=60_000) as info:
        page.get_by_role("button", name="Progress report (printable page)").click()
    download = info.value
    assert re.fullmatch(rf"{PATIENT}-progress-\d{{4}}-\d{{2}}-\d{{2}}\.html",
                        download.suggested_filename)
    saved = tmp_path / download.suggested_filename
    download.save_as(saved)
    page.get_by_text("is downloading to this computer").first.wait_for(timeout=10_000)
    source = saved.read_text(encoding="utf-8")
    # Self-contained: nothing to fetch, no script.
    assert "<script" not in source and "http" not in source and "src=" not in source

    report = chromium.new_page(viewport={"width": 1000, "height": 1400})
    report.goto(saved.as_uri())
    report.screenshot(path=str(artifacts_dir / "report_1_page.png"), full_page=True)
    text = report.inner_text("body")
    assert_plain_words(text)
    assert not re.search(r"\d{4}-\d{2}-\d{2}T", text)            # no stored ISO times
    assert f"Progress report: {PATIENT}" in text and "Left hand" in text
    days = sorted(history["dates"].values())
    assert (f"4 session(s), {local_time_words(days[0], with_time=False)} to "
            f"{local_time_words(days[-1], with_time=False)}") in text

    glove = report.locator("h2", has_text="Trials on the glove").locator(
        "xpath=following-sibling::*[following-sibling::h2]")
    sim = report.locator("h2", has_text="Previews in simulation").locator(
        "xpath=following-sibling::div")
    assert glove.locator("h3").all_inner_texts() == ["Cylinder grasp, glue jar",
                                                     "Tip grasp, small box"]
    assert sim.locator("h3").all_inner_texts() == ["Cylinder grasp, glue jar"]

    # The glue jar on the glove: one row per session, oldest first, the verdicts counted.
    sid_of = {day: sid for sid, day in history["dates"].items()}
    jar = _rows(glove.filter(has_text="Cylinder grasp, glue jar"))
    want = []
    for day, groups in GLOVE_VERDICTS.items():
        v = groups[("cylinder", "glue_jar")]
        pains = [p for p in PAIN[:len(v)] if p is not None]
        held = v.count("held")
        want.append([local_time_words(day), "emulated glove", str(len(v)), str(held),
                     str(v.count("partly")), str(v.count("dropped")), "0",
                     f"{held / len(v):.0%}", f"{sum(pains) / len(pains):.1f}",
                     f"{sum(range(len(v))) / len(v):.1f}",
                     f"{_hold_force_sql(history['db'], sid_of[day], *JAR):.2f}",
                     f"{sum(6.0 + k for k in range(len(v))) / len(v):.2f}"])
    assert jar == want
    # The previews apart, judged by the simulation.
    [preview] = _rows(sim)
    n_ok = sum(SIM_SUCCESS)
    assert preview[:4] == [local_time_words(SIM_DAY), str(len(SIM_SUCCESS)), str(n_ok),
                           f"{n_ok / len(SIM_SUCCESS):.0%}"]
    sim_hold = _hold_force_sql(history["db"], sid_of[SIM_DAY], "cylinder", "glue_jar")
    assert preview[4] == f"{sim_hold:.2f}"
    assert report.locator("svg").count() == 3                    # a trend chart per group

    # Printable: the print layout renders the same page.
    report.emulate_media(media="print")
    report.screenshot(path=str(artifacts_dir / "report_2_print.png"), full_page=True)
    report.close()
    page.close()

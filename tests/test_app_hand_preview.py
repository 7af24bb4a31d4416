"""The app's preview uses the selected patient's identified hand (issue 19): a patient with a
stiff identified hand previews a grasp whose digits close less than on the default hand, for
the same commanded forces; the app says which hand each preview used (the status, the result
line, the Patient view) and the stored trial names it. Real parts: the app's loop and
handlers, the simulated glove (MuJoCo with the firmware core), the scripted controller, the
session store in SQLite."""

from __future__ import annotations

import numpy as np
import pytest

from app import requests as rq
from app.handlers.patients import patient_summary
from app.words import day_words
from glove.calibration_hand_fit import Estimate, HandIdentification
from glove.device import LINEAR
from glove.params import DIGITS
from policy.runner import RunnerSample
from tests.browser_util import assert_plain_words, wait_until
from tests.drill_util import EMULATOR_ID, handle, make_app

PLAIN, STIFF = "P-0011", "P-0012"
STIFF_HAND = {"mcp": 0.49, "pip": 0.327, "dip": 0.163, "damping": 0.004}


def stiff_identification() -> HandIdentification:
    """What the store would hold after an identification of a stiff hand (the identification
    itself is tested against the emulator in tests/test_hand_identification.py)."""
    hand = {k: Estimate(x, 0.94 * x, 1.06 * x, "N·m·s/rad" if k == "damping" else "N·m/rad")
            for k, x in STIFF_HAND.items()}
    return HandIdentification(status="identified", model="proportional", hand=hand,
                              proportional=hand, force_table="nominal")


def _preview(app, code: str) -> tuple[list[RunnerSample], str, str]:
    """Select the patient, preview the cylinder grasp of the glue jar, wait for its end:
    the samples, the message at its start and at its end."""
    handle(app, rq.SelectPatient(client_id=-1, code=code))
    assert app.state.patient == code
    samples: list[RunnerSample] = []
    app.sim_runner.add_listener(
        lambda item: samples.append(item) if isinstance(item, RunnerSample) else None)
    started = handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    wait_until(lambda: app.state.trial.phase == "idle" and app.state.result is not None
               and app.state.result_source == "sim", timeout_s=120, what="preview ended")
    assert app.wait_idle()
    return list(samples), started, app.state.message


@pytest.fixture(scope="module")
def previews(tmp_path_factory):
    app = make_app(tmp_path_factory.mktemp("hand-preview"), operator="dr-test",
                   realtime=False, trial_duration_s=6.0)
    try:
        for code in (PLAIN, STIFF):
            assert handle(app, rq.CreatePatient(client_id=-1, code=code)).endswith("created.")
        app.store.register_glove(EMULATOR_ID, "1.0.0")
        rec = app.store.add_hand_identification(STIFF, EMULATOR_ID, stiff_identification(),
                                                operator="dr-test")
        yield app, rec, {code: _preview(app, code) for code in (PLAIN, STIFF)}
    finally:
        app.stop()


def _strokes(samples: list[RunnerSample]) -> tuple[np.ndarray, np.ndarray]:
    pos = np.array([s.observation.position for s in samples])[:, list(LINEAR)]
    planned = np.array([[sp.value for sp in s.command.setpoints] for s in samples])
    return pos.max(axis=0), planned[:, list(LINEAR)].max(axis=0)


def test_a_stiff_identified_hand_closes_less_in_the_preview(previews):
    _, _, out = previews
    x0, f0 = _strokes(out[PLAIN][0])
    x1, f1 = _strokes(out[STIFF][0])
    print("largest stroke mm, default hand:", np.round(x0 * 1e3, 2), "stiff hand:",
          np.round(x1 * 1e3, 2))
    print("largest commanded force N, default hand:", np.round(f0, 2), "stiff hand:",
          np.round(f1, 2))
    for d, a, b, fa, fb in zip(DIGITS, x0, x1, f0, f1, strict=True):
        # Commanded at least as hard on the stiff hand, it still closes less.
        assert fb >= fa, f"{d}: commanded {fb:.2f} N on the stiff hand, {fa:.2f} on the default"
        assert b < a, f"{d}: {b * 1e3:.2f} mm on the stiff hand, {a * 1e3:.2f} on the default"


def _hand_words(text: str) -> str:
    """The message without the warning a lowered limit or a stiff hand may add after it
    (tests/test_app_beyond_limits.py checks the limits' one, the test below the hand's)."""
    return text.split(" Beyond th")[0]


def test_the_app_says_which_hand_each_preview_used(previews):
    app, rec, out = previews
    out = {k: (v[0], _hand_words(v[1]), _hand_words(v[2])) for k, v in out.items()}
    _, started, ended = out[PLAIN]
    assert started == f"Preview on the default hand (no hand identified for {PLAIN})."
    assert ended.endswith(f"It ran on the default hand (no hand identified for {PLAIN}).")
    _, started, ended = out[STIFF]
    day = started.split("N·m/rad, ")[1].rstrip(").")
    assert started == f"Preview on {STIFF}'s identified hand (stiff: MCP 0.49 N·m/rad, {day})."
    assert ended == ("The simulation preview ended. It ran on "
                     f"{STIFF}'s identified hand (stiff: MCP 0.49 N·m/rad, {day}).")
    for text in (started, ended):
        assert_plain_words(text)
    # The stored trials name the hand each ran on.
    trials = {t.id: t for t in (app.store.get_trial(s[0][0].trial) for s in out.values())}
    assert [t.hand_id for t in trials.values()] == [None, rec.id]


def test_the_patient_view_shows_the_identified_hand(previews):
    app, rec, _ = previews
    plain = patient_summary(app.store, PLAIN)
    assert ("Hand: not identified yet; previews use the default hand (supple: MCP 0.03 "
            "N·m/rad).") in plain
    stiff = patient_summary(app.store, STIFF)
    line = next(x for x in stiff.splitlines() if x.startswith("Hand:"))
    print(line)
    assert line.startswith(f"Hand: stiff, identified {day_words(rec.created_at)} on glove "
                           f"{EMULATOR_ID} by dr-test (version 1).")
    assert "MCP 0.49 (0.46 to 0.52), PIP 0.33 (0.31 to 0.35), DIP 0.16 (0.15 to 0.17)" in line
    assert line.rstrip().endswith("Previews use this hand.")
    assert_plain_words(stiff)
    # With the table, the view says which objects the hand is too stiff for: on MCP 0.49,
    # read as the table's 0.64 hand, every one; the default hand, none.
    beyond = app.hub.objects_beyond_glove
    assert "Beyond the glove for this hand" not in patient_summary(app.store, PLAIN, beyond)
    with_table = patient_summary(app.store, STIFF, beyond)
    assert ("Beyond the glove for this hand: every object. In simulation, on a measured hand "
            "at least as stiff in every finger joint (or the stiffest measured), even the "
            "glove's full force held each in fewer than half of its grasps.") in with_table, \
        with_table
    assert_plain_words(with_table)


def test_a_preview_on_a_hand_beyond_the_glove_says_so_before_it_runs(previews):
    """The stiff hand (MCP 0.49) is read as the table's next stiffer hand (0.64), on which
    the glove's full force did not hold the glue jar; the default hand's preview gives no such
    warning. The table decides which hands are beyond the glove, so the test reads it."""
    from policy.holding_table import load

    table = load()
    read, default = table.hand_for(STIFF_HAND["mcp"]), table.hand_for(0.03)
    assert read.needs["glue_jar"].beyond_glove and not default.needs["glue_jar"].beyond_glove
    out = previews[2]
    _, started, ended = out[STIFF]
    warning = started[started.index(" Beyond the glove") + 1:]
    assert warning.startswith("Beyond the glove for this hand: in simulation, on a measured "
                              f"hand of MCP {read.mcp_stiffness_nm_per_rad:g} N·m/rad, at "
                              "least as stiff in every finger joint as this patient's (MCP "
                              "0.49, PIP 0.33, DIP 0.16 N·m/rad), even the glove's full force "
                              "held the glue jar in "), warning
    assert "the finger joints' stiffness takes much of the glove's force" in warning
    assert_plain_words(warning)
    assert "Beyond the glove" in ended
    for text in out[PLAIN][1:]:
        assert "Beyond the glove" not in text, text

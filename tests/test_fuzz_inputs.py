"""Bad input: every form field of the app (driven through its requests, as the widgets send
them) and every command-line option. Each bad value is refused with a message, changes
nothing, and leaves the app working; each bad option exits 2 with one line naming it."""

from __future__ import annotations

import math
import signal

import pytest

from app import requests as rq
from app.cli import main
from tests.drill_util import handle, make_app

DEVICE_MAX = (13.0, 13.0, 13.0, 13.0, 13.0, 0.35)


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    a = make_app(tmp_path_factory.mktemp("bad_input"))
    yield a
    a.stop()


# --- the patient form ----------------------------------------------------------------------

BAD_CODES = ["", "   ", "P", "x" * 33, "P-" + "1" * 200, "John Smith", "JohnSmith",
             "Müller-01", "P-0001; DROP TABLE patients", "P-00\x001", "P-0001\nP-2",
             "../../etc/passwd1", "<script>1</script>"]


@pytest.mark.parametrize("code", BAD_CODES, ids=range(len(BAD_CODES)))
def test_bad_patient_codes_are_refused(app, code):
    before = app.store.list_patients()
    msg = handle(app, rq.CreatePatient(client_id=-1, code=code))
    assert app.store.list_patients() == before
    assert "not created" in msg and "pseudonymous" in msg, msg


BAD_LIMITS = [
    (-1.0, 13, 13, 13, 13, 0.35), (math.nan, 13, 13, 13, 13, 0.35),
    (math.inf, 13, 13, 13, 13, 0.35), (13.5, 13, 13, 13, 13, 0.35),
    (13, 13, 13, 13, 13, 0.36), (13, 13, 13, 13, 13, -0.1), (13, 13, 13, 13, 13),
    (13, 13, 13, 13, 13, 0.35, 1.0), (1e308, 13, 13, 13, 13, 0.35), (0.0, 13, 13, 13, 13, 0.35),
]


@pytest.mark.parametrize("limits", BAD_LIMITS, ids=range(len(BAD_LIMITS)))
def test_bad_force_limits_are_refused(app, limits):
    before = app.store.list_patients()
    msg = handle(app, rq.CreatePatient(client_id=-1, code="P-0777",
                                        force_limits=tuple(float(x) for x in limits)))
    assert app.store.list_patients() == before
    assert msg and "created." not in msg, msg


@pytest.mark.parametrize("field,value", [("hand_side", "middle"), ("hand_side", ""),
                                         ("notes", "n" * 5000), ("notes", "bell\x07")])
def test_bad_hand_side_and_notes_are_refused(app, field, value):
    before = app.store.list_patients()
    msg = handle(app, rq.CreatePatient(client_id=-1, code="P-0778", **{field: value}))
    assert app.store.list_patients() == before
    assert "not created" in msg, msg


def test_unknown_patient_cannot_be_selected(app):
    before = app.state.patient
    for code in ("", "P-9999", "x" * 1000, "' OR 1=1 --"):
        msg = handle(app, rq.SelectPatient(client_id=-1, code=code))
        assert app.state.patient == before and "No such patient" in msg, msg


# --- the grasp form -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def with_patient(app):
    msg = handle(app, rq.CreatePatient(client_id=-1, code="P-0500"))
    assert app.state.patient == "P-0500", msg
    return app


BAD_TASKS = [("", ""), ("cylinder", ""), ("cylinder", "pen"), ("fist", "glue_jar"),
             ("cylinder", "glue_jar " * 50), ("CYLINDER", "glue_jar"), ("tip", "\x00")]


@pytest.mark.parametrize("grasp,obj", BAD_TASKS, ids=range(len(BAD_TASKS)))
@pytest.mark.parametrize("where", ["preview", "glove"])
def test_unknown_grasp_or_object_starts_nothing(with_patient, grasp, obj, where):
    app = with_patient
    req = (rq.Preview(client_id=-1, grasp=grasp, object_name=obj) if where == "preview" else
           rq.RunOnGlove(client_id=-1, grasp=grasp, object_name=obj, confirmed=True))
    msg = handle(app, req)
    assert app.state.trial.phase == "idle"
    assert "is not an object" in msg, msg
    app.submit(rq.ChooseGrasp(client_id=-1, grasp=grasp))   # harmless for any value
    assert app.wait_idle()


def test_unconfirmed_or_unconnected_glove_run_starts_nothing(with_patient):
    app = with_patient
    msg = handle(app, rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    assert app.state.trial.phase == "idle" and "Confirm" in msg
    msg = handle(app, rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar",
                                     confirmed=True))
    assert app.state.trial.phase == "idle" and "Connect the glove" in msg


# --- the glove form -----------------------------------------------------------------------

BAD_PORTS = ["", " ", "/dev/does-not-exist", "/etc/passwd", "/tmp", "../../../dev/null0",
             "emulator; rm -rf /", "emulator2", "COM3", "x" * 5000, "/dev/tty\x00S0"]


@pytest.mark.parametrize("port", BAD_PORTS, ids=range(len(BAD_PORTS)))
def test_bad_ports_are_refused_and_nothing_connects(app, port):
    msg = handle(app, rq.ConnectGlove(client_id=-1, port=port))
    assert not app.state.glove.connected and app.glove_runner is None
    assert msg.startswith("Could not connect"), msg


def test_other_requests_with_bad_values_leave_the_app_working(app):
    for req in (rq.AcknowledgeAlarm(client_id=-1, alarm_id=-5),
                rq.ShowTrial(client_id=-1, trial_id=-1),
                rq.ReplayAt(client_id=-1, trial_id=10**12, t_s=math.nan),
                rq.PoseFromSliders(client_id=-1, strokes_mm=(math.nan,), cmc_rad=math.inf),
                rq.CalibrationAction(client_id=-1, action="drop", procedure="x" * 999),
                rq.Unlock(client_id=-1, code="\x00" * 100), rq.DisconnectGlove(client_id=-1)):
        app.submit(req)
        assert app.wait_idle(20.0)
    msg = handle(app, rq.CreatePatient(client_id=-1, code="P-0601"))
    assert msg == "Patient P-0601 created.", msg


# --- the command line -----------------------------------------------------------------------

class _Hung(Exception):
    pass


@pytest.fixture()
def no_hang(monkeypatch):
    """A command that accepted a bad value and went on running fails instead of hanging."""
    import app.app as app_mod

    def refuse_start(self):
        raise _Hung("the app was built and started despite the bad option")

    monkeypatch.setattr(app_mod.ExoGloveApp, "start", refuse_start)

    def alarm(*_):
        raise _Hung("the command kept running despite the bad option")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


COMMANDS = ["serve", "kinematics", "synthesize", "emulator", "evaluate", "train", "export",
            "calibrate"]


def _run_cli(argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    return int(code or 0), err


REQUIRED = {"kinematics": ["--digit", "index", "--stroke", "1"],
            "export": ["--session", "1", "--out", "/tmp/exoglove-never"],
            "calibrate": ["--glove", "/dev/does-not-exist", "--procedure", "fsr"]}


@pytest.mark.parametrize("cmd", COMMANDS)
def test_unknown_option_exits_2_naming_it(cmd, capsys, no_hang):
    code, err = _run_cli([cmd, *REQUIRED.get(cmd, []), "--bad"], capsys)
    assert code == 2 and "Traceback" not in err
    assert any("error:" in line and "--bad" in line for line in err.splitlines()), err


BAD_OPTIONS = [
    ("serve", ["--port", "abc"], "--port"), ("serve", ["--port", "0"], "port"),
    ("serve", ["--port", "70000"], "port"), ("serve", ["--host", "0.0.0.0"], "access code"),
    ("serve", ["--trial-seconds", "nan"], "trial_duration_s"),
    ("serve", ["--trial-seconds", "-3"], "trial_duration_s"),
    ("serve", ["--operator", ""], "operator"),
    ("serve", ["--access-code-file", "/nonexistent/code"], "/nonexistent/code"),
    ("serve", ["--params", "/nonexistent/glove.toml"], "/nonexistent/glove.toml"),
    ("serve", ["--policy", "/nonexistent/policy.pt"], "/nonexistent/policy.pt"),
    ("serve", ["--db", "/proc/nonexistent/s.db"], "/proc/nonexistent"),
    ("kinematics", ["--digit", "pinky", "--stroke", "1"], "--digit"),
    ("kinematics", ["--digit", "index", "--stroke", "abc"], "--stroke"),
    ("kinematics", ["--digit", "index", "--stroke", "inf"], "finite"),
    ("kinematics", ["--digit", "index", "--stroke", "1", "--params", "/nonexistent.toml"],
     "/nonexistent.toml"),
    ("synthesize", ["--landmarks", "/nonexistent.json"], "/nonexistent.json"),
    ("emulator", ["--seed", "abc"], "--seed"),
    ("emulator", ["--object-at", "0", "--duration-s", "0.5"], "--object-at"),
    ("emulator", ["--object-at", "nan", "--duration-s", "0.5"], "--object-at"),
    ("emulator", ["--telemetry-hz", "0", "--duration-s", "0.5"], "--telemetry-hz"),
    ("emulator", ["--telemetry-hz", "1000", "--duration-s", "0.5"], "--telemetry-hz"),
    ("emulator", ["--duration-s", "-1"], "--duration-s"),
    ("evaluate", ["--controller", "oracle"], "--controller"),
    ("evaluate", ["--episodes", "0"], "--episodes"),
    ("evaluate", ["--episodes", "1", "--object", "anvil"], "anvil"),
    ("evaluate", ["--actuators", "magic"], "--actuators"),
    ("train", ["--steps", "0"], "steps"), ("train", ["--n-envs", "0"], "n_envs"),
    ("train", ["--steps", "x"], "--steps"),
    ("train", ["--actuators", "magic"], "--actuators"),
    ("export", ["--db", "/nonexistent.db", "--session", "1", "--out", "/tmp/x"],
     "/nonexistent.db"),
    ("export", ["--session", "1"], "--out"),
    ("export", ["--format", "xml", "--session", "1", "--out", "/tmp/x"], "--format"),
    ("calibrate", ["--glove", "emulator", "--procedure", "guess"], "--procedure"),
    ("calibrate", ["--glove", "/dev/does-not-exist", "--procedure", "fsr", "--no-apply"],
     "/dev/does-not-exist"),
    ("calibrate", ["--glove", "emulator", "--procedure", "current-force", "--digit", "pinky"],
     "pinky"),
]


@pytest.mark.parametrize("cmd,args,named", BAD_OPTIONS,
                         ids=[f"{c} {' '.join(a)}"[:40] for c, a, _ in
                              (x.values if hasattr(x, "values") else x for x in BAD_OPTIONS)])
def test_bad_option_values_exit_2_with_one_line(cmd, args, named, capsys, no_hang):
    code, err = _run_cli([cmd, *args], capsys)
    assert "Traceback" not in err, err
    assert code == 2, err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    # The option by its flag or its config field (--telemetry-hz or telemetry_hz).
    assert len(lines) == 1 and _norm(named) in _norm(lines[0]), err


def _norm(text: str) -> str:
    return text.replace("--", "").replace("-", "_")

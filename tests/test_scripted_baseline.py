"""Scripted baseline, evaluation helper, `exoglove evaluate`, SimDevice and grasp creep."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from glove.device import Command, GloveDevice, GraspTask, Mode
from policy.evaluate import evaluate
from policy.scripted import ScriptedController
from sim.device import SimDevice
from sim.env import GraspEnv, GraspEnvCfg
from sim.model import ACTUATOR_MODELS, SimCfg

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py


def test_scripted_actions_stay_in_the_action_box() -> None:
    env, ctrl = GraspEnv(), ScriptedController()
    obs, _ = env.reset(seed=0, options={"object": "glue_jar"})
    ctrl.reset()
    for _ in range(10):
        a = ctrl(obs)
        assert env.action_space.contains(a)
        obs, *_ = env.step(a)


def test_scripted_lifts_and_holds_the_heavy_box() -> None:
    res = evaluate(ScriptedController(), episodes=1, seed=0, objects=["heavy_box"])
    (o,) = res.objects
    assert o.object == "heavy_box" and o.grasp == "tip"
    assert o.success_rate == 1.0
    # Measured force is the firmware's estimate: the 5th-order 2 Hz Butterworth overshoots a
    # step by up to 13 %, and the supervisor trips OVER_FORCE only above 1.2x the limit.
    assert o.mean_slip_m < 0.01 and 0 < o.mean_peak_force_n <= 13.0 * 1.2


def test_silicone_sleeves_carry_the_water_bottle() -> None:
    """Sim version 3: at the sleeves' friction the 600 g bottle follows the lift (at 1.0 the
    1-3 N fingertip forces let it slide 1-2 cm in 4 grasps of 5)."""
    res = evaluate(ScriptedController(), episodes=3, seed=0, objects=["water_bottle"])
    (o,) = res.objects
    assert o.success_rate == 1.0, o
    assert o.mean_slip_m < 0.01


@pytest.mark.parametrize("name", ["pen", "paper_bowl"])
def test_natural_spots_let_the_ideal_baseline_hold_the_pen_and_the_bowl(name: str) -> None:
    """The pen and the bowl at their grasp's natural spot (sim version 6, `sim.scene.placement`)
    with the tripod's resting ring and little fingers: held with ideal actuators, as on sim
    version 4's tuned spots. NOTE: sim version 6 took away the orange's and the tennis ball's
    offsets (chosen from this baseline's results); at their natural spots the same check holds
    2 and 4 of these 5 (orange, tennis ball), which `bench/bench_policy.py` reports rather than
    a test asserting it."""
    ideal = GraspEnvCfg(sim=SimCfg(actuators="ideal"))
    res = evaluate(ScriptedController(), episodes=5, seed=0, objects=[name], cfg=ideal)
    (o,) = res.objects
    assert o.success_rate == 1.0, o
    assert o.mean_slip_m < 0.01


def test_evaluate_takes_any_callable_and_reports_every_object() -> None:
    res = evaluate(lambda obs: -np.ones(6, dtype=np.float32), episodes=1, seed=0,
                   objects=["pen", "orange"])
    assert [o.object for o in res.objects] == ["pen", "orange"]
    assert all(o.success_rate == 0.0 for o in res.objects)  # never closes: never lifts
    d = res.to_dict()
    assert set(d["objects"]) == {"pen", "orange"}
    for k in ("success_rate", "mean_peak_force_n", "mean_slip_m", "mean_force_rate_n_s"):
        assert k in d["objects"]["pen"]
    with pytest.raises(ValueError, match="episodes"):
        evaluate(ScriptedController(), episodes=0)


def test_cli_evaluate_prints_json_for_either_actuator_model(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Firmware actuators by default; `--actuators ideal` the MuJoCo motors, which apply the
    scripted 13 N command exactly and report it, where the firmware reports its estimate
    from filtered current (its Butterworth overshoots the step)."""
    runs = {}
    for extra in ([], ["--actuators", "ideal"]):
        rc = main(["evaluate", "--controller", "scripted", "--episodes", "1", "--seed", "3",
                   "--object", "heavy_box", "--json", *extra])
        assert rc == 0
        out = json.loads(capsys.readouterr().out)
        assert out["controller"] == "scripted" and out["seed"] == 3
        assert out["objects"]["heavy_box"]["episodes"] == 1
        runs[out["actuators"]] = out["objects"]["heavy_box"]
    assert set(runs) == {"firmware", "ideal"}
    assert runs["ideal"]["mean_peak_force_n"] == 13.0
    fw = runs["firmware"]["mean_peak_force_n"]
    assert fw != 13.0 and 0 < fw <= 13.0 * 1.2


def test_cli_evaluate_bad_actuators_exits_2_naming_the_choices(
        capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "--episodes", "1", "--actuators", "magic"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--actuators" in err and "'magic'" in err
    assert all(a in err.splitlines()[-1] for a in ACTUATOR_MODELS), err


def test_cli_evaluate_bad_object_is_one_clear_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--episodes", "1", "--object", "teapot"]) == 2
    assert "unknown object 'teapot'" in capsys.readouterr().err


def test_sim_device_speaks_the_glove_interface() -> None:
    dev = SimDevice()
    assert isinstance(dev, GloveDevice)
    assert dev.control_period_s == pytest.approx(0.1)
    obs = dev.reset(GraspTask("tip", "heavy_box", seed=1))
    assert obs.time_s == 0.0 and len(obs.position) == 6
    cmd = Command.all(Mode.FORCE, 8.0)
    for _ in range(15):
        obs = dev.step(cmd)
    assert obs.time_s == pytest.approx(1.5)
    assert max(obs.position[:5]) > 0.003  # the digits closed (m of stroke)
    assert all(0 <= f <= 13.0 + 1e-6 for f in obs.force[:5])
    with pytest.raises(ValueError, match="not allowed"):
        dev.reset(GraspTask("cylinder", "pen"))


def test_sim_device_stop_releases_at_the_safe_speed() -> None:
    dev = SimDevice()
    dev.reset(GraspTask("cylinder", "glue_jar", seed=0))
    for _ in range(12):
        obs = dev.step(Command.all(Mode.FORCE, 13.0))
    before = np.array(obs.position[:5])
    obs = dev.stop()
    after = np.array(obs.position[:5])
    rate = (before - after) / dev.control_period_s
    v = dev.params.actuators.release_speed_mm_s * 1e-3
    assert np.all(after <= before + 1e-5)
    assert np.all(rate <= v * 1.3 + 1e-4)  # no faster than the constant release speed
    for _ in range(40):
        obs = dev.stop()
    assert max(obs.position[:5]) < 0.001  # fully open again


def test_held_object_creeps_less_than_one_mm_per_second() -> None:
    """Lift and hold with the scripted controller; over the last second the object moves
    relative to the hand by less than 1 mm/s."""
    env, ctrl = GraspEnv(), ScriptedController()
    obs, _ = env.reset(seed=0, options={"object": "heavy_box"})
    ctrl.reset()
    rel = []
    for _ in range(env.max_steps):
        obs, _, term, trunc, info = env.step(ctrl(obs))
        sc = env.scene
        rel.append(sc._obj_rel().copy())
        if term or trunc:
            break
    assert info["is_success"]
    last = np.array(rel[-11:])
    creep = np.linalg.norm(last[-1] - last[0]) / 1.0
    assert creep < 0.001

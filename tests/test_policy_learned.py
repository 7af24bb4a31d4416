"""A learned policy drives the SimDevice exactly as it drives the environment."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from glove.device import GraspTask, Mode
from glove.params import default_params
from policy.checkpoint import PolicyMeta, grasp_obs_layout, save_policy, sim_version
from policy.ddpg import Actor, DDPGCfg
from policy.learned import LearnedController, LearnedPolicy, action_to_command
from sim.env import GraspEnv
from sim.observation import OBS_SIZE

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py


@pytest.fixture(scope="module")
def random_policy_path(tmp_path_factory):
    """A random (untrained) actor saved as a grasp policy: its forces vary over time."""
    torch.manual_seed(0)
    cfg = DDPGCfg(hidden=(32, 32), obs_norm=False)
    actor = Actor(OBS_SIZE, -np.ones(6), np.ones(6), cfg.hidden, cfg.obs_norm)
    with torch.no_grad():
        for p in actor.net.parameters():
            p.mul_(3.0)
    meta = PolicyMeta(algorithm="ddpg", env_id="exoglove/Grasp-v0", obs_size=OBS_SIZE,
                      action_low=(-1.0,) * 6, action_high=(1.0,) * 6,
                      obs_layout=grasp_obs_layout(), glove_version=default_params().version,
                      sim_version=sim_version(), ddpg=cfg)
    return save_policy(tmp_path_factory.mktemp("pol") / "random.pt", actor, meta)


@pytest.mark.parametrize("obj", ["glue_jar", "small_box"])
def test_controller_on_sim_device_matches_the_environment(random_policy_path, obj):
    """Same seed, same object: the runner path (Observation -> normalize -> actor ->
    Command -> SimDevice) sees the same observations as the env path (vector -> actor ->
    action -> env.step)."""
    from sim.device import SimDevice
    from sim.objects import object_spec

    policy = LearnedPolicy.from_path(random_policy_path)
    ctrl = LearnedController(policy)
    env = GraspEnv()
    dev = SimDevice()
    grasp = object_spec(obj).grasp
    obs_v, _ = env.reset(seed=11, options={"object": obj})
    ctrl.reset(GraspTask(grasp, obj, seed=11))
    obs = dev.reset(GraspTask(grasp, obj, seed=11))
    from sim.observation import normalize_observation
    for _ in range(env.max_steps):
        np.testing.assert_allclose(normalize_observation(obs, dev.params, grasp), obs_v,
                                   atol=1e-5)
        cmd = ctrl(obs)
        obs = dev.step(cmd)
        obs_v, _, term, trunc, _ = env.step(policy(obs_v))
        if term or trunc:
            break


def test_action_to_command_follows_the_grasp_mask():
    p = default_params()
    cmd = action_to_command(np.array([-1, 1, 0, 0.5, 1, 1.0]), "tip", p)
    modes = [s.mode for s in cmd.setpoints]
    assert modes == [Mode.FORCE, Mode.FORCE, Mode.POSITION, Mode.POSITION, Mode.POSITION,
                     Mode.FORCE]
    assert cmd.setpoints[0].value == 0.0
    assert cmd.setpoints[1].value == pytest.approx(p.actuators.linear_force_max_n)
    assert cmd.setpoints[5].value == pytest.approx(p.actuators.rotary_torque_max_nm)
    assert all(s.value > 0 for s in cmd.setpoints[2:5])   # held at 0.8 of the stroke
    cyl = action_to_command(np.zeros(6), "cylinder", p)
    assert all(s.mode == Mode.FORCE for s in cyl.setpoints)
    assert cyl.setpoints[0].value == pytest.approx(p.actuators.linear_force_max_n / 2)
    with pytest.raises(ValueError, match="finite"):
        action_to_command(np.array([np.nan, 0, 0, 0, 0, 0]), "tip", p)


def test_controller_needs_a_task_and_a_known_grasp(random_policy_path):
    from sim.device import SimDevice

    ctrl = LearnedController(LearnedPolicy.from_path(random_policy_path))
    obs = SimDevice().reset(GraspTask("tip", "small_box", seed=0))
    with pytest.raises(RuntimeError, match="reset"):
        ctrl(obs)
    with pytest.raises(ValueError, match="grasp"):
        ctrl.reset(GraspTask("fist", "small_box"))
    assert ctrl.name == "ddpg" and ctrl.version.startswith("ddpg-")


def test_exoglove_evaluate_takes_a_policy_file_and_refuses_a_foreign_one(
        random_policy_path, tmp_path, capsys):
    import json

    from app.cli import main
    from policy.checkpoint import load_policy

    assert main(["evaluate", "--policy", str(random_policy_path), "--episodes", "1",
                 "--object", "pen", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "ddpg" and set(out["objects"]) == {"pen"}
    # The same weights, labelled as trained for another glove: refused with a clear line.
    pol = load_policy(random_policy_path)
    from dataclasses import replace
    other = save_policy(tmp_path / "other.pt", pol.actor,
                        replace(pol.meta, glove_version="someone-elses-glove"))
    assert main(["evaluate", "--policy", str(other), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "someone-elses-glove" in err and "retrain" in err
    assert main(["evaluate", "--controller", "scripted", "--policy", str(other)]) == 2

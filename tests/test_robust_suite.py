"""The robust evaluation suite: deterministic draws within their ranges, placements clear of
the hand, the action mapped into the episode's patient limits, and the evaluation's force
report (hold force, ripple, minimum holding force, episodes beyond the patient's limits)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.commands.evaluate import EvaluateConfig, run_evaluate
from glove.device import ROTARY
from policy.evaluate import episode_seed
from policy.holding import (
    ConstantForceController,
    MinHoldCfg,
    hold_stats,
    min_holding_force,
    probe_env,
)
from policy.scripted import ScriptedController
from sim.env import GraspEnv, GraspEnvCfg
from sim.objects import OBJECT_NAMES
from sim.suite import NOMINAL, ROBUST, SuiteCfg, draw_episode


def test_draws_are_deterministic_within_their_ranges_and_share_the_nominal_draws():
    for i, obj in enumerate(OBJECT_NAMES):
        grasp = "cylinder" if i < 2 else ("sphere" if i < 4 else "tip")
        a = draw_episode(ROBUST, np.random.default_rng(i), obj, grasp, 0.03)
        b = draw_episode(ROBUST, np.random.default_rng(i), obj, grasp, 0.03)
        n = draw_episode(NOMINAL, np.random.default_rng(i), obj, grasp, 0.03)
        assert a == b
        assert (a.size_scale, a.noise_seed) == (n.size_scale, n.noise_seed)
        assert 0.9 * 0.85 <= a.mass_scale / 1.0 <= 1.2 * 1.15
        assert 0.85 <= a.friction_scale <= 1.15
        assert 0.03 <= a.stiffness_scale * 0.03 <= 0.64
        assert all(0.4 <= f <= 1.0 for f in a.limit_fraction)
        half = 0.008 if grasp in ("cylinder", "sphere") else 0.004
        for dx, dy, yaw in a.placements:
            assert abs(dx) <= half and abs(dy) <= half and abs(yaw) <= 0.2
        assert a.placements[-1] == (0.0, 0.0, 0.0)


def test_suite_refuses_bad_ranges():
    with pytest.raises(ValueError, match="patient_limit_fraction"):
        SuiteCfg(name="robust", patient_limit_fraction=(0.4, 1.2)).validate()
    with pytest.raises(ValueError, match="friction_factor"):
        SuiteCfg(name="robust", friction_factor=(1.2, 0.8)).validate()
    with pytest.raises(ValueError, match="suite name must be one of nominal, robust"):
        GraspEnvCfg(suite=SuiteCfg(name="windy")).validate()


@pytest.fixture(scope="module")
def robust_env():
    env = GraspEnv(GraspEnvCfg(suite=ROBUST))
    yield env
    env.close()


@pytest.mark.parametrize("obj", ["water_bottle", "tennis_ball", "paper_bowl", "flat_box"])
def test_placement_starts_clear_of_the_hand_and_varies(robust_env, obj):
    env, starts = robust_env, set()
    for seed in range(6):
        env.reset(seed=seed, options={"object": obj})
        assert env.scene.object_clear_of_hand(), (obj, seed, env.scene.placement_offset)
        assert env.scene.placement_offset in env.draw.placements
        starts.add(tuple(np.round(env.scene.data.body("object").xpos, 4)))
    assert len(starts) == 6   # every episode starts the object somewhere else


def test_variation_reaches_the_physics(robust_env):
    env = robust_env
    env.reset(seed=11, options={"object": "glue_jar"})
    m, d = env.scene.model, env.draw
    pad = m.geom("index_distal_collision").friction[0]
    assert pad == pytest.approx(1.5 * d.friction_scale)
    assert m.joint("index_mcp").stiffness[0] == pytest.approx(0.03 * d.stiffness_scale)
    env.reset(seed=12, options={"object": "glue_jar"})   # not cumulative across episodes
    assert m.joint("index_mcp").stiffness[0] == pytest.approx(0.03 * env.draw.stiffness_scale)


def test_action_maps_into_the_episode_patient_limits(robust_env):
    env = robust_env
    env.reset(seed=5, options={"object": "glue_jar"})   # cylinder: all six force-controlled
    env.step(np.ones(6, dtype=np.float32))
    _, values = env.scene.commanded()
    assert values == pytest.approx(np.array(env.force_limits))
    assert np.all(np.array(env.force_limits) < np.array(env.limits.force_max) + 1e-12)
    assert not np.allclose(env.force_limits, env.limits.force_max)


def test_hold_stats():
    f = np.zeros((12, 6))
    f[:, 1] = 2.0
    f[-10:, 2] = [1.0, 3.0] * 5
    mean, ripple = hold_stats(f, np.array([1, 2]), 10)
    assert mean == pytest.approx(2.0)
    assert ripple == pytest.approx((0.0 + 0.5) / 2)
    with pytest.raises(ValueError, match="hold_steps"):
        hold_stats(f[:3], np.array([1]), 10)


def test_minimum_holding_force_brackets_the_need_and_flags_a_weak_patient():
    env = probe_env()
    obj, seed = "glue_jar", episode_seed(0, "glue_jar", 0)
    cfg = MinHoldCfg(iterations=4)
    dev = env.limits.force_max
    res = min_holding_force(env, seed, obj, dev, cfg)
    assert res.held_at_max and res.fraction is not None and res.force_n is not None
    assert res.probes == 1 + cfg.iterations and not res.beyond_limits
    assert res.force_n == pytest.approx(res.fraction * dev[0])

    def held(fraction: float) -> bool:
        c = ConstantForceController(fraction)
        obs, _ = env.reset(seed=seed, options={"object": obj})
        while True:
            obs, _, term, trunc, info = env.step(c(obs))
            if term or trunc:
                return bool(info["is_success"])

    step = math.exp(-math.log(cfg.fraction_low) / 2 ** cfg.iterations)
    assert held(res.fraction)
    assert not held(res.fraction / step)    # the bisection's lower bracket did not hold
    # A patient whose limits lie below that need: the same episode is beyond their limits.
    weak = tuple(0.9 * res.fraction * f for f in dev)
    assert min_holding_force(env, seed, obj, weak, cfg).beyond_limits
    env.close()


def test_scripted_baseline_clamps_in_the_robust_env(robust_env):
    env, ctrl = robust_env, ScriptedController()
    obs, _ = env.reset(seed=7, options={"object": "glue_jar"})
    ctrl.set_force_limits(env.force_limits)
    env.step(ctrl(obs))
    _, values = env.scene.commanded()
    # Closing at full force: every digit at the patient's limit, the CMC waits.
    assert values[:ROTARY] == pytest.approx(np.array(env.force_limits[:ROTARY]))


def test_evaluate_command_reports_the_suite_and_the_hold():
    out = json.loads(run_evaluate(EvaluateConfig(
        controller="scripted", episodes=1, objects=("glue_jar",), suite="robust",
        json=True, min_force=False)))
    assert out["suite"] == "robust"
    o = out["objects"]["glue_jar"]
    assert o["episodes"] == 1 and len(o["successes"]) == 1
    assert (o["mean_hold_force_n"] is None) == (o["success_rate"] == 0.0)
    with pytest.raises(ValueError, match="--suite robust applies to --glove sim only"):
        run_evaluate(EvaluateConfig(glove="emulator", suite="robust"))


def test_train_command_takes_the_suite():
    import argparse

    from app.commands.train import command_line, config_from_args, register
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    cfg = config_from_args(parser.parse_args(["train", "--suite", "robust"]))
    assert cfg.env_kwargs["cfg"].suite == ROBUST
    assert command_line(cfg).endswith("--suite robust")
    assert "cfg" not in config_from_args(parser.parse_args(["train"])).env_kwargs


def test_simulated_glove_places_the_episode_as_the_environment_does(robust_env):
    from glove.device import GraspTask
    from sim.device import SimDevice

    dev = SimDevice(suite=ROBUST)
    for obj, seed in (("water_bottle", 21), ("flat_box", 22)):
        robust_env.reset(seed=seed, options={"object": obj})
        dev.reset(GraspTask(robust_env.grasp, obj, seed=seed))
        assert dev.scene is not None
        assert dev.scene.placement_offset == robust_env.scene.placement_offset
        assert dev.scene.friction_scale == robust_env.scene.friction_scale
        np.testing.assert_allclose(dev.scene.data.body("object").xpos,
                                   robust_env.scene.data.body("object").xpos, atol=1e-12)
    dev.close()

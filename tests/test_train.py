"""Training runs end to end on a small env, reproducibly, and resume from their state."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from policy.checkpoint import load_policy, load_train_state
from policy.ddpg import DDPGCfg
from policy.train import DEFAULT_POLICY_PATH, TrainCfg, run_train


def _cfg(tmp_path, **kw) -> TrainCfg:
    base = dict(steps=600, seed=4, out=tmp_path / "pend.pt", env_id="Pendulum-v1",
                n_envs=1, async_envs=False, learning_starts=200, eval_every=300,
                eval_episodes=1, checkpoint_every=300, progress=False, warm_start="",
                warm_start_steps=0, bc_updates=0, critic_warmup_updates=0, obs_norm_steps=0,
                ddpg=DDPGCfg(hidden=(32, 32), batch_size=64, buffer_size=5000))
    base.update(kw)
    return TrainCfg(**base)


def _weights(path) -> list[torch.Tensor]:
    return list(load_policy(path).actor.state_dict().values())


def test_smoke_training_run_completes_and_writes_policy_and_state(tmp_path):
    res = run_train(_cfg(tmp_path))
    assert res.steps == 600 and res.updates == 400
    assert [e.step for e in res.evals] == [300, 600]
    assert res.policy_path.is_file() and _cfg(tmp_path).state_path.is_file()
    pol = load_policy(res.policy_path, expect_obs_layout="Pendulum-v1:size=3")
    assert pol.meta.algorithm == "ddpg" and pol.meta.train["seed"] == 4
    a = pol.actor(torch.zeros(1, 3)).detach().numpy()
    assert np.all(np.abs(a) <= 2.0)  # Pendulum's box


def test_same_seed_same_policy(tmp_path):
    a = run_train(_cfg(tmp_path / "a"))
    b = run_train(_cfg(tmp_path / "b"))
    for x, y in zip(_weights(a.policy_path), _weights(b.policy_path), strict=True):
        assert torch.equal(x, y)
    c = run_train(_cfg(tmp_path / "c", seed=5))
    assert not all(torch.equal(x, y) for x, y in
                   zip(_weights(a.policy_path), _weights(c.policy_path), strict=True))


def test_resume_continues_from_the_saved_state(tmp_path):
    first = run_train(_cfg(tmp_path, steps=300))
    st = load_train_state(_cfg(tmp_path).state_path)
    assert st["step"] == 300 and st["buffer"]["size"] == 300
    resumed = run_train(_cfg(tmp_path, steps=600, resume=True))
    assert resumed.steps == 600
    assert resumed.updates == first.updates + 300
    assert [e.step for e in resumed.evals] == [300, 600]


def test_async_envs_match_sync_envs(tmp_path):
    """Worker processes change the timing, never the transitions: same seed, same policy."""
    s = run_train(_cfg(tmp_path / "s", n_envs=2, steps=400))
    a = run_train(_cfg(tmp_path / "a", n_envs=2, steps=400, async_envs=True))
    for x, y in zip(_weights(s.policy_path), _weights(a.policy_path), strict=True):
        assert torch.equal(x, y)


def test_bad_config_is_refused(tmp_path):
    with pytest.raises(ValueError, match="steps"):
        run_train(_cfg(tmp_path, steps=0))
    with pytest.raises(ValueError, match="warm_start"):
        run_train(replace(_cfg(tmp_path), warm_start_steps=10))


def test_warm_start_with_behaviour_cloning_starts_from_the_demonstrator(tmp_path):
    """A constant demonstrator, cloned for a few hundred steps, is what the actor does."""
    cfg = _cfg(tmp_path, steps=400, learning_starts=10_000, warm_start="tests.test_train:Half",
               warm_start_steps=300, warm_start_noise=0.0, bc_updates=500, eval_every=400,
               ddpg=DDPGCfg(hidden=(32, 32), batch_size=64, obs_norm=False, actor_lr=1e-3))
    res = run_train(cfg)
    # The cloned actor is evaluated (a candidate for the kept policy) before any DDPG update.
    assert [e.step for e in res.evals] == [300, 400]
    actor = load_policy(res.policy_path).actor
    import gymnasium as gym
    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=9)
    seen = [obs]
    for _ in range(63):
        seen.append(env.step(np.array([1.0]))[0])
    with torch.no_grad():
        a = actor(torch.as_tensor(np.array(seen), dtype=torch.float32)).numpy()
    np.testing.assert_allclose(a, 1.0, atol=0.1)


class Half:
    """Demonstrator for the test above: always +1 N·m (half of Pendulum's +-2 box)."""

    def reset(self) -> None:
        pass

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.array([1.0], dtype=np.float32)


def test_exoglove_train_cli_trains_the_grasp_env_and_writes_its_record(tmp_path):
    """A few hundred steps on the real grasp environment through the CLI entry point."""
    import json

    from app.cli import main

    out = tmp_path / "grasp.pt"
    rc = main(["train", "--steps", "120", "--seed", "2", "--out", str(out), "--eval-every",
               "120", "--eval-episodes", "1", "--sync", "--no-progress", "--no-warm-start"])
    assert rc == 0
    rec = json.loads(out.with_suffix(".json").read_text())
    assert rec["command"].startswith("exoglove train --steps 120 --seed 2")
    assert rec["steps"] == 120 and rec["seed"] == 2
    assert set(rec["evals"][0]["success"]) >= {"glue_jar", "pen", "heavy_box"}
    assert "load_avg" in rec["machine_before"]
    from policy.checkpoint import load_grasp_policy
    pol = load_grasp_policy(out)
    assert pol.meta.env_id == "exoglove/Grasp-v0"
    from glove.params import default_params
    assert pol.meta.glove_version == default_params().version


def test_train_cli_defaults_are_the_shipped_recipe():
    """`exoglove train` with no flags is TrainCfg(), the recipe of the shipped policy but for
    its seed (1) and suite (robust), and the recorded command line reproduces a run's
    config."""
    import argparse

    from app.commands.train import command_line, config_from_args, register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(["train", "--out", "x.pt"])
    cfg = config_from_args(args)
    assert replace(cfg, out=TrainCfg().out) == TrainCfg()
    assert command_line(cfg) == "exoglove train --steps 30000 --seed 0 --out x.pt"
    td3 = config_from_args(parser.parse_args(["train", "--td3", "--sync", "--seed", "3"]))
    assert td3.ddpg.algorithm == "td3" and not td3.async_envs
    assert command_line(td3).endswith("--sync --td3")
    again = config_from_args(parser.parse_args(command_line(td3).split()[1:]))
    assert again == td3
    ideal = config_from_args(parser.parse_args(["train", "--actuators", "ideal"]))
    assert ideal.env_kwargs["cfg"].sim.actuators == "ideal"
    assert command_line(ideal).endswith("--actuators ideal")
    assert config_from_args(parser.parse_args(command_line(ideal).split()[1:])) == ideal
    # The shipped policy: these defaults but for its seed, the robust suite and no progress
    # bar (policy/checkpoints/README.md), as its recorded command line says.
    record = json.loads(DEFAULT_POLICY_PATH.with_suffix(".json").read_text())
    shipped = record["cfg"]
    differs = {k for k, v in TrainCfg().to_dict().items() if shipped.get(k) != v}
    assert differs <= {"seed", "out", "progress", "env_kwargs"}, differs
    assert shipped["env_kwargs"]["cfg"]["suite"]["name"] == "robust"
    assert "--suite robust" in record["command"]

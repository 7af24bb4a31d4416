"""Policy files: a round trip gives identical actions; a mismatched policy is refused."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

import sim
from policy.checkpoint import (
    CheckpointError,
    PolicyMeta,
    grasp_obs_layout,
    load_grasp_policy,
    load_policy,
    save_policy,
    sim_version,
)
from policy.ddpg import Actor, DDPGCfg

OBS, ACT = 25, 6


def _actor_and_meta(cfg: DDPGCfg) -> tuple[Actor, PolicyMeta]:
    torch.manual_seed(0)
    actor = Actor(OBS, -np.ones(ACT), np.ones(ACT), cfg.hidden, cfg.obs_norm, cfg.obs_clip)
    actor.norm.update(np.random.default_rng(0).random((100, OBS)))
    meta = PolicyMeta(algorithm=cfg.algorithm, env_id="exoglove/Grasp-v0", obs_size=OBS,
                      action_low=(-1.0,) * ACT, action_high=(1.0,) * ACT,
                      obs_layout="grasp:test-layout", glove_version="glove-1",
                      sim_version="sim-1", ddpg=cfg, train={"seed": 3, "steps": 10})
    return actor, meta


@pytest.mark.parametrize("cfg", [DDPGCfg(hidden=(32, 32)), DDPGCfg(hidden=(16,), obs_norm=False)])
def test_save_load_round_trip_gives_identical_actions(tmp_path, cfg):
    actor, meta = _actor_and_meta(cfg)
    path = save_policy(tmp_path / "p.pt", actor, meta)
    loaded = load_policy(path, expect_obs_layout="grasp:test-layout",
                         expect_glove_version="glove-1")
    obs = torch.as_tensor(np.random.default_rng(1).random((500, OBS)), dtype=torch.float32)
    with torch.no_grad():
        assert torch.equal(actor(obs), loaded.actor(obs))
    assert loaded.meta.ddpg == cfg
    assert loaded.meta.train["seed"] == 3
    assert loaded.meta.version.startswith(f"{cfg.algorithm}-")
    assert not any(p.requires_grad for p in loaded.actor.parameters())


def test_policy_for_another_glove_or_observation_is_refused(tmp_path):
    actor, meta = _actor_and_meta(DDPGCfg(hidden=(8,)))
    path = save_policy(tmp_path / "p.pt", actor, meta)
    with pytest.raises(CheckpointError, match="glove parameters version 'glove-1'.*'glove-2'"):
        load_policy(path, expect_glove_version="glove-2")
    with pytest.raises(CheckpointError, match="observation layout 'grasp:test-layout'"):
        load_policy(path, expect_obs_layout="grasp:other")
    with pytest.raises(CheckpointError, match="sim version 'sim-1'.*'sim-2'"):
        load_policy(path, expect_sim_version="sim-2")
    assert load_policy(path, expect_sim_version="sim-1").meta.sim_version == "sim-1"


def test_this_builds_sim_is_versioned_and_the_grasp_loader_checks_it(tmp_path):
    assert sim_version() == sim.SIM_VERSION != "unversioned"
    actor, meta = _actor_and_meta(DDPGCfg(hidden=(8,)))
    meta = replace(meta, obs_layout=grasp_obs_layout(), sim_version="unversioned")
    path = save_policy(tmp_path / "old.pt", actor, meta)
    with pytest.raises(CheckpointError, match="sim version 'unversioned'"):
        load_grasp_policy(path, "glove-1")
    save_policy(path, actor, replace(meta, sim_version=sim.SIM_VERSION))
    assert load_grasp_policy(path, "glove-1").meta.sim_version == sim.SIM_VERSION


def test_unreadable_or_foreign_files_are_refused(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_policy(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_policy(junk)
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(CheckpointError, match="not an ExoGlove policy"):
        load_policy(other)

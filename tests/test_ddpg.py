"""DDPG machinery: bounded actor, learning critic, normalizer, replay ring, noise."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from policy.ddpg import (
    Actor,
    DDPGAgent,
    DDPGCfg,
    ExplorationNoise,
    ObsNormalizer,
    ReplayBuffer,
    td3_cfg,
)

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py

OBS, ACT = 25, 6


def _batch(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.rand(n, OBS, generator=g),
            "action": torch.rand(n, ACT, generator=g) * 2 - 1,
            "reward": torch.rand(n, generator=g),
            "next_obs": torch.rand(n, OBS, generator=g),
            "done": (torch.rand(n, generator=g) < 0.1).float()}


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False, width=32)


@settings(max_examples=60, deadline=None)
@given(obs=arrays(np.float32, (8, OBS), elements=finite),
       low=st.floats(-20, 5, allow_nan=False), width=st.floats(1e-3, 30, allow_nan=False),
       weight_seed=st.integers(0, 2**31 - 1), gain=st.floats(0.1, 1e3))
def test_actor_output_always_inside_the_action_box(obs, low, width, weight_seed, gain):
    """Whatever the observation and the weights (scaled up to saturate tanh), the actor's
    action lies inside [low, high]."""
    torch.manual_seed(weight_seed)
    lo = np.full(ACT, low, dtype=np.float32)
    hi = (lo + np.float32(width)).astype(np.float32)
    actor = Actor(OBS, lo, hi, hidden=(16, 16), obs_norm=True)
    actor.norm.update(np.random.default_rng(weight_seed).normal(size=(32, OBS)))
    with torch.no_grad():
        for p in actor.net.parameters():
            p.mul_(gain)
        a = actor(torch.as_tensor(obs)).numpy()
    assert a.shape == (8, ACT)
    assert np.all(np.isfinite(a))
    assert np.all(a >= lo) and np.all(a <= hi)


def test_actor_on_the_grasp_box_maps_to_the_paper_force_range():
    """tanh into Box(-1, 1) then the env's (a + 1) / 2 * max equals the paper's sigmoid times
    the force factor: every force lies in 0-13 N."""
    actor = Actor(OBS, -np.ones(ACT), np.ones(ACT), hidden=(8,))
    with torch.no_grad():
        a = actor(torch.randn(256, OBS) * 100).numpy()
    force = (a + 1) / 2 * 13.0
    assert force.min() >= 0.0 and force.max() <= 13.0


def test_bad_action_bounds_are_refused():
    with pytest.raises(ValueError, match="high > low"):
        Actor(OBS, np.ones(ACT), np.ones(ACT))
    with pytest.raises(ValueError, match="finite"):
        Actor(OBS, -np.full(ACT, np.inf), np.ones(ACT))


@pytest.mark.parametrize("cfg", [DDPGCfg(hidden=(64, 64)), td3_cfg(hidden=(64, 64))],
                         ids=["ddpg", "td3"])
def test_one_update_lowers_critic_loss_on_a_fixed_batch(cfg):
    torch.manual_seed(0)
    agent = DDPGAgent(OBS, -np.ones(ACT), np.ones(ACT), cfg)
    batch = _batch(256)
    agent.actor.norm.update(batch["obs"].numpy())
    # TD3's target smoothing draws noise: the same seed gives each loss the same draw.
    torch.manual_seed(5)
    with torch.no_grad():
        before = float(agent.critic_loss(batch))
    torch.manual_seed(5)
    out = agent.update(batch)
    torch.manual_seed(5)
    with torch.no_grad():
        after = float(agent.critic_loss(batch))
    assert out["critic_loss"] == pytest.approx(before, rel=1e-5)
    assert after < before


def test_critic_fits_rewards_and_actor_climbs_the_critic():
    """With gamma 0 the critic must learn Q(s, a) = r; each actor step raises Q(s, mu(s))."""
    torch.manual_seed(1)
    cfg = DDPGCfg(hidden=(64, 64), gamma=0.0, critic_lr=3e-3, actor_lr=1e-4, obs_norm=False)
    agent = DDPGAgent(OBS, -np.ones(ACT), np.ones(ACT), cfg)
    g = torch.Generator().manual_seed(2)
    obs = torch.rand(512, OBS, generator=g)
    act = torch.rand(512, ACT, generator=g) * 2 - 1
    batch = {"obs": obs, "action": act, "reward": act.sum(-1) - (act ** 2).sum(-1),
             "next_obs": obs, "done": torch.ones(512)}
    first = agent.update(batch)["critic_loss"]
    for _ in range(300):
        last = agent.update(batch)["critic_loss"]
    assert last < 0.05 * first

    def q_of_actor() -> float:
        with torch.no_grad():
            return float(-agent.actor_loss(batch))

    before = q_of_actor()
    agent.critic_opt.param_groups[0]["lr"] = 0.0   # freeze the critic: only the actor moves
    for _ in range(20):
        agent.update(batch)
    assert q_of_actor() > before


def test_td3_naming_and_validation():
    assert DDPGCfg().algorithm == "ddpg"
    assert td3_cfg().algorithm == "td3"
    assert DDPGCfg(twin_critic=True).algorithm == "ddpg+"
    assert DDPGCfg.from_dict(td3_cfg().to_dict()) == td3_cfg()
    with pytest.raises(ValueError, match="gamma"):
        DDPGCfg(gamma=1.0).validate()
    with pytest.raises(ValueError, match="noise"):
        DDPGCfg(noise="pink").validate()  # type: ignore[arg-type]


def test_normalizer_matches_numpy_over_batches():
    rng = np.random.default_rng(3)
    data = rng.normal(2.0, 3.0, size=(1000, 4))
    data[:, 3] = 0.7  # a constant entry gets a finite scale
    norm = ObsNormalizer(4, clip=10.0)
    for chunk in np.array_split(data, 7):
        norm.update(chunk)
    np.testing.assert_allclose(norm.mean.numpy(), data.mean(0), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(norm.var.numpy(), data.var(0), rtol=1e-9, atol=1e-12)
    z = norm(torch.as_tensor(data, dtype=torch.float32)).numpy()
    assert np.all(np.isfinite(z))
    np.testing.assert_allclose(z[:, :3].mean(0), 0.0, atol=1e-3)
    np.testing.assert_allclose(z[:, :3].std(0), 1.0, atol=1e-3)
    assert np.all(z[:, 3] == 0.0)


def test_replay_buffer_ring_and_state_round_trip():
    buf = ReplayBuffer(OBS, ACT, capacity=10)
    for i in range(13):
        buf.add(np.full(OBS, i), np.full(ACT, i), i, np.full(OBS, i + 1), 0.0)
    assert len(buf) == 10 and buf.pos == 3
    assert sorted(buf.reward.tolist()) == list(range(3, 13))
    buf.add(np.zeros((4, OBS)), np.zeros((4, ACT)), np.zeros(4), np.zeros((4, OBS)), np.ones(4))
    assert buf.pos == 7 and buf.done.sum() == 4
    other = ReplayBuffer(OBS, ACT, capacity=10)
    other.load_state_dict(buf.state_dict())
    s1 = buf.sample(32, np.random.default_rng(0))
    s2 = other.sample(32, np.random.default_rng(0))
    for k in s1:
        assert torch.equal(s1[k], s2[k])
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(OBS, ACT, 4).sample(1, np.random.default_rng(0))


@pytest.mark.parametrize("kind", ["gaussian", "ou"])
def test_exploration_noise_has_the_configured_scale(kind):
    cfg = DDPGCfg(noise=kind, noise_std=0.2)
    noise = ExplorationNoise(cfg, np.full(ACT, 2.0), n_envs=4, rng=np.random.default_rng(0))
    samples = np.stack([noise() for _ in range(5000)])
    assert samples.shape == (5000, 4, ACT)
    assert samples.std() == pytest.approx(0.4, rel=0.1)
    noise.reset(1)
    assert np.all(noise.state[1] == 0.0)

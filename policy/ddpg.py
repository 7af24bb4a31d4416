"""DDPG (Lillicrap et al. 2016) in torch, written for the glove's force-control task.

The actor ends in tanh mapped affinely into the action box, so its output can never leave
the box: with the environment's symmetric Box(-1, 1) this is the paper's sigmoid output
times the force factor (Sec. 4.2.2), re-centred. The critic is Q(s, a). Both have target
copies updated by Polyak averaging. Exploration adds Gaussian or Ornstein-Uhlenbeck noise
to the actor's action and clips into the box.

TD3's three fixes (Fujimoto et al. 2018) are available behind flags of `DDPGCfg`: twin
critics with the minimum target, target policy smoothing, delayed actor updates. With all
three off (the default) this is DDPG, the algorithm the app names. One addition is on by
default: a Q-filtered behaviour-cloning term on demonstration transitions (DDPG from
demonstrations, Nair et al. 2018; `demo_bc_weight`, inert without demonstrations).
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

NoiseKind = Literal["gaussian", "ou"]


@dataclass(frozen=True)
class DDPGCfg:
    """Networks, optimisation and exploration of one DDPG agent."""

    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths of actor and critic (ReLU)."""
    actor_lr: float = 3e-5
    critic_lr: float = 1e-3
    gamma: float = 0.95
    """Discount per control step (10 Hz: 0.95 looks about 2 s ahead, half an episode)."""
    tau: float = 0.005
    """Polyak factor of the target networks."""
    batch_size: int = 256
    buffer_size: int = 200_000
    noise: NoiseKind = "gaussian"
    noise_std: float = 0.2
    """Exploration noise standard deviation, in units of the action box half-width."""
    ou_theta: float = 0.15
    """Mean reversion of the OU noise per step (only for noise="ou")."""
    obs_norm: bool = True
    """Standardize observations with running mean and std (frozen into the actor)."""
    obs_clip: float = 5.0
    """Standardized observations are clipped to +-obs_clip."""
    critic_grad_clip: float = 0.0
    """Clip the critic's gradient norm to this (0: off)."""
    twin_critic: bool = False
    """TD3: two critics, the target uses their minimum."""
    target_noise: float = 0.0
    """TD3: std of the Gaussian noise added to the target action (0: off)."""
    target_noise_clip: float = 0.5
    policy_delay: int = 1
    """TD3: update the actor and targets every `policy_delay` critic updates."""
    demo_bc_weight: float = 1.0
    """DDPG from demonstrations (Nair et al. 2018): weight of a Q-filtered behaviour-cloning
    term on demonstration samples: the actor is pulled toward a demonstrated action only
    where the critic rates that action above the actor's own. The policy term is then
    -Q / mean|Q| (as in TD3+BC) so the weight is scale-free. 0: off, plain DDPG."""

    def validate(self) -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden must be positive widths, got {self.hidden}")
        for name in ("actor_lr", "critic_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")
        if not 0 < self.tau <= 1:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        if self.batch_size < 1 or self.buffer_size < self.batch_size:
            raise ValueError(f"need 1 <= batch_size <= buffer_size, got {self.batch_size}, "
                             f"{self.buffer_size}")
        if self.noise not in ("gaussian", "ou"):
            raise ValueError(f"noise must be 'gaussian' or 'ou', got {self.noise!r}")
        if self.demo_bc_weight < 0:
            raise ValueError(f"demo_bc_weight must be >= 0, got {self.demo_bc_weight}")
        if self.noise_std < 0 or self.target_noise < 0 or self.target_noise_clip < 0:
            raise ValueError("noise standard deviations and clips must be >= 0")
        if self.policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {self.policy_delay}")

    @property
    def algorithm(self) -> str:
        """"ddpg", or "td3" when all three TD3 fixes are on, else "ddpg+" (some)."""
        fixes = (self.twin_critic, self.target_noise > 0, self.policy_delay > 1)
        if all(fixes):
            return "td3"
        return "ddpg+" if any(fixes) else "ddpg"

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> DDPGCfg:
        d = dict(d)
        d["hidden"] = tuple(d["hidden"])
        return DDPGCfg(**d)


def td3_cfg(**overrides: Any) -> DDPGCfg:
    """DDPGCfg with the three TD3 fixes switched on (Fujimoto et al. 2018 defaults)."""
    base: dict[str, Any] = dict(twin_critic=True, target_noise=0.2, target_noise_clip=0.5,
                                policy_delay=2)
    base.update(overrides)
    return DDPGCfg(**base)


def _mlp(n_in: int, hidden: tuple[int, ...], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.ReLU()]
        n_in = h
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


class ObsNormalizer(nn.Module):
    """Standardizes observations with a running mean and variance kept in buffers, so a
    saved actor carries its normalization. `update` is called by the trainer only."""

    # Buffers (registered in __init__), declared for the type checker.
    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor
    scale_mean: torch.Tensor
    scale_inv_std: torch.Tensor

    def __init__(self, size: int, clip: float = 5.0, enabled: bool = True) -> None:
        super().__init__()
        self.clip = float(clip)
        self.enabled = bool(enabled)
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(0.0, dtype=torch.float64))
        self.register_buffer("scale_mean", torch.zeros(size))
        self.register_buffer("scale_inv_std", torch.ones(size))

    @torch.no_grad()
    def update(self, batch: np.ndarray) -> None:
        """Chan's parallel update of mean and variance with a batch of observations."""
        if not self.enabled:
            return
        x = torch.as_tensor(np.asarray(batch, dtype=np.float64).reshape(-1, self.mean.numel()))
        n = float(x.shape[0])
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        tot = self.count + n
        delta = b_mean - self.mean
        self.mean += delta * n / tot
        m2 = self.var * self.count + b_var * n + delta.square() * self.count * n / tot
        self.var.copy_(m2 / tot)
        self.count.fill_(tot)
        self.scale_mean.copy_(self.mean.float())
        # A constant entry (a one-hot never seen, a sensor at rest) gets unit scale.
        self.scale_inv_std.copy_((1.0 / torch.sqrt(self.var + 1e-4)).float())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return obs
        return ((obs - self.scale_mean) * self.scale_inv_std).clamp(-self.clip, self.clip)


class Actor(nn.Module):
    """mu(s): normalized observation -> MLP -> tanh -> affine into [low, high]."""

    # Buffers (registered in __init__), declared for the type checker.
    low: torch.Tensor
    high: torch.Tensor
    half_width: torch.Tensor
    mid: torch.Tensor

    def __init__(self, obs_size: int, action_low: np.ndarray, action_high: np.ndarray,
                 hidden: tuple[int, ...] = (128, 128), obs_norm: bool = True,
                 obs_clip: float = 5.0) -> None:
        super().__init__()
        low = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        high = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        if low.shape != high.shape or low.ndim != 1 or not bool(torch.all(high > low)):
            raise ValueError(f"action bounds must be 1-D with high > low, got {low}, {high}")
        if not (bool(torch.all(torch.isfinite(low))) and bool(torch.all(torch.isfinite(high)))):
            raise ValueError("action bounds must be finite (a bounded actor needs a box)")
        self.obs_size = int(obs_size)
        self.action_size = int(low.numel())
        self.norm = ObsNormalizer(obs_size, obs_clip, obs_norm)
        self.net = _mlp(obs_size, tuple(hidden), self.action_size)
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.register_buffer("half_width", (high - low) / 2)
        self.register_buffer("mid", (high + low) / 2)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = torch.tanh(self.net(self.norm(obs))) * self.half_width + self.mid
        # Rounding in the affine map may overshoot a bound by one ulp; the box is a contract.
        return torch.minimum(torch.maximum(a, self.low), self.high)


class Critic(nn.Module):
    """Q(s, a) on the actor's normalized observation and the action scaled to [-1, 1]."""

    def __init__(self, obs_size: int, action_size: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = _mlp(obs_size + action_size, tuple(hidden), 1)

    def forward(self, obs_n: torch.Tensor, action_unit: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs_n, action_unit], dim=-1)).squeeze(-1)


class ReplayBuffer:
    """Fixed-size ring buffer of transitions in float32 numpy arrays."""

    def __init__(self, obs_size: int, action_size: int, capacity: int) -> None:
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_size), dtype=np.float32)
        self.action = np.zeros((capacity, action_size), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_size), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray | float,
            next_obs: np.ndarray, done: np.ndarray | float) -> None:
        """Add one transition, or a batch of them (leading axis). `done` means terminated
        (no bootstrap); a time-limit truncation is not done."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs.shape[1])
        n = obs.shape[0]
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.action[idx] = np.asarray(action, dtype=np.float32).reshape(n, -1)
        self.reward[idx] = np.asarray(reward, dtype=np.float32).reshape(n)
        self.next_obs[idx] = np.asarray(next_obs, dtype=np.float32).reshape(n, -1)
        self.done[idx] = np.asarray(done, dtype=np.float32).reshape(n)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        return {
            "obs": torch.from_numpy(self.obs[idx]),
            "action": torch.from_numpy(self.action[idx]),
            "reward": torch.from_numpy(self.reward[idx]),
            "next_obs": torch.from_numpy(self.next_obs[idx]),
            "done": torch.from_numpy(self.done[idx]),
        }

    def sample_range(self, batch_size: int, rng: np.random.Generator, end: int
                     ) -> dict[str, torch.Tensor] | None:
        """A batch from the first `end` transitions (None while fewer are stored)."""
        if self.size < end or end < 1:
            return None
        idx = rng.integers(0, end, size=batch_size)
        return {"obs": torch.from_numpy(self.obs[idx]),
                "action": torch.from_numpy(self.action[idx]),
                "reward": torch.from_numpy(self.reward[idx]),
                "next_obs": torch.from_numpy(self.next_obs[idx]),
                "done": torch.from_numpy(self.done[idx])}

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {"capacity": self.capacity, "pos": self.pos, "size": n,
                "obs": self.obs[:n].copy(), "action": self.action[:n].copy(),
                "reward": self.reward[:n].copy(), "next_obs": self.next_obs[:n].copy(),
                "done": self.done[:n].copy()}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        if int(d["capacity"]) != self.capacity:
            raise ValueError(f"replay buffer capacity {d['capacity']} != {self.capacity}")
        n = int(d["size"])
        for k in ("obs", "action", "reward", "next_obs", "done"):
            getattr(self, k)[:n] = d[k]
        self.pos, self.size = int(d["pos"]), n


class ExplorationNoise:
    """Gaussian or Ornstein-Uhlenbeck noise per environment, in action units."""

    def __init__(self, cfg: DDPGCfg, half_width: np.ndarray, n_envs: int,
                 rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.scale = np.asarray(half_width, dtype=np.float64) * cfg.noise_std
        self.rng = rng
        self.state = np.zeros((n_envs, self.scale.size))

    def reset(self, env_index: int | None = None) -> None:
        if env_index is None:
            self.state[:] = 0.0
        else:
            self.state[env_index] = 0.0

    def __call__(self) -> np.ndarray:
        eps = self.rng.standard_normal(self.state.shape)
        if self.cfg.noise == "gaussian":
            return eps * self.scale
        th = self.cfg.ou_theta
        # Stationary std of this discrete OU process is noise_std (per half-width).
        self.state += -th * self.state + math.sqrt(2 * th - th * th) * eps
        return self.state * self.scale


class DDPGAgent:
    """Actor, critic(s), their targets and optimisers; `update` is one gradient step."""

    def __init__(self, obs_size: int, action_low: np.ndarray, action_high: np.ndarray,
                 cfg: DDPGCfg | None = None) -> None:
        self.cfg = cfg or DDPGCfg()
        self.cfg.validate()
        c = self.cfg
        self.actor = Actor(obs_size, action_low, action_high, c.hidden, c.obs_norm, c.obs_clip)
        n_act = self.actor.action_size
        self.critics = nn.ModuleList(
            [Critic(obs_size, n_act, c.hidden) for _ in range(2 if c.twin_critic else 1)])
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critics_target = copy.deepcopy(self.critics).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.net.parameters(), lr=c.actor_lr,
                                          foreach=True)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=c.critic_lr,
                                           foreach=True)
        self.updates = 0
        # Target parameter pairs for the Polyak update (normalizer buffers are copied).
        self._pairs_src: list[torch.Tensor] = [*self.actor.net.parameters(),
                                               *self.critics.parameters()]
        self._pairs_dst: list[torch.Tensor] = [*self.actor_target.net.parameters(),
                                               *self.critics_target.parameters()]
        self._critic_pairs_src: list[torch.Tensor] = list(self.critics.parameters())

    @property
    def obs_size(self) -> int:
        return self.actor.obs_size

    @property
    def action_size(self) -> int:
        return self.actor.action_size

    def _unit(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.actor.mid) / self.actor.half_width

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for a batch (or one) of observations."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        return self.actor(x).numpy()

    def critic_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        c = self.cfg
        norm = self.actor.norm
        with torch.no_grad():
            next_obs_n = norm(batch["next_obs"])
            a2 = torch.tanh(self.actor_target.net(next_obs_n))  # unit box
            if c.target_noise > 0:
                eps = (torch.randn_like(a2) * c.target_noise).clamp(-c.target_noise_clip,
                                                                    c.target_noise_clip)
                a2 = (a2 + eps).clamp(-1.0, 1.0)
            q2 = torch.stack([q(next_obs_n, a2) for q in self.critics_target]).min(0).values
            y = batch["reward"] + c.gamma * (1.0 - batch["done"]) * q2
        obs_n = norm(batch["obs"])
        a = self._unit(batch["action"])
        return torch.stack([((q(obs_n, a) - y) ** 2).mean() for q in self.critics]).sum()

    def actor_loss(self, batch: dict[str, torch.Tensor],
                   demo: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
        obs_n = self.actor.norm(batch["obs"])
        q = self.critics[0](obs_n, torch.tanh(self.actor.net(obs_n)))
        w = self.cfg.demo_bc_weight
        if w <= 0 or demo is None:
            return -q.mean()
        loss = -q.mean() / q.abs().mean().detach().clamp_min(1e-6)
        d_obs = self.actor.norm(demo["obs"])
        pi = torch.tanh(self.actor.net(d_obs))
        a_demo = self._unit(demo["action"])
        with torch.no_grad():
            better = (self.critics[0](d_obs, a_demo) > self.critics[0](d_obs, pi)).float()
        return loss + w * (((pi - a_demo) ** 2).sum(-1) * better).mean()

    def bc_update(self, batch: dict[str, torch.Tensor]) -> float:
        """One behaviour-cloning step of the actor toward the batch's actions (used once, to
        start the actor from the demonstrations of a warm start); targets follow exactly."""
        obs_n = self.actor.norm(batch["obs"])
        loss = ((torch.tanh(self.actor.net(obs_n)) - self._unit(batch["action"])) ** 2).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        self.actor_target.net.load_state_dict(self.actor.net.state_dict())
        return float(loss.detach())

    def update(self, batch: dict[str, torch.Tensor], actor: bool = True,
               demo: dict[str, torch.Tensor] | None = None) -> dict[str, float]:
        """One critic step, and (every policy_delay, unless `actor` is False) one actor step
        and target update."""
        c = self.cfg
        loss_q = self.critic_loss(batch)
        self.critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        if c.critic_grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critics.parameters(), c.critic_grad_clip)
        self.critic_opt.step()
        self.updates += 1
        out = {"critic_loss": float(loss_q.detach())}
        if not actor:
            with torch.no_grad():
                n = len(self._critic_pairs_src)
                torch._foreach_lerp_(self._pairs_dst[-n:], self._critic_pairs_src, c.tau)
            return out
        if self.updates % c.policy_delay == 0:
            self.critics.requires_grad_(False)
            loss_a = self.actor_loss(batch, demo)
            self.actor_opt.zero_grad(set_to_none=True)
            loss_a.backward()
            self.actor_opt.step()
            self.critics.requires_grad_(True)
            with torch.no_grad():
                torch._foreach_lerp_(self._pairs_dst, self._pairs_src, c.tau)
            out["actor_loss"] = float(loss_a.detach())
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "critics": self.critics.state_dict(),
                "actor_target": self.actor_target.state_dict(),
                "critics_target": self.critics_target.state_dict(),
                "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(), "updates": self.updates}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.actor.load_state_dict(d["actor"])
        self.critics.load_state_dict(d["critics"])
        self.actor_target.load_state_dict(d["actor_target"])
        self.critics_target.load_state_dict(d["critics_target"])
        self.actor_opt.load_state_dict(d["actor_opt"])
        self.critic_opt.load_state_dict(d["critic_opt"])
        self.updates = int(d["updates"])

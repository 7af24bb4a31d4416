"""Train a DDPG force-control policy: `run_train(TrainCfg(...))` (CLI: `exoglove train`).

One loop, any gymnasium env with a Box action space (the grasp env, or Pendulum-v1 in
tests). Environments run in a vector env with same-step autoreset; with `async_envs` they
step in worker processes while this process does the gradient updates, so on two cores the
simulation and the learning overlap. Transitions, updates and evaluations happen in a fixed
order whatever the timing, so a run is reproducible from its seed.

Periodically the actor is evaluated deterministically (no noise) on fixed evaluation seeds:
per object on the grasp env (strict success rate), by mean return elsewhere, and once
right after behaviour cloning, so DDPG has to beat its own start to replace it. The best
evaluated actor is written to `out` (a policy file, see `policy.checkpoint`); the resumable
training state goes beside it (`<out>.state`).

The replay buffer can be warm-started with episodes of a demonstration controller (the
scripted baseline, with exploration noise); the learner is DDPG all the same, off-policy
data is what it is built for.
"""

from __future__ import annotations

import importlib
import json
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from policy.checkpoint import (
    GRASP_ENV_ID,
    PolicyMeta,
    env_obs_layout,
    load_train_state,
    save_policy,
    save_train_state,
)
from policy.ddpg import Actor, DDPGAgent, DDPGCfg, ExplorationNoise, ReplayBuffer
from policy.safety import AcceptsForceLimits

DEFAULT_POLICY_PATH = Path(__file__).parent / "checkpoints" / "ddpg_grasp.pt"


@dataclass(frozen=True)
class TrainCfg:
    """One training run."""

    steps: int = 30_000
    """Environment transitions in total (all envs together)."""
    seed: int = 0
    out: Path = Path("runs/ddpg_grasp.pt")
    """Where the best evaluated policy goes; the training state goes to <out>.state."""
    env_id: str = GRASP_ENV_ID
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1
    async_envs: bool = True
    """Step the envs in worker processes, overlapping simulation and gradient updates."""
    ddpg: DDPGCfg = field(default_factory=DDPGCfg)
    learning_starts: int = 2_000
    """Transitions collected before the first update."""
    random_steps: int = 0
    """Transitions with uniform random actions at the start (after any warm start)."""
    updates_per_step: float = 1.0
    """Gradient updates per environment transition (fractions accumulate)."""
    warm_start: str = "scripted"
    """Demonstration controller for the first `warm_start_steps`: "scripted" or
    "module:factory" (called with no arguments, returning `__call__(obs) -> action` with
    an optional `reset()`). Empty: none."""
    warm_start_steps: int = 4_000
    warm_start_noise: float = 0.05
    """Gaussian noise std (per action half-width) added to the demonstrations."""
    bc_updates: int = 4_000
    """After the warm start: this many behaviour-cloning steps start the actor from the
    demonstrations (then plain DDPG updates)."""
    obs_norm_steps: int = 4_000
    """Update the observation normalizer's statistics only during the first this-many
    transitions, then freeze them (0: update all along). Frozen statistics keep the
    actor's input mapping, and so a cloned demonstrator, from drifting under it."""
    critic_warmup_updates: int = 3_000
    """The first this-many DDPG updates train the critic only, so the actor is not pushed
    around by a critic that has not yet learned anything."""
    eval_every: int = 5_000
    eval_after_bc: bool = True
    """Also evaluate the actor right after behaviour cloning (a candidate for `out`)."""
    eval_episodes: int = 20
    """Per object on the grasp env, in total elsewhere. NOTE: on sim version 4, selection
    on 10 kept an actor that held all ten paper bowls of its evaluation and 17 of the
    bench's 20 (a kicked 8 g bowl is chaotic); 20 halve that noise."""
    eval_seed: int = 1_000_000
    """Evaluation episodes use seeds eval_seed + i, the same for every run and every eval."""
    goal_success: float = 0.95
    """The goal: strict success at least this on every object (grasp env)."""
    stop_at_goal: bool = False
    checkpoint_every: int = 25_000
    resume: bool = False
    torch_threads: int = 1
    progress: bool = True

    def validate(self) -> None:
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")
        if self.updates_per_step < 0:
            raise ValueError(f"updates_per_step must be >= 0, got {self.updates_per_step}")
        if self.eval_every < 1 or self.eval_episodes < 1 or self.checkpoint_every < 1:
            raise ValueError("eval_every, eval_episodes and checkpoint_every must be >= 1")
        if self.warm_start_steps > 0 and not self.warm_start:
            raise ValueError("warm_start_steps > 0 needs a warm_start controller")
        self.ddpg.validate()

    @property
    def state_path(self) -> Path:
        return Path(str(self.out) + ".state")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["out"] = str(self.out)
        d["ddpg"] = self.ddpg.to_dict()
        return d


@dataclass
class EvalResult:
    step: int
    wall_s: float
    success: dict[str, float]
    """Strict success rate per object (grasp env); empty elsewhere."""
    mean_return: float

    @property
    def min_success(self) -> float:
        return min(self.success.values()) if self.success else float("nan")

    def score(self) -> tuple[float, float, float]:
        """Order of merit: worst object, mean over objects, mean return."""
        if self.success:
            vals = list(self.success.values())
            return (min(vals), float(np.mean(vals)), self.mean_return)
        return (self.mean_return, self.mean_return, self.mean_return)


@dataclass
class TrainResult:
    policy_path: Path
    steps: int
    wall_s: float
    evals: list[EvalResult]
    best: EvalResult | None
    goal_reached_step: int | None
    goal_reached_s: float | None
    updates: int
    final_critic_loss: float | None
    meta: dict[str, Any] = field(default_factory=dict)


# --- environments ---------------------------------------------------------------------

def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """One env by id; the exoglove ids register on importing `sim`."""
    if env_id.startswith("exoglove/"):
        importlib.import_module("sim")
    return gym.make(env_id, **(env_kwargs or {}))


def _make_vec(cfg: TrainCfg) -> gym.vector.VectorEnv:
    fns = [partial(make_env, cfg.env_id, dict(cfg.env_kwargs)) for _ in range(cfg.n_envs)]
    mode = gym.vector.AutoresetMode.SAME_STEP
    if cfg.async_envs:
        return gym.vector.AsyncVectorEnv(fns, context="spawn", autoreset_mode=mode)
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)


def _objects(env: gym.Env) -> tuple[str, ...]:
    return tuple(getattr(env.unwrapped, "objects", ()) or ())


def _tell_limits(demo: Any, info: dict[str, Any], i: int) -> None:
    """Give a demonstration controller that shapes its output to the patient's limits env
    i's episode limits (`info["force_limit"]`, the grasp env's), if it reports them."""
    limits = info.get("force_limit")
    if isinstance(demo, AcceptsForceLimits) and limits is not None:
        demo.set_force_limits(tuple(float(x) for x in limits[i]))


def resolve_controller(spec: str) -> Callable[[], Any]:
    """A controller factory from "scripted" or "module:attr"."""
    if spec == "scripted":
        mod = importlib.import_module("policy.scripted")
        for name in ("ScriptedController", "ScriptedGrasp", "make_scripted"):
            if hasattr(mod, name):
                return getattr(mod, name)
        raise ValueError("policy.scripted has no ScriptedController")
    if ":" not in spec:
        raise ValueError(f"controller must be 'scripted' or 'module:attr', got {spec!r}")
    mod_name, attr = spec.split(":", 1)
    return getattr(importlib.import_module(mod_name), attr)


# --- evaluation -----------------------------------------------------------------------

@torch.no_grad()
def evaluate_actor(actor: Actor | Callable[[np.ndarray], np.ndarray], env: gym.Env,
                   episodes: int, seed: int) -> tuple[dict[str, float], float]:
    """Deterministic episodes: (success rate per object, mean return). On an env with an
    object catalogue, `episodes` per object with seeds seed + i; else `episodes` in all."""
    def act(o: np.ndarray) -> np.ndarray:
        if isinstance(actor, Actor):
            return actor(torch.as_tensor(o, dtype=torch.float32)).numpy()
        return np.asarray(actor(o))

    objects = _objects(env)
    returns: list[float] = []
    success: dict[str, float] = {}
    for name in objects or (None,):
        ok = 0
        for i in range(episodes):
            options = {"object": name} if name is not None else None
            obs, _ = env.reset(seed=seed + i, options=options)
            if hasattr(actor, "reset") and not isinstance(actor, Actor):
                actor.reset()
            limits = getattr(env.unwrapped, "force_limits", None)
            if isinstance(actor, AcceptsForceLimits) and limits is not None:
                actor.set_force_limits(limits)   # the episode's patient limits
            total, done = 0.0, False
            info: dict[str, Any] = {}
            while not done:
                obs, r, term, trunc, info = env.step(act(obs))
                total += float(r)
                done = bool(term or trunc)
            ok += bool(info.get("is_success", False))
            returns.append(total)
        if name is not None:
            success[name] = ok / episodes
    return success, float(np.mean(returns))


# --- the loop -------------------------------------------------------------------------

def _versions(env_id: str) -> tuple[str, str]:
    if env_id.startswith("exoglove/"):
        from policy.checkpoint import glove_version, sim_version
        return glove_version(), sim_version()
    return "n/a", "n/a"


def _policy_meta(cfg: TrainCfg, agent: DDPGAgent, env: gym.Env, extra: dict[str, Any]
                 ) -> PolicyMeta:
    glove_v, sim_v = _versions(cfg.env_id)
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"DDPG needs a Box action space, {cfg.env_id} has {space}")
    return PolicyMeta(algorithm=cfg.ddpg.algorithm, env_id=cfg.env_id, obs_size=agent.obs_size,
                      action_low=tuple(map(float, space.low)),
                      action_high=tuple(map(float, space.high)),
                      obs_layout=env_obs_layout(cfg.env_id, agent.obs_size),
                      glove_version=glove_v, sim_version=sim_v, ddpg=cfg.ddpg, train=extra)


def run_train(cfg: TrainCfg, on_eval: Callable[[EvalResult], None] | None = None
              ) -> TrainResult:
    """Train, evaluate periodically, keep the best policy at cfg.out; returns a summary."""
    cfg.validate()
    t0 = time.perf_counter()
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    eval_env = make_env(cfg.env_id, cfg.env_kwargs)
    space = eval_env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"DDPG needs a Box action space, {cfg.env_id} has {space}")
    obs_shape = eval_env.observation_space.shape
    if obs_shape is None:
        raise ValueError(f"{cfg.env_id}: the observation space has no shape")
    obs_size = int(np.prod(obs_shape))
    agent = DDPGAgent(obs_size, space.low, space.high, cfg.ddpg)
    buffer = ReplayBuffer(obs_size, agent.action_size, cfg.ddpg.buffer_size)
    half = (space.high - space.low) / 2.0
    noise = ExplorationNoise(cfg.ddpg, half, cfg.n_envs, rng)

    step, episodes, evals = 0, 0, []
    best: EvalResult | None = None
    goal_step: int | None = None
    goal_s: float | None = None
    wall_before = 0.0
    if cfg.resume and cfg.state_path.is_file():
        st = load_train_state(cfg.state_path)
        agent.load_state_dict(st["agent"])
        buffer.load_state_dict({k: (v.numpy() if torch.is_tensor(v) else v)
                                for k, v in st["buffer"].items()})
        rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        step, episodes = int(st["step"]), int(st["episodes"])
        evals = [EvalResult(**e) for e in st["evals"]]
        best = EvalResult(**st["best"]) if st.get("best") else None
        goal_step, goal_s = st.get("goal_step"), st.get("goal_s")
        wall_before = float(st["wall_s"])

    def wall() -> float:
        return wall_before + time.perf_counter() - t0

    demo_factory = resolve_controller(cfg.warm_start) if cfg.warm_start_steps > 0 else None
    demos = [demo_factory() for _ in range(cfg.n_envs)] if demo_factory else []
    envs = _make_vec(cfg)
    # Seeds: fresh runs start at seed*1000 + i; a resumed run re-seeds from its step count.
    base = cfg.seed * 1000 + (step // max(cfg.n_envs, 1)) * 7919
    # Sync/AsyncVectorEnv take one seed per env; VectorEnv.reset is typed for one int.
    obs, reset_info = envs.reset(seed=[base + i for i in range(cfg.n_envs)])  # type: ignore[arg-type]
    for k, d in enumerate(demos):
        getattr(d, "reset", lambda: None)()
        _tell_limits(d, reset_info, k)
    noise.reset()
    update_credit = 0.0
    bc_done = step > cfg.warm_start_steps
    # The warm start's transitions are the buffer's first ones (it never wraps over them
    # while buffer_size exceeds the run): demonstrations for the Q-filtered BC term.
    n_demo = min(cfg.warm_start_steps, cfg.ddpg.buffer_size)
    use_demo = (cfg.ddpg.demo_bc_weight > 0 and n_demo > 0
                and cfg.ddpg.buffer_size >= cfg.steps)
    last_losses: dict[str, float] = {}
    recent_success: deque[bool] = deque(maxlen=100)
    next_eval = (step // cfg.eval_every + 1) * cfg.eval_every
    next_ckpt = (step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
    is_async = isinstance(envs, gym.vector.AsyncVectorEnv)

    from tqdm import tqdm
    bar = tqdm(total=cfg.steps, initial=step, disable=not cfg.progress, unit="step",
               dynamic_ncols=True, desc=f"train {cfg.ddpg.algorithm}")

    def do_eval() -> None:
        nonlocal best, goal_step, goal_s
        agent.actor.eval()
        success, ret = evaluate_actor(agent.actor, eval_env, cfg.eval_episodes, cfg.eval_seed)
        agent.actor.train()
        res = EvalResult(step, wall(), success, ret)
        evals.append(res)
        if best is None or res.score() > best.score():
            best = res
            save_policy(cfg.out, agent.actor, _policy_meta(cfg, agent, eval_env, _train_meta(
                cfg, step, res, wall(), agent.updates)))
        if (goal_step is None and success
                and min(success.values()) >= cfg.goal_success):
            goal_step, goal_s = step, wall()
        bar.set_postfix(eval_min=f"{res.min_success:.2f}" if success else f"{ret:.1f}",
                        best=f"{best.score()[0]:.2f}", refresh=False)
        if on_eval is not None:
            on_eval(res)

    def checkpoint() -> None:
        save_train_state(cfg.state_path, {
            "cfg": json.dumps(cfg.to_dict()), "agent": agent.state_dict(),
            "buffer": {k: (torch.from_numpy(v) if isinstance(v, np.ndarray) else v)
                       for k, v in buffer.state_dict().items()},
            "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
            "step": step, "episodes": episodes, "wall_s": wall(),
            "evals": [asdict(e) for e in evals], "best": asdict(best) if best else None,
            "goal_step": goal_step, "goal_s": goal_s})

    try:
        while step < cfg.steps:
            if step < cfg.warm_start_steps and demos:
                action = np.stack([np.asarray(d(o), dtype=np.float64)
                                   for d, o in zip(demos, obs, strict=True)])
                action = action + rng.standard_normal(action.shape) * half * cfg.warm_start_noise
            elif step < cfg.warm_start_steps + cfg.random_steps:
                action = rng.uniform(space.low, space.high, size=(cfg.n_envs, agent.action_size))
            else:
                action = agent.act(obs) + noise()
            action = np.clip(action, space.low, space.high).astype(np.float32)
            if is_async:
                envs.step_async(action)  # type: ignore[attr-defined]
            # Updates on the data so far; with async envs they overlap the simulation.
            eval_bc = False
            if (cfg.bc_updates > 0 and not bc_done and demos
                    and step >= cfg.warm_start_steps):
                for _ in range(cfg.bc_updates):
                    last_losses = {"bc_loss": agent.bc_update(
                        buffer.sample(cfg.ddpg.batch_size, rng))}
                bc_done = True
                eval_bc = cfg.eval_after_bc
            if len(buffer) >= cfg.learning_starts:
                update_credit += cfg.updates_per_step * cfg.n_envs
                while update_credit >= 1.0:
                    demo = (buffer.sample_range(cfg.ddpg.batch_size, rng, n_demo)
                            if use_demo else None)
                    last_losses = agent.update(
                        buffer.sample(cfg.ddpg.batch_size, rng),
                        actor=agent.updates >= cfg.critic_warmup_updates, demo=demo)
                    update_credit -= 1.0
            if is_async:
                nobs, rew, term, trunc, info = envs.step_wait()  # type: ignore[attr-defined]
            else:
                nobs, rew, term, trunc, info = envs.step(action)
            done = np.logical_or(term, trunc)
            real_next = np.array(nobs, copy=True)
            if done.any():
                fin_mask = info.get("_final_obs", done)
                for i in np.flatnonzero(done):
                    if fin_mask[i]:
                        real_next[i] = info["final_obs"][i]
                    noise.reset(int(i))
                    if demos:
                        getattr(demos[i], "reset", lambda: None)()
                        _tell_limits(demos[i], info, int(i))   # the new episode's (same step)
                    fi = info.get("final_info", {})
                    if "is_success" in fi:
                        recent_success.append(bool(fi["is_success"][i]))
                    episodes += 1
            buffer.add(obs, action, rew, real_next, term)
            if cfg.obs_norm_steps <= 0 or step < cfg.obs_norm_steps:
                agent.actor.norm.update(obs)
            obs = nobs
            if eval_bc:
                # The cloned actor, before any DDPG update of it, competes for `out` too:
                # DDPG must improve on its behaviour-cloning start to replace it.
                do_eval()
            step += cfg.n_envs
            bar.update(cfg.n_envs)
            if step >= next_eval:
                next_eval += cfg.eval_every
                do_eval()
                if cfg.stop_at_goal and goal_step is not None:
                    break
            if step >= next_ckpt:
                next_ckpt += cfg.checkpoint_every
                checkpoint()
            if recent_success and step % 1000 < cfg.n_envs:
                bar.set_postfix(train_succ=f"{np.mean(recent_success):.2f}",
                                q=f"{last_losses.get('critic_loss', math.nan):.3g}",
                                best=f"{best.score()[0]:.2f}" if best else "-", refresh=False)
        if not evals or evals[-1].step != step:
            do_eval()
        checkpoint()
    finally:
        bar.close()
        envs.close()
        eval_env.close()
    assert best is not None
    return TrainResult(policy_path=cfg.out, steps=step, wall_s=wall(), evals=evals, best=best,
                       goal_reached_step=goal_step, goal_reached_s=goal_s,
                       updates=agent.updates,
                       final_critic_loss=last_losses.get("critic_loss"),
                       meta={"episodes": episodes})


def _train_meta(cfg: TrainCfg, step: int, res: EvalResult, wall_s: float, updates: int
                ) -> dict[str, Any]:
    return {"seed": cfg.seed, "steps": step, "updates": updates, "wall_s": round(wall_s, 1),
            "eval_episodes": cfg.eval_episodes, "eval_seed": cfg.eval_seed,
            "eval_success": dict(res.success), "eval_mean_return": res.mean_return,
            "train_cfg": json.dumps(replace(cfg, out=Path(cfg.out.name)).to_dict())}

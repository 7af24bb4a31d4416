"""Benchmark: the shipped DDPG policy against the scripted baseline, as one table.

Run: `python -m bench.bench_policy [--episodes N] [--train-steps N] [--sb3-steps N]`.

Rows: training wall time to the goal (strict success >= 95 % on every object) on this
machine, inference latency per 10 Hz control step (p50, p99: Observation -> normalization ->
actor -> Command, the runner's path; the scripted controller timed the same way), and the
strict success rate per object over N randomized episodes (seeded, deterministic actions;
the same episodes for every column). Training time comes from the shipped checkpoint's run
record unless `--train-steps` retrains here (fresh, `exoglove train`'s recipe, stopping at
the goal). With `--sb3-steps`, Stable-Baselines3 TD3 (if installed) trains on the same
environment and is a third column (its wall time for that budget in the training row).
The machine's load average is printed: other processes share these two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from glove.device import GraspTask
from policy.evaluate import EvaluationResult, evaluate
from policy.learned import LearnedController, LearnedPolicy
from policy.scripted import ScriptedController
from policy.train import DEFAULT_POLICY_PATH, TrainCfg, run_train
from sim.device import SimDevice
from sim.observation import normalize_observation


def _percentiles_ms(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def inference_latency(controller: Any, steps: int = 2000) -> tuple[float, float]:
    """p50, p99 (ms) of one control step's computation: the controller's __call__ on
    device Observations recorded from a real SimDevice grasp (device time excluded)."""
    dev = SimDevice()
    observations = []
    for obj, grasp in (("glue_jar", "cylinder"), ("tennis_ball", "sphere"), ("pen", "tripod"),
                       ("flat_box", "lateral"), ("small_box", "tip")):
        task = GraspTask(grasp, obj, seed=0)
        obs = dev.reset(task)
        controller.reset(task)
        for _ in range(40):
            observations.append((task, obs))
            obs = dev.step(controller(obs))
    dev.close()
    times = []
    for i in range(steps):
        task, obs = observations[i % len(observations)]
        if i % 40 == 0:
            controller.reset(task)
        t0 = time.perf_counter()
        controller(obs)
        times.append(time.perf_counter() - t0)
    return _percentiles_ms(times)


class _ScriptedRunnerController:
    """The scripted baseline behind the runner's Controller shape (for the latency row)."""

    name, version = "scripted", "1"

    def __init__(self) -> None:
        from glove.params import default_params
        from policy.learned import action_to_command
        self._p = default_params()
        self._to_cmd = action_to_command
        self._c = ScriptedController()
        self._grasp = "cylinder"

    def reset(self, task: GraspTask) -> None:
        self._grasp = task.grasp
        self._c.reset()

    def __call__(self, obs):  # noqa: ANN001, ANN204
        v = normalize_observation(obs, self._p, self._grasp)
        return self._to_cmd(self._c(v), self._grasp, self._p)


def _train_record(policy_path: Path) -> dict[str, Any]:
    rec = policy_path.with_suffix(".json")
    return json.loads(rec.read_text()) if rec.is_file() else {}


def sb3_td3(steps: int, seed: int) -> tuple[Any, float] | None:
    """SB3 TD3 trained on exoglove/Grasp-v0 for `steps` (None if SB3 is not installed)."""
    try:
        from stable_baselines3 import TD3
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError:
        return None
    from policy.train import make_env
    torch.set_num_threads(1)
    env = make_env("exoglove/Grasp-v0")
    noise = NormalActionNoise(np.zeros(6), 0.2 * np.ones(6))
    model = TD3("MlpPolicy", env, action_noise=noise, seed=seed, learning_starts=2000,
                policy_kwargs={"net_arch": [128, 128]}, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0

    class _Peer:
        def reset(self) -> None:
            pass

        def __call__(self, obs: np.ndarray) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

    return _Peer(), wall


def run_bench(episodes: int = 20, seed: int = 0, policy_path: Path | None = None,
              train_steps: int = 0, sb3_steps: int = 0) -> str:
    torch.set_num_threads(1)
    policy_path = Path(policy_path or DEFAULT_POLICY_PATH)
    load0 = os.getloadavg()
    train_note, train_s = "", None
    if train_steps > 0:
        out = Path("runs/bench_policy.pt")
        res = run_train(replace(TrainCfg(), steps=train_steps, out=out, stop_at_goal=True,
                                progress=False))
        train_s = res.goal_reached_s
        train_note = (f"fresh run here, {res.steps} steps, {res.wall_s:.0f} s"
                      + ("" if train_s is not None else ": goal not reached"))
    else:
        rec = _train_record(policy_path)
        train_s = rec.get("goal_reached_s")
        if rec:
            train_note = (f"from {policy_path.with_suffix('.json').name}: "
                          f"{rec.get('command', '?')}, {rec.get('wall_s', '?')} s in all, load "
                          f"{rec.get('machine_before', {}).get('load_avg', '?')}")
    policy = LearnedPolicy.from_path(policy_path)
    p50, p99 = inference_latency(LearnedController(policy))
    obs_v = np.random.default_rng(0).random((256, policy.actor.obs_size)).astype(np.float32)
    times = []
    for i in range(4000):
        t0 = time.perf_counter()
        policy(obs_v[i % 256])
        times.append(time.perf_counter() - t0)
    a50, a99 = _percentiles_ms(times)
    s50, s99 = inference_latency(_ScriptedRunnerController())
    ours = evaluate(policy, episodes=episodes, seed=seed, name="ddpg")
    base = evaluate(ScriptedController(), episodes=episodes, seed=seed, name="scripted")
    peer: EvaluationResult | None = None
    peer_wall = None
    if sb3_steps > 0:
        got = sb3_td3(sb3_steps, seed)
        if got is not None:
            peer_ctrl, peer_wall = got
            peer = evaluate(peer_ctrl, episodes=episodes, seed=seed, name="sb3-td3")

    cols = ["shipped DDPG", "scripted"] + (["SB3 TD3"] if peer else [])
    w = 14
    head = f"{'':<34}" + "".join(f"{c:>{w}}" for c in cols)
    lines = [f"policy benchmark: {episodes} randomized episodes per object (seed {seed}), "
             f"one torch thread; load avg {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} "
             f"on {os.cpu_count()} CPUs", head, "-" * len(head)]

    def row(label: str, vals: list[str]) -> None:
        lines.append(f"{label:<34}" + "".join(f"{v:>{w}}" for v in vals))

    tr = "not reached" if train_s is None else f"{train_s:.0f} s"
    row("training wall time to goal", [tr, "n/a"]
        + ([f"{peer_wall:.0f} s*"] if peer else []))
    row("inference p50 per step (ms)", [f"{p50:.3f}", f"{s50:.3f}"] + (["-"] if peer else []))
    row("inference p99 per step (ms)", [f"{p99:.3f}", f"{s99:.3f}"] + (["-"] if peer else []))
    row("  actor alone p50 / p99 (ms)", [f"{a50:.3f}/{a99:.3f}", "-"] + (["-"] if peer else []))
    results = [ours, base] + ([peer] if peer else [])
    for i, o in enumerate(ours.objects):
        row(f"success {o.object} ({o.grasp})",
            [f"{r.objects[i].success_rate:.0%}" for r in results])
    row("success mean", [f"{r.mean_success:.0%}" for r in results])
    row("success worst object", [f"{min(x.success_rate for x in r.objects):.0%}"
                                 for r in results])
    row("mean peak force (N)", [f"{np.mean([x.mean_peak_force_n for x in r.objects]):.2f}"
                                for r in results])
    row("mean |dF/dt| (N/s)", [f"{np.mean([x.mean_force_rate_n_s for x in r.objects]):.2f}"
                               for r in results])
    beats = all(a.success_rate >= b.success_rate for a, b in
                zip(ours.objects, base.objects, strict=True))
    lines.append("-" * len(head))
    lines.append(f"shipped >= scripted on every object: {'yes' if beats else 'NO'}; goals: "
                 f"success >= 95 % each ({'met' if min(o.success_rate for o in ours.objects) >= 0.95 else 'NOT met'}), "
                 f"training < 20 min ({'met' if train_s is not None and train_s < 1200 else 'NOT met'}), "
                 f"p99 < 1 ms ({'met' if p99 < 1.0 else 'NOT met'})")
    if train_note:
        lines.append(f"training: {train_note}")
    if peer:
        lines.append(f"* SB3 TD3: wall time of its {sb3_steps}-step budget (same env, "
                     "net 128x128, default hyperparameters otherwise), not time to goal")
    load1 = os.getloadavg()
    lines.append(f"load avg at the end: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", type=Path, default=None)
    p.add_argument("--train-steps", type=int, default=0,
                   help="retrain from scratch here (stop at the goal) instead of reading the "
                        "shipped run record")
    p.add_argument("--sb3-steps", type=int, default=0, help="train SB3 TD3 as a peer")
    a = p.parse_args()
    print(run_bench(a.episodes, a.seed, a.policy, a.train_steps, a.sb3_steps))


if __name__ == "__main__":
    main()

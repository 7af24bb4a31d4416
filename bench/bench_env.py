"""Benchmark: grasp-environment control steps/s against raw `mj_step` on the same model,
and the scripted baseline's success table. Run: `python -m bench.bench_env [--episodes N]`.

Both run in this process on the same compiled model: states are recorded from randomized
episodes, then from each state the raw frame_skip x mj_step and env.step are timed back
to back, so the ratio is the environment's own cost (action map, observation, reward,
contact checks) over the physics it runs, and load from other processes hits both alike.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from policy.evaluate import evaluate, format_table
from policy.scripted import ScriptedController
from sim.env import GraspEnv

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _record(env: GraspEnv, obj: str, steps: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Physics state before each control step, and the action taken, over `steps` steps
    of randomized episodes."""
    rng = np.random.default_rng(0)
    env.reset(seed=0, options={"object": obj})
    sc = env.scene
    assert sc is not None
    size = mujoco.mj_stateSize(sc.model, _STATE)
    out = []
    for i in range(steps):
        buf = np.empty(size)
        mujoco.mj_getState(sc.model, sc.data, buf, _STATE)
        a = rng.uniform(-0.2, 0.6, 6).astype(np.float32)
        out.append((buf, a))
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset(seed=i, options={"object": obj})
    return out


def _paired(env: GraspEnv, record: list[tuple[np.ndarray, np.ndarray]], repeats: int = 3
            ) -> tuple[float, float]:
    """Seconds per control step of env.step and of the raw frame_skip x mj_step, timed
    back to back from each recorded state (so load from other processes hits both alike);
    the best of `repeats` per state."""
    sc = env.scene
    assert sc is not None
    m, d = sc.model, sc.data
    t_env = np.full(len(record), np.inf)
    t_raw = np.full(len(record), np.inf)
    for _ in range(repeats):
        for k, (buf, a) in enumerate(record):
            mujoco.mj_setState(m, d, buf, _STATE)
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, nstep=sc.frame_skip)
            t1 = time.perf_counter()
            mujoco.mj_setState(m, d, buf, _STATE)
            t2 = time.perf_counter()
            env.step(a)
            t3 = time.perf_counter()
            t_raw[k] = min(t_raw[k], t1 - t0)
            t_env[k] = min(t_env[k], t3 - t2)
    return float(t_env.sum()), float(t_raw.sum())


def run_bench(episodes: int = 10, steps: int = 400, seed: int = 0) -> str:
    env = GraspEnv()
    env.reset(seed=seed)
    sc = env.scene
    assert sc is not None
    lines = [f"environment speed: control steps/s (each {sc.frame_skip} x "
             f"{sc.model.opt.timestep * 1e3:g} ms of physics); raw = the same",
             "mj_step calls from the same recorded states, same model, timed back to back",
             f"{'object':<13} {'raw mj_step':>12} {'env.step':>10} {'overhead':>9}"]
    overheads = []
    for obj in ("tennis_ball", "water_bottle", "pen", "small_box"):
        record = _record(env, obj, steps)
        t_env, t_raw = _paired(env, record)
        raw, envr = len(record) / t_raw, len(record) / t_env
        over = t_env / t_raw - 1.0
        overheads.append(over)
        lines.append(f"{obj:<13} {raw:>12.0f} {envr:>10.0f} {over:>9.1%}")
    lines.append(f"{'mean':<13} {'':>12} {'':>10} {float(np.mean(overheads)):>9.1%}"
                 "   (goal <= 15 %)")
    env.close()
    lines.append("")
    lines.append(f"scripted baseline, {episodes} randomized episodes per object (seed {seed})")
    lines.append(format_table(evaluate(ScriptedController(), episodes=episodes, seed=seed,
                                       name="scripted")))
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    print(run_bench(a.episodes, a.steps, a.seed))


if __name__ == "__main__":
    main()

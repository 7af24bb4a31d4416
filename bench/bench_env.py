"""Benchmark: grasp-environment control steps/s against raw `mj_step` on the same model,
and the scripted baseline's success table. Run: `python -m bench.bench_env [--episodes N]`.

Both loops run in this process, one after the other, on the same compiled model; the raw
loop advances the same frame_skip physics steps per control step with constant controls,
so the ratio is the environment's own cost (action map, observation, reward, contact
checks) over the physics it runs.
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


def _episodes(env: GraspEnv, obj: str, steps: int) -> tuple[float, list[np.ndarray]]:
    """Run env.step for `steps` control steps (resetting as episodes end); return the
    wall time spent in step() and the physics state before each step."""
    rng = np.random.default_rng(0)
    env.reset(seed=0, options={"object": obj})
    sc = env.scene
    assert sc is not None
    states, spent = [], 0.0
    size = mujoco.mj_stateSize(sc.model, _STATE)
    for i in range(steps):
        buf = np.empty(size)
        mujoco.mj_getState(sc.model, sc.data, buf, _STATE)
        states.append(buf)
        a = rng.uniform(-0.2, 0.6, 6).astype(np.float32)
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        spent += time.perf_counter() - t0
        if term or trunc:
            env.reset(seed=i, options={"object": obj})
    return spent, states


def _raw(env: GraspEnv, states: list[np.ndarray]) -> float:
    """Wall time of the same frame_skip x mj_step from each recorded state."""
    sc = env.scene
    assert sc is not None
    m, d = sc.model, sc.data
    spent = 0.0
    for buf in states:
        mujoco.mj_setState(m, d, buf, _STATE)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=sc.frame_skip)
        spent += time.perf_counter() - t0
    return spent


def run_bench(episodes: int = 10, steps: int = 400, seed: int = 0) -> str:
    lines = ["environment speed: control steps/s (each 50 x 2 ms of physics); raw = the same",
             "mj_step calls replayed from the env's own states, same model, same run",
             f"{'object':<13} {'raw mj_step':>12} {'env.step':>10} {'overhead':>9}"]
    env = GraspEnv()
    overheads = []
    for obj in ("tennis_ball", "water_bottle", "pen", "small_box"):
        t_env, t_raw = [], []
        for _ in range(2):  # interleaved, best of two
            spent, states = _episodes(env, obj, steps)
            t_env.append(spent)
            t_raw.append(_raw(env, states))
        raw, envr = steps / min(t_raw), steps / min(t_env)
        over = raw / envr - 1.0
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

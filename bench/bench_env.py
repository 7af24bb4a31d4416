"""Benchmark: grasp-environment control steps/s with firmware actuators against ideal ones
and against raw `mj_step` on the same models, and the scripted baseline's success with each.
Run: `python -m bench.bench_env [--episodes N] [--timed-episodes N] [--repeats N]`.

What is timed. With firmware actuators a step's state includes the firmware core's and the
actuator model's own (PID integrators, filters, winding current), which `mj_setState` cannot
restore, so env steps are not timed from restored states. Instead whole episodes are replayed:
per object, the same seeds and the same random action sequences run on an ideal-actuator env
and on a firmware-actuator env, interleaved (one episode of each, back to back, the order
swapped every repeat), `repeats` times. Each episode is deterministic (checked: every repeat
sees the same observations), so each control step's time is the best of its repeats. Resets
are not timed. Before each env.step the MuJoCo state is saved, frame_skip raw `mj_step` calls
are timed from it (the controls and applied forces it holds kept constant, no firmware), and
the state is restored; that leaves the episode bit-identical (checked once when this was
written), and times each model's physics along its own trajectory right beside its env step,
so load from other processes hits both alike.

The two models run the same actions but not the same trajectory (the firmware's forces are
its control loops' through the actuator model, not the commanded ones), and each episode ends
where it ends (termination or the time limit): steps/s is steps over their summed best
times, the firmware's cost over ideal is the ratio of the env's seconds per step, and the
raw columns show how much of that is the physics of a different trajectory. The summary's
last number divides that out: the firmware env's time over its raw physics, against the
ideal env's over its own (the mean overheads' ratio).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from policy.evaluate import EvaluationResult, evaluate
from policy.scripted import ScriptedController
from sim.env import GraspEnv, GraspEnvCfg
from sim.model import SimCfg

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
MODELS = ("ideal", "firmware")
TIMED_OBJECTS = ("tennis_ball", "water_bottle", "pen", "small_box")
FIRMWARE_COST_GOAL = 0.25
"""Issue #14: firmware actuators cost at most 25 % over ideal per control step."""


@dataclass(frozen=True)
class _Episode:
    env_s: np.ndarray   # seconds of each env.step
    raw_s: np.ndarray   # seconds of frame_skip x mj_step from the state before it
    obs: np.ndarray     # the observations, to check that a repeat replays the episode


def _make_env(actuators: str) -> GraspEnv:
    return GraspEnv(GraspEnvCfg(sim=SimCfg(actuators=actuators)))


def _actions(seed: int, steps: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.2, 0.6, (steps, 6)).astype(np.float32)


def _episode(env: GraspEnv, obj: str, seed: int, actions: np.ndarray) -> _Episode:
    """One episode from reset(seed) under `actions`, timing each env.step and the raw
    frame_skip x mj_step from the state before it (saved and restored around it)."""
    env.reset(seed=seed, options={"object": obj})
    sc = env.scene
    assert sc is not None
    m, d = sc.model, sc.data
    buf = np.empty(mujoco.mj_stateSize(m, _STATE))
    env_s, raw_s, obs = [], [], []
    for a in actions:
        mujoco.mj_getState(m, d, buf, _STATE)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=sc.frame_skip)
        t1 = time.perf_counter()
        mujoco.mj_setState(m, d, buf, _STATE)
        t2 = time.perf_counter()
        o, _, term, trunc, _ = env.step(a)
        t3 = time.perf_counter()
        raw_s.append(t1 - t0)
        env_s.append(t3 - t2)
        obs.append(o)
        if term or trunc:
            break
    return _Episode(np.array(env_s), np.array(raw_s), np.array(obs))


@dataclass(frozen=True)
class ObjectTiming:
    """Best-of-repeats totals for one object and one actuator model."""

    steps: int
    env_s: float
    raw_s: float

    @property
    def env_per_s(self) -> float:
        return self.steps / self.env_s

    @property
    def raw_per_s(self) -> float:
        return self.steps / self.raw_s

    @property
    def overhead(self) -> float:
        """The env's own cost over the physics it runs."""
        return self.env_s / self.raw_s - 1.0


def time_object(envs: dict[str, GraspEnv], obj: str, episodes: int, repeats: int, seed: int
                ) -> dict[str, ObjectTiming]:
    """Per actuator model: the best of `repeats` per control step over `episodes` episodes
    (seeds seed..seed+episodes-1), the models interleaved episode by episode."""
    steps = envs[MODELS[0]].max_steps
    best: dict[str, list[_Episode]] = {k: [] for k in MODELS}
    for r in range(repeats):
        for i in range(episodes):
            acts = _actions(seed + i, steps)
            for k in (MODELS if r % 2 == 0 else MODELS[::-1]):
                ep = _episode(envs[k], obj, seed + i, acts)
                if r == 0:
                    best[k].append(ep)
                    continue
                first = best[k][i]
                if not np.array_equal(ep.obs, first.obs):
                    raise RuntimeError(f"{k} actuators, {obj}, seed {seed + i}: a repeat did "
                                       "not replay the episode; its timings cannot be paired")
                best[k][i] = _Episode(np.minimum(first.env_s, ep.env_s),
                                      np.minimum(first.raw_s, ep.raw_s), first.obs)
    return {k: ObjectTiming(steps=sum(len(e.env_s) for e in eps),
                            env_s=float(sum(e.env_s.sum() for e in eps)),
                            raw_s=float(sum(e.raw_s.sum() for e in eps)))
            for k, eps in best.items()}


def speed_table(episodes: int = 10, repeats: int = 3, seed: int = 0) -> str:
    envs = {k: _make_env(k) for k in MODELS}
    envs["ideal"].reset(seed=seed)
    sc = envs["ideal"].scene
    assert sc is not None
    lines = [f"environment speed: control steps/s (each {sc.frame_skip} x "
             f"{sc.model.opt.timestep * 1e3:g} ms of physics), {episodes} episodes of random "
             f"actions per object, best of {repeats};",
             "raw = frame_skip x mj_step from each step's state on the same model, timed "
             "beside it; cost = firmware s/step over ideal",
             f"{'':<13} {'------------ ideal ------------':>31}   "
             f"{'---------- firmware -----------':>31}",
             f"{'object':<13} {'steps':>5} {'raw':>7} {'env':>7} {'overhead':>9}   "
             f"{'steps':>5} {'raw':>7} {'env':>7} {'overhead':>9} {'cost':>7}"]
    costs: list[float] = []
    physics: list[float] = []
    over: dict[str, list[float]] = {k: [] for k in MODELS}
    for obj in TIMED_OBJECTS:
        t = time_object(envs, obj, episodes, repeats, seed)
        ti, tf = t["ideal"], t["firmware"]
        cost = ti.env_per_s / tf.env_per_s - 1.0
        costs.append(cost)
        physics.append(ti.raw_per_s / tf.raw_per_s - 1.0)
        for k in MODELS:
            over[k].append(t[k].overhead)
        lines.append(f"{obj:<13} " + "   ".join(
            f"{x.steps:>5} {x.raw_per_s:>7.0f} {x.env_per_s:>7.0f} {x.overhead:>9.1%}"
            for x in (ti, tf)) + f" {cost:>+7.1%}")
    for e in envs.values():
        e.close()
    mean = float(np.mean(costs))
    lines.append(f"{'mean':<13} {'':>21} {float(np.mean(over['ideal'])):>9.1%}   "
                 f"{'':>21} {float(np.mean(over['firmware'])):>9.1%} {mean:>+7.1%}")
    verdict = "meets" if mean <= FIRMWARE_COST_GOAL else "MISSES"
    own = (1.0 + float(np.mean(over["firmware"]))) / (1.0 + float(np.mean(over["ideal"]))) - 1
    lines.append(f"firmware over ideal: {mean:+.1%} per control step ({verdict} the goal of "
                 f"<= {FIRMWARE_COST_GOAL:.0%}); the raw physics of its trajectories alone "
                 f"{float(np.mean(physics)):+.1%}, so per second of its own physics {own:+.1%}")
    return "\n".join(lines)


def compare_table(ideal: EvaluationResult, firmware: EvaluationResult) -> str:
    """The same episodes' outcomes side by side, ideal | firmware."""
    rows = [f"{'object':<13} {'grasp':<9} {'success':>15} {'peak F (N)':>13} "
            f"{'slip (mm)':>11} {'|dF/dt| (N/s)':>13}",
            f"{'':<23} {'ideal':>7} {'fw':>7} {'ideal':>6} {'fw':>6} {'ideal':>5} {'fw':>5} "
            f"{'ideal':>6} {'fw':>6}"]
    for a, b in zip(ideal.objects, firmware.objects, strict=True):
        rows.append(f"{a.object:<13} {a.grasp:<9} {a.success_rate:>7.0%} "
                    f"{b.success_rate:>7.0%} {a.mean_peak_force_n:>6.2f} "
                    f"{b.mean_peak_force_n:>6.2f} {a.mean_slip_m * 1e3:>5.1f} "
                    f"{b.mean_slip_m * 1e3:>5.1f} {a.mean_force_rate_n_s:>6.2f} "
                    f"{b.mean_force_rate_n_s:>6.2f}")
    rows.append(f"{'mean':<23} {ideal.mean_success:>7.0%} {firmware.mean_success:>7.0%}")
    return "\n".join(rows)


def run_bench(episodes: int = 10, timed_episodes: int = 10, repeats: int = 3,
              seed: int = 0) -> str:
    if min(episodes, timed_episodes, repeats) < 1:
        raise ValueError(f"episodes, timed_episodes and repeats must be >= 1, got "
                         f"{episodes}, {timed_episodes}, {repeats}")
    res = {k: evaluate(ScriptedController(), episodes=episodes, seed=seed, name="scripted",
                       cfg=GraspEnvCfg(sim=SimCfg(actuators=k))) for k in MODELS}
    return "\n".join([
        speed_table(timed_episodes, repeats, seed), "",
        f"scripted baseline, {episodes} randomized episodes per object (seed {seed}), the same "
        "episodes with ideal and firmware actuators",
        compare_table(res["ideal"], res["firmware"])])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=10,
                   help="scripted-baseline episodes per object and actuator model")
    p.add_argument("--timed-episodes", type=int, default=10,
                   help="timed episodes per object and actuator model")
    p.add_argument("--repeats", type=int, default=3, help="timing repeats (best of)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    print(run_bench(a.episodes, a.timed_episodes, a.repeats, a.seed))


if __name__ == "__main__":
    main()

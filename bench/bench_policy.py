"""Benchmark: the shipped DDPG policy against the scripted baseline on the robust suite.

Run: `python -m bench.bench_policy [--episodes N] [--seed S] [--suite robust|nominal]
[--drive back-drivable|self-locking] [--train-steps N] [--sb3-steps N]`.

Every row is measured in this run on the same episodes for both columns: the robust suite
(`sim.suite`: placement, friction, mass, the patient's finger stiffness and force limits
40-100 %, the firmware's sensor noise and actuators), on seeds that no training or selection
used (`bench_seeds`, checked against `policy.train.TrainCfg`). Rows:

- strict success per object, and the failures on the same episodes (both fail / only the
  policy / only the baseline);
- mean hold force (the closing digits' measured force over the last second of a successful
  episode) against the baseline's and against the episode's minimum holding force
  (`policy.holding`: the smallest constant force that holds, by bisection on the same seeds);
  hold-phase ripple (std over mean of each digit's force in the last second);
- episodes whose minimum holding force lies beyond the patient's limits, apart;
- the app's "beyond the glove" warning (the shipped `policy.holding_table`, read on each
  episode's hand) against each episode's own bisection: on how many of the episodes that no
  constant force holds it warns, and on how many that some force holds; and success on the
  episodes where the app warns of nothing (beyond the glove, may not hold on this hand, or
  beyond the episode's limits);
- the 40 %-limits run: every episode again on the simulated glove (`SimDevice`) through the
  grasp runner with the patient's limits at 40 % of the device's, as the app previews: safety
  stops by kind (a bad command: the controller's output refused; over-force: the measured
  force above limit x 1.25) and success per object;
- training wall time to the goal (the shipped run record, or `--train-steps` retrains here)
  and inference latency per 10 Hz control step (p50, p99).

`--drive self-locking` runs every row on the self-locking drive (`sim.model.SimCfg.drive`) in
place of the back-drivable one the figures, the shipped policy's training and the shipped
holding table are made with: a what-if (README, the known gap in how the hand is modelled).

The machine's load average is printed: other processes share these cores.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from glove.device import GraspTask, PlantFaultError
from glove.limits import TRIAL_S, limits_of
from glove.params import default_params
from policy.evaluate import (
    EvaluationResult,
    episode_seed,
    evaluate,
    minimum_holding_forces,
    runner_controller,
)
from policy.holding import MinHold
from policy.holding_table import HoldingTable, HoldingTableError, assess, load, table_hand
from policy.learned import LearnedController, LearnedPolicy
from policy.runner import GraspRunner, RunnerCfg, TrialRequest
from policy.safety import SafetyLimits
from policy.scripted import ScriptedController
from policy.train import DEFAULT_POLICY_PATH, TrainCfg, run_train
from sim.device import SimDevice
from sim.env import GraspEnvCfg
from sim.model import DRIVE_MODELS, PatientProfile, SimCfg
from sim.objects import OBJECT_NAMES, object_spec
from sim.suite import ROBUST, SUITES, EpisodeDraw, SuiteCfg, draw_episode, suite_named


def _percentiles_ms(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def inference_latency(controller: Any, steps: int = 2000) -> tuple[float, float]:
    """p50, p99 (ms) of one control step's computation: the controller's __call__ on
    device Observations recorded from a real SimDevice grasp (device time excluded). A grasp
    whose physics blows up gives its observations up to the blow-up only."""
    dev = SimDevice()
    observations = []
    for obj, grasp in (("glue_jar", "cylinder"), ("tennis_ball", "sphere"), ("pen", "tripod"),
                       ("flat_box", "lateral"), ("small_box", "tip")):
        task = GraspTask(grasp, obj, seed=0)
        obs = dev.reset(task)
        controller.reset(task)
        for _ in range(40):
            observations.append((task, obs))
            try:
                obs = dev.step(controller(obs))
            except PlantFaultError:
                break
    dev.close()
    times = []
    for i in range(steps):
        task, obs = observations[i % len(observations)]
        if i % len(observations) == 0 or task is not observations[i % len(observations) - 1][0]:
            controller.reset(task)   # each grasp's observations from its own start
        t0 = time.perf_counter()
        controller(obs)
        times.append(time.perf_counter() - t0)
    return _percentiles_ms(times)


def _scripted_runner_controller() -> Any:
    """The scripted baseline behind the runner's Controller shape, told the patient's limits
    (it clamps to them) as the app's preview would."""
    return runner_controller(ScriptedController(), "scripted")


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


BENCH_SEED = 5_000_000
"""The benchmark's episode seeds start here (`policy.evaluate.episode_seed`)."""


def bench_seeds(seed: int, episodes: int) -> set[int]:
    """Every episode seed the benchmark runs."""
    return {episode_seed(seed, o, i) for o in OBJECT_NAMES for i in range(episodes)}


def training_seeds(train: TrainCfg) -> set[int]:
    """Seeds a fresh training run resets with (its envs' first resets) and its selection
    (evaluation) seeds."""
    fresh = {train.seed * 1000 + i for i in range(train.n_envs)}
    selection = {train.eval_seed + i for i in range(train.eval_episodes)}
    return fresh | selection


def check_disjoint(seed: int, episodes: int, record: dict[str, Any]) -> str:
    """Refuse benchmark seeds that a training or selection run used; say which were checked."""
    train = TrainCfg()
    rec_cfg = record.get("cfg", {})
    train = replace(train, seed=int(record.get("seed", train.seed)),
                    n_envs=int(rec_cfg.get("n_envs", train.n_envs)),
                    eval_seed=int(rec_cfg.get("eval_seed", train.eval_seed)),
                    eval_episodes=int(rec_cfg.get("eval_episodes", train.eval_episodes)))
    used = training_seeds(train) | training_seeds(TrainCfg())
    clash = bench_seeds(seed, episodes) & used
    if clash:
        raise ValueError(f"benchmark seeds {sorted(clash)[:5]} were used by training or "
                         f"selection; pick another --seed")
    return (f"seeds {seed}+ disjoint from training (seed {train.seed}: {train.seed * 1000}.."
            f"{train.seed * 1000 + train.n_envs - 1}) and selection ({train.eval_seed}.."
            f"{train.eval_seed + train.eval_episodes - 1})")


@dataclass(frozen=True)
class LimitedRun:
    """One controller's episodes on the simulated glove at fixed patient limits."""

    success: dict[str, float]
    stops: dict[str, int]
    """Safety stops by kind (bad_command, over_force, device_fault, ...)."""
    episodes: int


def run_at_limits(controller: Any, fraction: float, episodes: int, seed: int,
                  suite: SuiteCfg = ROBUST, sim: SimCfg | None = None) -> LimitedRun:
    """`controller` (a runner Controller) on a `SimDevice` of `suite` through the grasp
    runner, as fast as it computes, with the patient's limits at `fraction` of the device's."""
    params = default_params()
    limits = SafetyLimits.for_device(params, tuple(fraction * f for f in
                                                   limits_of(params).force_max))
    dev = SimDevice(params, cfg=sim, suite=suite)
    runner = GraspRunner(dev, controller, limits, RunnerCfg(realtime=False))
    success: dict[str, float] = {}
    stops: dict[str, int] = {}
    try:
        for obj in OBJECT_NAMES:
            ok = 0
            for i in range(episodes):
                task = GraspTask(object_spec(obj).grasp, obj, seed=episode_seed(seed, obj, i))
                runner.last_result = None
                runner.request_trial(TrialRequest(task, duration_s=TRIAL_S))
                deadline = time.monotonic() + 120.0
                while runner.last_result is None:
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"the {obj} episode at {fraction:.0%} limits did "
                                           "not end")
                    time.sleep(0.005)
                res = runner.last_result
                ok += bool(res.success)
                if res.status == "safety_stopped":
                    kind = res.stop_reason.split(":", 1)[0]
                    stops[kind] = stops.get(kind, 0) + 1
            success[obj] = ok / episodes
    finally:
        runner.close()
        dev.close()
    return LimitedRun(success, stops, episodes * len(OBJECT_NAMES))


STIFFNESS_BANDS = ((0.03, 0.06), (0.06, 0.15), (0.15, 0.65))
"""MCP passive stiffness bands (N·m/rad) the success is broken down by: flaccid or healthy,
mild, spastic (Modified Ashworth 2-3 at the top)."""


DEFAULT_MCP = PatientProfile().mcp_stiffness_nm_per_rad
"""The default hand's MCP stiffness (N·m/rad): the suite scales it per episode."""


def episode_draws(episodes: int, seed: int, suite: SuiteCfg = ROBUST
                  ) -> dict[str, list[EpisodeDraw]]:
    """Each benchmark episode's draw (hand, limits, ...), drawn as the environment draws it."""
    return {obj: [draw_episode(suite, np.random.default_rng(episode_seed(seed, obj, i)), obj,
                               object_spec(obj).grasp, DEFAULT_MCP) for i in range(episodes)]
            for obj in OBJECT_NAMES}


def episode_mcp_stiffness(draws: dict[str, list[EpisodeDraw]]
                          ) -> dict[str, list[float]]:
    """Each episode's MCP stiffness (N·m/rad)."""
    return {obj: [DEFAULT_MCP * d.stiffness_scale for d in ds] for obj, ds in draws.items()}


def app_warns(table: HoldingTable, draws: dict[str, list[EpisodeDraw]],
              device_max: tuple[float, ...]) -> dict[str, list[bool]]:
    """Per episode: whether the app would warn before it runs (beyond the glove for the
    episode's hand, may not hold on it, or beyond its patient's limits), read from the
    shipped table."""
    out: dict[str, list[bool]] = {}
    for obj, ds in draws.items():
        out[obj] = []
        for d in ds:
            need = assess(table, obj, table_hand(DEFAULT_MCP * d.stiffness_scale),
                          d.force_limits(device_max), device_max)
            out[obj].append(need.beyond_glove or need.may_not_hold or bool(need.shortfalls))
    return out


@dataclass(frozen=True)
class WarningCheck:
    """The beyond-the-glove warning against the episodes' own minimum holding forces."""

    warned_unheld: int
    unheld: int
    warned_held: int
    held: int


def check_glove_warning(table: HoldingTable, mins: dict[str, list[MinHold]],
                        stiffness: dict[str, list[float]]) -> WarningCheck:
    """Count, over the episodes, where the table read on the episode's hand says "beyond
    the glove" and where the episode's bisection found no constant force that holds."""
    warned_unheld = unheld = warned_held = held = 0
    for obj, ms in mins.items():
        for m, mcp in zip(ms, stiffness[obj], strict=True):
            warned = table.hand_of(table_hand(mcp)).needs[obj].beyond_glove
            if m.held_at_max:
                held += 1
                warned_held += warned
            else:
                unheld += 1
                warned_unheld += warned
    return WarningCheck(warned_unheld, unheld, warned_held, held)


def success_where(result: EvaluationResult, keep: dict[str, list[bool]]) -> str:
    """Success over the episodes `keep` marks, as "57% of 7" ("-": none marked)."""
    ok = [x for o in result.objects for x, k in zip(o.successes, keep[o.object], strict=True)
          if k]
    return f"{np.mean(ok):.0%} of {len(ok)}" if ok else "-"


def _mean(vals: list[float | None]) -> float | None:
    v = [x for x in vals if x is not None]
    return float(np.mean(v)) if v else None


def _fmt(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def hold_over_min(result: EvaluationResult, mins: dict[str, list[MinHold]]) -> float | None:
    """Mean hold force over mean minimum holding force, on the same episodes: the successful
    ones whose minimum holding force lies within the patient's limits (a ratio of means: an
    episode whose constant-force probe held at 0.1 N would dominate a mean of ratios)."""
    holds: list[float] = []
    needs: list[float] = []
    for o in result.objects:
        for ok, hold, m in zip(o.successes, o.hold_forces_n, mins[o.object], strict=True):
            if ok and hold is not None and m.force_n and not m.beyond_limits:
                holds.append(hold)
                needs.append(m.force_n)
    return float(np.mean(holds) / np.mean(needs)) if holds else None


def run_bench(episodes: int = 10, seed: int = BENCH_SEED, policy_path: Path | None = None,
              train_steps: int = 0, sb3_steps: int = 0, suite: SuiteCfg = ROBUST,
              sim: SimCfg | None = None) -> str:
    sim = sim or SimCfg()
    torch.set_num_threads(1)
    policy_path = Path(policy_path or DEFAULT_POLICY_PATH)
    load0 = os.getloadavg()
    t_start = time.perf_counter()
    train_note, train_s = "", None
    rec = _train_record(policy_path)
    seeds_note = check_disjoint(seed, episodes, rec)
    if train_steps > 0:
        out = Path("runs/bench_policy.pt")
        # The drive alone changes: the training's own suite stays (TrainCfg's environment).
        train_cfg = TrainCfg() if sim == SimCfg() else replace(
            TrainCfg(), env_kwargs={"cfg": GraspEnvCfg(sim=sim)})
        res = run_train(replace(train_cfg, steps=train_steps, out=out, stop_at_goal=True,
                                progress=False))
        train_s = res.goal_reached_s
        train_note = (f"fresh run here, {res.steps} steps, {res.wall_s:.0f} s"
                      + ("" if train_s is not None else ": goal not reached"))
        policy_path = out
    else:
        train_s = rec.get("goal_reached_s")
        if rec:
            train_note = (f"from {policy_path.with_suffix('.json').name}: "
                          f"{rec.get('command', '?')}, {rec.get('wall_s', '?')} s in all, load "
                          f"{rec.get('machine_before', {}).get('load_avg', '?')}")
    policy = LearnedPolicy.from_path(policy_path)
    p50, p99 = inference_latency(LearnedController(policy))
    s50, s99 = inference_latency(_scripted_runner_controller())
    env_cfg = GraspEnvCfg(sim=sim, suite=suite)
    t0 = time.perf_counter()
    mins = minimum_holding_forces(episodes, seed, cfg=env_cfg)
    t_min = time.perf_counter() - t0
    ours = evaluate(policy, episodes=episodes, seed=seed, cfg=env_cfg, name="ddpg",
                    min_hold=mins)
    base = evaluate(ScriptedController(), episodes=episodes, seed=seed, cfg=env_cfg,
                    name="scripted", min_hold=mins)
    peer: EvaluationResult | None = None
    peer_wall = None
    if sb3_steps > 0:
        got = sb3_td3(sb3_steps, seed)
        if got is not None:
            peer_ctrl, peer_wall = got
            peer = evaluate(peer_ctrl, episodes=episodes, seed=seed, cfg=env_cfg,
                            name="sb3-td3", min_hold=mins)
    t0 = time.perf_counter()
    lim_ours = run_at_limits(LearnedController(policy), 0.4, episodes, seed, suite, sim)
    lim_base = run_at_limits(_scripted_runner_controller(), 0.4, episodes, seed, suite, sim)
    t_lim = time.perf_counter() - t0

    cols = ["shipped DDPG", "scripted"] + (["SB3 TD3"] if peer else [])
    w = 14
    head = f"{'':<40}" + "".join(f"{c:>{w}}" for c in cols)
    drive = "" if sim.drive == SimCfg().drive else f", {sim.drive} drive (a what-if)"
    lines = [f"policy benchmark, {suite.name} suite{drive}: {episodes} episodes per object "
             f"({seeds_note}); "
             f"one torch thread; load avg {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} "
             f"on {os.cpu_count()} CPUs", head, "-" * len(head)]

    def row(label: str, vals: list[str]) -> None:
        lines.append(f"{label:<40}" + "".join(f"{v:>{w}}" for v in vals))

    results = [ours, base] + ([peer] if peer else [])
    tr = "not reached" if train_s is None else f"{train_s:.0f} s"
    row("training wall time to goal", [tr, "n/a"] + ([f"{peer_wall:.0f} s*"] if peer else []))
    row("inference p50 / p99 per step (ms)", [f"{p50:.3f}/{p99:.3f}", f"{s50:.3f}/{s99:.3f}"]
        + (["-"] if peer else []))
    for i, o in enumerate(ours.objects):
        row(f"success {o.object} ({o.grasp})",
            [f"{r.objects[i].success_rate:.0%}" for r in results])
    row("success mean", [f"{r.mean_success:.0%}" for r in results])
    row("success worst object", [f"{min(x.success_rate for x in r.objects):.0%}"
                                 for r in results])
    both = only_ours = only_base = 0
    for a, b in zip(ours.objects, base.objects, strict=True):
        for sa, sb in zip(a.successes, b.successes, strict=True):
            both += (not sa) and (not sb)
            only_ours += (not sa) and sb
            only_base += sa and (not sb)
    fails_ours, fails_base = both + only_ours, both + only_base
    row("failures (same episodes)", [str(fails_ours), str(fails_base)] + (["-"] if peer else []))
    row("  both fail / only this one fails", [f"{both} / {only_ours}", f"{both} / {only_base}"]
        + (["-"] if peer else []))
    row("  of them, the physics blew up", [str(sum(x.plant_faults for x in r.objects))
                                          for r in results])
    hold = [_mean([x.mean_hold_force_n for x in r.objects]) for r in results]
    row("mean hold force, mean of objects (N)", [_fmt(h, ".2f") for h in hold])
    row("  vs the baseline's", [_fmt(None if h is None or hold[1] is None else h / hold[1],
                                     ".0%") for h in hold])
    row("  vs min holding force (same eps.)",
        [_fmt(hold_over_min(r, mins), ".2f") for r in results])
    row("hold-phase ripple, mean", [_fmt(_mean([x.mean_ripple for x in r.objects]), ".1%")
                                    for r in results])
    row("mean peak force (N)", [f"{np.mean([x.mean_peak_force_n for x in r.objects]):.2f}"
                                for r in results])
    draws = episode_draws(episodes, seed, suite)
    stiff = episode_mcp_stiffness(draws)
    for lo, hi in STIFFNESS_BANDS:
        in_band = {o: [lo <= k < hi for k in ks] for o, ks in stiff.items()}
        row(f"success, MCP stiffness {lo:.2f}-{hi:.2f} N·m/rad",
            [success_where(r, in_band) for r in results])
    lines.append("-" * len(head))
    lines.append("minimum holding force (same episodes, controller-independent; N: mean over "
                 "episodes within the patient's limits):")
    for o in ours.objects:
        ms = mins[o.object]
        beyond = sum(m.beyond_limits for m in ms)
        unheld = sum(not m.held_at_max for m in ms)
        within_ok = [a for a, m in zip(o.successes, ms, strict=True)
                     if m.held_at_max and not m.beyond_limits]
        base_ok = [b for b, m in zip(base.objects[ours.objects.index(o)].successes, ms,
                                     strict=True) if m.held_at_max and not m.beyond_limits]
        lines.append(f"  {o.object:<13} min F {_fmt(o.min_hold_force_n, '.2f'):>6} N; beyond "
                     f"this patient's limits {beyond}, no constant force holds {unheld}; "
                     f"success within: ddpg {_fmt(_mean([float(x) for x in within_ok]), '.0%')}"
                     f", scripted {_fmt(_mean([float(x) for x in base_ok]), '.0%')}")
    try:
        table: HoldingTable | None = load()
    except HoldingTableError as exc:
        table = None
        lines.append(f"the app's beyond-the-glove warning: not checked ({exc})")
    if table is not None:
        wc = check_glove_warning(table, mins, stiff)
        lines.append(f"the app's beyond-the-glove warning (shipped table, each episode's hand): "
                     f"given on {wc.warned_unheld} of the {wc.unheld} episodes no constant force"
                     f" holds, and on {wc.warned_held} of the {wc.held} that some force holds")
        warns = app_warns(table, draws, tuple(limits_of(default_params()).force_max))
        row("success where the app warns of nothing",
            [success_where(r, {o: [not w for w in ws] for o, ws in warns.items()})
             for r in results])
    lines.append("-" * len(head))
    lines.append(f"patient limits at 40 % of the device's, simulated glove through the runner "
                 f"({lim_ours.episodes} episodes each; beyond those limits: "
                 f"{sum(m.fraction is not None and m.fraction > 0.4 for ms in mins.values() for m in ms)}"
                 f" episodes of {lim_ours.episodes}, no constant force holds: "
                 f"{sum(not m.held_at_max for ms in mins.values() for m in ms)})")
    lim = [lim_ours, lim_base]
    for obj in OBJECT_NAMES:
        row(f"  success {obj}", [f"{r.success[obj]:.0%}" for r in lim])
    row("  success mean", [f"{np.mean(list(r.success.values())):.0%}" for r in lim])
    for kind in sorted(set(lim_ours.stops) | set(lim_base.stops) | {"bad_command"}):
        row(f"  safety stops: {kind}", [str(r.stops.get(kind, 0)) for r in lim])
    lines.append("-" * len(head))
    worst = min(o.success_rate for o in ours.objects)
    ratio = None if hold[0] is None or hold[1] is None else hold[0] / hold[1]
    hmin = hold_over_min(ours, mins)
    ripple = _mean([x.mean_ripple for x in ours.objects])
    lines.append(
        "goals (shipped policy): success >= 95 % each: "
        f"{'met' if worst >= 0.95 else 'NOT met'} (worst {worst:.0%}); failures <= half the "
        f"baseline's: {'met' if fails_ours <= fails_base / 2 else 'NOT met'} ({fails_ours} vs "
        f"{fails_base}); hold force <= 50 % of the baseline's: "
        f"{'met' if ratio is not None and ratio <= 0.5 else 'NOT met'} ({_fmt(ratio, '.0%')}); "
        f"within 1.5x the minimum holding force: "
        f"{'met' if hmin is not None and hmin <= 1.5 else 'NOT met'} ({_fmt(hmin, '.2f')}x); "
        f"ripple <= 2 %: {'met' if ripple is not None and ripple <= 0.02 else 'NOT met'} "
        f"({_fmt(ripple, '.1%')}); no safety stop from a policy output at 40 %: "
        f"{'met' if not lim_ours.stops else 'NOT met'} ({sum(lim_ours.stops.values())}); "
        f"training < 20 min: {'met' if train_s is not None and train_s < 1200 else 'NOT met'}; "
        f"p99 < 1 ms: {'met' if p99 < 1.0 else 'NOT met'}")
    if train_note:
        lines.append(f"training: {train_note}")
    if peer:
        lines.append(f"* SB3 TD3: wall time of its {sb3_steps}-step budget (same env, "
                     "net 128x128, default hyperparameters otherwise), not time to goal")
    load1 = os.getloadavg()
    lines.append(f"wall: minimum holding forces {t_min:.0f} s, 40 % run {t_lim:.0f} s, all "
                 f"{time.perf_counter() - t_start:.0f} s; load avg at the end: {load1[0]:.2f} "
                 f"{load1[1]:.2f} {load1[2]:.2f}")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=10, help="episodes per object")
    p.add_argument("--seed", type=int, default=BENCH_SEED,
                   help=f"first episode seed (default {BENCH_SEED}: no training or selection "
                        "seed)")
    p.add_argument("--policy", type=Path, default=None)
    p.add_argument("--train-steps", type=int, default=0,
                   help="retrain from scratch here (stop at the goal) instead of reading the "
                        "shipped run record")
    p.add_argument("--sb3-steps", type=int, default=0, help="train SB3 TD3 as a peer")
    p.add_argument("--suite", choices=SUITES, default="robust",
                   help="the evaluation suite (default robust; nominal for comparison)")
    p.add_argument("--drive", choices=DRIVE_MODELS, default=SimCfg().drive,
                   help=f"the simulated drive (default {SimCfg().drive}; self-locking: a "
                        "what-if)")
    a = p.parse_args()
    print(run_bench(a.episodes, a.seed, a.policy, a.train_steps, a.sb3_steps,
                    suite_named(a.suite), SimCfg(drive=a.drive)))


if __name__ == "__main__":
    main()

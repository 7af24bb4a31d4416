"""`exoglove train`: train the DDPG grasp policy from scratch (or resume) on this machine.

The defaults are the recipe of the shipped checkpoint: `exoglove train --out PATH`
reproduces it from its seed. Next to the policy file goes `<PATH minus .pt>.json`: the
command, seed, steps, wall time, machine and its load, and the evaluation history.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from policy.ddpg import DDPGCfg, td3_cfg
from policy.train import TrainCfg, TrainResult, run_train


def register(subparsers: argparse._SubParsersAction) -> None:
    from sim.model import ACTUATOR_MODELS
    d = TrainCfg()
    p = subparsers.add_parser(
        "train", help="train the DDPG grasp policy in simulation",
        description="Train the DDPG force-control policy on exoglove/Grasp-v0 (all nine "
                    "Table 3 objects, randomized +-15 %%), evaluating deterministically "
                    "every --eval-every steps and keeping the best policy at --out.")
    p.add_argument("--steps", type=int, default=d.steps, help=f"env steps (default {d.steps})")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", type=Path, default=Path("runs/ddpg_grasp.pt"),
                   help="policy file to write (default runs/ddpg_grasp.pt; the shipped one "
                        "is policy/checkpoints/ddpg_grasp.pt)")
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes,
                   help="evaluation episodes per object")
    p.add_argument("--n-envs", type=int, default=d.n_envs)
    p.add_argument("--sync", action="store_true",
                   help="step the envs in this process (no worker processes)")
    p.add_argument("--td3", action="store_true",
                   help="TD3 fixes on (twin critics, target smoothing, delayed actor)")
    p.add_argument("--no-warm-start", action="store_true",
                   help="no scripted-baseline episodes in the replay buffer at the start")
    p.add_argument("--stop-at-goal", action="store_true",
                   help="stop at the first evaluation with every object at the goal")
    p.add_argument("--resume", action="store_true", help="continue from <out>.state")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--actuators", choices=ACTUATOR_MODELS, default=_default_actuators(),
                   help="the grasp env's actuators: firmware (default: the firmware's control "
                        "core drives the actuator model) or ideal (motors apply the commanded "
                        "force exactly)")
    p.add_argument("--suite", choices=_suites(), default="nominal",
                   help="what varies per episode (sim.suite): nominal (default: size and mass "
                        "+-15 %%, sensor noise) or robust (also placement, friction, mass, the "
                        "patient's finger stiffness and force limits)")
    p.set_defaults(func=_main)


def config_from_args(args: argparse.Namespace) -> TrainCfg:
    base = TrainCfg()
    ddpg: DDPGCfg = td3_cfg(**_ddpg_overrides(base.ddpg)) if args.td3 else base.ddpg
    cfg = replace(base, steps=args.steps, seed=args.seed, out=args.out,
                  eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                  n_envs=args.n_envs, async_envs=not args.sync, ddpg=ddpg,
                  stop_at_goal=args.stop_at_goal, resume=args.resume,
                  progress=not args.no_progress)
    if args.no_warm_start:
        cfg = replace(cfg, warm_start="", warm_start_steps=0)
    suite = getattr(args, "suite", "nominal")
    if args.actuators != _default_actuators() or suite != "nominal":
        from sim.env import GraspEnvCfg
        from sim.model import SimCfg
        from sim.suite import suite_named
        cfg = replace(cfg, env_kwargs={"cfg": GraspEnvCfg(sim=SimCfg(actuators=args.actuators),
                                                          suite=suite_named(suite))})
    return cfg


def _suites() -> tuple[str, ...]:
    from sim.suite import SUITES
    return SUITES


def suite_of(cfg: TrainCfg) -> str:
    """The evaluation suite (`sim.suite`) of the grasp env `cfg` trains on."""
    env_cfg = cfg.env_kwargs.get("cfg")
    return env_cfg.suite.name if env_cfg is not None else "nominal"


def _default_actuators() -> str:
    from sim.model import SimCfg
    return SimCfg().actuators


def actuators_of(cfg: TrainCfg) -> str:
    """The actuator model of the grasp env `cfg` trains on."""
    env_cfg = cfg.env_kwargs.get("cfg")
    return env_cfg.sim.actuators if env_cfg is not None else _default_actuators()


def _ddpg_overrides(c: DDPGCfg) -> dict[str, Any]:
    d = c.to_dict()
    d["hidden"] = tuple(d["hidden"])
    for k in ("twin_critic", "target_noise", "target_noise_clip", "policy_delay"):
        d.pop(k)
    return d


def machine_info() -> dict[str, Any]:
    """What the run ran on, and how busy the machine was (others share it)."""
    info: dict[str, Any] = {"platform": platform.platform(), "python": platform.python_version(),
                            "cpus": os.cpu_count()}
    try:
        info["affinity_cpus"] = len(os.sched_getaffinity(0))
    except AttributeError:
        pass
    try:
        info["load_avg"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import torch
    info["torch"] = torch.__version__
    return info


def command_line(cfg: TrainCfg) -> str:
    """The `exoglove train` command that reproduces `cfg` (flags that differ from the
    defaults only)."""
    base = TrainCfg()
    parts = ["exoglove", "train", "--steps", str(cfg.steps), "--seed", str(cfg.seed),
             "--out", str(cfg.out)]
    if cfg.eval_every != base.eval_every:
        parts += ["--eval-every", str(cfg.eval_every)]
    if cfg.eval_episodes != base.eval_episodes:
        parts += ["--eval-episodes", str(cfg.eval_episodes)]
    if cfg.n_envs != base.n_envs:
        parts += ["--n-envs", str(cfg.n_envs)]
    if not cfg.async_envs:
        parts.append("--sync")
    if cfg.ddpg.algorithm == "td3":
        parts.append("--td3")
    if cfg.warm_start_steps == 0 and base.warm_start_steps > 0:
        parts.append("--no-warm-start")
    if cfg.stop_at_goal:
        parts.append("--stop-at-goal")
    if actuators_of(cfg) != _default_actuators():
        parts += ["--actuators", actuators_of(cfg)]
    if suite_of(cfg) != "nominal":
        parts += ["--suite", suite_of(cfg)]
    return " ".join(shlex.quote(p) for p in parts)


def run_training(cfg: TrainCfg) -> tuple[TrainResult, Path]:
    """Train and write the run record next to the policy; returns (result, record path)."""
    before = machine_info()
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    res = run_train(cfg)
    after = machine_info()
    record = {
        "command": command_line(cfg),
        "started_utc": started, "seed": cfg.seed, "steps": res.steps, "updates": res.updates,
        "wall_s": round(res.wall_s, 1),
        "goal": f"strict success >= {cfg.goal_success:.0%} on every object "
                f"({cfg.eval_episodes} deterministic episodes each)",
        "goal_reached_step": res.goal_reached_step,
        "goal_reached_s": None if res.goal_reached_s is None else round(res.goal_reached_s, 1),
        "best": {"step": res.best.step if res.best else None,
                 "success": res.best.success if res.best else None},
        "evals": [{"step": e.step, "wall_s": round(e.wall_s, 1), "success": e.success,
                   "mean_return": round(e.mean_return, 3)} for e in res.evals],
        "machine_before": before, "machine_after": after,
        "cfg": cfg.to_dict(),
    }
    path = cfg.out.with_suffix(".json")
    path.write_text(json.dumps(record, indent=2) + "\n")
    return res, path


def _main(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    res, record = run_training(cfg)
    best = res.best
    print(f"trained {res.steps} steps in {res.wall_s:.0f} s; best policy at step "
          f"{best.step if best else '-'} -> {cfg.out}")
    if best and best.success:
        worst = min(best.success, key=best.success.get)  # type: ignore[arg-type]
        print("  success: " + ", ".join(f"{k} {v:.0%}" for k, v in best.success.items()))
        print(f"  worst object: {worst} {best.success[worst]:.0%}")
    if res.goal_reached_s is not None:
        print(f"  goal reached at step {res.goal_reached_step} after {res.goal_reached_s:.0f} s")
    else:
        print("  goal not reached")
    print(f"  record: {record}")
    return 0

"""Benchmark: what each ingredient of the shipped training recipe contributes (ablation).

Run: `python -m bench.bench_ablation [--steps N] [--seed S] [--episodes N] [--out DIR]
[--variants NAME,...]`.

Trains the shipped recipe (`exoglove train --suite robust`: `policy.train.TrainCfg`'s
defaults on the robust suite) and, from the same seed, one run per ingredient taken away:

- `no-demos`: no scripted-baseline transitions in the replay buffer at the start, so nothing
  to clone and no demonstration term (plain DDPG, `--no-warm-start`);
- `no-cloning`: the demonstrations stay in the buffer and in the actor's loss, but the actor
  is not first cloned from them (`bc_updates=0`);
- `no-demo-term`: the actor is cloned, then trained by DDPG alone, without the Q-filtered
  behaviour-cloning term (`DDPGCfg.demo_bc_weight=0`);
- `no-critic-warmup`: the actor is updated from the first DDPG update on
  (`critic_warmup_updates=0`).

Each run keeps its best actor by its own selection episodes (as the shipped run does). Every
kept actor and the scripted baseline (the same-run baseline) are then evaluated on the same
episodes, on the robust and on the nominal suite, on `bench.bench_policy`'s seeds, which no
training or selection uses. A run whose policy file already lies in DIR is evaluated, not
trained again (so the shipped run can be copied in, and an interrupted campaign resumed).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from app.commands.train import config_from_args, register, run_training
from bench.bench_policy import BENCH_SEED, bench_seeds, training_seeds
from policy.evaluate import EvaluationResult, evaluate
from policy.learned import LearnedPolicy
from policy.scripted import ScriptedController
from policy.train import TrainCfg
from sim.env import GraspEnvCfg
from sim.suite import NOMINAL, ROBUST


def shipped_recipe(seed: int, steps: int, out: Path) -> TrainCfg:
    """What `exoglove train --seed S --steps N --suite robust --out OUT` trains."""
    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    args = p.parse_args(["train", "--seed", str(seed), "--steps", str(steps), "--out", str(out),
                         "--suite", "robust", "--no-progress"])
    return config_from_args(args)


VARIANTS: dict[str, Callable[[TrainCfg], TrainCfg]] = {
    "shipped": lambda c: c,
    "no-demos": lambda c: replace(c, warm_start="", warm_start_steps=0),
    "no-cloning": lambda c: replace(c, bc_updates=0),
    "no-demo-term": lambda c: replace(c, ddpg=replace(c.ddpg, demo_bc_weight=0.0)),
    "no-critic-warmup": lambda c: replace(c, critic_warmup_updates=0),
}


def _check_seeds(cfg: TrainCfg, episodes: int, seed: int) -> None:
    clash = training_seeds(cfg) & bench_seeds(seed, episodes)
    if clash:
        raise ValueError(f"bench seeds {sorted(clash)[:5]} were used by the runs' training or "
                         "selection")


def train_variant(name: str, seed: int, steps: int, out_dir: Path) -> tuple[Path, dict]:
    """The variant's kept policy and its run record (trained here unless already in out_dir)."""
    path = out_dir / f"{name}.pt"
    rec_path = path.with_suffix(".json")
    if not (path.is_file() and rec_path.is_file()):
        cfg = VARIANTS[name](shipped_recipe(seed, steps, path))
        cfg.validate()
        run_training(cfg)
    return path, json.loads(rec_path.read_text())


def _mean_worst(r: EvaluationResult) -> tuple[float, float]:
    rates = [o.success_rate for o in r.objects]
    return float(np.mean(rates)), float(min(rates))


def run_bench(variants: list[str], seed: int, steps: int, episodes: int, out_dir: Path) -> str:
    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_seeds(shipped_recipe(seed, steps, out_dir / "x.pt"), episodes, BENCH_SEED)
    suites = {"robust": GraspEnvCfg(suite=ROBUST), "nominal": GraspEnvCfg(suite=NOMINAL)}
    base = {s: evaluate(ScriptedController(), episodes=episodes, seed=BENCH_SEED, cfg=c,
                        name="scripted") for s, c in suites.items()}
    head = (f"{'variant':<18}{'kept step':>10}{'train s':>9}{'robust mean / worst':>22}"
            f"{'nominal mean / worst':>23}{'nominal vs scripted':>21}")
    lines = [f"ablation of the training recipe: seed {seed}, {steps} steps each, robust-suite "
             f"training; evaluated on {episodes} episodes per object (seeds {BENCH_SEED}+, no "
             f"training or selection seed); {os.cpu_count()} CPUs", head, "-" * len(head)]

    def fmt(r: EvaluationResult) -> str:
        m, w = _mean_worst(r)
        return f"{m:.0%} / {w:.0%}"

    lines.append(f"{'scripted baseline':<18}{'-':>10}{'-':>9}{fmt(base['robust']):>22}"
                 f"{fmt(base['nominal']):>23}{'-':>21}")
    for name in variants:
        path, rec = train_variant(name, seed, steps, out_dir)
        policy = LearnedPolicy.from_path(path)
        res = {s: evaluate(policy, episodes=episodes, seed=BENCH_SEED, cfg=c, name=name)
               for s, c in suites.items()}
        ours = [o.success_rate for o in res["nominal"].objects]
        theirs = [o.success_rate for o in base["nominal"].objects]
        diff = float(np.mean(ours) - np.mean(theirs))
        lines.append(f"{name:<18}{rec['best']['step']:>10}{rec['wall_s']:>9.0f}"
                     f"{fmt(res['robust']):>22}{fmt(res['nominal']):>23}{diff:>+20.0%}")
    lines.append("-" * len(head))
    load = os.getloadavg()
    lines.append(f"wall {time.perf_counter() - t0:.0f} s; load avg at the end {load[0]:.2f} "
                 f"{load[1]:.2f} {load[2]:.2f}")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=TrainCfg().steps)
    p.add_argument("--seed", type=int, default=1, help="training seed (the shipped run's: 1)")
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes per object")
    p.add_argument("--out", type=Path, default=Path("runs/ablation"),
                   help="where each variant's policy and run record go")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help=f"comma-separated, of: {', '.join(VARIANTS)}")
    a = p.parse_args()
    names = [v for v in a.variants.split(",") if v]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        p.error(f"--variants: unknown {', '.join(unknown)}; expected some of "
                f"{', '.join(VARIANTS)}")
    print(run_bench(names, a.seed, a.steps, a.episodes, a.out))


if __name__ == "__main__":
    main()

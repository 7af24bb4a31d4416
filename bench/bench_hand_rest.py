"""What-if benchmark: the patient's finger springs pulling toward a flexed rest instead of
full extension (README, "Evaluation suites", the known gap in how the hand is modelled).

Run: `python -m bench.bench_hand_rest [--episodes N] [--seed S] [--mcp-rest-deg A]
[--ip-rest-deg B]`.

`sim.model.PatientProfile`'s springs pull every finger joint toward 0 rad, so a stiff hand
resists every degree of the glove's closing. The stiffness range of the robust suite comes
from a study that measured it about a flexed resting angle (MCP 35-64° in its stroke
subjects, 40-58° in its healthy ones; Front. Bioeng. Biotechnol. 2020, Table 2). This bench
asks what that difference does to what the glove can hold, on the robust bench's episodes
(`bench.bench_policy`'s seeds), with no controller in the way: each episode is the maximum
holding force probe of `policy.holding` (the scripted closing, then every force-controlled
digit held at the device's maximum), once with the model's springs (rest 0 rad) and once with
the four fingers' springs at rest at `--mcp-rest-deg` (default 51°, the study's stroke
subjects' mean) and their PIP and DIP at `--ip-rest-deg` (default 30°: a guess, the study
measured the MCP only). The thumb's springs are left at 0 rad. Every column runs in this run
on the same episodes.

The flexed columns set `PatientProfile`'s finger rest angles on this bench's patient; the
suite's default patient rests at 0 rad, so every other figure stays as it is. With the rest
flexed, a stiff hand's springs drive the fingers' motors, which the simulated drive lets them
do, and the firmware stops on over-force; so each rest is run with both of
`sim.model.DRIVE_MODELS`: the back-drivable drive the product's figures use, and the
self-locking one the real 1000:1 gear is (`SimCfg.drive`).

Outcomes per episode: held (the strict success rule, `sim.outcome`); a firmware stop (the
episode ended on a fault the grasp runner stops the glove on: over-force, a stall, a sensor
out of range); no lift (thumb and index never both touched the object, so the lift never
began); lost (lifted, then dropped or slipped beyond the success rule).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections import Counter
from dataclasses import replace

from bench.bench_policy import BENCH_SEED, STIFFNESS_BANDS
from glove.device import Fault
from policy.evaluate import episode_seed
from policy.holding import ConstantForceController, probe_env
from sim.env import GraspEnv, GraspEnvCfg
from sim.model import DRIVE_MODELS, PatientProfile, SimCfg
from sim.objects import OBJECT_NAMES
from sim.suite import suite_named

OUTCOMES = ("held", "firmware stop", "no lift", "lost")


def probe_at_max(env: GraspEnv, seed: int, obj: str) -> tuple[str, float]:
    """One episode's outcome at the device's maximum force, and its MCP stiffness
    (N·m/rad)."""
    ctrl = ConstantForceController(1.0, env.params)
    obs, _ = env.reset(seed=seed, options={"object": obj})
    ctrl.set_force_limits(env.force_limits)
    mcp = env.cfg.patient.mcp_stiffness_nm_per_rad * env.draw.stiffness_scale
    while True:
        obs, _, term, trunc, info = env.step(ctrl(obs))
        if term or trunc:
            break
    assert env.scene is not None
    if info["is_success"]:
        return "held", mcp
    if Fault(info["faults"]):
        return "firmware stop", mcp
    return ("lost" if env.scene.lifted else "no lift"), mcp


def flexed_patient(mcp_rest_rad: float, ip_rest_rad: float) -> PatientProfile:
    """The suite's default patient with the four fingers' springs at rest flexed."""
    patient = replace(PatientProfile(), finger_mcp_rest_rad=mcp_rest_rad,
                      finger_ip_rest_rad=ip_rest_rad)
    patient.validate()
    return patient


def run(episodes: int, seed: int, flexed: PatientProfile) -> dict[str, list[tuple[str, float]]]:
    """Per column (spring rest × drive), each episode's (outcome, MCP stiffness), objects in
    OBJECT_NAMES order."""
    name = (f"flexed rest (MCP {math.degrees(flexed.finger_mcp_rest_rad):.0f}°, PIP/DIP "
            f"{math.degrees(flexed.finger_ip_rest_rad):.0f}°)")
    out: dict[str, list[tuple[str, float]]] = {}
    for drive in DRIVE_MODELS:
        cfg = GraspEnvCfg(sim=SimCfg(drive=drive), suite=suite_named("robust"))
        tag = " (the model)" if drive == SimCfg().drive else ""
        envs = {f"rest at 0 rad, {drive}{tag}": probe_env(cfg),
                f"{name}, {drive}": probe_env(replace(cfg, patient=flexed))}
        for column, env in envs.items():
            out[column] = [probe_at_max(env, episode_seed(seed, obj, i), obj)
                         for obj in OBJECT_NAMES for i in range(episodes)]
            env.close()
    return out


def table(results: dict[str, list[tuple[str, float]]]) -> str:
    """Per stiffness band (rows) and column: held of all, then every other outcome's count;
    the columns' names above the table, numbered."""
    names = list(results)
    rows = [(f"MCP {lo:g}-{hi:g} N·m/rad", lo, hi) for lo, hi in STIFFNESS_BANDS]
    rows.append(("all", -math.inf, math.inf))
    w, c = 24, 26
    lines = [f"({k}) {n}" for k, n in enumerate(names, 1)]
    lines += [f"{'':{w}}" + "".join(f"{f'({k})':>{c}}" for k in range(1, len(names) + 1)),
              "-" * (w + c * len(names))]
    for label, lo, hi in rows:
        cells = []
        for n in names:
            count = Counter(o for o, k in results[n] if lo <= k < hi)
            rest = "/".join(str(count[o]) for o in OUTCOMES[1:])
            cells.append(f"held {count['held']} of {sum(count.values())} ({rest})")
        lines.append(f"{label:{w}}" + "".join(f"{x:>{c}}" for x in cells))
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=10, help="episodes per object (default 10)")
    p.add_argument("--seed", type=int, default=BENCH_SEED,
                   help=f"first episode seed (default {BENCH_SEED}: bench_policy's)")
    p.add_argument("--mcp-rest-deg", type=float, default=51.0)
    p.add_argument("--ip-rest-deg", type=float, default=30.0)
    a = p.parse_args()
    flexed = flexed_patient(math.radians(a.mcp_rest_deg), math.radians(a.ip_rest_deg))
    load0, t0 = os.getloadavg(), time.monotonic()
    results = run(a.episodes, a.seed, flexed)
    print(f"hand-rest what-if, robust suite: {a.episodes} episodes per object from seed "
          f"{a.seed}, every force-controlled digit at the device maximum; load avg "
          f"{load0[0]:.2f} on {os.cpu_count()} CPUs")
    print(table(results))
    print(f"in brackets: {' / '.join(OUTCOMES[1:])}; wall {time.monotonic() - t0:.0f} s, load avg "
          f"at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

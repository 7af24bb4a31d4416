"""Benchmark: the physics emulator against the simulation on the same episodes, and its real-time
loop. Run: `python -m bench.bench_emulator [--objects glue_jar pen] [--episodes 2]`.

Each episode runs twice with the same seed and the scripted baseline: in process on the
grasp environment (path 1), and over the wire on the physics emulator through the grasp
runner, as the app runs a grasp on the glove (path 2). The table gives success, largest slip
(Eq. 21), peak measured force and the return on both. The emulator's `timing` line at the end
gives its 100 Hz loop's record: control ticks, overruns (a tick served a full tick or more
late), the largest lateness, and time given up after a stall.
"""

from __future__ import annotations

import argparse

from firmware.emulator_device import EmulatorDevice
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.device import GraspTask
from glove.serial_config import SerialConfig
from policy.evaluate import episode_seed, run_device_episode, run_episode, runner_controller
from policy.scripted import ScriptedController
from sim.env import GraspEnv, GraspEnvCfg
from sim.objects import object_spec


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=["glue_jar", "pen"])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    env_cfg = GraspEnvCfg()
    env = GraspEnv(env_cfg)
    emu = EmulatorProcess(EmulatorConfig(seed=env_cfg.sim.glove_seed, object=args.objects[0]))
    port = emu.start()
    device = EmulatorDevice(SerialConfig(port), plant=emu)
    controller = runner_controller(ScriptedController(), "scripted")
    print(f"{'object':<10} {'seed':>5} | {'success':>7} {'slip mm':>8} {'peak N':>7} "
          f"{'return':>7} | {'success':>7} {'slip mm':>8} {'peak N':>7} {'return':>7}")
    print(f"{'':<16} | {'simulation (path 1)':^31} | {'physics emulator (path 2)':^31}")
    episodes = [(obj, object_spec(obj).grasp, episode_seed(args.seed, obj, i))
                for obj in args.objects for i in range(args.episodes)]
    try:
        # The simulation first: while it runs, the emulator (idle) shares the CPUs with it.
        sims = [run_episode(env, ScriptedController(), seed, obj) for obj, _, seed in episodes]
        before = emu.timing()
        for (obj, grasp, seed), sim in zip(episodes, sims, strict=True):
            wire = run_device_episode(device, controller, GraspTask(grasp, obj, seed=seed),
                                      env_cfg.episode_s)
            row = [f"{obj:<10} {seed:>5}"]
            for r in (sim, wire):
                row.append(f"{'yes' if r['success'] else 'no':>7} {r['slip'] * 1e3:>8.3f} "
                           f"{r['peak']:>7.2f} {r['return']:>7.2f}")
            print(" | ".join(row), flush=True)
        after = emu.timing()
    finally:
        device.close()
        emu.stop()
        env.close()
    ticks = after["control_ticks"] - before["control_ticks"]
    print(f"\nemulator loop over the emulator episodes: {ticks} control ticks, "
          f"{after['overruns'] - before['overruns']} overruns (>= one 10 ms tick late), "
          f"{after['skipped_s'] - before['skipped_s']:.2f} s given up; since its start: max "
          f"lateness {after['max_lag_ms']:.1f} ms, {after['overruns']} overruns in "
          f"{after['control_ticks']} ticks")


if __name__ == "__main__":
    main()

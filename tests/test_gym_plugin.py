"""`gymnasium.make` finds the grasp environment in a fresh interpreter (no `import sim`).

Gymnasium 1.x has no plugin entry points (the `gymnasium.envs` group of 0.26-0.29 is gone),
so the id names the module that registers it: `sim:exoglove/Grasp-v0` (`sim.MAKE_ID`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TIMEOUT_S = 120

FRESH = textwrap.dedent("""
    import json, sys
    import gymnasium as gym
    assert "sim" not in sys.modules
    env = gym.make(sys.argv[1])
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    print(json.dumps({"id": env.spec.id, "entry_point": env.spec.entry_point,
                      "obs": list(obs.shape), "reward": float(reward)}))
    env.close()
""")


def _fresh(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    return subprocess.run([sys.executable, "-c", code, *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT_S)


def test_make_in_a_fresh_interpreter() -> None:
    from sim import ENV_ID, MAKE_ID
    from sim.observation import OBS_SIZE

    done = _fresh(FRESH, MAKE_ID)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.splitlines()[-1])
    assert out["id"] == ENV_ID == "exoglove/Grasp-v0"
    assert out["entry_point"] == "sim.env:GraspEnv" and out["obs"] == [OBS_SIZE]


def test_import_sim_registers_without_loading_mujoco() -> None:
    done = _fresh(textwrap.dedent("""
        import sys
        import gymnasium as gym
        import sim
        assert "mujoco" not in sys.modules, "registering must stay cheap"
        assert gym.spec("exoglove/Grasp-v0").entry_point == "sim.env:GraspEnv"
        gym.make("exoglove/Grasp-v0").close()
        print("ok")
    """))
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr

"""`gymnasium.make("exoglove/Grasp-v0")` in a fresh interpreter, with no `import sim` first.

Gymnasium 1.x loads no plugin entry points, so the install carries a start-up hook
(`sim/gymnasium_plugin.py`, installed by `setup.py` as `exoglove_gymnasium_plugin` and a
`.pth` line). These tests run the interpreter of the environment the project is installed in,
from a folder outside the repository, so only the installed hook can register the id.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TIMEOUT_S = 180

FRESH = textwrap.dedent("""
    import json, sys
    import gymnasium as gym
    assert "sim" not in sys.modules and "mujoco" not in sys.modules, "registering is cheap"
    loader = type(gym.__spec__.loader).__name__
    env = gym.make(sys.argv[1])
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    print(json.dumps({"id": env.spec.id, "entry_point": env.spec.entry_point,
                      "obs": list(obs.shape), "reward": float(reward), "loader": loader}))
    env.close()
""")


def _fresh(code: str, *args: str, cwd: Path, flags: tuple[str, ...] = (),
           env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    base = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, *flags, "-c", code, *args], cwd=cwd,
                          env={**base, **(env or {})}, capture_output=True, text=True,
                          timeout=TIMEOUT_S)


def _made(done: subprocess.CompletedProcess[str]) -> dict[str, object]:
    assert done.returncode == 0, done.stderr
    out: dict[str, object] = json.loads(done.stdout.splitlines()[-1])
    return out


def test_bare_id_in_a_fresh_interpreter(tmp_path: Path) -> None:
    from sim import ENV_ID
    from sim.observation import OBS_SIZE

    out = _made(_fresh(FRESH, ENV_ID, cwd=tmp_path))
    assert out["id"] == ENV_ID == "exoglove/Grasp-v0"
    assert out["entry_point"] == "sim.env:GraspEnv" and out["obs"] == [OBS_SIZE]
    assert out["loader"] == "SourceFileLoader", "gymnasium keeps its own loader"


def test_module_prefixed_id_without_the_hook(tmp_path: Path) -> None:
    """`sim:exoglove/Grasp-v0` still works where no start-up line ran (`python -S`)."""
    from sim import MAKE_ID

    site_packages = sysconfig.get_paths()["purelib"]
    out = _made(_fresh(FRESH, MAKE_ID, cwd=tmp_path, flags=("-S",),
                       env={"PYTHONPATH": os.pathsep.join([str(REPO), site_packages])}))
    assert out["id"] == "exoglove/Grasp-v0"


def test_start_up_loads_neither_gymnasium_nor_the_project(tmp_path: Path) -> None:
    done = _fresh(textwrap.dedent("""
        import sys
        print(sorted(m for m in ("gymnasium", "sim", "numpy", "importlib.abc")
                     if m in sys.modules))
        print(sum(type(f).__name__ == "_AwaitGymnasium" for f in sys.meta_path))
    """), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[]", "1"]


def test_a_failed_registration_warns_and_gymnasium_still_imports(tmp_path: Path) -> None:
    done = _fresh(textwrap.dedent("""
        import warnings
        import exoglove_gymnasium_plugin as plugin
        def refuse():
            raise RuntimeError("no registry today")
        plugin.register_grasp_env = refuse
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import gymnasium as gym
        gym.make("CartPole-v1").close()
        print([str(w.message) for w in caught if w.category is RuntimeWarning])
    """), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "exoglove/Grasp-v0 was not registered" in done.stdout
    assert "no registry today" in done.stdout


def test_import_sim_registers_without_loading_mujoco(tmp_path: Path) -> None:
    done = _fresh(textwrap.dedent("""
        import sys
        import sim
        import gymnasium as gym
        assert "mujoco" not in sys.modules, "registering must stay cheap"
        assert gym.spec("exoglove/Grasp-v0").entry_point == "sim.env:GraspEnv"
        print("ok")
    """), cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


@pytest.mark.slow
def test_the_wheel_carries_the_hook(tmp_path: Path) -> None:
    """A plain (non-editable) wheel installs the same hook at its root."""
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                           "--no-build-isolation", "-w", str(tmp_path), str(REPO)],
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    (wheel,) = tmp_path.glob("exoglove-*.whl")
    with zipfile.ZipFile(wheel) as z:
        pth = z.read("exoglove-gymnasium.pth").decode()
        plugin = z.read("exoglove_gymnasium_plugin.py")
    assert pth == "import exoglove_gymnasium_plugin; exoglove_gymnasium_plugin.install()\n"
    assert plugin == (REPO / "sim" / "gymnasium_plugin.py").read_bytes()

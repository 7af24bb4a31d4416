"""Build the firmware's host targets (tests, protocol tool, emulator, and the firmware-in-the-
loop library `exo_rig` the simulation drives) into `firmware/build/`.

`build_firmware()` runs CMake once per process and make incrementally (-j2: the build box is
shared), under a file lock so parallel test runs do not collide. Needs cmake and a C++17
compiler (`apt-get install cmake g++`).
"""

from __future__ import annotations

import fcntl
import re
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

FIRMWARE_DIR = Path(__file__).resolve().parent
BUILD_DIR = FIRMWARE_DIR / "build"
TARGETS = ("exo_emulator", "exo_proto_tool", "test_framing", "test_control", "test_firmware",
           "test_fuzz", "exo_rig")


class FirmwareBuildError(RuntimeError):
    """The host build of the firmware failed; the message holds the compiler's output tail."""


def _run(cmd: list[str], cwd: Path) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stdout + proc.stderr)[-4000:]
        raise FirmwareBuildError(f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{tail}")


def mujoco_dir() -> Path:
    """The mujoco Python package's folder: its libmujoco and headers are what `exo_rig` links
    against, so the library always matches the MuJoCo that Python loads."""
    import mujoco

    return Path(mujoco.__file__).resolve().parent


def _configured_for(mj: Path) -> bool:
    """Whether the build folder is configured, and against this MuJoCo."""
    cache = BUILD_DIR / "CMakeCache.txt"
    if not (BUILD_DIR / "Makefile").exists() or not cache.exists():
        return False
    return re.search(rf"^MUJOCO_DIR:\w+={re.escape(str(mj))}$", cache.read_text(),
                     re.MULTILINE) is not None


@lru_cache(maxsize=8)
def build_firmware(jobs: int = 2, target: str | None = None) -> Path:
    """Configure and build (every target, or one of TARGETS); returns the build directory."""
    if target is not None and target not in TARGETS:
        raise ValueError(f"target must be one of {', '.join(TARGETS)}, got {target!r}")
    for tool in ("cmake", "make"):
        if shutil.which(tool) is None:
            raise FirmwareBuildError(f"{tool} not found: install it (apt-get install cmake g++)")
    BUILD_DIR.mkdir(exist_ok=True)
    with open(BUILD_DIR / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        mj = mujoco_dir()
        if not _configured_for(mj):
            _run(["cmake", "-S", str(FIRMWARE_DIR), "-B", str(BUILD_DIR),
                  "-DCMAKE_BUILD_TYPE=RelWithDebInfo", f"-DMUJOCO_DIR={mj}"], FIRMWARE_DIR)
        only = ["--target", target] if target else []
        _run(["cmake", "--build", str(BUILD_DIR), *only, "--", f"-j{jobs}"], FIRMWARE_DIR)
    return BUILD_DIR


def emulator_path() -> Path:
    """The emulator executable, built if needed."""
    return build_firmware(target="exo_emulator") / "exo_emulator"


def rig_library_path() -> Path:
    """The firmware-in-the-loop shared library (rig/rig.h), built if needed."""
    return build_firmware(target="exo_rig") / "libexo_rig.so"


if __name__ == "__main__":
    import sys

    print(build_firmware(target=sys.argv[1] if len(sys.argv) > 1 else None))

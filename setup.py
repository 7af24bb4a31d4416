"""The one build step pyproject.toml cannot declare: gymnasium's start-up hook.

Everything else about the package is in pyproject.toml. Gymnasium 1.x loads no plugin entry
points, so the wheel (and the editable install) carries `sim/gymnasium_plugin.py` as the
top-level module `exoglove_gymnasium_plugin` and a `.pth` line that installs it at start-up
(see that module). Uninstalling the package removes both.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

PLUGIN_SOURCE = Path(__file__).parent / "sim" / "gymnasium_plugin.py"
PLUGIN_MODULE = "exoglove_gymnasium_plugin"
PTH_FILE = "exoglove-gymnasium.pth"
PTH_LINE = f"import {PLUGIN_MODULE}; {PLUGIN_MODULE}.install()\n"


class BuildPyWithGymnasiumHook(build_py):
    """build_py, plus the hook at the root of what is installed."""

    def run(self) -> None:
        super().run()
        # An editable wheel installs from `install_lib` (build_lib is thrown away there).
        root = Path(self.get_finalized_command("install").install_lib if self.editable_mode
                    else self.build_lib)
        root.mkdir(parents=True, exist_ok=True)
        self.copy_file(str(PLUGIN_SOURCE), str(root / f"{PLUGIN_MODULE}.py"), preserve_mode=False)
        (root / PTH_FILE).write_text(PTH_LINE)


setup(cmdclass={"build_py": BuildPyWithGymnasiumHook})

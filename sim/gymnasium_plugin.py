"""`exoglove/Grasp-v0` registered with gymnasium in every interpreter where exoglove is
installed, so `gymnasium.make("exoglove/Grasp-v0")` works without `import sim` first.

Gymnasium 0.26-0.29 loaded the `gymnasium.envs` entry-point group; 1.0 removed plugin
loading. So the install ships this module as `exoglove_gymnasium_plugin` beside a start-up
line, `exoglove-gymnasium.pth` (`setup.py`), which calls `install()`: a finder waits for
gymnasium's first import and registers the id once gymnasium has loaded. Until then nothing
is imported, so an interpreter that never uses gymnasium pays one finder on `sys.meta_path`.

Standard library only, and nothing here may raise: it runs at every interpreter start. A
registration that fails is a warning, never a failed `import gymnasium`.
"""

from __future__ import annotations

import sys
import warnings

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (5 ms at start-up)

if TYPE_CHECKING:  # importlib.abc alone would add 20 ms to every start-up
    from collections.abc import Sequence
    from importlib.abc import Loader
    from importlib.machinery import ModuleSpec
    from types import ModuleType

ENV_ID = "exoglove/Grasp-v0"
ENTRY_POINT = "sim.env:GraspEnv"
TRIGGER_MODULE = "gymnasium"


def register_grasp_env() -> None:
    """Register the grasp environment (once; MuJoCo is loaded only when it is made)."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point=ENTRY_POINT, disable_env_checker=True)


def _register_or_warn() -> None:
    try:
        register_grasp_env()
    except Exception as exc:  # a plugin must not break gymnasium for its other users
        warnings.warn(f"exoglove: gymnasium loaded, but {ENV_ID} was not registered: {exc!r}",
                      RuntimeWarning, stacklevel=2)


class _RegisterAfterExec:
    """Runs gymnasium's own loader, registers, then puts that loader back on the module."""

    def __init__(self, loader: Loader) -> None:
        self._loader = loader

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        try:
            self._loader.exec_module(module)
        finally:
            module.__loader__ = self._loader
            if module.__spec__ is not None:
                module.__spec__.loader = self._loader
        _register_or_warn()


class _AwaitGymnasium:
    """Finds nothing itself: hands gymnasium's first import a loader that registers after."""

    def __init__(self) -> None:
        self._armed = True

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname != TRIGGER_MODULE or not self._armed:
            return None
        self._armed = False          # also keeps the search below from coming back here
        from importlib.util import find_spec

        spec = find_spec(fullname)
        if spec is None or spec.loader is None:
            return None
        spec.loader = _RegisterAfterExec(spec.loader)  # type: ignore[assignment]
        return spec


def install() -> None:
    """Register now if gymnasium is loaded, else when it is first imported (idempotent)."""
    if TRIGGER_MODULE in sys.modules:
        _register_or_warn()
    elif not any(isinstance(f, _AwaitGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _AwaitGymnasium())

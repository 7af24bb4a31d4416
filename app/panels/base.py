"""What every panel of a browser's view shares: its client, the glove, and how it submits."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import viser

from app import requests as rq
from app.glove_scene import GloveScene
from glove.params import GloveParams
from sessions.records import Operator

Submit = Callable[[rq.Request], None]
PLOT_COLORS = ("#e6550d", "#3182bd", "#31a354", "#756bb1", "#636363", "#d6616b")
class PanelBase:
    """The state `ClientView` sets up before any panel builds (declared for the panels)."""

    client: viser.ClientHandle
    params: GloveParams
    unlocked: bool
    operator: Operator | None    # who signed in here (None in --demo, which has no accounts)
    scene: GloveScene | None
    _submit: Submit
    _objects_for: Callable[[str], Sequence[tuple[str, str]]]
    _object_names: dict[str, str]

    @property
    def id(self) -> int:
        return self.client.client_id

    @property
    def engineer(self) -> bool:
        """May calibrate the glove: an engineer signed in, or --demo (no accounts)."""
        return self.operator is None or self.operator.engineer

    def _send(self, req_type: type, **kw: object) -> None:
        self._submit(req_type(client_id=self.id, **kw))

    # Every control's callback goes through these (the top bar's Stop alone excepted: a
    # stop is always safe, so it is never refused). viser runs a callback for any message
    # naming the control, shown or not: a hand-made click on a disabled or hidden control,
    # or a value no option offers, is dropped here and reported (rq.ForgedInput).
    def _on_click(self, handle: Any, fn: Callable[[Any], None]) -> None:
        handle.on_click(self._checked(handle, fn))

    def _on_update(self, handle: Any, fn: Callable[[Any], None]) -> None:
        handle.on_update(self._checked(handle, fn))

    def _checked(self, handle: Any, fn: Callable[[Any], None]) -> Callable[[Any], None]:
        def run(event: Any) -> None:
            # The control itself; of every dropdown the callback may read, its value (one
            # the panel hides or disables keeps its value and may be read).
            checks = [(handle, refused_input(handle))]
            checks += [(v, refused_value(v)) for v in vars(self).values()
                       if isinstance(v, viser.GuiDropdownHandle)]
            for h, why in checks:
                if why is not None:
                    self._send(rq.ForgedInput, what=f"{h.label!r}: {why}")
                    return
            fn(event)
        return run


def refused_input(handle: Any) -> str | None:
    """Why a browser could not have sent this input through the page, or None."""
    if getattr(handle, "disabled", False):
        return "input on a disabled control"
    if not getattr(handle, "visible", True):
        return "input on a hidden control"
    return refused_value(handle)


def refused_value(handle: Any) -> str | None:
    """Why this control's value could not have come from the page, or None."""
    if isinstance(handle, viser.GuiDropdownHandle) and handle.value not in handle.options:
        return f"value {str(handle.value)[:40]!r} is none of the options"
    if isinstance(handle, viser.GuiSliderHandle):
        value = float(handle.value)
        if not (math.isfinite(value) and handle.min <= value <= handle.max):
            return f"value {value!r} outside [{handle.min}, {handle.max}]"
    return None

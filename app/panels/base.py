"""What every panel of a browser's view shares: its client, the glove, and how it submits."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import viser

from app import requests as rq
from app.glove_scene import GloveScene
from glove.params import GloveParams

Submit = Callable[[rq.Request], None]
PLOT_COLORS = ("#e6550d", "#3182bd", "#31a354", "#756bb1", "#636363", "#d6616b")
SOURCE_WORDS = {"sim": "SIMULATION preview", "glove": "GLOVE"}


def source_words(source: str | None, glove_kind: str) -> str:
    """Which glove a trial runs on, as the therapist must read it: the simulation preview,
    the emulated glove (firmware with a simulated hand and object) or the real glove."""
    if source == "sim":
        return SOURCE_WORDS["sim"]
    if source != "glove":
        return ""
    if glove_kind == "emulator":
        return "EMULATED glove: simulated hand and object"
    return "REAL glove"


def label(name: str) -> str:
    """An actuator's name as the operator reads it."""
    return "Thumb CMC" if name == "thumb_cmc" else name.capitalize()


class PanelBase:
    """The state `ClientView` sets up before any panel builds (declared for the panels)."""

    client: viser.ClientHandle
    params: GloveParams
    unlocked: bool
    scene: GloveScene | None
    _submit: Submit
    _objects_for: Callable[[str], Sequence[tuple[str, str]]]
    _object_names: dict[str, str]

    @property
    def id(self) -> int:
        return self.client.client_id

    def _send(self, req_type: type, **kw: object) -> None:
        self._submit(req_type(client_id=self.id, **kw))

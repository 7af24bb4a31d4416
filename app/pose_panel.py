"""Manual pose panel: one slider per actuator and a read-out of the coupled joint angles."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import viser

from glove.hand_pose import GlovePose
from glove.kinematics import stroke_range
from glove.params import DIGITS, GloveParams


@dataclass(frozen=True)
class PoseRequest:
    """Set the glove model's pose (display only: this never moves a real glove)."""

    strokes_mm: dict[str, float]
    cmc_rad: float


class PosePanel:
    """Sliders that enqueue `PoseRequest`s; `show(pose)` refreshes the read-out."""

    def __init__(self, gui: viser.GuiApi, params: GloveParams,
                 submit: Callable[[PoseRequest], None]) -> None:
        self._submit = submit
        self._sliders: dict[str, viser.GuiSliderHandle[float]] = {}
        with gui.add_folder("Glove model (display only)", expand_by_default=True):
            for digit in DIGITS:
                rng = stroke_range(params.digit(digit), params.joint_limits)
                s = gui.add_slider(f"{digit.capitalize()} stroke (mm)", min=0.0,
                                   max=round(rng.max_mm, 2), step=0.05, initial_value=0.0,
                                   hint=f"Lead-screw travel; valid 0-{rng.max_mm:.2f} mm "
                                        f"(limited by {rng.limited_by})")
                s.on_update(lambda _e: self._changed())
                self._sliders[digit] = s
            lo, hi = params.thumb_cmc.c1_range_rad
            self._cmc = gui.add_slider("Thumb CMC angle (deg)", min=math.degrees(lo),
                                       max=math.degrees(hi), step=0.5, initial_value=0.0)
            self._cmc.on_update(lambda _e: self._changed())
            self._readout = gui.add_markdown(self._table(None))

    def _changed(self) -> None:
        # Runs on viser's thread pool: only enqueue.
        self._submit(PoseRequest({d: float(s.value) for d, s in self._sliders.items()},
                                 math.radians(float(self._cmc.value))))

    def show(self, pose: GlovePose) -> None:
        self._readout.content = self._table(pose)

    @staticmethod
    def _table(pose: GlovePose | None) -> str:
        rows = ["| digit | MCP ° | PIP ° | DIP/IP ° | valid |", "|---|---|---|---|---|"]
        for digit in DIGITS:
            if pose is None:
                rows.append(f"| {digit} | 0.0 | 0.0 | 0.0 | yes |")
                continue
            mcp, pip, dip = (math.degrees(a) for a in pose.joints_rad[digit])
            pip_s = "—" if digit == "thumb" else f"{pip:.1f}"
            rows.append(f"| {digit} | {mcp:.1f} | {pip_s} | {dip:.1f} | "
                        f"{'yes' if pose.valid[digit] else 'NO'} |")
        return "\n".join(rows)

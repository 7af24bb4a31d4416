"""The Patient tab: choose or create a patient, with force limits per actuator.

A part of `app.view.ClientView` (a mixin over `PanelBase`): it builds its widgets and
shows what the app's loop thread hands it; its callbacks only submit requests.
"""

# `# type: ignore[misc]` on `handle.value = ...`: viser's input handles declare a setter that
# mypy does not see through their generic base (it reports the property read-only).

from __future__ import annotations

from collections.abc import Sequence

import viser

from app import requests as rq
from app.panels.base import PanelBase, label
from glove.device import ACTUATORS, ROTARY
from glove.limits import limits_of


class PatientPanel(PanelBase):
    # --- patient -----------------------------------------------------------------------
    def _build_patient(self, gui: viser.GuiApi) -> None:
        self.patient_dd = gui.add_dropdown("Patient", options=("—",), initial_value="—")
        use = gui.add_button("Use this patient")
        self._on_click(use, lambda _e: self._send(rq.SelectPatient, code=self.patient_dd.value))
        self.patient_md = gui.add_markdown("")
        with gui.add_folder("New patient", expand_by_default=False):
            self.new_code = gui.add_text("Patient code", initial_value="",
                                         hint="A pseudonymous code, e.g. P-0042 (no names)")
            self.new_hand = gui.add_dropdown("Hand", options=("right", "left"))
            self.new_notes = gui.add_text("Notes", initial_value="", multiline=True)
            self.new_limits = []
            for i, a in enumerate(ACTUATORS):
                dev = self._device_max(i)
                self.new_limits.append(gui.add_number(
                    f"{label(a)} limit ({'N·m' if i == ROTARY else 'N'})", dev, min=0.0,
                    max=dev, step=0.01 if i == ROTARY else 0.5))
            create = gui.add_button("Create patient")
            self._on_click(create, lambda _e: self._send(
                rq.CreatePatient, code=self.new_code.value.strip(),
                hand_side=self.new_hand.value, notes=self.new_notes.value,
                force_limits=tuple(float(n.value) for n in self.new_limits)))

    def _device_max(self, i: int) -> float:
        return limits_of(self.params).force_max[i]

    def show_patients(self, codes: Sequence[str], current: str | None, summary: str) -> None:
        if not self.unlocked:
            return
        opts = tuple(codes) or ("—",)
        self.patient_dd.options = opts
        if current in opts:
            self.patient_dd.value = current  # type: ignore[misc]
        self.patient_md.content = summary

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
from app.panels.base import PanelBase
from app.patient_limits import device_max, limit_label, limit_problems, new_patient_limits
from glove.device import ROTARY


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
            # No min or max on these boxes: the browser would clamp a typed -3 to 0 or 20
            # to 13 without a word. The app checks them instead (app/patient_limits.py).
            self.new_limits = []
            for i, value in enumerate(new_patient_limits(self.params)):
                box = gui.add_number(limit_label(i), value,
                                     step=0.005 if i == ROTARY else 0.5,
                                     hint=f"At most {device_max(self.params)[i]:g} "
                                          f"{'N·m' if i == ROTARY else 'N'} (the glove's "
                                          "maximum).")
                self._on_update(box, lambda _e: self._show_limit_problems())
                self.new_limits.append(box)
            self.limits_hint_md = gui.add_markdown("")
            create = gui.add_button("Create patient")
            self._on_click(create, lambda _e: self._send(
                rq.CreatePatient, code=self.new_code.value.strip(),
                hand_side=self.new_hand.value, notes=self.new_notes.value,
                force_limits=tuple(float(n.value) for n in self.new_limits)))

    def _show_limit_problems(self) -> None:
        """Say at once, under the boxes, which typed limit cannot be taken (display only:
        the app checks them again when the patient is created)."""
        problems = limit_problems([n.value for n in self.new_limits], self.params)
        self.limits_hint_md.content = "\n\n".join(f"**Not taken:** {p}" for p in problems)

    def show_patients(self, codes: Sequence[str], current: str | None, summary: str) -> None:
        if not self.unlocked:
            return
        opts = tuple(codes) or ("—",)
        self.patient_dd.options = opts
        if current in opts:
            self.patient_dd.value = current  # type: ignore[misc]
        self.patient_md.content = summary

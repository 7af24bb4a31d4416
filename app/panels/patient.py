"""The Patient tab: choose, create, change or archive a patient, with force limits per
actuator.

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
from sessions.records import Patient


class PatientPanel(PanelBase):
    # --- patient -----------------------------------------------------------------------
    def _build_patient(self, gui: viser.GuiApi) -> None:
        self.patient_dd = gui.add_dropdown("Patient", options=("—",), initial_value="—",
                                           hint="Type to search")
        use = gui.add_button("Use this patient")
        self._on_click(use, lambda _e: self._send(rq.SelectPatient, code=self.patient_dd.value))
        self.show_archived_cb = gui.add_checkbox("Show archived patients", False)
        self._on_update(self.show_archived_cb, lambda _e: self._send(rq.ListPatients))
        self.patient_md = gui.add_markdown("")
        self._edited: tuple[str, str] | None = None   # (code, updated_at) the form shows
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
            self._on_click(create, lambda _e: self._create())
        self._creating: str | None = None   # the code this browser last asked to create
        self._build_patient_edit(gui)

    def _create(self) -> None:
        code = self.new_code.value.strip()
        # A code already listed is refused by the store: nothing to clear after it.
        self._creating = None if code in self.patient_dd.options else code
        self._send(rq.CreatePatient, code=code, hand_side=self.new_hand.value,
                   notes=self.new_notes.value,
                   force_limits=tuple(float(n.value) for n in self.new_limits))

    def _clear_new_patient(self) -> None:
        """Empty the New patient form once the patient it described exists, so that the
        next patient does not start from the last one's code, notes or limits."""
        self.new_code.value = ""  # type: ignore[misc]
        self.new_notes.value = ""  # type: ignore[misc]
        self.new_hand.value = "right"  # type: ignore[misc]
        for box, value in zip(self.new_limits, new_patient_limits(self.params), strict=True):
            box.value = value  # type: ignore[misc]
        self.limits_hint_md.content = ""

    def _build_patient_edit(self, gui: viser.GuiApi) -> None:
        """Change the current patient's limits and notes (each change kept with who made
        it), or archive the patient: every record stays, the patient leaves the list and
        no grasp runs until restored."""
        self.edit_folder = gui.add_folder("Change this patient", expand_by_default=False,
                                          visible=False)
        with self.edit_folder:
            self.edit_limits = []
            for i in range(len(device_max(self.params))):
                box = gui.add_number(limit_label(i), 0.0, step=0.005 if i == ROTARY else 0.5,
                                     hint=f"At most {device_max(self.params)[i]:g} "
                                          f"{'N·m' if i == ROTARY else 'N'} (the glove's "
                                          "maximum).")
                self._on_update(box, lambda _e: self._show_edit_problems())
                self.edit_limits.append(box)
            self.edit_notes = gui.add_text("Notes on this patient", initial_value="",
                                           multiline=True)
            self.edit_hint_md = gui.add_markdown("")
            save = gui.add_button("Save changes", color="green")
            self._on_click(save, lambda _e: self._send(
                rq.UpdatePatientLimits, notes=self.edit_notes.value,
                force_limits=tuple(float(n.value) for n in self.edit_limits)))
            self.archive_btn = gui.add_button("Archive this patient")
            self._on_click(self.archive_btn, lambda _e: self._send(
                rq.ArchivePatient, archived=self.archive_btn.label.startswith("Archive")))

    def _show_edit_problems(self) -> None:
        problems = limit_problems([n.value for n in self.edit_limits], self.params)
        self.edit_hint_md.content = "\n\n".join(f"**Not taken:** {p}" for p in problems)

    def _show_limit_problems(self) -> None:
        """Say at once, under the boxes, which typed limit cannot be taken (display only:
        the app checks them again when the patient is created)."""
        problems = limit_problems([n.value for n in self.new_limits], self.params)
        self.limits_hint_md.content = "\n\n".join(f"**Not taken:** {p}" for p in problems)

    def show_patients(self, patients: Sequence[Patient], current: Patient | None,
                      summary: str) -> None:
        """The list (archived patients only if this browser asks for them; the current one
        always), the current patient's summary, and the change form filled with their
        values whenever the patient or their record changed."""
        if not self.unlocked:
            return
        archived_too = bool(self.show_archived_cb.value)
        opts = tuple(p.code for p in patients
                     if archived_too or not p.archived
                     or (current is not None and p.code == current.code)) or ("—",)
        self.patient_dd.options = opts
        if current is not None and current.code in opts:
            self.patient_dd.value = current.code  # type: ignore[misc]
        self.patient_md.content = summary
        self.edit_folder.visible = current is not None
        if current is None:
            self._edited = None
            return
        if current.code == self._creating:   # created (a refusal keeps what was typed)
            self._creating = None
            self._clear_new_patient()
        self.archive_btn.label = ("Restore this patient" if current.archived
                                  else "Archive this patient")
        if self._edited != (current.code, current.updated_at):
            self._edited = (current.code, current.updated_at)
            for box, value in zip(self.edit_limits, current.force_limits, strict=True):
                box.value = value  # type: ignore[misc]
            self.edit_notes.value = current.notes  # type: ignore[misc]
            self.edit_hint_md.content = ""

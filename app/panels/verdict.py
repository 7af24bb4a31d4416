"""The therapist's verdict form (held, partly held or dropped; pain and fatigue 0-10 if
asked; a note), as the Grasp tab offers it after a glove trial and the Review tab for any
glove trial shown: only the therapist can judge a grasp on a real glove."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import viser

from app import requests as rq

# The form's choices as the therapist reads them -> what the store keeps.
VERDICTS = {"Held": "held", "Partly held": "partly", "Dropped": "dropped"}
# No verdict is chosen for the therapist: a default would be stored by a hurried Save.
VERDICT_UNSET = "Choose…"
NOT_ASKED = "not asked"
SCORES = (NOT_ASKED, *(str(i) for i in range(11)))


def _score(choice: str) -> int | None:
    return None if choice == NOT_ASKED else int(choice)


@dataclass
class VerdictForm:
    """A verdict form's controls and the trial it judges (0: none)."""

    folder: Any
    said: Any        # a line above the form (the verdict stored already, if any)
    outcome: Any
    pain: Any
    fatigue: Any
    note: Any
    trial_id: int = 0

    def offer(self, trial_id: int | None, said: str = "") -> None:
        """Offer the form for `trial_id` (a glove trial that ended), or hide it, with the
        line `said` above it; a new trial starts on no choice and no note."""
        self.said.content = said
        if trial_id != self.trial_id:
            self.note.value = ""
            self.outcome.value = VERDICT_UNSET
        self.trial_id = trial_id or 0
        self.folder.visible = trial_id is not None

    def request(self) -> dict[str, object]:
        """The RecordVerdict fields the form holds now."""
        return {"trial_id": self.trial_id, "outcome": VERDICTS.get(self.outcome.value, ""),
                "pain": _score(self.pain.value), "fatigue": _score(self.fatigue.value),
                "note": self.note.value}


def build_verdict_form(panel: Any, gui: viser.GuiApi, title: str, prefix: str = ""
                       ) -> VerdictForm:
    """The form in a folder `title`, hidden until offered; `prefix` keeps its labels apart
    from another form's ("Verdict: the object was")."""
    def label(text: str) -> str:
        return f"{prefix}{text[0].lower()}{text[1:]}" if prefix else text

    folder = gui.add_folder(title, expand_by_default=True, visible=False)
    with folder:
        said = gui.add_markdown("")
        outcome = gui.add_dropdown(label("The object was"), options=(VERDICT_UNSET, *VERDICTS),
                                   initial_value=VERDICT_UNSET)
        pain = gui.add_dropdown(label("Pain (0-10)"), options=SCORES,
                                hint="As the patient reports it; 0 is none")
        fatigue = gui.add_dropdown(label("Fatigue (0-10)"), options=SCORES,
                                   hint="As the patient reports it; 0 is none")
        note = gui.add_text(label("Note"), initial_value="", multiline=True)
        save = gui.add_button(label("Save verdict"), color="green", icon=viser.Icon.CHECK)
    form = VerdictForm(folder, said, outcome, pain, fatigue, note)
    panel._on_click(save, lambda _e: panel._send(rq.RecordVerdict, **form.request()))
    return form

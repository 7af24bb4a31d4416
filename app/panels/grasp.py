"""The Grasp tab: grasp type, object, preview, run on the glove (confirmed), live plot.

A part of `app.view.ClientView` (a mixin over `PanelBase`): it builds its widgets and
shows what the app's loop thread hands it; its callbacks only submit requests.
"""

# `# type: ignore[misc]` on `handle.value = ...`: viser's input handles declare a setter that
# mypy does not see through their generic base (it reports the property read-only).

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser
from viser import uplot

from app import requests as rq
from app.panels.base import PLOT_COLORS, PanelBase
from app.panels.verdict import build_verdict_form
from app.state import ProtocolStatus
from app.words import actuator_label, object_words
from glove.device import ACTUATORS, ROTARY
from glove.grasps import GRASP_TYPES, GRASPS
from sessions.store_protocols import ExerciseProtocol


class GraspPanel(PanelBase):
    # --- grasp ---------------------------------------------------------------------------
    def _build_grasp(self, gui: viser.GuiApi) -> None:
        self.grasp_dd = gui.add_dropdown("Grasp type", options=GRASP_TYPES,
                                         initial_value="cylinder")
        self.object_dd = gui.add_dropdown("Object", options=self._object_options("cylinder"))
        self._on_update(self.grasp_dd,
                        lambda _e: self._send(rq.ChooseGrasp, grasp=self.grasp_dd.value))
        self.grasp_md = gui.add_markdown(GRASPS["cylinder"].label)
        self.preview_btn = gui.add_button("Preview in simulation", icon=viser.Icon.PLAYER_PLAY)
        self._on_click(self.preview_btn, lambda _e: self._send(
            rq.Preview, grasp=self.grasp_dd.value, object_name=self._object_name()))
        self.run_btn = gui.add_button("Run on glove", color="green", icon=viser.Icon.HAND_FINGER)
        self._on_click(self.run_btn, lambda _e: self._confirm_run())
        self.result_md = gui.add_markdown("")
        self._build_verdict(gui)
        self._build_protocol(gui)
        x = np.zeros(2)
        series: list[uplot.Series] = [uplot.Series(label="t (s)")]
        data = [x]
        for i, a in enumerate(ACTUATORS):
            series.append(uplot.Series(label=f"{actuator_label(a)} planned", stroke=PLOT_COLORS[i],
                                       dash=(6, 4), width=1.5,
                                       scale="tq" if i == ROTARY else "n"))
            series.append(uplot.Series(label=f"{actuator_label(a)} measured", stroke=PLOT_COLORS[i],
                                       width=2, scale="tq" if i == ROTARY else "n"))
            data += [np.zeros(2), np.zeros(2)]
        self.plot = gui.add_uplot(
            data=tuple(data), series=tuple(series), title="Planned (dashed) and measured force",
            scales={"x": {"time": False, "auto": True}, "n": {"auto": True},
                    "tq": {"auto": True}},
            axes=({"label": "time (s)"}, {"label": "force (N)", "scale": "n"},
                  {"label": "torque (N·m)", "scale": "tq", "side": 1}),
            aspect=1.4)

    def _build_verdict(self, gui: viser.GuiApi) -> None:
        """Your verdict on the glove trial that just ended, stored with the trial and
        counted in the Review tab's trends. Shown after a trial on the glove, never after
        a preview."""
        self.verdict = build_verdict_form(self, gui, "Your verdict on this glove trial")

    def _build_protocol(self, gui: viser.GuiApi) -> None:
        """An exercise protocol on the glove: repetitions and sets of the grasp and object
        chosen above, with a hold and a rest. The boxes have no min or max of their own (a
        browser clamps silently): the app refuses an out-of-range value by its label."""
        d = ExerciseProtocol("cylinder", "")
        self.protocol_folder = gui.add_folder("Exercise protocol (on the glove)",
                                              expand_by_default=False)
        with self.protocol_folder:
            self.protocol_md = gui.add_markdown("")
            self.protocol_reps = gui.add_number("Repetitions", d.repetitions, step=1)
            self.protocol_sets = gui.add_number("Sets", d.sets, step=1)
            self.protocol_hold = gui.add_number(
                "Hold (s)", d.hold_s, step=0.5,
                hint="How long each repetition keeps the grasp before the glove opens")
            self.protocol_rest = gui.add_number("Rest (s)", d.rest_s, step=0.5,
                                                hint="Between repetitions, the glove open")
            self.protocol_set_rest = gui.add_number("Rest between sets (s)",
                                                    d.rest_between_sets_s, step=1)
            self.protocol_btn = gui.add_button("Run protocol on glove", color="green",
                                               icon=viser.Icon.REPEAT)
            self._on_click(self.protocol_btn, lambda _e: self._confirm_protocol())

    def _confirm_protocol(self) -> None:
        grasp, obj, label = self.grasp_dd.value, self._object_name(), self.object_dd.value
        form = {"repetitions": self.protocol_reps.value, "sets": self.protocol_sets.value,
                "hold_s": self.protocol_hold.value, "rest_s": self.protocol_rest.value,
                "rest_between_sets_s": self.protocol_set_rest.value}
        self._confirm(
            "Start the protocol on the glove?",
            f"The glove will close the patient's hand around the **{label}** (**{grasp}** "
            f"grasp) {form['repetitions']} times in each of {form['sets']} set(s), holding "
            f"{form['hold_s']} s and resting {form['rest_s']} s between repetitions. Put the "
            "object back in the hand during each rest. The red **STOP** button (bottom left "
            "of the page) or the **Esc** key opens the glove and ends the protocol at any time.",
            "Yes, start the protocol",
            lambda: self._send(rq.StartProtocol, grasp=grasp, object_name=obj, confirmed=True,
                               **form))

    def show_protocol(self, p: ProtocolStatus) -> None:
        """The protocol's progress, as every browser shows it."""
        if p.phase == "idle":
            self.protocol_md.content = ""
            return
        if p.phase == "ended":
            self.protocol_md.content = p.words
            return
        total = p.sets * p.repetitions
        where = (f"set {p.set_number} of {p.sets}, " if p.sets > 1 else "") + \
            f"repetition {p.repetition} of {p.repetitions}"
        if p.phase == "grasping":
            now = f"**Protocol running:** {where}: the glove holds the grasp."
        else:
            now = (f"**Protocol running:** resting {p.rest_left_s} s; next: {where}. Put the "
                   f"{object_words(p.object_name)} back in the hand.")
        self.protocol_md.content = f"{now}  \n{p.done} of {total} repetitions done."

    def show_verdict_form(self, trial_id: int | None) -> None:
        """Offer the verdict form for `trial_id` (a glove trial that ended), or hide it."""
        self.verdict.offer(trial_id)

    def _object_options(self, grasp: str) -> tuple[str, ...]:
        pairs = self._objects_for(grasp)
        self._object_names = {label: name for name, label in pairs}
        return tuple(label for _, label in pairs)

    def _object_name(self) -> str:
        return self._object_names.get(self.object_dd.value, self.object_dd.value)

    def show_objects(self, grasp: str) -> None:
        self.object_dd.options = self._object_options(grasp)
        self.grasp_md.content = GRASPS[grasp].label

    def _confirm_run(self) -> None:
        grasp, obj, label = self.grasp_dd.value, self._object_name(), self.object_dd.value
        self._confirm(
            "Start the glove?",
            f"The glove will close the patient's hand around the **{label}** (**{grasp}** "
            "grasp). Check the patient is ready and the object is in the hand. The red "
            "**STOP** button (bottom left of the page) or the **Esc** key opens the glove at "
            "any time.",
            "Yes, start the glove",
            lambda: self._send(rq.RunOnGlove, grasp=grasp, object_name=obj, confirmed=True))

    def _confirm(self, title: str, body: str, go_label: str, go: Callable[[], None]) -> None:
        """A modal that asks before the glove moves: `go` on yes, nothing on Cancel."""
        with self.client.gui.add_modal(title) as modal:
            self.client.gui.add_markdown(body)
            yes = self.client.gui.add_button(go_label, color="green")
            cancel = self.client.gui.add_button("Cancel")

            def start(_e: object) -> None:
                modal.close()
                go()

            self._on_click(yes, start)
            self._on_click(cancel, lambda _e: modal.close())

    def show_plot(self, t: np.ndarray, planned: np.ndarray, measured: np.ndarray,
                  handle: viser.GuiUplotHandle | None = None) -> None:
        """planned/measured: (N, 6) in N (linear) and N·m (thumb CMC)."""
        if not self.unlocked or len(t) < 2:
            return
        cols: list[np.ndarray] = [np.asarray(t, float)]
        for i in range(len(ACTUATORS)):
            cols += [planned[:, i].astype(float), measured[:, i].astype(float)]
        (handle or self.plot).data = tuple(cols)

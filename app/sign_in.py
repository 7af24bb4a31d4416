"""Signing in: who the operator at a browser is, what their role lets them do, and when an
unused browser is signed out.

Every browser must sign in with a named account (`sessions.store_operators`) before it sees
a patient or can move the glove; only `exoglove serve --demo` (the simulation on a throw-away
database) skips it. The Stop bar works for anyone, signed in or not. Tries are limited per
source address with growing waits (the access code's limiter, `app.access.AccessGate`), each
failure is a security event, and a secret is never logged or shown.

Roles: therapists run grasps, protocols and the patient's hand identification; engineers do
that and calibrate the glove (`ENGINEER_PROCEDURES`).
"""

from __future__ import annotations

SECRET_LABEL = "Password"
ENGINEER_PROCEDURES = ("current-force", "current-torque", "fsr")
"""Calibration procedures only an engineer may run (the glove's own sensors and motors)."""

# viser has no password field: the page masks the prompt's one as soon as it appears (and
# asks browsers not to remember it, on a station many people use).
MASK_SECRET_HTML = """
<script>
(function () {
  "use strict";
  // The input whose row's label (a sibling of the input's branch) reads __LABEL__.
  function labelled(input) {
    for (var el = input, i = 0; el.parentElement && i < 5; el = el.parentElement, i++) {
      var kids = el.parentElement.children;
      for (var k = 0; k < kids.length; k++) {
        if (kids[k] !== el && !kids[k].contains(input)
            && kids[k].textContent.trim() === "__LABEL__") { return true; }
      }
    }
    return false;
  }
  function mask() {
    document.querySelectorAll("input").forEach(function (input) {
      if (input.type === "text" && labelled(input)) {
        input.type = "password";
        input.autocomplete = "off";
      }
    });
  }
  // React may set the type back when it renders the input again: watch that too.
  new MutationObserver(mask).observe(document.documentElement, {
    childList: true, subtree: true, attributes: true, attributeFilter: ["type"]});
})();
</script>
""".replace("__LABEL__", SECRET_LABEL)


def idle_words(idle_s: float) -> str:
    """'15 min' — how long a browser was unused before it was signed out."""
    return f"{round(idle_s / 60.0)} min" if idle_s >= 90.0 else f"{round(idle_s)} s"

"""A patient's progress report: one self-contained HTML page (inline style and charts, no
script, nothing fetched) that a browser opens and prints to PDF.

Trends over the patient's sessions for each grasp and object: on the glove, the therapist's
verdicts (held, partly held, dropped; pain and fatigue); in the simulation preview, the
simulation's own success; both with hold and peak force. Previews and glove trials are kept
apart: a preview predicts, a glove trial is what the patient did. Dates in the station's
local time. Words from app/words.py, so the page passes the same plain-words check as the
app.
"""

from __future__ import annotations

import html
import re
from datetime import datetime

from app.words import device_kind_words, local_time_words, object_words
from sessions.progress import HOLD_WINDOW_S, ProgressRow
from sessions.records import Patient

_STYLE = """
body { font-family: system-ui, sans-serif; color: #1b1b1b; margin: 2em; max-width: 60em; }
h1 { font-size: 1.6em; margin-bottom: .2em; }
h2 { font-size: 1.25em; border-bottom: 2px solid #3182bd; padding-bottom: .2em;
     margin-top: 1.6em; }
h3 { font-size: 1.05em; margin: 1.2em 0 .4em; }
table { border-collapse: collapse; width: 100%; font-size: .92em; }
th, td { border: 1px solid #ccc; padding: .25em .45em; text-align: right; }
th:first-child, td:first-child { text-align: left; white-space: nowrap; }
.caption { color: #555; font-size: .85em; margin: .2em 0 0; }
th { background: #eef3f8; }
.group { break-inside: avoid; page-break-inside: avoid; }
.meta, .note { color: #555; }
svg { display: block; margin: .3em 0 .2em; }
@media print { body { margin: 0; } h2 { break-after: avoid; } }
"""

CHART_W, CHART_H, CHART_PAD = 360, 110, 28


def report_name(patient_code: str, at_epoch_s: float) -> str:
    """The report's file name: e.g. P-0042-progress-2026-12-17.html."""
    code = re.sub(r"[^A-Za-z0-9._-]", "_", patient_code) or "patient"
    return f"{code}-progress-{datetime.fromtimestamp(at_epoch_s):%Y-%m-%d}.html"


def _e(text: object) -> str:
    return html.escape(str(text))


def _num(x: float | None, digits: int = 1) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _pct(n: int, of: int) -> str:
    return "—" if of == 0 else f"{n / of:.0%}"


def _chart(points: list[tuple[str, float | None]], what: str) -> str:
    """An inline SVG line of a rate (0-100 %) over the sessions, labelled by date."""
    known = [(i, r) for i, (_, r) in enumerate(points) if r is not None]
    if not known:
        return ""
    w, h, pad = CHART_W, CHART_H, CHART_PAD
    step = (w - 2 * pad) / max(1, len(points) - 1)

    def xy(i: int, r: float) -> tuple[float, float]:
        return pad + i * step, h - pad - r * (h - 2 * pad)

    line = " ".join(f"{x:.1f},{y:.1f}" for x, y in (xy(i, r) for i, r in known))
    dots = "".join(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="3" fill="#3182bd"/>'
                   for x, y in (xy(i, r) for i, r in known))
    labels = "".join(
        f'<text x="{pad + i * step:.1f}" y="{h - 8}" font-size="9" text-anchor="middle">'
        f"{_e(d)}</text>" for i, (d, _) in enumerate(points))
    axis = (f'<line x1="{pad}" y1="{h - pad}" x2="{w - pad}" y2="{h - pad}" stroke="#999"/>'
            f'<line x1="{pad}" y1="{pad}" x2="{w - pad}" y2="{pad}" stroke="#ddd"/>'
            f'<text x="2" y="{pad + 3}" font-size="9">100 %</text>'
            f'<text x="2" y="{h - pad + 3}" font-size="9">0 %</text>')
    return (f"<p class='caption'>{_e(what.capitalize())}, session by session</p>"
            f'<svg width="{w}" height="{h}" viewBox="0 0 {w} {h}" role="img" '
            f'aria-label="{_e(what)} over the sessions">{axis}'
            f'<polyline points="{line}" fill="none" stroke="#3182bd" stroke-width="2"/>'
            f"{dots}{labels}</svg>")


def _date(row: ProgressRow) -> str:
    return local_time_words(row.started_at)


def _glove_group(rows: list[ProgressRow]) -> str:
    head = ("<tr><th>session</th><th>where</th><th>trials</th><th>held</th>"
            "<th>partly held</th><th>dropped</th><th>not judged</th><th>held, of judged</th>"
            "<th>pain (0-10)</th><th>fatigue (0-10)</th><th>hold force (N)</th>"
            "<th>peak force (N)</th></tr>")
    body = "".join(
        f"<tr><td>{_e(_date(r))}</td><td>{_e(device_kind_words(r.device_kind))}</td>"
        f"<td>{r.n_trials}</td><td>{r.n_held}</td><td>{r.n_partly}</td>"
        f"<td>{r.n_dropped}</td><td>{r.n_trials - r.n_judged}</td>"
        f"<td>{_pct(r.n_held, r.n_judged)}</td><td>{_num(r.mean_pain)}</td>"
        f"<td>{_num(r.mean_fatigue)}</td><td>{_num(r.mean_hold_force_n, 2)}</td>"
        f"<td>{_num(r.mean_peak_force_n, 2)}</td></tr>" for r in rows)
    chart = _chart([(local_time_words(r.started_at, with_time=False),
                     r.n_held / r.n_judged if r.n_judged else None) for r in rows],
                   "held, of the trials judged")
    return f"{chart}<table>{head}{body}</table>"


def _sim_group(rows: list[ProgressRow]) -> str:
    head = ("<tr><th>session</th><th>previews</th><th>successful</th><th>success</th>"
            "<th>hold force (N)</th><th>peak force (N)</th></tr>")
    body = "".join(
        f"<tr><td>{_e(_date(r))}</td><td>{r.n_trials}</td><td>{r.n_success}</td>"
        f"<td>{_pct(r.n_success, r.n_trials)}</td><td>{_num(r.mean_hold_force_n, 2)}</td>"
        f"<td>{_num(r.mean_peak_force_n, 2)}</td></tr>" for r in rows)
    chart = _chart([(local_time_words(r.started_at, with_time=False),
                     r.n_success / r.n_trials if r.n_trials else None) for r in rows],
                   "success in the simulation")
    return f"{chart}<table>{head}{body}</table>"


def _section(title: str, intro: str, rows: list[ProgressRow], glove: bool) -> str:
    if not rows:
        return (f"<h2>{_e(title)}</h2><p class='note'>None yet.</p>")
    groups: dict[tuple[str, str], list[ProgressRow]] = {}
    for r in rows:
        groups.setdefault((r.grasp_type, r.object_name), []).append(r)
    parts = [f"<h2>{_e(title)}</h2><p class='note'>{_e(intro)}</p>"]
    for (grasp, obj), group in sorted(groups.items()):
        parts.append(f"<div class='group'><h3>{_e(grasp.capitalize())} grasp, "
                     f"{_e(object_words(obj))}</h3>"
                     f"{_glove_group(group) if glove else _sim_group(group)}</div>")
    return "".join(parts)


def progress_report_html(patient: Patient, rows: list[ProgressRow], *, made_by: str,
                         made_at_utc: str) -> str:
    """The report page for `patient` from `patient_progress` rows (oldest first)."""
    glove = [r for r in rows if r.device_kind != "sim"]
    sim = [r for r in rows if r.device_kind == "sim"]
    sessions = sorted({(r.started_at, r.session_id) for r in rows})
    span = ("no sessions yet" if not sessions else
            f"{len(sessions)} session(s), {local_time_words(sessions[0][0], with_time=False)}"
            f" to {local_time_words(sessions[-1][0], with_time=False)}")
    return (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>Progress report: {_e(patient.code)}</title><style>{_STYLE}</style>"
        "</head><body>"
        f"<h1>Progress report: {_e(patient.code)}</h1>"
        f"<p class='meta'>{_e(patient.hand_side.capitalize())} hand · {_e(span)} · "
        f"made {_e(local_time_words(made_at_utc))} by {_e(made_by)}</p>"
        + _section("Trials on the glove",
                   "Judged by the therapist after each trial: held, partly held or "
                   "dropped; pain and fatigue as the patient reported them (means, of the "
                   "trials where they were asked).", glove, glove=True)
        + _section("Previews in simulation",
                   "Judged by the simulation: the object held at the end of the preview. "
                   "A preview predicts a grasp; it is not the patient's own.", sim,
                   glove=False)
        + f"<p class='note'>Hold force: the mean force the glove's fingers measured over "
          f"the last {HOLD_WINDOW_S:g} s of each trial, while they held the object. Peak "
          "force: the largest force any finger measured. Dates and times are the station's "
          "local time. To keep this report as a PDF, print this page and choose "
          "\"Save as PDF\".</p></body></html>")

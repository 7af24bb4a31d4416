"""Protocol soak: an exercise protocol on the emulated glove for 45 minutes at the fastest
cycle the app allows, every repetition recorded, none lost.

    .venv/bin/python -m bench.bench_protocol_soak                  # 45 min
    .venv/bin/python -m bench.bench_protocol_soak --minutes 2      # a quick look

The app (`ExoGloveApp`, no browser) runs one protocol of the most repetitions and sets the
form allows (100 x 10) of the cylinder grasp of the glue jar on the physics emulator: each
repetition holds `--hold-s` (default the shortest hold a repetition may have,
`sessions.store_protocols.MIN_HOLD_S`) and rests the shortest rest (`MIN_REST_S`). After
`--minutes` the bench presses Stop, as a therapist would, and reads the store back.

The calibration is the firmware's nominal line (`tests.drill_util.store_nominal_calibration`,
as the safety drills use): the soak measures the cycle and the records, not a fit.

Checks (exit 1 if any fails): every repetition the app started is a stored trial linked to the
run, each ended with its status, none left running; every repetition that ran its course has
samples for its whole hold (at the app's 10 Hz) and no sample dropped; the protocol ran until
the press and ended "stopped" by it (a repetition that ends early, a lost link for one, ends
a protocol, and the bench says how). Prints repetitions per minute beside the reference dose: robot-assisted
therapy about 28 movements a minute (1,023 ± 344 in 36 min, PMC8869251) and conventional
therapy about 32 repetitions a session.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from app import requests as rq
from app.app import ExoGloveApp
from app.config import AppConfig
from app.wiring import build_app
from sessions.store_protocols import MAX_REPETITIONS, MAX_SETS, MIN_HOLD_S, MIN_REST_S
from tests.browser_util import wait_until
from tests.drill_util import prepare_patient_and_calibration

ROBOT_DOSE_PER_MIN = 1023 / 36          # PMC8869251
CONVENTIONAL_PER_SESSION = 32
PORT = 8199


def _run(app: ExoGloveApp, minutes: float, hold_s: float) -> tuple[int, float, bool]:
    prepare_patient_and_calibration(app)
    app.submit(rq.ConnectGlove(client_id=-1, port="emulator"))
    wait_until(lambda: app.state.glove.connected and app.state.calibration.valid,
               timeout_s=60, what="emulated glove connected")
    app.submit(rq.StartProtocol(client_id=-1, grasp="cylinder", object_name="glue_jar",
                                repetitions=MAX_REPETITIONS, sets=MAX_SETS, hold_s=hold_s,
                                rest_s=MIN_REST_S, rest_between_sets_s=MIN_REST_S,
                                confirmed=True))
    assert app.wait_idle(30.0)
    run_id = app.state.protocol.run_id
    if run_id is None:
        raise RuntimeError(f"the protocol did not start: {app.state.message}")
    t0 = time.monotonic()
    while time.monotonic() - t0 < minutes * 60 and app.state.protocol.active:
        time.sleep(1.0)
    elapsed = time.monotonic() - t0
    ran_out = app.state.protocol.active      # still running when the time was up
    app.stop_alarms.stop_now("127.0.0.1", "button")
    wait_until(lambda: app.state.protocol.phase == "ended", timeout_s=30,
               what="protocol ended by the stop")
    assert app.wait_idle(30.0)
    app.recorder.flush()
    return run_id, elapsed, ran_out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=45.0)
    ap.add_argument("--hold-s", type=float, default=MIN_HOLD_S)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="exoglove-protocol-soak-"))
    app = build_app(AppConfig(port=PORT, db_path=str(tmp / "s.db"), policy_path="scripted",
                              export_dir=str(tmp / "exports"), operator="soak")).start()
    try:
        run_id, elapsed, ran_out = _run(app, args.minutes, args.hold_s)
        run = app.store.protocol_run(run_id)
        period_s = app.hub.glove.control_period_s if app.hub.glove is not None else 0.1
        trials = {t["id"]: t for t in app.store.db.query(
            "SELECT t.id, t.status, t.samples_dropped, COUNT(s.id) AS n FROM trials t"
            " LEFT JOIN samples s ON s.trial_id = t.id WHERE t.session_id = ?"
            " GROUP BY t.id", (run.session_id,))}
    finally:
        app.stop()
    started = app.protocols.started
    reps = run.repetitions
    completed = [r for r in reps if r.status == "completed"]
    need = int(args.hold_s / period_s * 0.9)
    short = [r.trial_id for r in completed if trials[r.trial_id]["n"] < need]
    dropped = sum(int(t["samples_dropped"]) for t in trials.values())
    running = [t for t in trials.values() if t["status"] == "running"]
    unlinked = set(trials) - {r.trial_id for r in reps}
    per_min = len(completed) / (elapsed / 60)
    checks = {
        "every started repetition is a stored trial of the run": len(reps) == started
        and not unlinked,
        "no trial left running": not running,
        f"every completed repetition has >= {need} samples": not short,
        "no sample dropped": dropped == 0,
        "the protocol ran until the press ended it, as stopped": ran_out
        and run.status == "stopped",
    }
    print(f"protocol soak: {elapsed / 60:.1f} min of the cylinder grasp of the glue jar on the "
          f"emulated glove, hold {args.hold_s:g} s, rest {MIN_REST_S:g} s")
    print("| measure | value | reference |")
    print("|---|---:|---|")
    print(f"| repetitions started | {started} | - |")
    print(f"| repetitions completed (stored, ran their course) | {len(completed)} | - |")
    print(f"| repetitions per minute | {per_min:.1f} | robot-assisted {ROBOT_DOSE_PER_MIN:.1f}"
          f" /min; conventional {CONVENTIONAL_PER_SESSION} per session |")
    print(f"| cycle (hold + opening + rest), mean | {elapsed / max(1, len(completed)):.2f} s | "
          "- |")
    print(f"| samples stored | {sum(int(t['n']) for t in trials.values())} | - |")
    print(f"| samples dropped | {dropped} | 0 |")
    print(f"how the protocol ended: {run.end_reason}")
    for name, ok in checks.items():
        print(f"{'ok  ' if ok else 'FAIL'} {name}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

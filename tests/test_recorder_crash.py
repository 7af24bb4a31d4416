"""A recorder killed with SIGKILL mid-trial loses at most the last half second."""

from __future__ import annotations

import datetime
import os
import signal
import subprocess
import sys
import textwrap
import time

from sessions import SessionStore, trial_samples
from sessions.schema import to_us

RATE_HZ = 100.0
LOSS_BOUND_S = 0.5  # the promise: every sample older than this before the kill

# The child records a 100 Hz trial whose sample times are wall-clock times, and reports each
# time on stdout just before handing the sample to the recorder.
CHILD = textwrap.dedent("""
    import sys, time
    from sessions import Recorder, SessionStore
    from sessions.synthetic import observation

    store = SessionStore(sys.argv[1])
    store.create_patient("P-0001", "right")
    store.register_glove("sim", "n/a")
    session = store.start_session("P-0001", "sim", operator="t", device_kind="sim")
    rec = Recorder(store)
    trial = rec.start_trial(session.id, "cylinder", "water bottle", policy_name="ddpg",
                            policy_version="1.0")
    out = sys.stdout
    out.write(f"trial {trial.id}\\n"); out.flush()
    period = 1.0 / float(sys.argv[2])
    next_t = time.monotonic()
    while True:
        t = time.time()
        out.write(f"{t!r}\\n"); out.flush()
        rec.record(trial.id, observation(t))
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
""")


def test_sigkill_mid_trial_keeps_all_but_the_last_half_second(tmp_path) -> None:
    db = tmp_path / "crash.db"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(db), str(RATE_HZ)],
                             stdout=subprocess.PIPE, text=True, bufsize=1)
    assert child.stdout is not None
    header = child.stdout.readline()
    assert header.startswith("trial "), header
    trial_id = int(header.split()[1])
    handed: list[float] = []
    start = time.monotonic()
    while time.monotonic() - start < 2.0:
        line = child.stdout.readline()
        assert line, "child ended early"
        handed.append(float(line))
    kill_time = time.time()
    os.kill(child.pid, signal.SIGKILL)
    handed += [float(x) for x in child.stdout.read().split()]
    child.wait()
    assert child.returncode == -signal.SIGKILL

    store = SessionStore(db)  # the next start: recovery runs
    assert next(store.db.query("PRAGMA integrity_check"))["integrity_check"] == "ok"
    # Stored in whole microseconds from the first sample, whose device time the trial keeps.
    trial = store.get_trial(trial_id)
    assert trial.device_t0_us is not None
    stored = {trial.device_t0_us + int(t) for t in trial_samples(store, trial_id).t_us}
    handed_us = [to_us(t) for t in handed]
    must_have = [t for t in handed_us if t < to_us(kill_time - LOSS_BOUND_S)]
    assert len(must_have) >= 100
    missing = [t for t in must_have if t not in stored]
    assert not missing, f"{len(missing)} samples older than {LOSS_BOUND_S} s were lost"
    assert stored <= set(handed_us)
    lost = [t for t in handed_us if t not in stored]
    print(f"handed {len(handed)}, stored {len(stored)}, lost {len(lost)}, oldest lost "
          f"{kill_time - min(lost, default=to_us(kill_time)) / 1e6:.3f} s before the kill")
    assert trial.status == "interrupted" and trial.ended_at
    # Ended when its last sample was taken, not when the interruption was found.
    last_sample = datetime.datetime.fromtimestamp(max(stored) / 1e6, datetime.UTC)
    ended = datetime.datetime.strptime(trial.ended_at, "%Y-%m-%dT%H:%M:%S.%fZ").replace(
        tzinfo=datetime.UTC)
    assert abs((ended - last_sample).total_seconds()) < 1.0
    assert store.get_session(1).ended_at == trial.ended_at
    assert trial.peak_force_n is not None and trial.duration_s > 1.0
    assert store.recovered_trials == (trial_id,)
    assert [e.kind for e in store.events(trial_id=trial_id)] == ["interrupted"]
    store.close()

"""Recorder throughput and database size, against raw executemany measured in the same run.

    .venv/bin/python -m bench.bench_recorder [--rows 100000] [--repeats 3] [--paced-s 3]

Prints: sustained samples/s through the recorder (record() as fast as the caller can, until
the last sample is committed) beside a baseline of raw `executemany` of the same rows into
the same schema; the caller's cost per record(); the CPU share of a paced 100 Hz trial; and
the database size per trial-minute at 10 Hz and 100 Hz. Goal: >= 50,000 samples/s.
Throughputs are the best of --repeats runs: the machine is shared, single runs are noisy.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from sessions import Recorder, SessionStore
from sessions.recorder import INSERT_SAMPLE_SQL, sample_row
from sessions.store import write_txn
from sessions.synthetic import observation

GOAL_ROWS_S = 50_000


def _store(path: Path) -> tuple[SessionStore, int]:
    store = SessionStore(path)
    store.create_patient("P-0001", "right")
    store.register_glove("bench", "n/a")
    session = store.start_session("P-0001", "bench", operator="bench", device_kind="sim")
    return store, session.id


def _trial(store: SessionStore, session_id: int) -> int:
    return store.start_trial(session_id, "cylinder", "bottle", policy_name="bench",
                             policy_version="0").id


def bench_baseline(path: Path, observations: list, batch: int) -> float:
    """Raw executemany of prebuilt rows, committed every `batch` rows."""
    store, session_id = _store(path)
    trial_id = _trial(store, session_id)
    rows = [sample_row(trial_id, o) for o in observations]
    t0 = time.perf_counter()
    for i in range(0, len(rows), batch):
        with write_txn(store.db):
            store.db.conn.executemany(INSERT_SAMPLE_SQL, rows[i:i + batch])
    elapsed = time.perf_counter() - t0
    store.close()
    return len(rows) / elapsed


def bench_recorder(path: Path, observations: list) -> tuple[float, float]:
    """Samples/s from the first record() until all are committed; caller µs per record()
    (which includes turning the observation into a row)."""
    store, session_id = _store(path)
    with Recorder(store, max_pending=len(observations) + 1) as rec:
        trial = rec.start_trial(session_id, "cylinder", "bottle", policy_name="bench",
                                policy_version="0")
        t0 = time.perf_counter()
        for o in observations:
            rec.record(trial.id, o)
        t_caller = time.perf_counter() - t0
        rec.flush(600)
        elapsed = time.perf_counter() - t0
        rec.end_trial(trial.id, status="completed").result(600)
        assert rec.stats.written == len(observations), rec.stats
    store.close()
    return len(observations) / elapsed, t_caller / len(observations) * 1e6


def bench_paced(path: Path, rate_hz: float, seconds: float, *, record: bool = True) -> float:
    """CPU time of the whole process (caller + writer) over wall time, recording at rate_hz;
    with record=False the same paced loop without the recorder (its baseline)."""
    store, session_id = _store(path)
    with Recorder(store) as rec:
        trial = rec.start_trial(session_id, "cylinder", "bottle", policy_name="bench",
                                policy_version="0")
        n = int(rate_hz * seconds)
        obs = [observation(i / rate_hz) for i in range(n)]
        period = 1.0 / rate_hz
        c0, w0 = time.process_time(), time.perf_counter()
        next_t = w0
        for o in obs:
            if record:
                rec.record(trial.id, o)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        rec.end_trial(trial.id, status="completed").result(60)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    store.close()
    return cpu / wall


def _db_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.parent.glob(path.name + "*")
               if not p.name.endswith(".lock"))


def bench_size(path: Path, rate_hz: float, minutes: int) -> float:
    """Bytes of database per trial-minute, over `minutes` one-minute trials."""
    store, session_id = _store(path)
    store.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    before = _db_bytes(path)
    n = int(rate_hz * 60)
    with Recorder(store, max_pending=n + 1) as rec:
        for _ in range(minutes):
            trial = rec.start_trial(session_id, "cylinder", "bottle", policy_name="bench",
                                    policy_version="0")
            for i in range(n):
                rec.record(trial.id, observation(i / rate_hz))
            rec.end_trial(trial.id, status="completed").result(60)
    store.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    after = _db_bytes(path)
    store.close()
    return (after - before) / minutes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3,
                    help="best of N, baseline and recorder alternating (the box is shared)")
    ap.add_argument("--paced-s", type=float, default=3.0)
    args = ap.parse_args()
    obs = [observation(i * 0.01) for i in range(args.rows)]
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        base, rec, caller_us = 0.0, 0.0, float("inf")
        for i in range(args.repeats):
            base = max(base, bench_baseline(d / f"base{i}.db", obs, batch=10_000))
            r, c = bench_recorder(d / f"rec{i}.db", obs)
            rec, caller_us = max(rec, r), min(caller_us, c)
        cpu_idle = bench_paced(d / "idle.db", 100.0, args.paced_s, record=False)
        cpu_share = bench_paced(d / "paced.db", 100.0, args.paced_s)
        size10 = bench_size(d / "size10.db", 10.0, 10)
        size100 = bench_size(d / "size100.db", 100.0, 5)
    rows = [
        ("baseline: raw executemany, prebuilt rows", f"{base:,.0f} rows/s", "1.00"),
        ("recorder: record() -> committed", f"{rec:,.0f} rows/s", f"{rec / base:.2f}"),
        ("recorder goal", f"{GOAL_ROWS_S:,} rows/s",
         "met" if rec >= GOAL_ROWS_S else "NOT met"),
        ("caller cost of record()", f"{caller_us:.2f} µs/call", ""),
        (f"paced 100 Hz loop alone, {args.paced_s:g} s", f"{cpu_idle * 100:.2f} % of one core",
         "baseline"),
        (f"paced 100 Hz loop recording, {args.paced_s:g} s",
         f"{cpu_share * 100:.2f} % of one core",
         f"recorder adds {(cpu_share - cpu_idle) * 100:.2f} %"),
        ("db size, 10 Hz", f"{size10 / 1024:,.0f} KiB/trial-min", ""),
        ("db size, 100 Hz", f"{size100 / 1024:,.0f} KiB/trial-min",
         f"{size100 / 6000:.0f} B/sample"),
    ]
    w = max(len(r[0]) for r in rows)
    print(f"{'measure':<{w}}  {'value':>22}  ratio/note")
    for name, value, note in rows:
        print(f"{name:<{w}}  {value:>22}  {note}")


if __name__ == "__main__":
    main()

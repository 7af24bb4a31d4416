"""Benchmark: full synthesis wall time, and vectorized kinematics against the scalar solver.

Run: .venv/bin/python -m bench.bench_glove
Goal (issues 2, 18): full synthesis of all five digits under 30 s on the 2-core machine,
every digit feasible (constraints_ok) from the shipped landmarks and Table 2; prints each
digit's joint RMSE. Per-digit seconds sum that digit's runs in the worker processes.
"""

from __future__ import annotations

import time

import numpy as np

from glove import loop_closure
from glove.kinematics import forward, stroke_range
from glove.params import DIGITS, default_params
from glove.synthesis import load_landmarks, synthesize


def _rate(fn, n_items: int, min_s: float = 1.0) -> float:
    reps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_s:
        fn()
        reps += 1
    return reps * n_items / (time.perf_counter() - t0)


def main() -> None:
    params = default_params()
    link = params.digit("index")
    rng = stroke_range(link, params.joint_limits)
    rows = []
    for n in (1, 100, 10_000):
        strokes = np.linspace(0.0, rng.max_mm, n)
        rows.append((f"closed form, vectorized, {n} strokes/call",
                     _rate(lambda s=strokes: forward(link, params.joint_limits, s), n)))
    few = np.linspace(0.0, rng.max_mm, 20)
    rows.append(("loop-closure solve (baseline), scalar",
                 _rate(lambda: [loop_closure.solve_digit(link, float(x)) for x in few], 20)))
    base = rows[-1][1]
    print("| kinematics (index finger) | evaluations/s | x baseline |")
    print("|---|---:|---:|")
    for name, r in rows:
        print(f"| {name} | {r:,.0f} | {r / base:,.1f} |")

    t0, c0 = time.perf_counter(), time.process_time()
    res = synthesize(params, load_landmarks())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print()
    print("| synthesis (shipped landmarks) | seconds | starts | objective Z (deg) "
          "| joint RMSE (deg) | worst margin | constraints |")
    print("|---|---:|---:|---:|---|---|---|")
    for d in DIGITS:
        s = res.digits[d]
        joints = ("cmc", "mcp", "ip") if d == "thumb" else ("mcp", "pip", "dip")
        rmse = ", ".join(f"{j} {v:.2f}" for j, v in zip(joints, s.joint_rmse_deg, strict=True))
        print(f"| {d} | {s.seconds:.2f} | {s.starts_run} | {s.objective:.3f} | {rmse} | "
              f"{s.worst_constraint} {s.worst_margin:+.1e} | "
              f"{'hold' if s.constraints_ok else 'violated: ' + ', '.join(s.violated)} |")
    verdict = "meets" if wall < 30.0 else "MISSES"
    feasible = "all hold" if res.constraints_ok else "SOME VIOLATED"
    print(f"| all five digits | {wall:.2f} wall ({cpu:.2f} cpu here) | | {res.objective:.3f} | "
          f"| | {feasible}; goal < 30 s: {verdict} |")


if __name__ == "__main__":
    main()

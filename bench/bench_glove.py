"""Benchmark: full synthesis wall time, and vectorized kinematics against the scalar solver.

Run: .venv/bin/python -m bench.bench_glove
Goal (issue 2): full synthesis of all five digits under 30 s on the 2-core machine.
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

    t0 = time.perf_counter()
    res = synthesize(params, load_landmarks())
    wall = time.perf_counter() - t0
    print()
    print("| synthesis (shipped landmarks) | seconds | objective Z (deg) | constraints |")
    print("|---|---:|---:|---|")
    for d in DIGITS:
        s = res.digits[d]
        print(f"| {d} | {s.seconds:.2f} | {s.objective:.3f} | "
              f"{'hold' if s.constraints_ok else 'violated: ' + ', '.join(s.violated)} |")
    verdict = "meets" if wall < 30.0 else "MISSES"
    print(f"| all five digits | {wall:.2f} | {res.objective:.3f} | goal < 30 s: {verdict} |")


if __name__ == "__main__":
    main()

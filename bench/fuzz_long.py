"""The long fuzz campaign: the C++ frame decoder and firmware under ASan + UBSan, and the
Python decoder's hypothesis properties, each run far past the test suite's bounded counts.

    .venv/bin/python -m bench.fuzz_long                      # ~2-4 min on 2 cores
    .venv/bin/python -m bench.fuzz_long --cpp-scale 500 --py-examples 20000 --seed 7

Prints cases run per target and the crashes / failures found (the goal: zero); exits 1 if
any. C++ cases are frames or 4 KiB blocks (see firmware/tests/test_fuzz.cpp); Python cases
are hypothesis examples, each a stream or frame, counted as they run.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Any

from firmware.build import build_firmware


@dataclass
class Row:
    target: str
    cases: int
    failures: int
    seconds: float
    note: str = ""


def run_cpp(scale: int, seed: int) -> list[Row]:
    exe = build_firmware() / "test_fuzz"
    env = {**os.environ, "EXO_FUZZ_SCALE": str(scale), "EXO_FUZZ_SEED": str(seed)}
    t0 = time.perf_counter()
    proc = subprocess.run([str(exe)], capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    counts = re.findall(r"^fuzz_cases (\S+) (\d+)$", proc.stdout, re.M)
    failed = re.search(r"(\d+) failed checks", proc.stdout)
    n_fail = int(failed.group(1)) if failed else 1
    sanitizer = "ERROR: AddressSanitizer" in proc.stderr or "runtime error" in proc.stderr
    crashed = proc.returncode != 0 and (sanitizer or proc.returncode < 0)
    note = ("sanitizer report: " + proc.stderr[-500:]) if sanitizer else (
        "" if proc.returncode == 0 else f"exit {proc.returncode}")
    # One process runs all four targets: its time goes on the first row.
    rows = [Row(f"C++ {name}", int(n), 0, dt if k == 0 else 0.0)
            for k, (name, n) in enumerate(counts)]
    if rows:
        rows[-1].failures = n_fail + int(crashed)
        rows[-1].note = note
    else:
        rows = [Row("C++ test_fuzz", 0, 1, dt, note or proc.stdout[-300:])]
    return rows


def run_python(examples: int, seed: int) -> list[Row]:
    os.environ["EXOGLOVE_FUZZ_EXAMPLES"] = str(examples)
    from hypothesis import seed as hyp_seed

    from tests import test_fuzz_protocol as fz
    from tests import test_protocol as tp

    tool = build_firmware() / "exo_proto_tool"
    targets: list[tuple[str, Any, dict[str, Any]]] = [(name, getattr(fz, name), {}) for name in dir(fz)
               if name.startswith("test_") and hasattr(getattr(fz, name), "hypothesis")]
    # Differential: the C++ and Python receivers on the same random streams (one subprocess
    # per example, so a tenth of the examples).
    from hypothesis import given, settings

    diff_inner = tp.test_cpp_and_python_receivers_agree_on_random_streams.hypothesis.inner_test  # type: ignore[attr-defined]  # hypothesis adds it

    @settings(max_examples=max(50, examples // 10), deadline=None, database=None)
    @given(pieces=tp._stream_pieces())
    def cpp_and_python_receivers_agree(pieces):
        diff_inner(tool, pieces)

    targets.append(("test_cpp_and_python_receivers_agree_on_random_streams",
                    cpp_and_python_receivers_agree, {}))
    rows = []
    for name, fn, kwargs in targets:
        counter = {"n": 0}
        inner = fn.hypothesis.inner_test

        def counted(*a, _inner=inner, _c=counter, **kw):
            _c["n"] += 1
            return _inner(*a, **kw)

        fn.hypothesis.inner_test = counted
        t0 = time.perf_counter()
        failures, note = 0, ""
        try:
            hyp_seed(seed)(fn)(**kwargs)
        except Exception as exc:  # noqa: BLE001 - every failure is reported, none hidden
            failures = 1
            note = "".join(traceback.format_exception_only(type(exc), exc))[-300:]
        finally:
            fn.hypothesis.inner_test = inner
        rows.append(Row(f"Python {name.removeprefix('test_')}", counter["n"], failures,
                        time.perf_counter() - t0, note.strip()))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpp-scale", type=int, default=100,
                    help="multiplier on the C++ test's case counts (default 100: 2M frames)")
    ap.add_argument("--py-examples", type=int, default=3000,
                    help="hypothesis examples per Python property (default 3000)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.cpp_scale < 1 or args.py_examples < 1:
        ap.error("--cpp-scale and --py-examples must be >= 1")
    rows = run_cpp(args.cpp_scale, args.seed) + run_python(args.py_examples, args.seed)
    width = max(len(r.target) for r in rows)
    print(f"{'target':<{width}}  {'cases':>10}  {'crashes/failures':>16}  {'s':>7}")
    for r in rows:
        print(f"{r.target:<{width}}  {r.cases:>10}  {r.failures:>16}  {r.seconds:>7.1f}"
              + (f"  {r.note}" if r.note else ""))
    total = sum(r.cases for r in rows)
    bad = sum(r.failures for r in rows)
    print(f"total: {total} cases, {bad} crashes/failures (seed {args.seed})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

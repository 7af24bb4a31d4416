"""Benchmark: calibration fit error against the noise floor over many emulator plant seeds.

Run: .venv/bin/python -m bench.bench_calibration [--seeds 20] [--first-seed 1000]
      [--parallel 3] [--procedures current-torque,current-force,fsr] [--plan-baseline]
Goal (issue 18): every procedure's held-out MAPE within 1.2x the noise floor on any plant
seed, not only on the seeds the tests use. The noise floor is the plant's true curve scored
on the same held-out readings (as tests/test_calibration_emulator.py measures it): what a
fit that recovered the truth exactly would show. Each seed's recorded readings are fitted
twice, by the current fit model and by the previous one (the same-run baseline), so the
two columns differ only in the model. With --plan-baseline each thumb plant is also
recorded with the previous sweep plan (1 s of settling per level, not 2.5 s), the same-run
baseline for the plan. The default seeds start at 1000; evaluate a change on seeds nobody
used to develop it (--first-seed).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.calibration import (
    ForceSamples,
    TorqueSamples,
    fit_current_force,
    fit_current_torque,
    fit_fsr,
    fsr_conductance,
    mape_pct,
    weights_to_force_n,
)
from glove.calibration_procedure import CalibrationProcedure, Phase
from glove.calibration_results import ForcePoint
from glove.calibration_rig import EMULATOR_CMC_LEVER_M, EmulatorRig
from glove.calibration_steps import unattended_answer
from glove.calibration_sweeps import ROTARY_PLAN, settling_drift_pct
from glove.kinematics import force_ratio
from glove.params import GloveParams, default_params
from glove.serial_device import SerialConfig, SerialDevice

INDEX, CMC = 1, 5
PROCEDURES = ("current-torque", "current-force", "fsr")
GOAL_RATIO = 1.2
# The thumb's sweep before its settling went from 1 s to 2.5 s per level.
PREVIOUS_PLAN = "current-torque, previous plan"
PREVIOUS_ROTARY_PLAN = replace(ROTARY_PLAN, settle_min_s=1.0)


@dataclass(frozen=True)
class Recorded:
    """One procedure's readings on one plant, with that plant's hidden truth."""

    procedure: str
    seed: int
    truth: dict[str, Any]
    points: tuple[dict[str, Any], ...]
    seconds: float


def _advance(proc: CalibrationProcedure) -> Phase:
    while proc.state.phase is not Phase.REVIEW and not proc.state.finished:
        s = proc.state
        proc.advance(unattended_answer(s.expects))
    return proc.state.phase


def _make(procedure: str, dev: SerialDevice) -> CalibrationProcedure:
    rig = EmulatorRig(dev)
    if procedure == "current-torque":
        return CalibrationProcedure.current_torque(dev, rig)
    if procedure == PREVIOUS_PLAN:
        return CalibrationProcedure.current_torque(dev, rig, plan=PREVIOUS_ROTARY_PLAN)
    if procedure == "current-force":
        return CalibrationProcedure.current_force(dev, rig, "index")
    return CalibrationProcedure.fsr(dev, rig, "index")


def record(procedure: str, seed: int, tries: int = 3) -> Recorded:
    """Run one procedure on a fresh emulator plant; retried when the shared machine stalls
    the glove past its watchdog (the procedure then fails, as it should)."""
    t0 = time.perf_counter()
    last = ""
    for _ in range(tries):
        emu = EmulatorProcess(EmulatorConfig(seed=seed, reveal_truth=True))
        emu.start()
        try:
            dev = SerialDevice(SerialConfig(emu.port, kind="emulator", silence_timeout_s=2.0))
            try:
                truth = emu.truth()
                proc = _make(procedure, dev)
                if _advance(proc) is Phase.REVIEW:
                    pts = tuple(dict(vars(q)) for q in proc.points)
                    return Recorded(procedure, seed, truth, pts, time.perf_counter() - t0)
                last = proc.state.message
            finally:
                dev.close()
        finally:
            emu.stop()
    raise RuntimeError(f"{procedure} seed {seed}: no review after {tries} tries: {last}")


# --- fits and floors on recorded readings -------------------------------------------------

def _split(points: Sequence[dict[str, Any]]) -> tuple[list[dict], list[dict]]:
    return ([q for q in points if q["subset"] == "fit"],
            [q for q in points if q["subset"] == "validate"])


def _true_force(truth: dict, axis: int, current_a: np.ndarray) -> np.ndarray:
    k, q = truth["force_per_amp"][axis], truth["force_quadratic_per_a"][axis]
    return k * (current_a + q * current_a * current_a)


def _col(sel: list[dict], key: str) -> np.ndarray:
    return np.array([q[key] for q in sel], dtype=float)


def _holds(sel: list[dict], grouped: bool) -> list[int] | None:
    ids: dict[tuple[float, int], int] = {}
    return [ids.setdefault((q["angle_rad"], q["level"]), len(ids)) for q in sel] if grouped \
        else None


def torque_ratio(rec: Recorded, grouped: bool) -> tuple[float, float]:
    """(fit MAPE, noise-floor MAPE) of the current-torque fit on its held-out readings."""
    fit, val = _split(rec.points)

    def samples(sel: list[dict], hold: list[int] | None = None) -> TorqueSamples:
        return TorqueSamples.of(_col(sel, "current_a"), _col(sel, "angle_rad"),
                                [EMULATOR_CMC_LEVER_M] * len(sel), _col(sel, "load_cell_n"),
                                hold)

    cal = fit_current_torque(samples(fit, _holds(fit, grouped)), samples(val), model="auto")
    cur, ang = _col(val, "current_a"), _col(val, "angle_rad")
    floor = mape_pct(_true_force(rec.truth, CMC, cur)
                     / (rec.truth["cmc_lever_m"] * np.cos(ang)), _col(val, "load_cell_n"))
    return cal.quality.mape_pct, floor


def force_ratio_pct(rec: Recorded, grouped: bool, params: GloveParams
                    ) -> tuple[float, float]:
    """(fit MAPE, noise-floor MAPE) of the index current-force fit."""
    fit, val = _split(rec.points)
    link, lim = params.digit("index"), params.joint_limits

    def samples(sel: list[dict], hold: list[int] | None = None) -> ForceSamples:
        return ForceSamples.of(_col(sel, "current_a"), _col(sel, "position") * 1e3,
                               _col(sel, "angle_rad"), _col(sel, "load_cell_n"), hold)

    cal = fit_current_force(link, lim, samples(fit, _holds(fit, grouped)), samples(val),
                            model="auto")
    scale = force_ratio(link, lim, _col(val, "position") * 1e3) * np.cos(_col(val, "angle_rad"))
    floor = mape_pct(_true_force(rec.truth, INDEX, _col(val, "current_a")) * scale,
                     _col(val, "load_cell_n"))
    return cal.quality.mape_pct, floor


def fsr_ratio_pct(rec: Recorded, params: GloveParams) -> tuple[float, float]:
    """(fit MAPE, noise-floor MAPE) of the index FSR fit (force from the ADC reading)."""
    fit, val = _split(rec.points)
    c = params.sensors
    cal = fit_fsr("index", c, _col(fit, "raw"), weights_to_force_n(_col(fit, "mass_g")),
                  _col(val, "raw"), weights_to_force_n(_col(val, "mass_g")), model="auto")
    a, b = rec.truth["fsr_us_per_n"], rec.truth["fsr_curvature_per_n"]
    g_us = fsr_conductance(_col(val, "raw"), c) * 1e6
    true_f = (np.sqrt(1.0 + 4.0 * b * g_us / a) - 1.0) / (2.0 * b)
    floor = mape_pct(true_f, weights_to_force_n(_col(val, "mass_g")))
    return cal.quality.mape_pct, floor


# --- report --------------------------------------------------------------------------------

def _ratios(recs: list[Recorded], score: Callable[[Recorded], tuple[float, float]]
            ) -> list[tuple[int, float, float]]:
    out = []
    for r in recs:
        mape, floor = score(r)
        out.append((r.seed, mape, floor))
    return out


def _row(name: str, rows: list[tuple[int, float, float]]) -> str:
    ratios = [m / f for _, m, f in rows]
    worst = max(range(len(rows)), key=lambda i: ratios[i])
    seed, m, f = rows[worst]
    ok = sum(r <= GOAL_RATIO for r in ratios)
    return (f"| {name} | {statistics.median(ratios):.3f} | {max(ratios):.3f} "
            f"(seed {seed}: {m:.3f} % / {f:.3f} %) | {ok}/{len(ratios)} |")


def report(recs: dict[str, list[Recorded]], params: GloveParams) -> bool:
    """Print the ratio table; True when every plant meets the goal with the current model."""
    scorers: dict[str, Callable[[Recorded, bool], tuple[float, float]]] = {
        "current-torque": torque_ratio,
        PREVIOUS_PLAN: torque_ratio,
        "current-force": lambda r, g: force_ratio_pct(r, g, params),
        "fsr": lambda r, g: fsr_ratio_pct(r, params),
    }
    print("| procedure, fit model | ratio median | ratio max (worst seed: fit / floor MAPE) "
          f"| plants <= {GOAL_RATIO}x |")
    print("|---|---:|---:|---:|")
    all_ok = True
    for name, rs in recs.items():
        if not rs:
            continue
        score = scorers[name]

        def grouped(r: Recorded, sc: Callable[[Recorded, bool], tuple[float, float]] = score
                    ) -> tuple[float, float]:
            return sc(r, True)

        def ungrouped(r: Recorded, sc: Callable[[Recorded, bool], tuple[float, float]] = score
                      ) -> tuple[float, float]:
            return sc(r, False)

        now = _ratios(rs, grouped)
        if name != PREVIOUS_PLAN:
            all_ok &= all(m / f <= GOAL_RATIO for _, m, f in now)
        print(_row(f"{name}, current model", now))
        if name in ("current-torque", "current-force"):
            print(_row(f"{name}, previous model", _ratios(rs, ungrouped)))
    _settling_table(recs)
    return all_ok


def _settling_table(recs: dict[str, list[Recorded]]) -> None:
    """Whether each sweep read its holds settled (glove.calibration_sweeps), and its cost."""
    print("\n| sweep | load-cell drift over a hold, % (median, range) | procedure s (median) |")
    print("|---|---:|---:|")
    for name, rs in recs.items():
        if not rs or name == "fsr":
            continue
        d = [settling_drift_pct([ForcePoint(**q) for q in r.points]) for r in rs]
        print(f"| {name} | {statistics.median(d):+.2f} ({min(d):+.2f} to {max(d):+.2f}) "
              f"| {statistics.median(r.seconds for r in rs):.0f} |")


def _load(path: Path) -> dict[str, list[Recorded]]:
    raw = json.loads(path.read_text())
    return {k: [Recorded(**r) for r in v] for k, v in raw.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--parallel", type=int, default=3,
                    help="emulators run at once (each runs in real time, mostly waiting)")
    ap.add_argument("--procedures", default=",".join(PROCEDURES))
    ap.add_argument("--plan-baseline", action="store_true",
                    help="also record each thumb plant with the previous sweep plan")
    ap.add_argument("--save", type=Path, help="write the recorded readings here (JSON)")
    ap.add_argument("--load", type=Path, help="fit readings recorded earlier with --save")
    args = ap.parse_args(argv)
    names = [n for n in args.procedures.split(",") if n]
    if unknown := set(names) - set(PROCEDURES):
        ap.error(f"--procedures: unknown {', '.join(sorted(unknown))}")
    t0 = time.perf_counter()
    if args.load:
        recs = _load(args.load)
    else:
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        if args.plan_baseline and "current-torque" in names:
            names.append(PREVIOUS_PLAN)
        jobs = [(n, s) for n in names for s in seeds]
        with ThreadPoolExecutor(args.parallel) as pool:
            done = list(pool.map(lambda j: record(*j), jobs))
        recs = {n: [r for r in done if r.procedure == n] for n in names}
        if args.save:
            args.save.write_text(json.dumps({k: [vars(r) for r in v]
                                             for k, v in recs.items()}))
    n_seeds = {k: len(v) for k, v in recs.items()}
    print(f"plants (emulator seeds) per procedure: {n_seeds}; "
          f"recorded and fitted in {time.perf_counter() - t0:.0f} s")
    ok = report(recs, default_params())
    print(f"goal (every plant <= {GOAL_RATIO}x its noise floor): {'meets' if ok else 'MISSES'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

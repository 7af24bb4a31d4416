"""Serial path benchmark over the emulator: host round-trip latency and the sustained rate.

Measures, on this machine, through the real driver (`SerialDevice`), the real codec and the
firmware core behind a pseudo-terminal:

- link RTT: PING -> PONG (p50, p99);
- telemetry delivery: device timestamp -> decoded on the host (same CLOCK_MONOTONIC);
- step latency: `step(command)` -> the first telemetry reflecting it, in lockstep at each
  telemetry rate (the device applies commands at its 100 Hz tick and reports at its rate);
- sustained rate: lockstep steps per second with no frame lost either way, and open-loop
  command streaming to find where the link starts losing frames.

Ratios are against the paper's 10 Hz exchange measured in the same run. Goal (issue 5): 100 Hz
with host-side p99 under 5 ms. Run: `.venv/bin/python -m bench.bench_serial [--quick]`.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass

from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove import protocol as p
from glove.device import Command, GraspTask, Mode
from glove.serial_device import SerialConfig, SerialDevice

BASELINE_HZ = 10


@dataclass(frozen=True)
class Quantiles:
    p50_ms: float
    p99_ms: float
    max_ms: float

    @staticmethod
    def of(samples_s: list[float]) -> Quantiles:
        xs = sorted(samples_s)
        q = statistics.quantiles(xs, n=100, method="inclusive")
        return Quantiles(q[49] * 1e3, q[98] * 1e3, xs[-1] * 1e3)


@dataclass(frozen=True)
class LockstepResult:
    rate_hz: int
    steps: int
    achieved_hz: float
    step: Quantiles
    delivery: Quantiles
    lost: int


def _device(port: str, rate_hz: int) -> SerialDevice:
    return SerialDevice(SerialConfig(port, telemetry_hz=rate_hz, kind="emulator",
                                     silence_timeout_s=max(0.5, 3.0 / rate_hz)))


def bench_ping(port: str, n: int) -> Quantiles:
    with _device(port, BASELINE_HZ) as dev:
        for _ in range(20):
            dev.ping()
        return Quantiles.of([dev.ping() for _ in range(n)])


def bench_lockstep(port: str, rate_hz: int, seconds: float) -> LockstepResult:
    dev = _device(port, rate_hz)
    try:
        dev.reset(GraspTask("cylinder", "glue_jar"))
        cmd = Command.all(Mode.POSITION, 0.002)
        before = dev.telemetry
        missed0 = dev.frames_missed
        steps, step_s, delivery_s = 0, [], []
        t_start = time.perf_counter()
        while time.perf_counter() - t_start < seconds:
            t0 = time.perf_counter()
            dev.step(cmd)
            step_s.append(time.perf_counter() - t0)
            delivery_s.append(dev.telemetry_rx_time_s - dev.telemetry.time_us / 1e6)
            steps += 1
        elapsed = time.perf_counter() - t_start
        after = dev.telemetry
        device_lost = sum(getattr(after, k) - getattr(before, k) for k in
                          ("drop_crc", "drop_malformed", "drop_oversized", "drop_replayed"))
        host_lost = dev.frames_missed - missed0 + dev.link_stats.dropped()
        dev.stop()
    finally:
        dev.close()
    return LockstepResult(rate_hz, steps, steps / elapsed, Quantiles.of(step_s),
                          Quantiles.of(delivery_s), device_lost + host_lost)


def bench_stream(port: str, rate_hz: int, seconds: float) -> tuple[float, int]:
    """Open-loop commands at rate_hz (telemetry at 100 Hz); returns (achieved Hz, lost)."""
    dev = _device(port, p.SPEC.telemetry_hz_max)
    try:
        dev.reset(GraspTask("cylinder", "glue_jar"))
        msg = p.CommandMsg(mode=(2,) * 6, setpoint=(0.002,) * 5 + (0.1,))
        time.sleep(0.05)
        before = dev.telemetry
        period = 1.0 / rate_hz
        sent = 0
        t_start = time.perf_counter()
        next_t = t_start
        while time.perf_counter() - t_start < seconds:
            dev.send_message(msg)
            sent += 1
            next_t += period
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        elapsed = time.perf_counter() - t_start
        time.sleep(0.1)
        dev.step(Command.all(Mode.POSITION, 0.002))
        after = dev.telemetry
        received = after.rx_frames - before.rx_frames - 1  # minus the closing step
        dropped = sum(getattr(after, k) - getattr(before, k) for k in
                      ("drop_crc", "drop_malformed", "drop_oversized", "drop_replayed"))
        lost = max(0, sent - received) + dropped + dev.frames_missed
        dev.stop()
    finally:
        dev.close()
    return sent / elapsed, lost


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    args = ap.parse_args()
    seconds = 2.0 if args.quick else 6.0
    with EmulatorProcess(EmulatorConfig()) as emu:
        port = emu.port
        ping = bench_ping(port, 300 if args.quick else 2000)
        print(f"link RTT (PING->PONG), n={300 if args.quick else 2000}: p50 {ping.p50_ms:.3f} ms,"
              f" p99 {ping.p99_ms:.3f} ms, max {ping.max_ms:.3f} ms\n")
        rows = [bench_lockstep(port, hz, seconds) for hz in (10, 20, 50, 100)]
        base = rows[0]
        print("lockstep step(command) -> telemetry reflecting it")
        print(f"{'rate Hz':>8} {'steps':>6} {'achieved':>9} {'x 10 Hz':>8} {'step p50':>9} "
              f"{'step p99':>9} {'deliv p50':>10} {'deliv p99':>10} {'lost':>5}")
        for r in rows:
            print(f"{r.rate_hz:>8} {r.steps:>6} {r.achieved_hz:>9.2f} "
                  f"{r.achieved_hz / base.achieved_hz:>8.2f} {r.step.p50_ms:>7.2f}ms "
                  f"{r.step.p99_ms:>7.2f}ms {r.delivery.p50_ms:>8.3f}ms "
                  f"{r.delivery.p99_ms:>8.3f}ms {r.lost:>5}")
        print("\nopen-loop command streaming (device counts every frame)")
        print(f"{'target Hz':>9} {'achieved':>9} {'x 10 Hz':>8} {'lost':>5}")
        best = 0.0
        for hz in (10, 100, 200, 500, 1000):
            got, lost = bench_stream(port, hz, seconds / 2)
            if lost == 0:
                best = max(best, got)
            print(f"{hz:>9} {got:>9.1f} {got / BASELINE_HZ:>8.1f} {lost:>5}")
        r100 = rows[-1]
        ok = r100.lost == 0 and r100.achieved_hz >= 95 and r100.delivery.p99_ms < 5.0
        print(f"\nhighest lossless command rate: {best:.0f} Hz; lockstep 100 Hz: "
              f"{r100.achieved_hz:.1f} Hz, host-side p99 {r100.delivery.p99_ms:.3f} ms "
              f"-> goal {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

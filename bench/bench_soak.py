"""Soak: repeated grasps for minutes, checking that nothing is lost, nothing grows, and the
control loop keeps its deadlines.

    .venv/bin/python -m bench.bench_soak                    # 180 s, two Chromium watchers
    .venv/bin/python -m bench.bench_soak --duration-s 60 --browsers 0

What runs, all in this one process (as in the app, which hosts its runners):

* the control path at 100 Hz: `GraspRunner(period_s=0.01)` driving the emulated firmware
  over its pseudo-terminal with telemetry at 100 Hz (`SerialConfig(telemetry_hz=100)`), the
  scripted controller, every sample into a `Recorder` writing a temporary SQLite file;
* beside it, the app (`ExoGloveApp`) running back-to-back glove trials on its own emulator
  at the paper's 10 Hz, recorded by the app's recorder, watched live by `--browsers` real
  Chromium pages (the app drives gloves at 10 Hz; its 100 Hz path is the runner above).

Checks (exit 1 if any fails): no lost samples (runner samples = recorder written = rows in
the database, nothing dropped, no telemetry frame missed), RSS growth after the warm-up below
--rss-bound-mb, control deadline misses (a period late by more than half) below
--miss-bound-pct of periods. Prints the figures as a table.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from bench.stall_probe import StallProbe
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.device import DeviceError, GraspTask
from glove.params import default_params
from glove.realtime import tune_interpreter_for_latency
from glove.serial_device import SerialConfig, SerialDevice
from policy.runner import GraspRunner, RunnerCfg, RunnerSample, TrialRequest, TrialResult
from policy.safety import SafetyLimits
from sessions import Recorder, SessionStore

CHROMIUM = os.environ.get("EXOGLOVE_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                 "--disable-background-networking", "--disable-quic"]
EMULATOR_ID = "EXOGLOVE-EMU-001"


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


@dataclass
class PathStats:
    trials: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    samples: int = 0
    periods: int = 0
    misses: int = 0
    max_late_ms: float = 0.0


class ControlPath:
    """The 100 Hz runner + recorder + emulator, grasping back to back on its own thread."""

    def __init__(self, work: Path, hz: int, trial_s: float) -> None:
        params = default_params()
        self.emu = EmulatorProcess(EmulatorConfig(telemetry_hz=hz, seed=11))
        self.device = SerialDevice(SerialConfig(self.emu.start(), telemetry_hz=hz,
                                                kind="emulator"))
        from app.devices import scripted_controller

        self.store = SessionStore(work / "soak_100hz.db")
        self.store.create_patient("P-0100", "right")
        self.store.register_glove(self.device.info.identity, self.device.info.firmware_version)
        self.session = self.store.start_session("P-0100", self.device.info.identity,
                                                operator="soak", device_kind="emulator")
        self.recorder = Recorder(self.store)
        self.stats = PathStats()
        self.trial_ids: list[int] = []
        self.link_losses: list[str] = []
        self._trial: int | None = None
        self.runner = GraspRunner(self.device, scripted_controller(params),
                                  SafetyLimits.for_device(params),
                                  RunnerCfg(period_s=1.0 / hz), [self._listen])
        self.trial_s = trial_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="soak-100hz", daemon=True)

    def _listen(self, item: object) -> None:
        if isinstance(item, RunnerSample) and self._trial is not None:
            self.stats.samples += 1
            self.recorder.record(self._trial, item.observation, item.command)
        elif isinstance(item, TrialResult):
            self.stats.statuses[item.status] = self.stats.statuses.get(item.status, 0) + 1

    def _loop(self) -> None:
        k = 0
        while not self._stop.is_set():
            trial = self.recorder.start_trial(self.session.id, "cylinder", "glue_jar",
                                              policy_name="scripted", policy_version="soak")
            self._trial = trial.id
            self.trial_ids.append(trial.id)
            self.runner.request_trial(TrialRequest(GraspTask("cylinder", "glue_jar", seed=k),
                                                   self.trial_s, trial=trial.id))
            time.sleep(0.05)
            self.runner.wait_idle(self.trial_s + 30)
            res = self.runner.last_result
            self.recorder.end_trial(trial.id, status="completed" if res and
                                    res.status == "completed" else "stopped")
            self._trial = None
            self.stats.trials += 1
            k += 1
            loss = self.device.link_loss
            if loss is not None:   # a real fault: counted, then reconnect
                self.link_losses.append(loss.detail)
                while not self._stop.is_set():
                    try:
                        self.device.reconnect()
                        break
                    except DeviceError:
                        time.sleep(0.5)

    def start(self) -> None:
        self._thread.start()

    def finish(self) -> None:
        self._stop.set()
        self._thread.join(self.trial_s + 40)
        c = self.runner.counters
        self.stats.periods, self.stats.misses = c.periods, c.deadline_misses
        self.stats.max_late_ms = c.max_lateness_s * 1e3
        self.recorder.flush()

    def close(self) -> None:
        self.runner.close()
        self.recorder.close()
        self.device.close()
        self.emu.stop()
        self.store.close()


class AppPath:
    """The app on its own emulator at 10 Hz, trials back to back, watched by browsers."""

    def __init__(self, work: Path, port: int, trial_s: float) -> None:
        from app import requests as rq
        from app.config import AppConfig
        from app.wiring import build_app

        self.rq = rq
        self.app = build_app(AppConfig(port=port, db_path=str(work / "soak_app.db"),
                                       export_dir=str(work / "exports"),
                                       policy_path="scripted",
                                       trial_duration_s=trial_s)).start()
        self.samples = 0
        self.stats = PathStats()
        self.trial_ids: list[int] = []
        self.alarms: list[str] = []
        self.refusals: list[str] = []
        self.runners: list[GraspRunner] = []
        self.reconnects = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="soak-app", daemon=True)

    def connect(self) -> None:
        app, rq = self.app, self.rq
        app.submit(rq.CreatePatient(client_id=-1, code="P-0200"))
        app.wait_idle()
        from tests.drill_util import store_nominal_calibration

        store_nominal_calibration(app.store, EMULATOR_ID)
        app.submit(rq.ConnectGlove(client_id=-1, port="emulator"))
        app.wait_idle(30)
        if not app.state.glove.connected or app.glove_runner is None:
            raise RuntimeError(f"app could not connect its glove: {app.state.message}")
        app.glove_runner.add_listener(self._listen)

    def _listen(self, item: object) -> None:
        if self.app.glove_runner is not None and self.app.glove_runner not in self.runners:
            self.runners.append(self.app.glove_runner)
        if isinstance(item, RunnerSample):
            self.samples += 1
        elif isinstance(item, TrialResult):
            self.stats.statuses[item.status] = self.stats.statuses.get(item.status, 0) + 1

    def _loop(self) -> None:
        app, rq = self.app, self.rq
        while not self._stop.is_set():
            if not app.state.glove.connected:      # after a real fault: reconnect, go on
                self.reconnects += 1
                app.submit(rq.ConnectGlove(client_id=-1, port="emulator"))
                app.wait_idle(30)
                if app.glove_runner is not None:
                    app.glove_runner.add_listener(self._listen)
            app.submit(rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar",
                                     confirmed=True))
            app.wait_idle()
            trial_id = app.state.trial.trial_id
            started = app.state.trial.phase != "idle" and trial_id is not None
            if started and trial_id is not None:
                self.trial_ids.append(trial_id)
            else:                                  # refused: noted, retried shortly
                self.refusals.append(app.state.message)
                time.sleep(0.5)
            deadline = time.monotonic() + 60
            while app.state.trial.phase != "idle" and time.monotonic() < deadline:
                time.sleep(0.05)
            self.stats.trials += int(started)
            for alarm in app.state.alarms:   # counted in the outcomes; the soak goes on
                self.alarms.append(alarm.message)
                app.submit(rq.AcknowledgeAlarm(client_id=-1, alarm_id=alarm.id))
            app.wait_idle()

    def start(self) -> None:
        self._thread.start()

    def finish(self) -> None:
        self._stop.set()
        self._thread.join(60)
        self.app.recorder.flush()
        for runner in self.runners:
            c = runner.counters
            self.stats.periods += c.periods
            self.stats.misses += c.deadline_misses
            self.stats.max_late_ms = max(self.stats.max_late_ms, c.max_lateness_s * 1e3)
        self.stats.samples = self.samples

    def close(self) -> None:
        self.app.stop()


def rows_in(store: SessionStore, trial_ids: list[int]) -> int:
    if not trial_ids:
        return 0
    marks = ",".join("?" * len(trial_ids))
    return next(store.db.query(f"SELECT COUNT(*) AS n FROM samples WHERE trial_id IN ({marks})",
                               trial_ids))["n"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=180.0, help="soak length (< 600 s)")
    ap.add_argument("--trial-s", type=float, default=4.0, help="length of one grasp")
    ap.add_argument("--hz", type=int, default=100, help="control and telemetry rate")
    ap.add_argument("--browsers", type=int, default=2, help="Chromium pages watching the app")
    ap.add_argument("--browser-nice", type=int, default=0,
                    help="niceness for every Chromium thread (default 0: the priority a "
                         "browser on the app's machine has; Chromium run as root raises its "
                         "GPU process to -8 by itself, which a clinic user cannot)")
    ap.add_argument("--port", type=int, default=8620)
    ap.add_argument("--rss-bound-mb", type=float, default=64.0)
    ap.add_argument("--miss-bound-pct", type=float, default=1.0)
    args = ap.parse_args(argv)
    if not 10 <= args.duration_s < 600:
        ap.error("--duration-s must be in [10, 600)")
    if not 1 <= args.hz <= 100 or args.browsers < 0 or not 0.5 <= args.trial_s <= 60:
        ap.error("--hz must be 1..100, --browsers >= 0, --trial-s 0.5..60")

    work = Path(tempfile.mkdtemp(prefix="exoglove-soak-"))
    control = ControlPath(work, args.hz, args.trial_s)
    app_path = AppPath(work, args.port, args.trial_s)
    app_path.connect()
    pw = browser = None
    pages = []
    if args.browsers:
        from playwright.sync_api import sync_playwright

        pw = sync_playwright().start()
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        for _ in range(args.browsers):
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.goto(f"http://127.0.0.1:{app_path.app.port}/", wait_until="domcontentloaded")
            page.wait_for_selector("text=Patient", timeout=120_000)
            pages.append(page)
        _renice_children(args.browser_nice)
    tune_interpreter_for_latency()   # as `exoglove serve` does once the app is built
    # Baseline in the same run: how often the machine itself holds off a top-priority sleeper.
    stall_probe = StallProbe(args.duration_s, late_ms=500.0 / args.hz)
    t0 = time.monotonic()
    control.start()
    app_path.start()
    warm_until = t0 + min(30.0, args.duration_s / 4)
    rss_warm = None
    rss_trace = []
    while time.monotonic() - t0 < args.duration_s:
        time.sleep(1.0)
        rss_trace.append(rss_mb())
        if rss_warm is None and time.monotonic() >= warm_until:
            rss_warm = rss_trace[-1]
    rss_end = rss_mb()
    control.finish()
    app_path.finish()
    elapsed = time.monotonic() - t0
    views = len(app_path.app.views)
    machine = stall_probe.result()

    c_rec, a_rec = control.recorder.stats, app_path.app.recorder.stats
    c_rows = rows_in(control.store, control.trial_ids)
    a_rows = rows_in(app_path.app.store, app_path.trial_ids)
    dev_missed = control.device.frames_missed
    dev_drops = control.device.link_stats.dropped()
    fw_overruns = control.device.telemetry.overruns
    growth = rss_end - (rss_warm if rss_warm is not None else rss_trace[0])

    checks = {
        "100 Hz: samples emitted = written = rows, none dropped":
            control.stats.samples == c_rec.written == c_rows and c_rec.dropped == 0
            and c_rec.failed == 0,
        "100 Hz: no telemetry frame missed or dropped": dev_missed == 0 and dev_drops == 0,
        "10 Hz app: samples emitted = rows, none dropped":
            app_path.stats.samples == a_rows and a_rec.dropped == 0 and a_rec.failed == 0,
        f"RSS growth after warm-up < {args.rss_bound_mb:g} MB": growth < args.rss_bound_mb,
        f"100 Hz deadline misses < {args.miss_bound_pct:g} % of periods":
            control.stats.misses < args.miss_bound_pct / 100 * max(1, control.stats.periods),
        f"10 Hz deadline misses < {args.miss_bound_pct:g} % of periods":
            app_path.stats.misses < args.miss_bound_pct / 100 * max(1, app_path.stats.periods),
        f"{args.browsers} browsers watching to the end": views >= args.browsers,
        "no grasp ended in a fault": not app_path.alarms and not control.link_losses and set(
            control.stats.statuses) <= {"completed"} and set(app_path.stats.statuses)
        <= {"completed"},
    }
    print(f"soak: {elapsed:.0f} s, control at {args.hz} Hz, app at 10 Hz with "
          f"{args.browsers} browser(s) at nice {args.browser_nice}; machine load {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} CPUs")
    print(f"{'figure':<34} {'100 Hz path':>14} {'app (10 Hz)':>14}")
    table = [
        ("grasps", control.stats.trials, app_path.stats.trials),
        ("trial outcomes", _fmt(control.stats.statuses), _fmt(app_path.stats.statuses)),
        ("control periods", control.stats.periods, app_path.stats.periods),
        ("samples emitted by the runner", control.stats.samples, app_path.stats.samples),
        ("samples written by the recorder", c_rec.written, a_rec.written),
        ("rows in the database", c_rows, a_rows),
        ("samples dropped / failed", f"{c_rec.dropped} / {c_rec.failed}",
         f"{a_rec.dropped} / {a_rec.failed}"),
        ("recorder commits", c_rec.commits, a_rec.commits),
        ("telemetry frames missed / dropped", f"{dev_missed} / {dev_drops}", "—"),
        ("firmware scheduler overruns", fw_overruns, "—"),
        ("deadline misses (> half a period)", control.stats.misses, app_path.stats.misses),
        ("max lateness, ms", f"{control.stats.max_late_ms:.1f}",
         f"{app_path.stats.max_late_ms:.1f}"),
        ("baseline: machine stalls / max, ms", f"{machine['stalls']} / "
         f"{machine['max_late_ms']:.1f}", "—"),
    ]
    for name, a, b in table:
        print(f"{name:<34} {a!s:>14} {b!s:>14}")
    for message in sorted(set(app_path.alarms)):
        print(f"app alarm ({app_path.alarms.count(message)}x): {message}")
    for reason in sorted(set(control.link_losses)):
        print(f"100 Hz link lost ({control.link_losses.count(reason)}x): {reason}")
    if app_path.reconnects:
        print(f"app glove reconnected {app_path.reconnects}x; refusals: "
              f"{sorted(set(app_path.refusals))}")
    print(f"RSS: {rss_trace[0]:.0f} MB at start, {rss_warm or rss_trace[0]:.0f} MB after "
          f"warm-up, {rss_end:.0f} MB at the end: growth {growth:+.1f} MB "
          f"(max {max(rss_trace):.0f} MB)")
    print(f"baseline: a process at nice {machine['nice']} sleeping 1 ms, {machine['wakeups']} "
          f"times during the soak, woke more than {500.0 / args.hz:g} ms late "
          f"{machine['stalls']} times (max {machine['max_late_ms']:.1f} ms): stalls the "
          "machine imposes on any process, whatever the control code does")
    for name, ok in checks.items():
        print(f"  [{'ok' if ok else 'FAIL'}] {name}")
    for page in pages:
        page.close()
    if browser is not None:
        browser.close()
    if pw is not None:
        pw.stop()
    control.close()
    app_path.close()
    return 0 if all(checks.values()) else 1


def _renice_children(nice: int) -> None:
    """Set the niceness of every thread of every Chromium process this one started."""
    me = os.getpid()
    parents = {me}
    for _ in range(4):   # playwright driver -> chromium -> its zygotes and renderers
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid in parents and int(entry.name) not in parents:
                parents.add(int(entry.name))
    for pid in parents - {me}:
        try:
            if "chrom" not in Path(f"/proc/{pid}/comm").read_text():
                continue
            for task in Path(f"/proc/{pid}/task").iterdir():   # niceness is per thread
                os.setpriority(os.PRIO_PROCESS, int(task.name), nice)
        except OSError:
            pass  # the process ended meanwhile


def _fmt(statuses: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())) or "—"


if __name__ == "__main__":
    sys.exit(main())

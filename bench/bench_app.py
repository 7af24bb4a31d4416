"""Benchmark the operator app in real Chromium: scene update rate reaching the browser during
a grasp, and the time from a Stop click to the actuators commanded to release.

Run: .venv/bin/python -m bench.bench_app [--trials 5] [--glove]
The baseline in the same run is the control period (100 ms): the issue's goals are a scene
at 30 Hz or more and a Stop that reaches the runner within one control period.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
from playwright.sync_api import sync_playwright

from app.config import AppConfig
from app.requests import CreatePatient
from app.wiring import build_app
from policy.runner import RunnerEvent
from tests.browser_util import wait_until
from tests.conftest import CHROMIUM, CHROMIUM_ARGS

_COUNT_WORKER_MESSAGES = """
window.__viserMsgs = [];
const _Worker = window.Worker;
window.Worker = function (...args) {
  const w = new _Worker(...args);
  w.addEventListener("message", () => window.__viserMsgs.push(performance.now()));
  return w;
};
window.Worker.prototype = _Worker.prototype;
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--policy", default=None, help="checkpoint, or 'scripted'")
    ap.add_argument("--glove", action="store_true",
                    help="also stop grasps on the emulated glove: click to release and to the "
                         "glove measured opening")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp()
    app = build_app(AppConfig(port=8290, db_path=f"{tmp}/s.db", policy_path=args.policy,
                              trial_duration_s=8.0)
                    ).start()
    stop_at: list[float] = []
    runner = app.sim_runner
    assert runner is not None, "the app starts its simulation runner"
    runner.add_listener(
        lambda i: stop_at.append(time.monotonic())
        if isinstance(i, RunnerEvent) and i.kind == "operator_stop" else None)
    rates, scene_rates, latencies, server_lat, roundtrips = [], [], [], [], []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            # viser's websocket lives in a Web Worker; count the batches the worker hands to
            # the page, i.e. the updates that reached the browser's main thread.
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.add_init_script(_COUNT_WORKER_MESSAGES)
            page.goto(f"http://127.0.0.1:{app.port}/")
            page.wait_for_selector("text=Patient", timeout=30_000)
            wait_until(lambda: len(app.views) == 1, what="view")
            cid = next(iter(app.views))
            app.submit(CreatePatient(cid, code="P-0900", hand_side="right"))
            app.wait_idle()
            page.get_by_role("tab", name="Grasp").click()
            for k in range(args.trials):
                sent0 = app.animator.frames_sent
                page.get_by_role("button", name="Preview in simulation").click()
                t_start = time.monotonic()
                wait_until(lambda: app.state.trial.phase == "running", what="running")
                def under_way(periods: int = 10 * (k + 1)) -> bool:
                    return runner.counters.periods >= periods

                wait_until(under_way, timeout_s=30, what="grasp under way")
                time.sleep(1.5)                      # mid-grasp
                # Resolve the button first: a role query walks the whole accessibility tree.
                stop_btn = page.get_by_role("button", name="Stop").element_handle()
                rates.append(page.evaluate(
                    "() => { const t = performance.now(); "
                    "return window.__viserMsgs.filter(x => x > t - 1500).length / 1.5; }"))
                t_rt = time.monotonic()
                page.evaluate("() => 0")
                roundtrips.append(time.monotonic() - t_rt)
                t0 = time.monotonic()
                scene_rates.append((app.animator.frames_sent - sent0) / (t0 - t_start))
                n = len(stop_at)
                # The click is dispatched in the page: Playwright's own click first waits for
                # the button to be stable over two animation frames, which under software
                # WebGL measures the renderer, not the app.
                stop_btn.evaluate("b => b.click()")
                def stopped(n: int = n) -> bool:
                    return len(stop_at) > n

                wait_until(stopped, what="stop reached the runner")
                latencies.append(stop_at[-1] - t0)
                clicked = app.stop_clicked_at
                assert clicked is not None, "the app records when Stop was clicked"
                server_lat.append(stop_at[-1] - clicked)
                wait_until(lambda: app.state.trial.phase == "idle", timeout_s=20, what="idle")
            glove = _glove_stops(page, app, args.trials) if args.glove else None
            browser.close()
    finally:
        app.stop()
    lat = np.array(latencies) * 1e3
    srv = np.array(server_lat) * 1e3
    print("| measure | value | goal | baseline (control period) |")
    print("|---|---:|---|---:|")
    print(f"| websocket frames reaching the browser during a grasp | "
          f"{np.median(rates):.1f} /s (median of {len(rates)}) | >= 30 /s | 10 /s |")
    print(f"| scene poses sent by the animator | {np.median(scene_rates):.1f} /s | >= 30 /s | "
          f"10 /s |")
    print(f"| Stop click -> release commanded, p50 | {np.percentile(lat, 50):.1f} ms | "
          f"<= 100 ms | 100 ms |")
    print(f"| Stop click -> release commanded, max | {lat.max():.1f} ms | <= 100 ms | 100 ms |")
    print(f"| page main-thread round trip (empty evaluate), median | "
          f"{np.median(roundtrips) * 1e3:.1f} ms | - | - |")
    print(f"| Stop received by server -> release commanded, p50 | "
          f"{np.percentile(srv, 50):.1f} ms | <= 100 ms | 100 ms |")
    print(f"| Stop received by server -> release commanded, max | {srv.max():.1f} ms | "
          f"<= 100 ms | 100 ms |")
    if glove is not None:
        released, opening = (np.array(x) * 1e3 for x in glove)
        print(f"| emulated glove: Stop click -> release commanded, p50 / max | "
              f"{np.percentile(released, 50):.1f} / {released.max():.1f} ms | <= 100 ms | "
              "100 ms |")
        print(f"| emulated glove: Stop click -> glove measured opening, p50 / max | "
              f"{np.percentile(opening, 50):.1f} / {opening.max():.1f} ms | - | 100 ms "
              "(+ the 10 Hz telemetry's own period) |")


def _glove_stops(page, app, trials: int) -> tuple[list[float], list[float]]:
    """Grasps on the emulated glove stopped mid-closing by a click on Stop: the time to the
    release being commanded and to the glove's index measured opening (its telemetry 0.2 mm
    back from where it was at the click, polled every 5 ms)."""
    from tests.browser_util import choose
    from tests.drill_util import store_nominal_calibration

    store_nominal_calibration(app.store)
    page.get_by_role("tab", name="Glove").click()
    choose(page, "Glove port", "emulator")
    page.get_by_role("button", name="Connect glove", exact=True).click()
    wait_until(lambda: app.state.glove.connected and app.glove_runner is not None
               and app.state.calibration.valid, timeout_s=60, what="emulated glove connected")
    stops: list[float] = []
    app.glove_runner.add_listener(
        lambda i: stops.append(time.monotonic())
        if isinstance(i, RunnerEvent) and i.kind == "operator_stop" else None)
    page.get_by_role("tab", name="Grasp").click()
    released, opening = [], []
    for _ in range(trials):
        r, o = _one_glove_stop(page, app, stops)
        released.append(r)
        opening.append(o)
    return released, opening


def _one_glove_stop(page, app, stops: list[float]) -> tuple[float, float]:
    runner, glove = app.glove_runner, app.hub.glove
    page.get_by_role("button", name="Run on glove").click()
    page.get_by_role("button", name="Yes, start the glove").click()
    wait_until(lambda: app.state.trial.phase == "running", timeout_s=20, what="glove run")
    start = runner.counters.periods
    wait_until(lambda: runner.counters.periods >= start + 12, timeout_s=20,
               what="the glove closing")
    stop_btn = page.get_by_role("button", name="Stop").element_handle()
    n, at_click = len(stops), glove.observation().position[1]
    t0 = time.monotonic()
    stop_btn.evaluate("b => b.click()")
    while glove.observation().position[1] >= at_click - 0.0002:
        if time.monotonic() - t0 > 10:
            raise RuntimeError("the glove did not open within 10 s of Stop")
        time.sleep(0.005)
    opened = time.monotonic() - t0
    wait_until(lambda: len(stops) > n, what="stop reached the glove's runner")
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=20, what="idle")
    return stops[-1] - t0, opened


if __name__ == "__main__":
    main()

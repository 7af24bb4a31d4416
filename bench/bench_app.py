"""Benchmark the operator app in real Chromium: scene update rate reaching the browser during
a grasp, and the time from a Stop click to the actuators commanded to release.

Run: .venv/bin/python -m bench.bench_app [--trials 5]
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


if __name__ == "__main__":
    main()

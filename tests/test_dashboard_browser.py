"""The dashboard in a real browser: ``rtctl serve --http`` on the simulated rig, the page in headless
Chromium (Debian's chromium and chromium-driver, driven by selenium), engage clicked, ENGAGED seen,
the pose numbers and the plots seen to change, a screenshot saved.

Skipped, saying why, without chromium, chromium-driver or selenium (``make test`` installs them
where it may). ``RTCTL_DASHBOARD_SCREENSHOT=FILE`` saves the screenshot there too (docs/figures).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from rtctl.service.web import read_token

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
try:
    import selenium  # noqa: F401
except ImportError:
    selenium = None

pytestmark = pytest.mark.skipif(
    CHROMIUM is None or CHROMEDRIVER is None or selenium is None,
    reason="the browser test needs chromium and chromium-driver (Debian packages; make test installs them as root) "
           "and selenium (pip install -e '.[test]'); missing: "
           + ", ".join(n for n, ok in (("chromium", CHROMIUM), ("chromedriver", CHROMEDRIVER), ("selenium", selenium))
                       if not ok))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


class Daemon:
    def __init__(self, tmp_path: Path) -> None:
        self.port = _free_port()
        self.token_file = tmp_path / "http-token"
        cfg = tmp_path / "rig.yaml"
        cfg.write_text(f"service:\n  socket_path: {tmp_path / 'ctl.sock'}\n  http:\n    token_file: {self.token_file}\n")
        self.base = f"http://127.0.0.1:{self.port}"
        self.p = subprocess.Popen([sys.executable, "-m", "rtctl.cli", "serve", "--config", str(cfg),
                                   "--http", str(self.port)], cwd=tmp_path, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)

    def wait_idle(self, timeout_s: float = 180.0) -> dict:
        end = time.monotonic() + timeout_s
        last: dict = {}
        while time.monotonic() < end:
            assert self.p.poll() is None, self.p.stderr.read() if self.p.stderr else ""
            try:
                last = _get(self.base + "/api/status")
                if last.get("ok") and last["status"]["state"] == "IDLE" and last["status"]["settled"]:
                    return last
            except OSError:
                pass
            time.sleep(0.2)
        raise AssertionError(f"the daemon did not reach IDLE within {timeout_s:g} s: {last}")

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()


def _browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1500,1120", "--hide-scrollbars", "--no-first-run", "--disable-extensions",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)


def _wait(driver, what: str, cond, timeout_s: float):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(0.05)
    stats = driver.execute_script("return window.rtctl")
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}; page stats {stats}; state "
                         f"{driver.find_element('id', 'state').text!r}; message "
                         f"{driver.find_element('id', 'message').text!r}")


_PIXELS = "return document.getElementById(arguments[0]).toDataURL()"
_COUNT = "return [window.rtctl.frames, performance.now()]"


class StallProbe:
    """A thread that sleeps 1 ms at a time and records how late it wakes: how long this machine kept
    a runnable process of the test's own priority (as the browser's) off the CPU."""

    def __init__(self) -> None:
        import threading

        self.worst_s = 0.0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            t = time.monotonic()
            time.sleep(0.001)
            self.worst_s = max(self.worst_s, time.monotonic() - t - 0.001)

    def take(self) -> float:
        worst, self.worst_s = self.worst_s, 0.0
        return worst

    def stop(self) -> None:
        self._stop.set()
        self._t.join()


def _page_rate(driver, probe: StallProbe, base: str, window_s: float = 3.0) -> tuple[float, list[str]]:
    """Frames per second the page took in over ``window_s``. Measured again (at most twice more) only
    when it is below 20/s and the probe saw this process kept off the CPU for more than 50 ms
    meanwhile (the shared machine starved the browser); the attempts are returned for the report."""
    attempts: list[str] = []
    for _ in range(3):
        probe.take()
        sent0, t0 = _get(base + "/api/status")["service"]["http"]["frames"], time.monotonic()
        f0, ms0 = driver.execute_script(_COUNT)
        time.sleep(window_s)
        f1, ms1 = driver.execute_script(_COUNT)
        sent1, t1 = _get(base + "/api/status")["service"]["http"]["frames"], time.monotonic()
        rate = (f1 - f0) / ((ms1 - ms0) / 1000)
        stall = probe.take()  # the daemon's own rate tells whether it or the browser fell short
        attempts.append(f"{rate:.1f}/s (daemon sent {(sent1 - sent0) / (t1 - t0):.1f}/s; worst stall "
                        f"{stall * 1e3:.0f} ms)")
        if rate >= 20.0 or stall <= 0.050:
            break
    return rate, attempts


def _digest(driver, canvas: str) -> str:
    return hashlib.sha256(driver.execute_script(_PIXELS, canvas).encode()).hexdigest()


def test_dashboard_in_chromium_engage_live_pose_and_plots(tmp_path) -> None:
    d = Daemon(tmp_path)
    driver = None
    probe = StallProbe()
    try:
        d.wait_idle()
        token = read_token(str(d.token_file))
        driver = _browser()
        driver.get(f"{d.base}/#token={token}")
        frames = lambda: driver.execute_script("return window.rtctl.frames")  # noqa: E731
        state = lambda: driver.find_element("id", "state").get_attribute("data-state")  # noqa: E731
        _wait(driver, "frames on the stream", lambda: frames() > 10, 30.0)
        _wait(driver, "IDLE on the page", lambda: state() == "IDLE", 10.0)
        # the page came from the daemon alone: every resource it loaded has the daemon's origin
        resources = driver.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
        assert resources and all(u.startswith(d.base + "/") for u in resources), resources
        nav = driver.execute_script("const n = performance.getEntriesByType('navigation')[0];"
                                    "return [n.domContentLoadedEventEnd, n.loadEventEnd]")
        assert "#token" not in driver.current_url  # the page took the token out of the address
        z_before = driver.find_element("id", "pose-2").text
        plots = ("plot-trans", "plot-len", "plot-prs", "plot-cur", "rig")
        before = {c: _digest(driver, c) for c in plots}
        f0, _ = driver.execute_script(_COUNT)
        driver.find_element("id", "btn-engage").click()
        _wait(driver, "the engage answer", lambda: "engage: accepted" in driver.find_element("id", "message").text, 10)
        _wait(driver, "ENGAGED on the page", lambda: state() == "ENGAGED", 60.0)
        shot = tmp_path / "dashboard.png"  # at once: the rise to neutral is still on the plots
        driver.save_screenshot(str(shot))
        if os.environ.get("RTCTL_DASHBOARD_SCREENSHOT"):
            shutil.copy(shot, os.environ["RTCTL_DASHBOARD_SCREENSHOT"])
        t_engaged = time.monotonic()
        _wait(driver, "1 s more of frames", lambda: time.monotonic() - t_engaged > 1.0, 5.0)
        f1, _ = driver.execute_script(_COUNT)
        z_after = driver.find_element("id", "pose-2").text
        after = {c: _digest(driver, c) for c in plots}
        rate_hz, attempts = _page_rate(driver, probe, d.base)
        print(f"dashboard: page DOMContentLoaded {nav[0]:.0f} ms, load {nav[1]:.0f} ms; frames {f0} -> {f1} "
              f"over the engage; stream rate seen by the page: {', '.join(attempts)}; drawn "
              f"{driver.execute_script('return window.rtctl.drawn')}; z {z_before} -> {z_after} mm")
        # the platform rose from park to neutral: the z the page shows moved by at least 100 mm
        assert abs(float(z_after) - float(z_before)) > 100.0, (z_before, z_after)
        changed = [c for c in plots if after[c] != before[c]]
        assert changed == list(plots), f"not redrawn: {set(plots) - set(changed)}"
        assert f1 > f0
        assert rate_hz >= 20.0, f"the page saw {', '.join(attempts)} updates"
        assert shot.stat().st_size > 20_000
        # and the daemon agrees with the page
        assert _get(d.base + "/api/status")["status"]["state"] == "ENGAGED"
    finally:
        probe.stop()
        if driver is not None:
            driver.quit()
        d.stop()

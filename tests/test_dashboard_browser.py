"""The dashboard in a real browser: ``rtctl serve --http`` on the simulated rig and over the emulated
CAN bridge (``rtctl bridge-sim``, a process of its own), the page in headless Chromium (Debian's
chromium and chromium-driver, driven by selenium), engage clicked, ENGAGED seen, the pose numbers and
the plots seen to change, park clicked, a screenshot saved; a command without the token refused.

Skipped, saying why, without chromium, chromium-driver or selenium (``make test`` installs them
where it may). ``RTCTL_DASHBOARD_SCREENSHOT=FILE`` saves the screenshot there too (docs/figures).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from rtctl.service.web import read_token
from sim_backend.stall_watch import StallWatch
from test_bridge_e2e import ROOT, RTCTL, _wait_line, explaining_stall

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
    """``rtctl serve --http`` on the simulated rig (``backend="sim"``) or over the emulated CAN bridge
    (``"can"``: ``rtctl bridge-sim`` first, the daemon with the example HIL config on a bus of its
    own and a calibration of the emulated rig's true valve nulls, as `rtctl calibrate` would find)."""

    def __init__(self, tmp_path: Path, backend: str = "sim") -> None:
        import yaml

        self.port = _free_port()
        self.token_file = tmp_path / "http-token"
        self.bridge: subprocess.Popen | None = None
        cfg_doc: dict = {"service": {"socket_path": str(tmp_path / "ctl.sock"),
                                     "http": {"token_file": str(self.token_file)}}}
        extra: list[str] = []
        if backend == "can":
            from bridge_rig import need_multicast

            need_multicast()
            hil = yaml.safe_load((ROOT / "deploy" / "examples" / "hil-can.yaml").read_text())
            hil["driver"]["can"]["udp_port"] = 20000 + (os.getpid() + 11) % 40000   # a bus of its own
            cfg_doc = {**hil, **cfg_doc}
        cfg = tmp_path / "rig.yaml"
        cfg.write_text(yaml.safe_dump(cfg_doc))
        if backend == "can":
            from bridge_rig import true_null_calibration

            extra = ["--calibration", str(true_null_calibration(cfg, tmp_path / "cal.yaml", "can"))]
            self.bridge = subprocess.Popen([*RTCTL, "bridge-sim", "--transport", "can", "--config", str(cfg),
                                            "--duration", "600"], cwd=ROOT, stdout=subprocess.PIPE,
                                           stderr=subprocess.PIPE, text=True)
            _wait_line(self.bridge, '"ready"', 180.0)
        self.base = f"http://127.0.0.1:{self.port}"
        self.p = subprocess.Popen([*RTCTL, "serve", "--config", str(cfg), "--http", str(self.port), *extra],
                                  cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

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
        for proc in (self.p, self.bridge):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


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


def _page_rate(driver, base: str, window_s: float = 3.0) -> tuple[float, list[str]]:
    """Frames per second the page took in over ``window_s``. Measured again (at most twice more) only
    when it is below 20/s and a stall watcher (a process of its own, at the browser's priority, not
    pinned) was kept off the CPU for more than 50 ms in the window: the shared machine starved
    every ordinary process, the browser among them; the attempts are returned for the report."""
    attempts: list[str] = []
    for _ in range(3):
        with StallWatch(priority=0, threshold_ms=10.0) as watch:
            sent0, t0 = _get(base + "/api/status")["service"]["http"]["frames"], time.monotonic()
            f0, ms0 = driver.execute_script(_COUNT)
            time.sleep(window_s)
            f1, ms1 = driver.execute_script(_COUNT)
            sent1, t1 = _get(base + "/api/status")["service"]["http"]["frames"], time.monotonic()
        rate = (f1 - f0) / ((ms1 - ms0) / 1000)
        stall = max((d for _, d in watch.overlapping(t0, t1)), default=0.0)
        attempts.append(f"{rate:.1f}/s (daemon sent {(sent1 - sent0) / (t1 - t0):.1f}/s; worst stall of an "
                        f"ordinary process {stall * 1e3:.0f} ms)")
        if rate >= 20.0 or stall <= 0.050:
            break
    return rate, attempts


def _digest(driver, canvas: str) -> str:
    return hashlib.sha256(driver.execute_script(_PIXELS, canvas).encode()).hexdigest()


#: deploy/examples/hil-can.yaml pins the daemon's loop here; a stall watcher above it measures freezes
LOOP_CPU = 0


def _bridge_trip_explained(d: "Daemon", watch: StallWatch) -> str | None:
    """Why a failed session over the emulated CAN bridge may run again, or None: the daemon's own
    first fault event judged by the HIL runs' one rule (test_bridge_e2e.explaining_stall), with the
    stalls of the loop's CPU that the watcher pinned there above the loop measured; over this bridge
    no emulator stall log is kept, so only a BRIDGE trip (the bridge's watchdog) can be explained."""
    import yaml

    err = d.p.stderr.read() if d.p.stderr and d.p.poll() is not None else ""
    fault = next((json.loads(x) for x in err.splitlines() if x.startswith("{") and '"event": "fault"' in x), None)
    if fault is None or fault.get("t_monotonic_s") is None:
        return None
    hil = yaml.safe_load((ROOT / "deploy" / "examples" / "hil-can.yaml").read_text())
    return explaining_stall(fault, hil, [], watch.stalls)


@pytest.mark.parametrize("backend", ["sim", "can"])
def test_dashboard_in_chromium_engage_live_pose_and_plots(tmp_path, backend: str) -> None:
    """Over the emulated CAN bridge (the rig's 50 ms bridge watchdog) a session runs again, at most
    twice more, only when a BRIDGE trip is explained by a measured stall of the loop's CPU."""
    if backend == "sim":
        _dashboard_session(tmp_path, backend)
        return
    from bridge_rig import retry_explained

    def attempt(k: int):
        out = tmp_path / f"attempt-{k}"
        out.mkdir()
        holder: dict = {}
        with StallWatch(cpu=LOOP_CPU) as watch:
            try:
                _dashboard_session(out, backend, holder)
                return True, None
            except AssertionError as exc:
                d = holder.get("daemon")   # None: the daemon never started; nothing explains that
                return None, (str(exc)[:600], _bridge_trip_explained(d, watch) if d is not None else None)

    retry_explained(attempt)


def _dashboard_session(tmp_path: Path, backend: str, holder: dict | None = None) -> None:
    d = Daemon(tmp_path, backend)
    if holder is not None:
        holder["daemon"] = d
    driver = None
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
        if os.environ.get("RTCTL_DASHBOARD_SCREENSHOT") and backend == "sim":
            shutil.copy(shot, os.environ["RTCTL_DASHBOARD_SCREENSHOT"])
        t_engaged = time.monotonic()
        _wait(driver, "1 s more of frames", lambda: time.monotonic() - t_engaged > 1.0, 5.0)
        f1, _ = driver.execute_script(_COUNT)
        z_after = driver.find_element("id", "pose-2").text
        after = {c: _digest(driver, c) for c in plots}
        rate_hz, attempts = _page_rate(driver, d.base)
        print(f"dashboard ({backend}): page DOMContentLoaded {nav[0]:.0f} ms, load {nav[1]:.0f} ms; frames {f0} -> {f1} "
              f"over the engage; stream rate seen by the page: {', '.join(attempts)}; drawn "
              f"{driver.execute_script('return window.rtctl.drawn')}; z {z_before} -> {z_after} mm")
        # the platform rose from park to neutral: the z the page shows moved by at least 100 mm
        assert abs(float(z_after) - float(z_before)) > 100.0, (z_before, z_after)
        changed = [c for c in plots if after[c] != before[c]]
        assert changed == list(plots), f"not redrawn: {set(plots) - set(changed)}"
        assert f1 > f0
        assert rate_hz >= 20.0, f"the page saw {', '.join(attempts)} updates"
        assert shot.stat().st_size > 20_000
        # and the daemon agrees with the page; the page says which rig it drives
        st = _get(d.base + "/api/status")["status"]
        assert st["state"] == "ENGAGED" and st["backend"] == backend, (st["state"], st["faults"], st["fault_cause"])
        assert driver.find_element("id", "backend").text == backend
        if backend == "can":   # the link probe's round trip, shown beside the read budget it was checked against
            assert 0 < st["link"]["rtt_p99_us"] and st["link"]["read_budget_ms"] > 0, st["link"]
            assert "rtt p99 us" in driver.find_element("id", "link").text
        # the power unit: the same view over the bridge (protocol v2) as on the simulated rig
        pu = st["power_unit"]
        assert pu["io"] and pu["pump_run"] and pu["dump_closed"] and all(pu["inputs"].values()), pu
        assert pu["supply_pa"] >= 180e5, pu
        power = driver.find_element("id", "power").text
        assert "dump valve closed (energised)" in power and "pump run" in power and "OPEN" not in power, power
        shown = re.search(r"supply ([0-9.]+)", power)   # bar, from a status read a moment apart
        assert shown and abs(float(shown.group(1)) - pu["supply_pa"] / 1e5) < 10.0, power
        # a command without the token is refused and changes nothing
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(urllib.request.Request(d.base + "/api/command/park", method="POST"), timeout=5)
        assert refused.value.code == 403
        time.sleep(0.5)
        st = _get(d.base + "/api/status")["status"]
        assert state() == "ENGAGED" and st["state"] == "ENGAGED", (st["state"], st["faults"], st["fault_cause"])
        # park from the page: the platform settles and the page shows it
        driver.find_element("id", "btn-park").click()
        _wait(driver, "IDLE after the park", lambda: state() == "IDLE", 60.0)
        assert _get(d.base + "/api/status")["status"]["settled"]
    finally:
        if driver is not None:
            driver.quit()
        d.stop()

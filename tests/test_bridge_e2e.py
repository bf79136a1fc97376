"""End to end: `rtctl bridge-sim` (the simulated plant behind the emulated bridge, a separate
process) and `rtctl run` (the executive through the real python-can / pyserial stacks) for the
10 s paper-like step sequence, over emulated CAN and over emulated serial."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from bridge_rig import need_multicast, need_pty

ROOT = Path(__file__).resolve().parents[1]
# steady-state bounds: the paper's PDGC results (0.41 mm, 0.04°) with slack for the transport
LINEAR_BOUND_M = 1.0e-3
ANGULAR_BOUND_RAD = np.radians(0.1)
#: A process frozen longer than this (ms) by the machine: the run may be repeated (see the test).
_FREEZE_MS = 50.0


# not `python -m rtctl.cli`: run as __main__, the module's UsageError would be a second class
RTCTL = [sys.executable, "-c", "import sys; from rtctl.cli import main; sys.exit(main(sys.argv[1:]))"]


def _rtctl(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([*RTCTL, *args], cwd=ROOT, text=True, **kw)


def _wait_line(proc: subprocess.Popen, word: str, timeout_s: float) -> str:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            line = proc.stdout.readline()
            if word in line:
                return line
            if not line and proc.poll() is not None:
                break
    raise AssertionError(f"bridge-sim did not print {word!r} within {timeout_s} s (exit {proc.poll()})")


def run_against_bridge(cfg: Path, transport: str, duration_s: float, out_dir: Path, *bridge_args: str):
    """`rtctl bridge-sim` in the background, `rtctl run --duration` against it; returns (summary,
    run's returncode, stdout, stderr, bridge's stdout, bridge's stderr)."""
    bridge = _rtctl("bridge-sim", "--transport", transport, "--config", str(cfg), "--duration", "150", *bridge_args,
                    stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_line(bridge, '"ready"', 60.0)
        run = _rtctl("run", "--config", str(cfg), "--allow-uncalibrated", "--duration", str(duration_s), "--out",
                     str(out_dir), "--no-plots", "--json", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = run.communicate(timeout=150)
    finally:
        bridge.terminate()
        b_out, b_err = bridge.communicate(timeout=10)
    summary = json.loads((out_dir / "summary.json").read_text())
    return summary, run.returncode, out, err, b_out, b_err


def _steady_state_errors(recording: str) -> np.ndarray:
    """Max |reference − FK pose| per axis over the ENGAGED cycles where the reference has stood still
    for at least 0.3 s (the ends of the step holds)."""
    from rtctl.executive.states import State
    from rtctl.executive.telemetry import load_recording

    d = load_recording(Path(recording))
    t, ref, pose = d["t_s"], d["ref_pose"], d["pose"]
    engaged = d["state"] == State.ENGAGED
    still = np.zeros(len(t), dtype=bool)
    since = None
    for i in range(1, len(t)):
        if engaged[i] and np.all(np.abs(ref[i] - ref[i - 1]) < 1e-9):
            since = t[i] if since is None else since
            still[i] = t[i] - since >= 0.3
        else:
            since = None
    assert still.sum() > 500, "the sequence has no steady holds to measure"
    return np.max(np.abs(ref[still] - pose[still]), axis=0)


@pytest.mark.parametrize("transport", ["can", "serial"])
def test_ten_second_step_sequence_over_the_emulated_bridge(transport: str, tmp_path: Path) -> None:
    need_multicast() if transport == "can" else need_pty()
    hil = yaml.safe_load((ROOT / "deploy" / "examples" / f"hil-{transport}.yaml").read_text())
    if transport == "can":
        hil["driver"]["can"]["udp_port"] = 20000 + os.getpid() % 40000      # a bus of its own
    else:
        hil["driver"]["serial"]["port"] = str(tmp_path / "bridge.pty")
    cfg = tmp_path / f"hil-{transport}.yaml"
    cfg.write_text(yaml.safe_dump(hil))
    # The VM's host freezes a process for up to ~130 ms now and then (README, Timing); over the
    # emulated bridge the rig runs on meanwhile, so a long freeze of the daemon is a following error
    # or the bridge's watchdog, as it would be on a real rig. Such a run says nothing about the
    # software: it is run again (at most twice more), and only then; any other fault fails at once.
    attempts = []
    for attempt in range(3):
        summary, code, out, err, b_out, b_err = run_against_bridge(cfg, transport, 10.0, tmp_path / f"run{attempt}")
        stopped = [json.loads(line) for line in b_out.splitlines() if '"stopped"' in line]
        assert stopped, f"bridge-sim did not stop cleanly: {b_err[-2000:]}"
        faults = summary["faults"]
        # how much this (virtual) machine froze the two processes: the emulator does not count its
        # own stalls as rig time, and deploy/examples/hil-*.yaml tolerate shorter freezes
        timing = summary["timing"]
        freeze_ms = max(timing["lateness_us"]["max"] / 1e3, timing["compute_us"]["max"] / 1e3,
                        float(stopped[0]["max_stall_ms"]))
        machine = (f"emulator stalled {stopped[0]['stalls']} times, {stopped[0]['stalled_ms']} ms in all, longest "
                   f"{stopped[0]['max_stall_ms']} ms; loop woke up to {timing['lateness_us']['max'] / 1e3:.1f} ms "
                   f"late, its longest cycle took {timing['compute_us']['max'] / 1e3:.1f} ms, "
                   f"{timing['overruns']} overruns")
        attempts.append((faults, machine))
        if not faults or freeze_ms <= _FREEZE_MS:
            break
    machine = f"{machine} (attempts: {attempts})" if len(attempts) > 1 else machine
    assert not faults, (faults, machine, err[-2000:])
    assert code == 0 and summary["outcome"] == "parked" and summary["final_state"] == "IDLE", (summary["outcome"], machine)
    assert summary["duration_s"] >= 10.0
    health = summary["driver_health"]
    assert not health["faulted"] and health["good_frames"] > 9000, (health, machine)
    ss = _steady_state_errors(summary["recording"])
    print(f"\ne2e over {transport}: steady-state max |ref - FK| {np.round(ss[:3] * 1e3, 3)} mm, "
          f"{np.round(np.degrees(ss[3:]), 4)} deg; {health['good_frames']} good frames, "
          f"{health['late_frames']} late; {machine}")
    assert np.all(ss[:3] <= LINEAR_BOUND_M), f"steady-state error {ss[:3] * 1e3} mm"
    assert np.all(ss[3:] <= ANGULAR_BOUND_RAD), f"steady-state error {np.degrees(ss[3:])}°"
    assert stopped[0]["commands"] > 9000 and stopped[0]["watchdog_trips"] == 0

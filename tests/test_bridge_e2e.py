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

from bridge_rig import firmware_build, need_multicast, need_pty, retry_explained
from sim_backend.stall_watch import StallWatch, overlapping

ROOT = Path(__file__).resolve().parents[1]
# steady-state bounds on the emulated rig's true pose: measured over the emulated CAN and serial
# bridges (deploy/examples/hil-*.yaml, seeded valve null biases, no calibration: the uncorrected
# null bias is most of it) 0.742-0.745 mm and 0.053° with the paper's PDGC (the default), 0.70 mm
# with the feed-forwards (docs/tracking.md); the bounds are about 2x that
LINEAR_BOUND_M = 1.5e-3
ANGULAR_BOUND_RAD = np.radians(0.1)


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


def _still(t: np.ndarray, ref: np.ndarray, engaged: np.ndarray) -> np.ndarray:
    """The ENGAGED cycles where the reference has stood still for at least 0.3 s (the step holds)."""
    still = np.zeros(len(t), dtype=bool)
    since = None
    for i in range(1, len(t)):
        if engaged[i] and np.all(np.abs(ref[i] - ref[i - 1]) < 1e-9):
            since = t[i] if since is None else since
            still[i] = t[i] - since >= 0.3
        else:
            since = None
    return still


def steady_state_errors(summary: dict, truth_file: Path) -> np.ndarray:
    """Max |reference − the emulated rig's true pose| per axis over the step holds. The truth is
    the emulator's plant state every 1 ms on CLOCK_MONOTONIC, lined up with the daemon's loop time
    by the summary's ``t0_monotonic_s`` (a hold stands still: a few ms of offset do not matter)."""
    from rtctl.executive.states import State
    from rtctl.executive.telemetry import load_recording

    d = load_recording(Path(summary["recording"]))
    tr = np.load(truth_file)
    t_mono = d["t_s"] + summary["t0_monotonic_s"]
    still = _still(d["t_s"], d["ref_pose"], d["state"] == State.ENGAGED)
    still &= (t_mono >= tr["t_monotonic_s"][0]) & (t_mono <= tr["t_monotonic_s"][-1])
    assert still.sum() > 500, "the sequence has no steady holds to measure"
    true_pose = np.column_stack([np.interp(t_mono[still], tr["t_monotonic_s"], tr["pose_m_rad"][:, k])
                                 for k in range(6)])
    return np.max(np.abs(d["ref_pose"][still] - true_pose), axis=0)


def explaining_stall(fault: dict, cfg: dict, emulator_stalls: list, loop_cpu_stalls: list) -> str | None:
    """Why a faulted HIL run may be run again, or None: only a named fault that a stall measured
    outside the daemon explains by itself, overlapping the 100 ms before the fault.

    - DRIVER (error bucket), STALE_FRAMES, OVERRUN (consecutive reads out of budget): the emulator
      did not answer, by its own stall log, for at least the periods the limit allows (each missed
      answer costs the bucket 4: +2 for the read out of budget, +2 for the answer arriving late).
    - BRIDGE (the bridge's watchdog nulled the valves): the loop's CPU was given to nobody, by the
      stall watcher pinned there above the loop's priority, for at least the watchdog time.
    Any other fault, or one without such a stall, is the software's and fails the test at once."""
    period = 1e-3
    dr, ex, sf = cfg["driver"], cfg.get("executive", {}), cfg.get("safety", {})
    need = {"DRIVER": ("emulator", dr["error_limit"] / 4 * period),
            "STALE_FRAMES": ("emulator", sf.get("stale_frames_max", 10) * period),
            "OVERRUN": ("emulator", ex.get("overrun_fault_count", 5) * period),
            "BRIDGE": ("loop CPU", dr["hardware_watchdog_ms"] * 1e-3)}.get(fault["fault"])
    if need is None:
        return None
    who, min_s = need
    stalls = emulator_stalls if who == "emulator" else loop_cpu_stalls
    t = fault["t_monotonic_s"]
    hits = overlapping(stalls, t - 0.1, t, min_s)
    if not hits:
        return None
    return (f"{fault['fault']} at {fault['t_s']:.3f} s: the {who} stalled {max(d for _, d in hits) * 1e3:.1f} ms "
            f"there (>= {min_s * 1e3:g} ms explains it)")


# the firmware's linux build on one transport (the wire codecs of both are judged by the cheaper
# contract and fault tests; this one judges the firmware in the loop with the whole daemon)
@pytest.mark.parametrize("transport, impl", [("can", "emulator"), ("serial", "emulator"), ("serial", "firmware")])
def test_ten_second_step_sequence_over_the_emulated_bridge(transport: str, impl: str, tmp_path: Path) -> None:
    need_multicast() if transport == "can" else need_pty()
    bridge_args = ["--firmware", firmware_build()] if impl == "firmware" else []
    hil = yaml.safe_load((ROOT / "deploy" / "examples" / f"hil-{transport}.yaml").read_text())
    if transport == "can":
        hil["driver"]["can"]["udp_port"] = 20000 + os.getpid() % 40000      # a bus of its own
    else:
        hil["driver"]["serial"]["port"] = str(tmp_path / "bridge.pty")
    cfg = tmp_path / f"hil-{transport}.yaml"
    cfg.write_text(yaml.safe_dump(hil))
    loop_cpu = hil["executive"]["cpu_affinity"][0]   # the emulator runs on the others (bridge-sim)

    def attempt(k: int):
        # a retry only for a fault that a stall measured outside the daemon explains (explaining_stall)
        truth = tmp_path / f"truth{k}.npz"
        with StallWatch(cpu=loop_cpu) as watch:
            summary, code, out, err, b_out, b_err = run_against_bridge(cfg, transport, 10.0, tmp_path / f"run{k}",
                                                                       "--truth", str(truth), *bridge_args)
        stopped = [json.loads(line) for line in b_out.splitlines() if '"stopped"' in line]
        assert stopped, f"bridge-sim did not stop cleanly: {b_err[-2000:]}"
        emu_stalls = [(t, ms * 1e-3) for t, ms in stopped[0]["stall_log"]]
        timing = summary["timing"]
        machine = (f"link {summary['link']}; emulator stalled {stopped[0]['stalls']} times, longest "
                   f"{stopped[0]['max_stall_ms']} ms; loop CPU {loop_cpu} stalled {len(watch.stalls)} times, longest "
                   f"{watch.max_gap_s * 1e3:.1f} ms; loop woke up to {timing['lateness_us']['max'] / 1e3:.1f} ms late, "
                   f"{timing['overruns']} overruns")
        faults = summary["fault_events"]
        if not faults:
            return (summary, code, truth, machine, stopped[0]), None
        return None, (f"{summary['faults'][0]} ({machine}; {err[-500:]})",
                      explaining_stall(faults[0], hil, emu_stalls, watch.stalls))

    (summary, code, truth, machine, stopped), _ = retry_explained(attempt)
    assert code == 0 and summary["outcome"] == "parked" and summary["final_state"] == "IDLE", (summary["outcome"], machine)
    assert summary["duration_s"] >= 10.0
    health = summary["driver_health"]
    assert not health["faulted"] and health["good_frames"] > 9000, (health, machine)
    ss = steady_state_errors(summary, truth)
    print(f"e2e over {transport} ({impl}): steady-state max |ref - true pose| {np.round(ss[:3] * 1e3, 3)} mm, "
          f"{np.round(np.degrees(ss[3:]), 4)} deg; {health['good_frames']} good frames, "
          f"{health['late_frames']} late; {machine}")
    assert np.all(ss[:3] <= LINEAR_BOUND_M), f"steady-state error {ss[:3] * 1e3} mm"
    assert np.all(ss[3:] <= ANGULAR_BOUND_RAD), f"steady-state error {np.degrees(ss[3:])}°"
    assert stopped["commands"] > 9000 and stopped["watchdog_trips"] == 0

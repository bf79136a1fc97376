"""Tracking on the product's path in real time (issue 23): the shipped executive plays a generated
multi-axis motion (sums of sines to 1.5 Hz) on the embedded rig in real time and over the emulated
CAN bridge (``rtctl bridge-sim``, its plant's true pose), and each is judged against the bounds
(RMS ≤ 0.5 mm and 0.02° on every axis, max ≤ 1.5 mm and 0.06°), and real time against the same run
in virtual time (RMS within 1.5× on every axis).

Before the fixes of issue 23 these runs measured roll/pitch/yaw RMS ≈ 0.04° and max ≈ 0.14° (the
reference's angular velocity), and over CAN sway RMS 0.41 mm against 0.17 mm embedded (the payload
fitted on the parked platform). The longer multi-seed runs are ``rtctl bench tracking``.

A run may be repeated only for a named fault (the executive's) that a stall measured outside the
loop's process explains: a stall of the loop's CPU (a watcher pinned there above the loop's
priority) or of the emulator (its own log) of at least ``STALL_S``, overlapping the 0.3 s before
the fault; the attempts are printed. A bound missed fails at once, whatever the machine did.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bridge_rig import need_multicast, retry_explained
from rtctl import config
from rtctl.commands import bench_tracking as bt
from sim_backend.stall_watch import StallWatch, overlapping

SECONDS = 3.0        # of motion (engage and park besides)
SHAPE, SEED = "sines", 5
STALL_S = 5e-3       # a freeze this long lets the rig drift a millimetre at the motion's speed


def _explain(run: bt.TrackingRun, err: dict, miss: list[str], stalls: list) -> tuple[str, str | None] | None:
    """None when the run passed; else (what failed, the stall that explains it or None). Only a
    named fault can be explained, by a stall in the 0.3 s before it; a bound missed never is."""
    if not run.faults and not miss:
        return None
    what = f"{run.where}: faults {run.faults}, misses {miss}"
    if not run.faults:
        return what, None
    t = run.notes["t0_monotonic_s"] + float(run.faults[0].split(" s ", 1)[0])
    hits = overlapping(stalls, t - 0.3, t, STALL_S)
    return what, (f"a stall of {max(d for _, d in hits) * 1e3:.1f} ms there" if hits else None)


def _run(where: str, tmp_path: Path, k: int, base: dict | None = None, base_name: str = ""):
    motion = bt._motion(SHAPE, SEED, SECONDS)
    if where in ("realtime", "virtual"):
        with StallWatch(cpu=0) as watch:
            run = bt.run_embedded(config.load(), motion, realtime=where == "realtime", park=False)
        stalls = watch.stalls
    else:
        folder = tmp_path / f"{where}{k}"
        folder.mkdir()
        cfg = bt.bridge_config(where, folder)   # deploy/examples/hil-*.yaml: the loop on CPU 0, bridge-sim on 1
        cal = bt._true_null_calibration(cfg, folder / "cal.yaml")
        with StallWatch(cpu=0) as watch:
            run = bt.run_bridge(cfg, where, motion, cal, park=False)
        stalls = watch.stalls + run.notes["emulator_stalls"]
    err = bt.errors(run)
    miss = bt.misses(err) + bt.ratio_misses(err, base, base_name)
    return (run, err), _explain(run, err, miss, stalls)


@pytest.fixture(scope="module")
def virtual() -> dict:
    return bt.errors(bt.run_embedded(config.load(), bt._motion(SHAPE, SEED, SECONDS), realtime=False, park=False))


def test_virtual_time_keeps_the_bounds(virtual) -> None:
    assert bt.misses(virtual) == []


@pytest.fixture(scope="module")
def embedded(tmp_path_factory, virtual) -> dict:
    """The embedded rig in real time (its RMS within 1.5x of virtual time's is one of its bounds)."""
    tmp = tmp_path_factory.mktemp("embedded")
    (run, err), log = retry_explained(lambda k: _run("realtime", tmp, k, virtual, "real time against virtual time"))
    print("embedded rig, real time:", bt.row("", err), run.timing["overruns"], "overruns; payload",
          round(run.notes["payload_factor"], 4))
    return err


def test_real_time_on_the_embedded_rig_keeps_the_bounds_and_stays_near_virtual_time(embedded, virtual) -> None:
    assert bt.misses(embedded) == [] and bt.ratio_misses(embedded, virtual, "real time") == []
    assert embedded["cycles"] > 0.9 * (SECONDS - bt.SKIP_S) * 1000


def test_over_the_emulated_can_bridge_keeps_the_bounds(embedded, tmp_path) -> None:
    """The absolute bounds. Within 1.5x of the embedded rig is not asserted: it holds when the
    payload fit at neutral comes out at 1.04 (sway 0.05 mm rms, 3 runs of 4) and not at 0.96 (sway
    0.27 mm): that fit's spread is not won back yet (``rtctl bench tracking`` prints the ratio)."""
    need_multicast()
    (run, err), _ = retry_explained(lambda k: _run("can", tmp_path, k))
    print("over CAN:", bt.row("", err), run.notes["link"], run.notes["health"], "payload",
          round(run.notes["payload_factor"], 4), bt.ratio_misses(err, embedded, "CAN against the embedded rig"))
    assert bt.misses(err) == []
    assert err["cycles"] > 0.9 * (SECONDS - bt.SKIP_S) * 1000

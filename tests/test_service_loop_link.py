"""The loop/service seam: bounded command queue, one answer per command, wake-up, snapshot."""

from __future__ import annotations

import select
import threading

import pytest

from rtctl.service.loop_link import COMMANDS, QueueFull, LoopLink, StatusSnapshot


def test_queue_is_bounded_and_polled_in_order() -> None:
    b = LoopLink(max_pending=3)
    empty = b.poll_commands()
    assert empty == () and b.poll_commands() is empty  # no allocation on the usual, empty cycle
    cmds = [b.submit(n, source="t") for n in ("engage", "park", "estop")]
    with pytest.raises(QueueFull):
        b.submit("reset")
    assert b.rejected_full == 1 and b.pending() == 3
    assert list(b.poll_commands()) == cmds and b.pending() == 0
    with pytest.raises(ValueError, match="unknown command 'fly'"):
        b.submit("fly")
    assert set(COMMANDS) >= {"engage", "park", "reset", "estop", "record", "fault"}
    b.close()


def test_answer_is_set_once_and_wakes_the_service_thread() -> None:
    b = LoopLink()
    c = b.submit("engage", {"cause": "test"})
    assert c.result is None and c.args == {"cause": "test"}
    assert select.select([b.wake_fd], [], [], 0)[0] == []
    b.poll_commands()[0].refuse("ENGAGE is accepted only from IDLE (state FAULT)")
    c.accept("too late")  # the first answer stands
    assert c.result == (False, "ENGAGE is accepted only from IDLE (state FAULT)")
    assert select.select([b.wake_fd], [], [], 0)[0] == [b.wake_fd]
    b.drain_wake()
    assert select.select([b.wake_fd], [], [], 0)[0] == []
    b.close()


def test_concurrent_submitters_never_exceed_the_bound() -> None:
    b = LoopLink(max_pending=16)
    ok = []
    full = []

    def spam() -> None:
        for _ in range(200):
            try:
                b.submit("park")
                ok.append(1)
            except QueueFull:
                full.append(1)

    ts = [threading.Thread(target=spam) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert len(ok) == 16 and len(full) == 800 - 16 and b.pending() == 16
    b.close()


def test_heartbeat_and_snapshot() -> None:
    b = LoopLink()
    assert b.snapshot() is None and b.heartbeat == 0
    for _ in range(5):
        b.beat()
    snap = StatusSnapshot(state="IDLE", settled=True, faults=("ESTOP",), timing={"lateness_us": {"p50": 1.0}})
    b.publish_status(snap)
    assert b.heartbeat == 5 and b.snapshot() is snap
    d = snap.to_dict()
    assert d["state"] == "IDLE" and d["faults"] == ["ESTOP"] and d["pose"] == [0.0] * 6
    assert d["timing"] == {"lateness_us": {"p50": 1.0}}
    b.close()

"""deploy/bridge.dbc describes the frames the project encodes: cantools decodes them, and back."""

from __future__ import annotations

import random
from pathlib import Path

import cantools
import pytest

from drivers import can_protocol as cp
from drivers.messages import Command, ConfigMessage, Feedback, StatusReport
from drivers.scaling import Scaling
from rtctl.config import load_dict

DBC = Path(__file__).resolve().parents[1] / "deploy" / "bridge.dbc"


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


@pytest.fixture(scope="module")
def scaling():
    return Scaling.from_config(load_dict(), corrections=False)


def test_dbc_lists_every_frame_with_its_length(db) -> None:
    assert {m.frame_id: m.length for m in db.messages} == cp.FRAME_LENGTHS
    assert {m.frame_id for m in db.messages if m.is_fd} == {cp.CMD_FD_ID, cp.FB_FD_ID}


@pytest.mark.parametrize("fd", [False, True])
def test_commands_round_trip_through_cantools(db, scaling, fd: bool) -> None:
    rng = random.Random(3)
    for seq in range(60):
        currents = [rng.uniform(-40, 39.9) for _ in range(6)]
        cmd = Command(seq, seq % 3 != 0, [scaling.current_to_code(i, k) for k, i in enumerate(currents)])
        signals = {}
        for can_id, data in cp.encode_command(cmd, fd):
            sig = db.decode_message(can_id, data)
            assert sig["seq"] == seq
            signals.update(sig)
        assert signals["enable"] == int(cmd.enable)
        for k in range(6):
            assert signals[f"valve{k}_current"] == pytest.approx(currents[k], abs=0.5 * scaling.current_lsb_ma + 1e-9)
        # and back: cantools encodes, the bridge's assembler decodes
        asm = cp.CommandAssembler()
        done = False
        for name in (["CMD_FD"] if fd else ["CMD_V345", "CMD_V012"]):
            msg = db.get_message_by_name(name)
            data = msg.encode({s.name: signals[s.name] for s in msg.signals})
            done = asm.feed(msg.frame_id, data)
        assert done and asm.cmd == cmd


@pytest.mark.parametrize("fd", [False, True])
def test_feedback_round_trips_through_cantools(db, scaling, fd: bool) -> None:
    rng = random.Random(4)
    for seq in range(40):
        lengths = [rng.uniform(1.45, 2.2) for _ in range(6)]
        pressures = [rng.uniform(-20e6, 20e6) for _ in range(6)]
        fb = Feedback(seq, rng.randrange(256), [scaling.length_to_code(x) for x in lengths],
                      [scaling.pressure_to_code(p) for p in pressures])
        asm = cp.FeedbackAssembler()
        for can_id, data in cp.encode_feedback(fb, fd):
            sig = db.decode_message(can_id, data)
            assert sig["seq"] == seq
            for k in range(6):
                if f"leg{k}_length" in sig:
                    assert sig[f"leg{k}_length"] == pytest.approx(lengths[k], abs=0.5 * scaling.length_lsb_m + 1e-12)
                if f"leg{k}_load_pressure" in sig:
                    assert sig[f"leg{k}_load_pressure"] == pytest.approx(pressures[k], abs=0.5 * scaling.pressure_lsb_pa + 1e-6)
            if "status_flags" in sig:
                assert sig["status_flags"] == fb.flags
            msg = db.get_message_by_frame_id(can_id)
            complete = asm.feed(can_id, msg.encode(sig))
        assert complete and asm.fb.length_codes == fb.length_codes and asm.fb.flags == fb.flags


def test_status_and_config_round_trip_through_cantools(db) -> None:
    st = StatusReport(9, 0x81, 77, 2, 1, 200, 55)
    can_id, data = cp.encode_status(st)
    sig = db.decode_message(can_id, data)
    assert sig == {"counter": 9, "status_flags": 0x81, "commands_received": 77, "frame_errors": 2,
                   "watchdog_trips": 1, "last_cmd_seq": 200, "watchdog_time": pytest.approx(5.5)}
    assert cp.decode_status(db.encode_message(can_id, sig)) == st
    can_id, data = cp.encode_config(ConfigMessage(50, 1))
    sig = db.decode_message(can_id, data)
    assert sig == {"watchdog_time": pytest.approx(5.0), "protocol_version": 1}
    assert cp.decode_config(db.encode_message(can_id, sig)) == ConfigMessage(50, 1)

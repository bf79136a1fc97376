"""The DBC describes the frames the project encodes: cantools decodes them, and back, for the default
rig (deploy/bridge.dbc, which must equal what ``rtctl dbc`` writes) and for a rig with other scaling."""

from __future__ import annotations

import random
from pathlib import Path

import cantools
import pytest

from drivers import can_protocol as cp
from drivers.can_dbc import dbc_string
from drivers.messages import Command, ConfigMessage, Feedback, StatusReport
from drivers.scaling import Scaling
from rtctl.cli import main
from rtctl.config import load_dict

DBC = Path(__file__).resolve().parents[1] / "deploy" / "bridge.dbc"
#: a rig unlike the default: half the rated current, a 10-bit D/A, other transducer ranges, 2 ms period
OTHER_RIG = {"rig_id": "other-rig", "valve": {"rated_current_ma": 20.0},
             "sensors": {"dac_bits": 10, "length_min_m": 1.40, "length_max_m": 2.30, "pressure_full_scale_pa": 35.0e6},
             "executive": {"period_s": 0.002}, "driver": {"can": {"bitrate": 500000, "fd": True}}}


@pytest.fixture(scope="module", params=["deploy/bridge.dbc", "other rig"])
def rig(request):
    """(cantools database, config): the committed default DBC, and one generated for OTHER_RIG."""
    if request.param == "other rig":
        cfg = load_dict(OTHER_RIG)
        return cantools.database.load_string(dbc_string(cfg), database_format="dbc"), cfg
    return cantools.database.load_file(str(DBC)), load_dict()


@pytest.fixture(scope="module")
def db(rig):
    return rig[0]


@pytest.fixture(scope="module")
def scaling(rig):
    return Scaling.from_config(rig[1], corrections=False)


def test_committed_dbc_is_what_rtctl_dbc_writes() -> None:
    assert DBC.read_text() == dbc_string(load_dict()), (
        "deploy/bridge.dbc is stale: run `rtctl dbc --out deploy/bridge.dbc` and commit it")


def test_cycle_times_are_the_rates_the_encoders_send(rig) -> None:
    # count each frame over 400 commands of the encoders; its period is cycles per frame x the loop period
    db, cfg = rig
    period_ms = cfg.executive.period_s * 1e3
    n = 400
    for fd in (False, True):
        counts: dict[int, int] = {}
        for seq in range(n):
            for can_id, _ in (*cp.encode_command(Command(seq, True, [2048] * 6), fd),
                              *cp.encode_feedback(Feedback(seq, 0, [0] * 6, [0] * 6), fd)):
                counts[can_id] = counts.get(can_id, 0) + 1
        for can_id, count in counts.items():
            assert db.get_message_by_frame_id(can_id).cycle_time == pytest.approx(n / count * period_ms), hex(can_id)
    assert db.get_message_by_name("STATUS").cycle_time == pytest.approx(cp.STATUS_PERIOD_S * 1e3)
    assert db.get_message_by_name("CONFIG").cycle_time is None          # sent at configure only
    assert db.buses[0].baudrate == cfg.driver.can.bitrate


def test_rtctl_dbc_writes_the_rigs_scaling(tmp_path, capsys) -> None:
    f = tmp_path / "rig.yaml"
    f.write_text("valve:\n  rated_current_ma: 10.0\nsensors:\n  dac_bits: 12\n")
    out = tmp_path / "rig.dbc"
    assert main(["dbc", "--config", str(f), "--out", str(out)]) == 0
    sig = cantools.database.load_file(str(out)).get_message_by_name("CMD_V012").get_signal_by_name("valve0_current")
    assert sig.scale == pytest.approx(10.0 / 2048) and sig.offset == pytest.approx(-10.0) and sig.unit == "mA"
    f.write_text("sensors:\n  dac_bits: 14\n")
    assert main(["dbc", "--config", str(f)]) == 2
    assert "sensors.dac_bits: 14 bits is wider than the bridge protocol carries" in capsys.readouterr().err
    assert main(["dbc", "--out", str(tmp_path / "none" / "x.dbc")]) == 2


def test_dbc_lists_every_frame_with_its_length(db) -> None:
    assert {m.frame_id: m.length for m in db.messages} == cp.FRAME_LENGTHS
    assert {m.frame_id for m in db.messages if m.is_fd} == {cp.CMD_FD_ID, cp.FB_FD_ID}


@pytest.mark.parametrize("fd", [False, True])
def test_commands_round_trip_through_cantools(db, scaling, fd: bool) -> None:
    rng = random.Random(3)
    for seq in range(60):
        rated = scaling.current_lsb_ma * scaling.dac_half
        currents = [rng.uniform(-rated, 0.99 * rated) for _ in range(6)]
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
        full_scale = scaling.pressure_lsb_pa * scaling.pressure_half
        pressures = [rng.uniform(-0.99 * full_scale, 0.99 * full_scale) for _ in range(6)]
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

"""Bridge protocol codec: CRC-16, COBS, scaling, CAN and serial frames (docs/bridge-protocol.md)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import bridge_spec as spec
from drivers import can_protocol as cp
from drivers import serial_protocol as sp
from drivers.messages import Command, ConfigMessage, Feedback, StatusReport
from drivers.scaling import Scaling
from drivers.wire import FrameDecodeError, cobs_decode, cobs_encode, crc16
from rtctl.config import ConfigError, load_dict

codes12 = st.lists(st.integers(0, 4095), min_size=6, max_size=6)
codes16 = st.lists(st.integers(0, 65535), min_size=6, max_size=6)


def test_crc16_ccitt_false_check_values() -> None:
    # published check value of CRC-16/CCITT-FALSE, and the empty message is the init value
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF
    assert crc16(b"A") == 0xB915


def _crc16_bitwise(data: bytes, crc: int = 0xFFFF) -> int:
    # the textbook shift-register form of CRC-16/CCITT-FALSE, one bit at a time
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@given(st.binary(max_size=80), st.binary(max_size=80))
def test_crc16_matches_the_bitwise_register_and_chains(a: bytes, b: bytes) -> None:
    assert crc16(a + b) == _crc16_bitwise(a + b)
    assert crc16(b, crc16(a)) == crc16(a + b)        # the running value seeds the next chunk
    assert crc16(memoryview(bytearray(a))) == crc16(a)


@pytest.mark.parametrize("raw, enc", [
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255)) + b"\x01"),
])
def test_cobs_known_vectors(raw: bytes, enc: bytes) -> None:
    # vectors from the COBS paper (Cheshire & Baker) as listed on Wikipedia
    assert cobs_encode(raw) == enc
    assert cobs_decode(enc) == raw


@given(st.binary(max_size=700))
def test_cobs_round_trip_has_no_zero(data: bytes) -> None:
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


# ---- scaling -------------------------------------------------------------------------------------
def test_scaling_lsb_and_null_from_config() -> None:
    cfg = load_dict()
    s = Scaling.from_config(cfg)
    # 12-bit D/A over +-40 mA: LSB 80/4096 mA, 0 mA is code 2048 exactly
    assert s.current_to_code(0.0) == 2048 and s.code_to_current(2048) == 0.0
    assert s.code_to_current(2049) == pytest.approx(80.0 / 4096)
    assert s.current_to_code(40.0) == 4095 and s.current_to_code(-40.0) == 0
    assert s.current_to_code(1e9) == 4095 and s.current_to_code(-1e9) == 0
    # 16-bit length A/D over [1.44, 2.22] m; pressure over +-25 MPa
    assert s.code_to_length(0) == pytest.approx(1.44)
    assert s.code_to_length(65536 // 2) == pytest.approx(1.83)
    assert s.code_to_pressure(32768) == 0.0
    assert s.code_to_pressure(32769) == pytest.approx(50e6 / 65536)


@given(st.floats(-40.0, 39.9), st.floats(1.44, 2.2199), st.floats(-24.9e6, 24.9e6))
def test_scaling_round_trip_within_half_lsb(i_ma: float, l_m: float, p_pa: float) -> None:
    s = Scaling.from_config(load_dict())
    assert abs(s.code_to_current(s.current_to_code(i_ma)) - i_ma) <= 0.5 * s.current_lsb_ma + 1e-12
    assert abs(s.code_to_length(s.length_to_code(l_m)) - l_m) <= 0.5 * s.length_lsb_m + 1e-12
    assert abs(s.code_to_pressure(s.pressure_to_code(p_pa)) - p_pa) <= 0.5 * s.pressure_lsb_pa + 1e-6


def test_scaling_corrections_and_errors() -> None:
    cfg = load_dict({"driver": {"scaling": {"valve_polarity": [1, -1, 1, 1, 1, 1],
                                            "length_offset_m": [0.001, 0, 0, 0, 0, 0]}}})
    s = Scaling.from_config(cfg)
    assert s.current_to_code(10.0, leg=1) == s.current_to_code(-10.0, leg=0)
    assert s.code_to_length(100, leg=0) - s.code_to_length(100, leg=1) == pytest.approx(0.001)
    raw = Scaling.from_config(cfg, corrections=False)
    assert raw.current_to_code(10.0, leg=1) == raw.current_to_code(10.0, leg=0)
    with pytest.raises(ValueError, match="valve 2: current nan mA is not finite"):
        s.current_to_code(math.nan, leg=2)
    with pytest.raises(ConfigError, match="sensors.length_adc_bits: 18 bits is wider"):
        Scaling.from_config(load_dict({"sensors": {"length_adc_bits": 18}}))
    with pytest.raises(ConfigError, match=r"driver.scaling.valve_polarity\[3\]: must be 1 or -1"):
        load_dict({"driver": {"scaling": {"valve_polarity": [1, 1, 1, 0, 1, 1]}}})


# ---- CAN -----------------------------------------------------------------------------------------
@settings(max_examples=200)
@given(st.integers(0, 255), st.booleans(), codes12, st.booleans())
def test_can_command_round_trip(seq: int, enable: bool, codes: list[int], fd: bool) -> None:
    cmd = Command(seq, enable, codes)
    frames = cp.encode_command(cmd, fd)
    assert all(len(d) == cp.FRAME_LENGTHS[i] for i, d in frames)
    asm = cp.CommandAssembler()
    assert [asm.feed(i, d) for i, d in frames] == [False] * (len(frames) - 1) + [True]
    assert asm.cmd == cmd and asm.incomplete == 0


@settings(max_examples=200)
@given(st.integers(0, 255), st.integers(0, 255), codes16, codes16)
def test_can_feedback_round_trip_and_pressure_schedule(seq: int, flags: int, lc: list[int], pc: list[int]) -> None:
    fb = Feedback(seq, flags, lc, pc)
    asm = cp.FeedbackAssembler()
    assert [asm.feed(i, d) for i, d in cp.encode_feedback(fb, fd=True)][-1]
    assert asm.fb == fb
    frames = cp.encode_feedback(fb)
    ids = [i for i, _ in frames]
    assert ids[-2:] == [cp.FB_L345_ID, cp.FB_L012_ID]
    expect_p = {0: [cp.FB_P012_ID], 2: [cp.FB_P345_ID]}.get(seq % 4, [])
    assert ids[:-2] == expect_p
    asm = cp.FeedbackAssembler()
    assert [asm.feed(i, d) for i, d in frames][-1]
    assert asm.fb.seq == seq and asm.fb.flags == flags and asm.fb.length_codes == lc
    if seq % 4 == 0:
        assert asm.fb.pressure_codes[:3] == pc[:3] and asm.fb.pressures_seq == seq


def test_can_broken_sets_are_counted_not_assembled() -> None:
    fb = Feedback(5, 1, list(range(6)), list(range(6)))
    other = Feedback(7, 1, [9] * 6, [9] * 6)   # seq 5 and 7 carry no pressure frame
    (l345, d345), (l012, d012) = cp.encode_feedback(fb)
    (_, e345), (_, e012) = cp.encode_feedback(other)
    asm = cp.FeedbackAssembler()
    assert not asm.feed(l012, d012) and asm.incomplete == 1          # closing frame without its first half
    assert not asm.feed(l345, d345) and not asm.feed(l345, e345)      # first half of 5 superseded by 6
    assert asm.incomplete == 2
    assert not asm.feed(l012, d012) and asm.incomplete == 3           # closing frame of 5 after 6's first half
    assert asm.feed(l345, e345) is False and asm.feed(l012, e012) and asm.fb.length_codes == [9] * 6
    cmd_asm = cp.CommandAssembler()
    (a, da), (b, db) = cp.encode_command(Command(1, True, [1] * 6))
    (_, da2), (_, db2) = cp.encode_command(Command(2, True, [2] * 6))
    assert not cmd_asm.feed(a, da) and not cmd_asm.feed(b, db2) and cmd_asm.incomplete == 1
    assert not cmd_asm.feed(a, da2) and cmd_asm.feed(b, db2) and cmd_asm.cmd.codes == [2] * 6


@pytest.mark.parametrize("can_id, data, kind, text", [
    (0x123, bytes(8), "id", "unexpected CAN id 0x123"),
    (cp.FB_L012_ID, bytes(7), "length", "0x103: 7 data bytes, expected 8"),
    (cp.CMD_V012_ID, bytes(6), "id", "unexpected CAN id 0x081"),      # a host frame seen by the host
    (cp.FB_P345_ID, bytes(7), "value", "pressure group 1 is not sent with seq 0"),
])
def test_can_host_decoder_rejects(can_id: int, data: bytes, kind: str, text: str) -> None:
    with pytest.raises(FrameDecodeError, match=text) as exc:
        cp.FeedbackAssembler().feed(can_id, data)
    assert exc.value.kind == kind


def test_can_bridge_decoder_rejects_reserved_bits_and_status_config_round_trip() -> None:
    with pytest.raises(FrameDecodeError, match="reserved bits"):
        cp.CommandAssembler().feed(cp.CMD_V012_ID, bytes([0, 0x08, 0, 0, 0, 0]))   # bit 11: reserved in v2 too
    st_ = StatusReport(7, 0x83, 200, 3, 1, 99, 50)
    i, d = cp.encode_status(st_)
    assert cp.decode_status(d) == st_
    i, d = cp.encode_config(ConfigMessage(55, 1))
    assert cp.decode_config(d) == ConfigMessage(55, 1)


# ---- serial --------------------------------------------------------------------------------------
messages = st.one_of(
    st.builds(Command, st.integers(0, 65535), st.booleans(), codes12, st.booleans(), st.booleans()),
    st.builds(Feedback, st.integers(0, 65535), st.integers(0, 255), codes16, codes16),
    st.builds(lambda s_, f, lc, pc, p, sc, oc: Feedback(s_, f, lc, pc, s_, 2, p, sc, oc, s_), st.integers(0, 65535),
              st.integers(0, 255), codes16, codes16, st.integers(0, 255), st.integers(0, 65535), st.integers(0, 65535)),
    st.builds(StatusReport, *[st.integers(0, 65535)] * 1, st.integers(0, 255), *[st.integers(0, 65535)] * 5,
              st.integers(0, 255)),
    st.builds(ConfigMessage, st.integers(0, 65535), st.integers(0, 255)),
)


@settings(max_examples=300)
@given(st.lists(messages, min_size=1, max_size=8), st.lists(st.binary(max_size=80), min_size=8, max_size=8),
       st.integers(1, 40))
def test_serial_stream_resynchronises_after_garbage(msgs: list, garbage: list[bytes], chunk: int) -> None:
    # garbage before each frame is ended by a delimiter (as a line glitch is followed by the next frame's)
    stream = b"".join(g + b"\x00" + sp.encode_message(m) for m, g in zip(msgs, garbage))
    d = sp.Deframer()
    got = []
    for k in range(0, len(stream), chunk):
        got += d.feed(stream[k:k + chunk])
    # every real frame comes through, in order; garbage can at most add frames that pass the CRC
    it = iter(got)
    assert all(any(g == m for g in it) for m in msgs)
    assert len(got) - len(msgs) <= sum(1 for g in garbage if g)


@settings(max_examples=100, derandomize=True)
@given(messages, st.data())
def test_serial_any_bit_flip_is_detected(msg, data) -> None:
    # CRC-16 catches every single-bit error of the raw frame; a flipped COBS code byte garbles the
    # frame's structure, which the CRC catches with probability 1 - 2^-16 (derandomised: no flake)
    enc = bytearray(sp.encode_message(msg)[:-1])
    bit = data.draw(st.integers(0, 8 * len(enc) - 1))
    enc[bit // 8] ^= 1 << (bit % 8)
    d = sp.Deframer()
    got = d.feed(bytes(enc) + b"\x00")
    assert got == []
    assert sum(d.errors.values()) >= 1


def test_serial_decoder_names_the_problem() -> None:
    good = sp.encode_message(Command(3, True, [2048] * 6))[:-1]
    raw = cobs_decode(good)
    bad_len = cobs_encode(raw[:-3] + crc16(raw[:-3]).to_bytes(2, "big"))
    with pytest.raises(FrameDecodeError, match="serial command message of 15 bytes, expected 16"):
        sp.decode_message(bad_len)
    body = b"\x09" + raw[1:-2]
    with pytest.raises(FrameDecodeError, match="unknown serial message type 0x09"):
        sp.decode_message(cobs_encode(body + crc16(body).to_bytes(2, "big")))
    with pytest.raises(FrameDecodeError, match="CRC mismatch") as exc:
        sp.decode_message(cobs_encode(raw[:-1] + bytes([raw[-1] ^ 1])))
    assert exc.value.kind == "crc"
    with pytest.raises(FrameDecodeError, match="valve 0: D/A code 4096"):
        sp.encode_message(Command(1, True, [4096] + [0] * 5))
    d = sp.Deframer()
    assert d.feed(b"\x01" * 200 + b"\x00" + good + b"\x00") == [Command(3, True, [2048] * 6)]
    assert d.errors["framing"] == 1 and "no delimiter within 64 bytes" in d.last_error


# ---- protocol v2: the power unit ---------------------------------------------------------------
@settings(max_examples=150)
@given(st.integers(0, 255), st.booleans(), st.booleans(), st.booleans(), codes12, st.booleans())
def test_v2_command_outputs_round_trip_on_every_transport(seq, enable, pump, dump, codes, fd) -> None:
    cmd = Command(seq, enable, codes, pump, dump)
    asm = cp.CommandAssembler()
    assert [asm.feed(i, d) for i, d in cp.encode_command(cmd, fd=fd)][-1] and asm.cmd == cmd
    assert sp.decode_message(sp.encode_message(cmd)[:-1]) == cmd
    # where the spec puts them: the flags' bits (on CAN: the frame's bits 8 + k)
    frame = dict(cp.encode_command(cmd, fd=fd))[cp.CMD_FD_ID if fd else cp.CMD_V012_ID]
    v = int.from_bytes(frame, "little")
    assert (v >> (8 + spec.CMD_FLAGS["PUMP_RUN"])) & 1 == pump and (v >> (8 + spec.CMD_FLAGS["DUMP_CLOSE"])) & 1 == dump


@settings(max_examples=150)
@given(st.integers(0, 255), st.integers(0, 255), codes16, codes16, st.integers(0, 255), st.integers(0, 65535),
       st.integers(0, 65535), st.booleans())
def test_v2_feedback_carries_the_power_unit_every_second_cycle_on_classic_can(seq, flags, lc, pc, power, sc, oc,
                                                                               fd) -> None:
    fb = Feedback(seq, flags, lc, pc, seq, 2, power, sc, oc, seq)
    frames = cp.encode_feedback(fb, fd=fd)
    ids = [i for i, _ in frames]
    assert len(frames) == (1 if fd else 3)          # classic: three frames every cycle, as in v1's busiest
    if not fd:
        assert (cp.FB_POWER_ID in ids) == bool(seq & 1) and ids[-2:] == [cp.FB_L345_ID, cp.FB_L012_ID]
    asm = cp.FeedbackAssembler(2)
    assert [asm.feed(i, d) for i, d in frames][-1]
    if fd or seq & 1:
        assert (asm.fb.power, asm.fb.supply_code, asm.fb.oil_code, asm.fb.power_seq) == (power, sc, oc, seq)
    else:
        assert asm.fb.power_seq == -1
    assert sp.decode_message(sp.encode_message(fb)[:-1]) == fb
    # a v1 feedback has none of it: the v1 frames, and the v1 serial message
    v1 = Feedback(seq, flags, lc, pc)
    assert cp.FB_POWER_ID not in [i for i, _ in cp.encode_feedback(v1, fd=fd)]
    assert sp.encode_message(v1)[:-1] != sp.encode_message(fb)[:-1]


def test_v2_config_ack_names_the_version_the_bridge_speaks() -> None:
    asm = cp.FeedbackAssembler(2)
    assert asm.status.version == 0                    # nothing confirmed yet
    asm.feed(*cp.encode_config_ack(StatusReport(watchdog_ms_x10=500, version=2)))
    assert asm.status_new and asm.status.version == 2 and asm.status.watchdog_ms_x10 == 500
    asm.feed(*cp.encode_status(StatusReport(3, 0, watchdog_ms_x10=500)))
    assert asm.status.version == 2                    # a STATUS does not carry it on CAN: kept
    asm.feed(*cp.encode_config_ack(StatusReport(watchdog_ms_x10=500, version=1), refused=True))
    assert asm.status.version == 1 and asm.config_refused
    with pytest.raises(FrameDecodeError, match="reserved bits"):
        asm.feed(cp.CONFIG_ACK_ID, bytes([0, 0, 2, 0x02]))


def test_power_bits_are_the_drivers_power_inputs() -> None:
    from rtctl.driver import PowerInput

    inputs = {k: 1 << v for k, v in spec.POWER_BITS.items() if not k.startswith("OUT_")}
    assert inputs == {p.name: int(p) for p in PowerInput if p.value}
    assert spec.CMD_FLAGS_SINCE == {"ENABLE": 1, "PUMP_RUN": 2, "DUMP_CLOSE": 2}

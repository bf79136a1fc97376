"""The bridge firmware's portable core against the host's protocol code: one protocol definition
(drivers/bridge_spec.py → firmware/src/bridge_proto.h), the core's C unit tests (CRC and COBS
vectors, the watchdog on a manual clock) under ASan + UBSan, and the core's decoders and encoders
fuzzed with the Python codecs as the oracle (the core built as a shared library, driven by ctypes)."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from drivers import bridge_spec as spec
from drivers import can_protocol as cp
from drivers import serial_protocol as sp
from drivers.messages import Command, ConfigMessage, Feedback, StatusReport
from drivers.wire import FrameDecodeError, cobs_encode, crc16
from sim_backend.firmware_bridge import FIRMWARE_DIR

RESULTS = {0: "ok", 1: "crc", 2: "framing", 3: "length", 4: "id", 5: "value", 6: "ignored"}


def _make(target: str) -> None:
    if shutil.which("cc") is None or shutil.which("make") is None:
        pytest.skip("no C compiler (cc) or make: the firmware's core cannot be built")
    r = subprocess.run(["make", "-s", "-C", str(FIRMWARE_DIR), target], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.fixture(scope="module")
def core():
    _make("lib")
    lib = ctypes.CDLL(str(FIRMWARE_DIR / "build" / "host" / "libbridgecore.so"))
    u32p, u8p, u16p = ctypes.POINTER(ctypes.c_uint32), ctypes.c_char_p, ctypes.POINTER(ctypes.c_uint16)
    lib.tb_serial_decode.argtypes = [u8p, ctypes.c_int, u32p]
    lib.tb_can_decode.argtypes = [ctypes.c_uint32, u8p, ctypes.c_int, u32p]
    lib.tb_deframe_byte.argtypes = [ctypes.c_uint8, u32p]
    lib.tb_encode_feedback.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_uint16, ctypes.c_uint8, u16p, u16p,
                                       ctypes.c_char_p, ctypes.c_int, ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint16]
    lib.tb_encode_feedback.restype = ctypes.c_uint
    return lib


def _out(n: int = 15):
    return (ctypes.c_uint32 * n)()


def _msg(out) -> Command | ConfigMessage:
    """The C decoder's output as the Python message it stands for."""
    if out[0] == 1:
        return Command(out[1], bool(out[2]), list(out[3:9]), bool(out[13]), bool(out[14]))
    return ConfigMessage(out[9], out[10])


# ---- one protocol definition --------------------------------------------------------------------
def test_the_checked_in_header_is_generated_from_the_spec() -> None:
    sys.path.insert(0, str(FIRMWARE_DIR / "tools"))
    try:
        import gen_protocol
    finally:
        sys.path.pop(0)
    assert (FIRMWARE_DIR / "src" / "bridge_proto.h").read_text() == gen_protocol.render(), \
        "firmware/src/bridge_proto.h is stale: run python firmware/tools/gen_protocol.py"


def _field_values(frame: dict) -> dict[str, list[int]]:
    """Distinct values for every field of a frame (a count per array), zero for reserved fields."""
    out, n = {}, 1
    for f in frame["fields"]:
        count = f[3] if len(f) > 3 else 1
        vals = []
        for _ in range(count):
            vals.append(0 if f[0].startswith("reserved") else (n * 2654435761) % (1 << min(f[2], 12)) | 1)
            n += 1
        out[f[0]] = vals
    return out


def _read_fields(frame: dict, data: bytes) -> dict[str, list[int]]:
    v = int.from_bytes(data, "little")
    out = {}
    for f in frame["fields"]:
        count = f[3] if len(f) > 3 else 1
        out[f[0]] = [(v >> (f[1] + k * f[2])) & ((1 << f[2]) - 1) for k in range(count)]
    return out


def test_the_python_can_codecs_put_every_field_where_the_spec_says() -> None:
    F = spec.CAN_FRAMES
    for name in ("CMD_V345", "CMD_V012", "CMD_FD"):
        vals = {**_field_values(F["CMD_V012"]), **_field_values(F[name])}
        codes = [0] * 6
        f = next(x for x in F[name]["fields"] if x[0] == "code")
        for k, c in enumerate(vals["code"]):
            codes[f[4] + k] = c
        for k in range(6):
            codes[k] = codes[k] or 7 + k
        cmd = Command(vals["seq"][0], True, codes)
        frames = dict(cp.encode_command(cmd, fd=name == "CMD_FD"))
        got = _read_fields(F[name], frames[F[name]["id"]])
        assert got["seq"] == [cmd.seq] and all(v == 0 for k, v in got.items() if k.startswith("reserved") for v in v)
        assert got["code"] == codes[f[4]:f[4] + f[3]]
        if "enable" in got:
            assert got["enable"] == [1]
    lc, pc = [101 + k for k in range(6)], [40001 + k for k in range(6)]
    for seq, fd in ((0, False), (2, False), (4, True)):
        frames = dict(cp.encode_feedback(Feedback(seq, 0x85, lc, pc), fd=fd))
        for name, frame in F.items():
            if frame["id"] not in frames:
                continue
            got = _read_fields(frame, frames[frame["id"]])
            for fld in frame["fields"]:
                if fld[0] in ("length", "pressure"):
                    src = lc if fld[0] == "length" else pc
                    assert got[fld[0]] == src[fld[4]:fld[4] + fld[3]], (name, fld)
            assert got["seq"] == [seq] and got.get("flags", [0x85]) == [0x85]
    st_ = StatusReport(*range(1, 8), 1)
    got = _read_fields(F["STATUS"], cp.encode_status(st_)[1])
    assert [got[f][0] for f in StatusReport.FIELDS[:-1]] == list(range(1, 8))
    assert _read_fields(F["CONFIG"], cp.encode_config(ConfigMessage(1234, 9))[1]) == {
        "watchdog_ms_x10": [1234], "version": [9], "reserved": [0]}
    assert cp.HOST_IDS | cp.BRIDGE_IDS == {f["id"] for f in F.values()}
    assert spec.STATUS_FLAGS["ESTOP"] == 7 and {k: 1 << v for k, v in spec.STATUS_FLAGS.items() if v < 5} == {
        s.name: int(s) for s in __import__("rtctl.driver", fromlist=["Status"]).Status if s.value}


# ---- the C unit tests ---------------------------------------------------------------------------
def test_the_cores_unit_tests_pass_under_asan_and_ubsan() -> None:
    _make("build/host/test_core")
    r = subprocess.run([str(FIRMWARE_DIR / "build" / "host" / "test_core")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and " 0 failed" in r.stdout, r.stdout + r.stderr
    assert int(r.stdout.split()[-4]) >= 40     # the checks ran


# ---- the decoders, fuzzed against the Python codecs ---------------------------------------------
def _py_serial(frame: bytes) -> tuple[str, object]:
    try:
        m = sp.decode_message(frame)
    except FrameDecodeError as exc:
        return exc.kind, None
    if isinstance(m, (Command, ConfigMessage)):
        return "ok", m
    return "ignored", None


def _sealed(body: bytes) -> bytes:
    return cobs_encode(body + crc16(body).to_bytes(2, "big"))


_bodies = st.one_of(
    st.binary(min_size=0, max_size=40),
    st.builds(lambda t, rest: bytes([t]) + rest, st.sampled_from([1, 2, 3, 4, 0x7F]), st.binary(max_size=32)),
    st.builds(lambda seq, fl, codes: sp.encode_message(Command(seq, bool(fl), codes))[:-1],
              st.integers(0, 0xFFFF), st.booleans(), st.lists(st.integers(0, 4095), min_size=6, max_size=6)),
)


@settings(max_examples=600)
@given(st.one_of(st.binary(max_size=80), _bodies.map(_sealed), _bodies))
@example(sp.encode_message(Command(513, True, [0, 1, 4095, 2048, 7, 8]))[:-1])
@example(_sealed(bytes([1]) + bytes(17)))                               # a command one byte long
@example(_sealed(bytes([1, 0, 0, 2]) + bytes(12)))                      # a reserved flag bit
@example(_sealed(bytes([1, 0, 0, 0]) + b"\x00\x10" + bytes(10)))        # a code of 13 bits
@example(sp.encode_message(ConfigMessage(50, 2))[:-1])
@example(sp.encode_message(Feedback(1, 0, [1] * 6, [2] * 6))[:-1])
@example(bytes(65))
def test_serial_decoder_agrees_with_the_python_codec(core, frame: bytes) -> None:
    out = _out()
    r = RESULTS[core.tb_serial_decode(frame, len(frame), out)]
    kind, msg = _py_serial(frame)
    assert r == kind, (frame.hex(), r, kind)
    if msg is not None:
        assert _msg(out) == msg


@settings(max_examples=200)
@given(st.lists(st.one_of(st.binary(max_size=90),
                          st.builds(lambda s, e, c: sp.encode_message(Command(s, e, c)), st.integers(0, 0xFFFF),
                                    st.booleans(), st.lists(st.integers(0, 4095), min_size=6, max_size=6)),
                          st.just(sp.encode_message(ConfigMessage(77, 1))), st.just(b"\x00")), max_size=12))
@example([b"\x55" * 100, sp.encode_message(Command(3, True, [1] * 6)), b"\x55" * 70 + b"\x00",
          sp.encode_message(Command(4, False, [2] * 6))])   # garbage longer than a frame: resync at the delimiter
def test_serial_stream_resynchronises_as_the_python_deframer(core, chunks: list[bytes]) -> None:
    core.tb_decoders_reset()
    stream = b"".join(chunks)
    d = sp.Deframer()
    want = [m for m in d.feed(stream) if isinstance(m, (Command, ConfigMessage))]
    got, errors = [], {k: 0 for k in d.errors}
    out = _out()
    for byte in stream:
        r = RESULTS[core.tb_deframe_byte(byte, out)]
        if r == "ok" and out[0]:
            got.append(_msg(out))
        elif r not in ("ok", "ignored"):
            errors[r] += 1
    assert got == want and errors == d.errors, (stream.hex(), got, want, errors, d.errors)


_HOST = sorted(cp.HOST_IDS)


@settings(max_examples=300)
@given(st.lists(st.tuples(st.one_of(st.sampled_from(_HOST), st.integers(0, 0x7FF).filter(lambda i: i not in cp.BRIDGE_IDS)),
                          st.one_of(st.binary(max_size=12),
                                    st.builds(lambda seq, e, c, fd: cp.encode_command(Command(seq, e, c), fd),
                                              st.integers(0, 255), st.booleans(),
                                              st.lists(st.integers(0, 4095), min_size=6, max_size=6), st.booleans()))),
                max_size=30))
def test_can_decoder_and_set_assembly_agree_with_the_python_codec(core, frames) -> None:
    core.tb_decoders_reset()
    asm = cp.CommandAssembler()
    seq_of = []
    for can_id, data in frames:
        items = data if isinstance(data, list) else [(can_id, data)]
        seq_of.extend(items)
    out = _out()
    for can_id, data in seq_of:
        r = RESULTS[core.tb_can_decode(can_id, bytes(data), len(data), out)]
        try:
            if can_id == cp.CONFIG_ID:
                want, msg = "ok", cp.decode_config(data)
            else:
                done = asm.feed(can_id, data)
                want, msg = "ok", (Command(asm.cmd.seq, asm.cmd.enable, asm.cmd.codes, asm.cmd.pump_run,
                                           asm.cmd.dump_close) if done else None)
        except FrameDecodeError as exc:
            want, msg = exc.kind, None
        assert r == want, (hex(can_id), bytes(data).hex(), r, want)
        if r == "ok":
            assert (_msg(out) if out[0] else None) == msg
        assert (out[11], out[12]) == (asm.incomplete, asm.duplicates)


@settings(max_examples=150)
@given(st.integers(0, 0xFFFF), st.integers(0, 255), st.lists(st.integers(0, 0xFFFF), min_size=12, max_size=12),
       st.sampled_from(["serial", "can", "can-fd"]), st.sampled_from(spec.PROTOCOL_VERSIONS), st.integers(0, 255),
       st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
def test_feedback_encoders_decode_with_the_host_codecs(core, seq, flags, codes, transport, version, power, supply,
                                                       oil) -> None:
    lc, pc = (ctypes.c_uint16 * 6)(*codes[:6]), (ctypes.c_uint16 * 6)(*codes[6:])
    buf = ctypes.create_string_buffer(128)
    n = core.tb_encode_feedback(transport == "can-fd", transport == "serial", seq, flags, lc, pc, buf, version, power,
                                supply, oil)
    raw = buf.raw[:n]
    v2 = version >= 2
    if transport == "serial":
        assert raw[-1] == 0 and b"\x00" not in raw[:-1]
        fb = sp.decode_message(raw[:-1])
        assert fb == Feedback(seq, flags, codes[:6], codes[6:], seq, version, power, supply, oil)
        assert fb.version == version
        return
    asm = cp.FeedbackAssembler(version)
    done, i = False, 0
    while i < n:
        can_id, ln = raw[i] | raw[i + 1] << 8, raw[i + 2]
        done = asm.feed(can_id, raw[i + 3:i + 3 + ln])
        i += 3 + ln
    assert done and asm.fb.seq == seq & 0xFF and asm.fb.flags == flags and asm.fb.length_codes == codes[:6]
    if v2 and (transport == "can-fd" or seq & 1):
        assert (asm.fb.power, asm.fb.supply_code, asm.fb.oil_code, asm.fb.power_seq) == (power, supply, oil, seq & 0xFF)
    else:
        assert asm.fb.power_seq == -1
    g = cp.pressure_group(seq) if transport == "can" else -2
    want_p = codes[6:] if g == -2 else [codes[6 + k] if g >= 0 and k // 3 == g else 0 for k in range(6)]
    assert asm.fb.pressure_codes == want_p

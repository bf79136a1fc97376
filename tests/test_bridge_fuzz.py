"""Decoder fuzzing: at least 10 000 random frames per transport; the decoders raise nothing but the
driver's own error type (FrameDecodeError, a DriverOperationError)."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import can_protocol as cp
from drivers import serial_protocol as sp
from drivers.messages import Command, Feedback
from drivers.wire import FrameDecodeError
from rtctl.driver import DriverError

N_EXAMPLES = 250
FRAMES_PER_EXAMPLE = 48          # 250 * 48 = 12 000 frames per transport
counts = {"can": 0, "serial": 0}

known_ids = st.sampled_from(sorted(cp.FRAME_LENGTHS))
can_frame = st.tuples(st.one_of(known_ids, st.integers(0, 0x7FF)), st.binary(max_size=64))
# half of the frames are mutations of real ones, so that the decoders get past the id/length checks
real = st.builds(lambda seq, codes, fd: cp.encode_command(Command(seq, True, codes), fd)
                 + cp.encode_feedback(Feedback(seq, 1, codes * 16, codes * 16), fd),
                 st.integers(0, 255), st.lists(st.integers(0, 4095), min_size=6, max_size=6), st.booleans())


def _mutate(frame: tuple[int, bytes], flip: int) -> tuple[int, bytes]:
    can_id, data = frame
    if not data:
        return frame
    b = bytearray(data)
    b[flip % len(b)] ^= 1 << (flip % 8)
    return can_id, bytes(b)


@settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(can_frame, min_size=FRAMES_PER_EXAMPLE // 2, max_size=FRAMES_PER_EXAMPLE // 2),
       real, st.lists(st.integers(0, 10_000), min_size=FRAMES_PER_EXAMPLE // 2, max_size=FRAMES_PER_EXAMPLE // 2))
def test_can_decoders_raise_only_protocol_errors(random_frames, real_frames, flips) -> None:
    mutated = [_mutate(real_frames[k % len(real_frames)], f) for k, f in enumerate(flips)]
    host, bridge = cp.FeedbackAssembler(), cp.CommandAssembler()
    for can_id, data in random_frames + mutated:
        for feed in (host.feed, bridge.feed):
            try:
                if feed(can_id, data):
                    asm = host if feed == host.feed else bridge
                    codes = asm.fb.length_codes if asm is host else asm.cmd.codes
                    assert all(0 <= c <= 0xFFFF for c in codes)
            except FrameDecodeError as exc:
                assert isinstance(exc, DriverError) and exc.kind in {"id", "length", "value"}
        counts["can"] += 1


@settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(st.binary(max_size=70),
                          st.builds(lambda s, c, k: _flip(sp.encode_message(Command(s, True, c))[:-1], k),
                                    st.integers(0, 65535), st.lists(st.integers(0, 4095), min_size=6, max_size=6),
                                    st.integers(0, 10_000))),
                min_size=FRAMES_PER_EXAMPLE, max_size=FRAMES_PER_EXAMPLE))
def test_serial_decoders_raise_only_protocol_errors(frames) -> None:
    d = sp.Deframer()
    for f in frames:
        try:
            sp.decode_message(f)
        except FrameDecodeError as exc:
            assert isinstance(exc, DriverError) and exc.kind in d.errors
        for m in d.feed(f + b"\x00"):   # the stream decoder never raises
            assert isinstance(m, (sp.Command, sp.Feedback, sp.StatusReport, sp.ConfigMessage))
        counts["serial"] += 1


def _flip(b: bytes, k: int) -> bytes:
    x = bytearray(b)
    x[k % len(x)] ^= 1 << (k % 8)
    return bytes(x)


def test_fuzzing_covered_at_least_10000_frames_per_transport() -> None:
    # runs after the two fuzz tests in file order (pytest keeps it); alone it runs them itself
    if counts["can"] == 0:
        test_can_decoders_raise_only_protocol_errors()
    if counts["serial"] == 0:
        test_serial_decoders_raise_only_protocol_errors()
    assert counts["can"] >= 10_000 and counts["serial"] >= 10_000, counts

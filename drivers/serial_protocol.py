"""The bridge protocol on a serial line (docs/bridge-protocol.md): each message is
``type | fields | CRC-16`` (little-endian fields, CRC-16/CCITT-FALSE over type and fields, sent
big-endian), COBS-encoded and terminated by a 0x00 delimiter. A receiver resynchronises on the
next delimiter after any garbage; every message carries a 16-bit sequence number or counter.

Protocol v2 (drivers/bridge_spec.py): the command's flags byte carries the pump-run and dump-close
outputs (bits 1, 2), and the bridge answers with ``FEEDBACK_V2`` (the v1 feedback and the power
byte, supply pressure and oil temperature codes) instead of ``FEEDBACK``.
"""

from __future__ import annotations

import struct

from . import bridge_spec as spec
from .messages import (CMD_FLAG_MASK, DUMP_CLOSE, ENABLE, PUMP_RUN, Command, ConfigMessage, Feedback,  # noqa: F401
                       StatusReport)
from .wire import FrameDecodeError, cobs_decode, cobs_encode, crc16

__all__ = ["T_COMMAND", "T_FEEDBACK", "T_FEEDBACK_V2", "T_STATUS", "T_CONFIG", "MAX_FRAME", "encode_message", "decode_message",
           "Deframer"]

T_COMMAND = spec.SERIAL_MESSAGES["COMMAND"]["type"]    # host → bridge, every cycle
T_FEEDBACK = spec.SERIAL_MESSAGES["FEEDBACK"]["type"]  # bridge → host, in reply to each command
T_STATUS = spec.SERIAL_MESSAGES["STATUS"]["type"]      # bridge → host, every 10 ms and in reply to a config message
T_CONFIG = spec.SERIAL_MESSAGES["CONFIG"]["type"]      # host → bridge, at configure()
T_FEEDBACK_V2 = spec.SERIAL_MESSAGES["FEEDBACK_V2"]["type"]  # bridge → host, v2: FEEDBACK with the power unit

_CMD = struct.Struct(spec.serial_struct_format("COMMAND"))
_FB = struct.Struct(spec.serial_struct_format("FEEDBACK"))
_STATUS = struct.Struct(spec.serial_struct_format("STATUS"))
_CONFIG = struct.Struct(spec.serial_struct_format("CONFIG"))
_FB2 = struct.Struct(spec.serial_struct_format("FEEDBACK_V2"))
_LAYOUTS = {T_COMMAND: _CMD, T_FEEDBACK: _FB, T_STATUS: _STATUS, T_CONFIG: _CONFIG, T_FEEDBACK_V2: _FB2}
_NAMES = {T_COMMAND: "command", T_FEEDBACK: "feedback", T_STATUS: "status", T_CONFIG: "config",
          T_FEEDBACK_V2: "feedback v2"}
MAX_FRAME = spec.SERIAL_MAX_FRAME   # longest encoded frame (bytes, without delimiter); a longer run is garbage


def _seal(body: bytes) -> bytes:
    return cobs_encode(body + crc16(body).to_bytes(2, "big")) + b"\x00"


def encode_message(msg: Command | Feedback | StatusReport | ConfigMessage) -> bytes:
    """The bytes on the wire for one message, delimiter included."""
    if isinstance(msg, Command):
        codes = msg.codes
        for k, c in enumerate(codes):
            if not 0 <= c <= 0xFFF:
                raise FrameDecodeError("value", f"valve {k}: D/A code {c} is outside 0..4095")
        flags = (ENABLE if msg.enable else 0) | (PUMP_RUN if msg.pump_run else 0) | (DUMP_CLOSE if msg.dump_close else 0)
        return _seal(_CMD.pack(T_COMMAND, msg.seq & 0xFFFF, flags, *codes))
    if isinstance(msg, Feedback):
        if msg.version >= 2:
            return _seal(_FB2.pack(T_FEEDBACK_V2, msg.seq & 0xFFFF, msg.flags & 0xFF, *msg.length_codes,
                                   *msg.pressure_codes, msg.power & 0xFF, msg.supply_code & 0xFFFF,
                                   msg.oil_code & 0xFFFF))
        return _seal(_FB.pack(T_FEEDBACK, msg.seq & 0xFFFF, msg.flags & 0xFF, *msg.length_codes, *msg.pressure_codes))
    if isinstance(msg, StatusReport):
        return _seal(_STATUS.pack(T_STATUS, msg.counter & 0xFFFF, msg.flags & 0xFF, msg.commands_received & 0xFFFF,
                                  msg.frame_errors & 0xFFFF, msg.watchdog_trips & 0xFFFF, msg.last_cmd_seq & 0xFFFF,
                                  msg.watchdog_ms_x10 & 0xFFFF, msg.version & 0xFF))
    if isinstance(msg, ConfigMessage):
        return _seal(_CONFIG.pack(T_CONFIG, msg.watchdog_ms_x10 & 0xFFFF, msg.version & 0xFF))
    raise TypeError(f"not a bridge message: {type(msg).__name__}")


def decode_message(frame: bytes | bytearray | memoryview) -> Command | Feedback | StatusReport | ConfigMessage:
    """One COBS frame (without its delimiter) → message. Raises FrameDecodeError only."""
    if len(frame) > MAX_FRAME:
        raise FrameDecodeError("framing", f"serial frame of {len(frame)} bytes is longer than {MAX_FRAME}")
    raw = cobs_decode(frame)
    if len(raw) < 3:
        raise FrameDecodeError("length", f"serial frame of {len(raw)} bytes is too short for type and CRC")
    body = raw[:-2]
    if crc16(body) != int.from_bytes(raw[-2:], "big"):
        raise FrameDecodeError("crc", f"serial frame type 0x{raw[0]:02X}: CRC mismatch")
    layout = _LAYOUTS.get(body[0])
    if layout is None:
        raise FrameDecodeError("id", f"unknown serial message type 0x{body[0]:02X}")
    if len(body) != layout.size:
        raise FrameDecodeError("length", f"serial {_NAMES[body[0]]} message of {len(body)} bytes, expected {layout.size}")
    f = layout.unpack(body)
    t = f[0]
    if t == T_COMMAND:
        if f[2] & ~CMD_FLAG_MASK & 0xFF:
            raise FrameDecodeError("value", f"serial command seq {f[1]}: reserved flag bits 0x{f[2]:02X}")
        if any(c > 0xFFF for c in f[3:9]):
            raise FrameDecodeError("value", f"serial command seq {f[1]}: a D/A code exceeds 12 bits")
        return Command(f[1], bool(f[2] & ENABLE), list(f[3:9]), bool(f[2] & PUMP_RUN), bool(f[2] & DUMP_CLOSE))
    if t == T_FEEDBACK:
        return Feedback(f[1], f[2], list(f[3:9]), list(f[9:15]), f[1])
    if t == T_FEEDBACK_V2:
        return Feedback(f[1], f[2], list(f[3:9]), list(f[9:15]), f[1], 2, f[15], f[16], f[17], f[1])
    if t == T_STATUS:
        return StatusReport(*f[1:])
    return ConfigMessage(f[1], f[2])


class Deframer:
    """Splits a byte stream into messages, resynchronising on the delimiter after garbage.

    ``feed(data)`` returns the messages completed by ``data``; bad frames are dropped and counted in
    ``errors`` by kind (crc, framing, length, id, value); ``last_error`` names the newest.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False
        self.errors = {"crc": 0, "framing": 0, "length": 0, "id": 0, "value": 0}
        self.last_error = ""

    def feed(self, data: bytes | bytearray) -> list:
        out = []
        buf = self._buf
        start = 0
        n = len(data)
        while start < n:
            z = data.find(b"\x00", start)
            end = n if z < 0 else z
            if not self._skipping:
                buf += data[start:end]
                if len(buf) > MAX_FRAME:
                    self._error(FrameDecodeError("framing", f"no delimiter within {MAX_FRAME} bytes"))
                    buf.clear()
                    self._skipping = True
            if z < 0:
                break
            if self._skipping:
                self._skipping = False
            elif buf:
                try:
                    out.append(decode_message(buf))
                except FrameDecodeError as exc:
                    self._error(exc)
                buf.clear()
            start = z + 1
        return out

    def _error(self, exc: FrameDecodeError) -> None:
        self.errors[exc.kind] += 1
        self.last_error = str(exc)

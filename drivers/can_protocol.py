"""The bridge protocol on CAN: frame identifiers, layouts, encoders, decoders and the per-cycle
assemblers (docs/bridge-protocol.md; deploy/bridge.dbc describes the same frames).

All multi-bit fields are little-endian (Intel) bit fields, as the DBC gives them. Classic CAN,
11-bit identifiers, per 1 ms cycle:

* host → bridge: ``CMD_V345`` then ``CMD_V012`` (6 bytes each: seq, [enable], three 12-bit codes);
  ``CMD_V012`` closes the command set.
* bridge → host, in reply: ``FB_P012`` when seq % 4 == 0 or ``FB_P345`` when seq % 4 == 2 (seq and
  three 16-bit pressure codes), then ``FB_L345`` (seq and three 16-bit length codes), then
  ``FB_L012`` (seq, status flags, three length codes), which closes the feedback set.
* bridge → host every 10 ms: ``STATUS`` (heartbeat with counters); host → bridge at configure:
  ``CONFIG`` (watchdog time, protocol version), answered by ``STATUS`` and (v2) ``CONFIG_ACK``.

Protocol v2 (drivers/bridge_spec.py): ``CMD_V012`` carries the pump-run and dump-close outputs in
bits 9 and 10; the feedback of an odd seq (no pressure frame then) starts with ``FB_POWER`` (the
power byte, supply pressure and oil temperature codes), so that every cycle still has three frames.

With ``fd`` the command is one 12-byte frame ``CMD_FD`` and the feedback one 32-byte ``FB_FD``
carrying all six pressures (and, v2, the power unit) every cycle.

A corrupted frame never reaches software on a real bus (the controller checks CAN's CRC-15 and
sends an error frame); python-can delivers it as an error frame, which the driver counts.
"""

from __future__ import annotations

from . import bridge_spec as spec
from .messages import PROTOCOL_VERSION, Command, ConfigMessage, Feedback, StatusReport
from .wire import FrameDecodeError

__all__ = [
    "CONFIG_ID", "CMD_V345_ID", "CMD_V012_ID", "CMD_FD_ID", "FB_P012_ID", "FB_P345_ID", "FB_L345_ID",
    "FB_L012_ID", "FB_FD_ID", "STATUS_ID", "FB_POWER_ID", "CONFIG_ACK_ID", "HOST_IDS", "BRIDGE_IDS", "FRAME_LENGTHS", "STATUS_PERIOD_S",
    "pressure_group", "encode_command", "encode_feedback", "encode_status", "encode_config",
    "decode_status", "decode_config", "encode_config_ack", "decode_config_ack", "CommandAssembler", "FeedbackAssembler", "check_frame",
]

_F = spec.CAN_FRAMES
CONFIG_ID = _F["CONFIG"]["id"]
CMD_V345_ID = _F["CMD_V345"]["id"]
CMD_V012_ID = _F["CMD_V012"]["id"]
CMD_FD_ID = _F["CMD_FD"]["id"]
FB_P012_ID = _F["FB_P012"]["id"]
FB_P345_ID = _F["FB_P345"]["id"]
FB_L345_ID = _F["FB_L345"]["id"]
FB_L012_ID = _F["FB_L012"]["id"]
FB_FD_ID = _F["FB_FD"]["id"]
STATUS_ID = _F["STATUS"]["id"]
FB_POWER_ID = _F["FB_POWER"]["id"]
CONFIG_ACK_ID = _F["CONFIG_ACK"]["id"]

HOST_IDS = spec.can_ids("host")
BRIDGE_IDS = spec.can_ids("bridge")
FRAME_LENGTHS = {f["id"]: f["length"] for f in _F.values()}
STATUS_PERIOD_S = spec.STATUS_PERIOD_MS * 1e-3
M12 = 0xFFF
M16 = 0xFFFF


def _off(frame: str, field: str) -> int:
    return next(f[1] for f in _F[frame]["fields"] if f[0] == field)


# the fields v2 added, where the spec puts them
_PUMP, _DUMP = _off("CMD_V012", "pump_run"), _off("CMD_V012", "dump_close")
_FD_PUMP, _FD_DUMP = _off("CMD_FD", "pump_run"), _off("CMD_FD", "dump_close")
_PW_POWER, _PW_SUPPLY, _PW_OIL = (_off("FB_POWER", n) for n in ("power", "supply_pressure", "oil_temperature"))
_FD_POWER, _FD_SUPPLY, _FD_OIL = (_off("FB_FD", n) for n in ("power", "supply_pressure", "oil_temperature"))
_FD_PAD = _off("FB_FD", "reserved")
_V012_RESERVED, _FD_RESERVED = _off("CMD_V012", "reserved"), _off("CMD_FD", "reserved")


def power_frame(seq: int) -> bool:
    """v2, classic CAN: an ``FB_POWER`` frame opens the feedback of ``seq`` (the odd ones)."""
    return bool(seq & 1)


def pressure_group(seq: int) -> int:
    """Which pressure frame follows the command of ``seq`` on classic CAN: 0 (legs 0-2),
    1 (legs 3-5), or -1 (none)."""
    r = seq & 3
    return 0 if r == 0 else (1 if r == 2 else -1)


def check_frame(can_id: int, data: bytes | bytearray, direction: frozenset[int]) -> None:
    """FrameDecodeError unless ``can_id`` is one of ``direction``'s and the length is right."""
    n = FRAME_LENGTHS.get(can_id)
    if n is None or can_id not in direction:
        raise FrameDecodeError("id", f"unexpected CAN id 0x{can_id:03X}")
    if len(data) != n:
        raise FrameDecodeError("length", f"CAN id 0x{can_id:03X}: {len(data)} data bytes, expected {n}")


def _pack3(seq: int, mid: int, codes: list[int], base: int, width: int, shift0: int) -> int:
    mask = (1 << width) - 1
    v = (seq & 0xFF) | (mid << 8)
    for k in range(3):
        v |= (codes[base + k] & mask) << (shift0 + k * width)
    return v


# ---- encoders -----------------------------------------------------------------------------------
def encode_command(cmd: Command, fd: bool = False) -> list[tuple[int, bytes]]:
    """The frames of one command, in send order."""
    c = cmd.codes
    if fd:
        v = (cmd.seq & 0xFF) | ((1 if cmd.enable else 0) << 8) | (bool(cmd.pump_run) << _FD_PUMP) | (
            bool(cmd.dump_close) << _FD_DUMP)
        for k in range(6):
            v |= (c[k] & M12) << (16 + 12 * k)
        return [(CMD_FD_ID, v.to_bytes(12, "little"))]
    mid = (1 if cmd.enable else 0) | (bool(cmd.pump_run) << (_PUMP - 8)) | (bool(cmd.dump_close) << (_DUMP - 8))
    return [(CMD_V345_ID, _pack3(cmd.seq, 0, c, 3, 12, 12).to_bytes(6, "little")),
            (CMD_V012_ID, _pack3(cmd.seq, mid, c, 0, 12, 12).to_bytes(6, "little"))]


def encode_feedback(fb: Feedback, fd: bool = False) -> list[tuple[int, bytes]]:
    """The frames of one feedback set, in send order (the pressure group follows ``fb.seq``; the
    power unit's fields are sent when ``fb.version`` is 2)."""
    lc, pc = fb.length_codes, fb.pressure_codes
    v2 = fb.version >= 2
    if fd:
        v = (fb.seq & 0xFF) | ((fb.flags & 0xFF) << 8)
        for k in range(6):
            v |= (lc[k] & M16) << (16 + 16 * k)
            v |= (pc[k] & M16) << (112 + 16 * k)
        if v2:
            v |= (fb.power & 0xFF) << _FD_POWER | (fb.supply_code & M16) << _FD_SUPPLY | (fb.oil_code & M16) << _FD_OIL
        return [(FB_FD_ID, v.to_bytes(32, "little"))]
    frames = []
    if v2 and power_frame(fb.seq):
        v = (fb.seq & 0xFF) | (fb.power & 0xFF) << _PW_POWER | (fb.supply_code & M16) << _PW_SUPPLY | (
            fb.oil_code & M16) << _PW_OIL
        frames.append((FB_POWER_ID, v.to_bytes(_F["FB_POWER"]["length"], "little")))
    g = pressure_group(fb.seq)
    if g >= 0:
        frames.append((FB_P012_ID if g == 0 else FB_P345_ID, _pack3(fb.seq, 0, pc, 3 * g, 16, 8).to_bytes(7, "little")))
    frames.append((FB_L345_ID, _pack3(fb.seq, 0, lc, 3, 16, 8).to_bytes(7, "little")))
    frames.append((FB_L012_ID, _pack3(fb.seq, fb.flags & 0xFF, lc, 0, 16, 16).to_bytes(8, "little")))
    return frames


def encode_status(st: StatusReport) -> tuple[int, bytes]:
    v = ((st.counter & 0xFF) | (st.flags & 0xFF) << 8 | (st.commands_received & 0xFF) << 16
         | (st.frame_errors & 0xFF) << 24 | (st.watchdog_trips & 0xFF) << 32 | (st.last_cmd_seq & 0xFF) << 40
         | (st.watchdog_ms_x10 & M16) << 48)
    return STATUS_ID, v.to_bytes(8, "little")


def encode_config_ack(st: StatusReport, refused: bool = False) -> tuple[int, bytes]:
    """v2: the answer to a CONFIG: the watchdog time and the version the bridge now speaks."""
    v = (st.watchdog_ms_x10 & M16) | (st.version & 0xFF) << 16 | (1 if refused else 0) << 24
    return CONFIG_ACK_ID, v.to_bytes(_F["CONFIG_ACK"]["length"], "little")


def decode_config_ack(data: bytes | bytearray) -> tuple[int, int, bool]:
    """(watchdog_ms_x10, version, refused) of a CONFIG_ACK."""
    check_frame(CONFIG_ACK_ID, data, BRIDGE_IDS)
    v = int.from_bytes(data, "little")
    if v >> 25:
        raise FrameDecodeError("value", f"CAN id 0x{CONFIG_ACK_ID:03X}: reserved bits set")
    return v & M16, (v >> 16) & 0xFF, bool((v >> 24) & 1)


def encode_config(cfg: ConfigMessage) -> tuple[int, bytes]:
    v = (cfg.watchdog_ms_x10 & M16) | (cfg.version & 0xFF) << 16
    return CONFIG_ID, v.to_bytes(4, "little")


# ---- decoders -----------------------------------------------------------------------------------
def decode_status(data: bytes | bytearray, out: StatusReport | None = None) -> StatusReport:
    check_frame(STATUS_ID, data, BRIDGE_IDS)
    v = int.from_bytes(data, "little")
    st = out if out is not None else StatusReport()
    st.counter, st.flags = v & 0xFF, (v >> 8) & 0xFF
    st.commands_received, st.frame_errors = (v >> 16) & 0xFF, (v >> 24) & 0xFF
    st.watchdog_trips, st.last_cmd_seq = (v >> 32) & 0xFF, (v >> 40) & 0xFF
    st.watchdog_ms_x10 = (v >> 48) & M16
    if out is None:    # not carried in STATUS on CAN: a decoder that keeps the status has CONFIG_ACK's
        st.version = PROTOCOL_VERSION
    return st


def decode_config(data: bytes | bytearray) -> ConfigMessage:
    check_frame(CONFIG_ID, data, HOST_IDS)
    v = int.from_bytes(data, "little")
    if v >> 24:
        raise FrameDecodeError("value", f"CAN id 0x{CONFIG_ID:03X}: reserved byte is {v >> 24}, expected 0")
    return ConfigMessage(v & M16, (v >> 16) & 0xFF)


def _unpack3(v: int, out: list[int], base: int, width: int, shift0: int) -> None:
    mask = (1 << width) - 1
    for k in range(3):
        out[base + k] = (v >> (shift0 + k * width)) & mask


class _SetAssembler:
    """Sequence bookkeeping of a two-frame set: the first frame opens it, the closing frame with the
    same seq completes it. A repeated closing frame is a duplicate; anything else breaks the set."""

    def __init__(self) -> None:
        self._pending = -1
        self._done = -1
        self.incomplete = 0
        self.duplicates = 0

    def _open(self, seq: int) -> None:
        if self._pending >= 0 and self._pending != seq:
            self.incomplete += 1
        self._pending = seq

    def _close(self, seq: int) -> bool:
        if self._pending == seq:
            self._pending = -1
            self._done = seq
            return True
        if seq == self._done:
            self.duplicates += 1
        else:
            self.incomplete += 1
            self._pending = -1
        return False


class CommandAssembler(_SetAssembler):
    """Bridge side: collects the frames of one command; ``feed`` returns True when ``cmd`` holds a
    complete, consistent command. ``incomplete`` counts sets that were broken off."""

    def __init__(self) -> None:
        super().__init__()
        self.cmd = Command()
        self._part = [0] * 6

    def feed(self, can_id: int, data: bytes | bytearray) -> bool:
        check_frame(can_id, data, HOST_IDS)
        if can_id == CONFIG_ID:
            return False
        v = int.from_bytes(data, "little")
        seq = v & 0xFF
        cmd = self.cmd
        if can_id == CMD_FD_ID:
            if (v >> _FD_RESERVED) & 0x1F or v >> 88:
                raise FrameDecodeError("value", f"CAN id 0x{can_id:03X}: reserved bits set")
            for k in range(6):
                cmd.codes[k] = (v >> (16 + 12 * k)) & M12
            cmd.seq, cmd.enable = seq, bool((v >> 8) & 1)
            cmd.pump_run, cmd.dump_close = bool((v >> _FD_PUMP) & 1), bool((v >> _FD_DUMP) & 1)
            return True
        if (v >> _V012_RESERVED) & 1 or (can_id == CMD_V345_ID and (v >> 8) & 0x7):
            raise FrameDecodeError("value", f"CAN id 0x{can_id:03X}: reserved bits set")
        if can_id == CMD_V345_ID:
            self._open(seq)
            _unpack3(v, self._part, 3, 12, 12)
            return False
        if not self._close(seq):     # CMD_V012 closes the set
            return False
        _unpack3(v, self._part, 0, 12, 12)
        cmd.codes[:] = self._part
        cmd.seq, cmd.enable = seq, bool((v >> 8) & 1)
        cmd.pump_run, cmd.dump_close = bool((v >> _PUMP) & 1), bool((v >> _DUMP) & 1)
        return True


class FeedbackAssembler(_SetAssembler):
    """Host side: collects the frames of one feedback set; ``feed`` returns True when ``fb`` holds
    a complete one. Pressure codes are kept from the newest pressure frame of each group, the power
    unit's from the newest ``FB_POWER`` (v2). ``incomplete`` counts sets broken off; ``status``
    holds the newest heartbeat (its ``version`` the newest CONFIG_ACK's, 0 before one) and
    ``status_new`` is set when one arrives. ``version``: the protocol the host configured (the
    feedback's, for the power fields of FB_FD)."""

    def __init__(self, version: int = PROTOCOL_VERSION) -> None:
        super().__init__()
        self.fb = Feedback(version=version)
        self.version = version
        self._part = [0] * 6
        self.status = StatusReport(version=0)
        self.status_new = False
        self.config_refused = False

    def feed(self, can_id: int, data: bytes | bytearray) -> bool:
        if can_id == STATUS_ID:
            decode_status(data, self.status)
            self.status_new = True
            return False
        if can_id == CONFIG_ACK_ID:
            self.status.watchdog_ms_x10, self.status.version, self.config_refused = decode_config_ack(data)
            self.status_new = True
            return False
        check_frame(can_id, data, BRIDGE_IDS)
        v = int.from_bytes(data, "little")
        seq = v & 0xFF
        fb = self.fb
        if can_id == FB_FD_ID:
            if v >> (_FD_PAD if self.version >= 2 else _FD_POWER):
                raise FrameDecodeError("value", f"CAN id 0x{can_id:03X}: padding bytes are not zero")
            for k in range(6):
                fb.length_codes[k] = (v >> (16 + 16 * k)) & M16
                fb.pressure_codes[k] = (v >> (112 + 16 * k)) & M16
            fb.seq, fb.flags, fb.pressures_seq = seq, (v >> 8) & 0xFF, seq
            if self.version >= 2:
                fb.power, fb.supply_code, fb.oil_code = (v >> _FD_POWER) & 0xFF, (v >> _FD_SUPPLY) & M16, (
                    v >> _FD_OIL) & M16
                fb.power_seq = seq
            return True
        if can_id == FB_POWER_ID:
            if not power_frame(seq):
                raise FrameDecodeError("value", f"CAN id 0x{can_id:03X}: the power frame is not sent with seq {seq}")
            fb.power, fb.supply_code, fb.oil_code = (v >> _PW_POWER) & 0xFF, (v >> _PW_SUPPLY) & M16, (
                v >> _PW_OIL) & M16
            fb.power_seq = seq
            return False
        if can_id == FB_P012_ID or can_id == FB_P345_ID:
            g = 0 if can_id == FB_P012_ID else 1
            if pressure_group(seq) != g:
                raise FrameDecodeError("value", f"CAN id 0x{can_id:03X}: pressure group {g} is not sent with seq {seq}")
            _unpack3(v, fb.pressure_codes, 3 * g, 16, 8)
            fb.pressures_seq = seq
            return False
        if can_id == FB_L345_ID:
            self._open(seq)
            _unpack3(v, self._part, 3, 16, 8)
            return False
        if not self._close(seq):     # FB_L012 closes the set
            return False
        _unpack3(v, self._part, 0, 16, 16)
        fb.length_codes[:] = self._part
        fb.seq, fb.flags = seq, (v >> 8) & 0xFF
        return True

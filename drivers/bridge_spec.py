"""The bridge protocol's one definition (docs/bridge-protocol.md): identifiers, frame and message
layouts, code widths and flag bits, for the host (``drivers/``) and the firmware (``firmware/``).

``drivers/can_protocol.py``, ``drivers/serial_protocol.py`` and ``drivers/messages.py`` take their
constants from here; ``firmware/tools/gen_protocol.py`` writes ``firmware/src/bridge_proto.h``
from it (``tests/test_firmware_protocol.py`` checks that the checked-in header is current and that
the Python codecs put every field where this says).

A CAN frame's fields are ``(name, bit offset, width)`` or, for an array, ``(name, bit offset,
width, count, first index)``: element ``k`` (``first + k``) at ``offset + k*width``, little-endian
(Intel) bit fields. Fields named ``reserved…`` must be zero. A serial message's fields are
``(name, type)`` or ``(name, type, count)``, little-endian, after the type byte.

Versions: each frame and message names the protocol version it appeared in (``since``), and a
field added to an older frame names its own (``field_since``): in an older version that field is
reserved (must be zero). A new version adds frames here with its number and raises
``PROTOCOL_VERSION``. The host asks for a version in its CONFIG (``driver.protocol_version``); a
bridge speaks every version of ``PROTOCOL_VERSIONS``, protocol v1 until a CONFIG asks for another,
and refuses (BRIDGE_FAULT, outputs off) a CONFIG of a version it does not speak. It confirms the
version it then speaks: in STATUS on serial, in CONFIG_ACK on CAN (whose STATUS has no room).

v2 (issue 24) adds the hydraulic power unit: two digital outputs in every command (``PUMP_RUN``;
``DUMP_CLOSE``, the dump valve's solenoid, energised = closed, so that a de-energised valve is open
and fails safe), the safety chain's six digital inputs and the outputs as driven (``POWER_BITS``)
and two analog inputs (supply pressure, oil temperature) in the feedback. The bridge's own rule:
its watchdog and its shutdown path de-energise both outputs (pump off, dump valve open) with the
amplifier enable, before they null the valve codes.
"""

from __future__ import annotations

__all__ = ["PROTOCOL_VERSION", "PROTOCOL_VERSIONS", "POWER_BITS", "CMD_FLAGS_SINCE", "WIRE_DAC_BITS", "WIRE_ADC_BITS", "STATUS_PERIOD_MS", "SERIAL_MAX_FRAME",
           "CMD_FLAGS", "STATUS_FLAGS", "CAN_FRAMES", "SERIAL_MESSAGES", "SERIAL_TYPE_SIZES", "VALVES"]

PROTOCOL_VERSION = 2      # the newest
PROTOCOL_VERSIONS = (1, 2)  # what a bridge speaks (protocol v1 from power-up until a CONFIG asks)
VALVES = 6               # valves, lengths and pressures per rig
WIRE_DAC_BITS = 12       # width of a valve code on the wire
WIRE_ADC_BITS = 16       # width of a length or pressure code on the wire
STATUS_PERIOD_MS = 10    # the bridge's heartbeat period
SERIAL_MAX_FRAME = 64    # longest COBS frame (without delimiter); a longer run is garbage

# command flags (bit numbers; on CAN bit k is the frame's bit 8 + k), and the version of each
CMD_FLAGS = {"ENABLE": 0, "PUMP_RUN": 1, "DUMP_CLOSE": 2}
CMD_FLAGS_SINCE = {"ENABLE": 1, "PUMP_RUN": 2, "DUMP_CLOSE": 2}
# the v2 feedback's power byte (bit numbers): bits 0-5 the inputs, each set when its contact is in
# the healthy state (rtctl.driver.PowerInput: a broken wire reads unsafe); bits 6-7 the two outputs
# as the bridge drives them now (after its watchdog or shutdown: both clear)
POWER_BITS = {"ESTOP_LOOP_CLOSED": 0, "GATE_CLOSED": 1, "RUN_KEY": 2, "PUMP_RUNNING": 3, "FILTER_OK": 4,
              "OIL_TEMP_OK": 5, "OUT_PUMP_RUN": 6, "OUT_DUMP_CLOSED": 7}
# feedback / status flags (bit numbers): bits 0-4 are rtctl.driver.Status, bit 7 the e-stop input
STATUS_FLAGS = {"VALVES_ENABLED": 0, "BRIDGE_WATCHDOG": 1, "SUPPLY_LOW": 2, "SENSOR_FAULT": 3, "BRIDGE_FAULT": 4,
                "ESTOP": 7}

# name: id, direction ("host": host → bridge), data bytes, protocol version, fields
CAN_FRAMES: dict[str, dict] = {
    "CONFIG": {"id": 0x070, "dir": "host", "length": 4, "since": 1,
               "fields": [("watchdog_ms_x10", 0, 16), ("version", 16, 8), ("reserved", 24, 8)]},
    "CMD_V345": {"id": 0x080, "dir": "host", "length": 6, "since": 1,
                 "fields": [("seq", 0, 8), ("reserved", 8, 4), ("code", 12, 12, 3, 3)]},
    "CMD_V012": {"id": 0x081, "dir": "host", "length": 6, "since": 1,
                 "fields": [("seq", 0, 8), ("enable", 8, 1), ("pump_run", 9, 1), ("dump_close", 10, 1),
                            ("reserved", 11, 1), ("code", 12, 12, 3, 0)],
                 "field_since": {"pump_run": 2, "dump_close": 2}},
    "CMD_FD": {"id": 0x088, "dir": "host", "length": 12, "since": 1,
               "fields": [("seq", 0, 8), ("enable", 8, 1), ("pump_run", 9, 1), ("dump_close", 10, 1),
                          ("reserved", 11, 5), ("code", 16, 12, 6, 0), ("reserved_tail", 88, 8)],
               "field_since": {"pump_run": 2, "dump_close": 2}},
    "FB_P012": {"id": 0x100, "dir": "bridge", "length": 7, "since": 1,
                "fields": [("seq", 0, 8), ("pressure", 8, 16, 3, 0)]},
    "FB_P345": {"id": 0x101, "dir": "bridge", "length": 7, "since": 1,
                "fields": [("seq", 0, 8), ("pressure", 8, 16, 3, 3)]},
    "FB_L345": {"id": 0x102, "dir": "bridge", "length": 7, "since": 1,
                "fields": [("seq", 0, 8), ("length", 8, 16, 3, 3)]},
    "FB_L012": {"id": 0x103, "dir": "bridge", "length": 8, "since": 1,
                "fields": [("seq", 0, 8), ("flags", 8, 8), ("length", 16, 16, 3, 0)]},
    # v2, classic CAN: after the command of an odd seq (no pressure frame then), before FB_L345
    "FB_POWER": {"id": 0x104, "dir": "bridge", "length": 6, "since": 2,
                 "fields": [("seq", 0, 8), ("power", 8, 8), ("supply_pressure", 16, 16), ("oil_temperature", 32, 16)]},
    "FB_FD": {"id": 0x108, "dir": "bridge", "length": 32, "since": 1,
              "fields": [("seq", 0, 8), ("flags", 8, 8), ("length", 16, 16, 6, 0), ("pressure", 112, 16, 6, 0),
                         ("power", 208, 8), ("supply_pressure", 216, 16), ("oil_temperature", 232, 16),
                         ("reserved", 248, 8)],
              "field_since": {"power": 2, "supply_pressure": 2, "oil_temperature": 2}},
    "STATUS": {"id": 0x1F0, "dir": "bridge", "length": 8, "since": 1,
               "fields": [("counter", 0, 8), ("flags", 8, 8), ("commands_received", 16, 8), ("frame_errors", 24, 8),
                          ("watchdog_trips", 32, 8), ("last_cmd_seq", 40, 8), ("watchdog_ms_x10", 48, 16)]},
    # v2: the answer to every CONFIG (after its STATUS): the version the bridge speaks from now on
    "CONFIG_ACK": {"id": 0x1F1, "dir": "bridge", "length": 4, "since": 2,
                   "fields": [("watchdog_ms_x10", 0, 16), ("version", 16, 8), ("refused", 24, 1), ("reserved", 25, 7)]},
}

SERIAL_TYPE_SIZES = {"u8": 1, "u16": 2}

# name: type byte, direction, protocol version, fields after the type byte
SERIAL_MESSAGES: dict[str, dict] = {
    "COMMAND": {"type": 0x01, "dir": "host", "since": 1,
                "fields": [("seq", "u16"), ("flags", "u8"), ("code", "u16", 6)]},
    "FEEDBACK": {"type": 0x02, "dir": "bridge", "since": 1,
                 "fields": [("seq", "u16"), ("flags", "u8"), ("length", "u16", 6), ("pressure", "u16", 6)]},
    # v2: the feedback with the power unit (sent instead of FEEDBACK once v2 is configured)
    "FEEDBACK_V2": {"type": 0x05, "dir": "bridge", "since": 2,
                    "fields": [("seq", "u16"), ("flags", "u8"), ("length", "u16", 6), ("pressure", "u16", 6),
                               ("power", "u8"), ("supply_pressure", "u16"), ("oil_temperature", "u16")]},
    "STATUS": {"type": 0x03, "dir": "bridge", "since": 1,
               "fields": [("counter", "u16"), ("flags", "u8"), ("commands_received", "u16"), ("frame_errors", "u16"),
                          ("watchdog_trips", "u16"), ("last_cmd_seq", "u16"), ("watchdog_ms_x10", "u16"),
                          ("version", "u8")]},
    "CONFIG": {"type": 0x04, "dir": "host", "since": 1,
               "fields": [("watchdog_ms_x10", "u16"), ("version", "u8")]},
}


def serial_struct_format(name: str) -> str:
    """The ``struct`` format of a serial message, type byte included (``<B…``)."""
    out = "<B"
    for f in SERIAL_MESSAGES[name]["fields"]:
        code = {"u8": "B", "u16": "H"}[f[1]]
        out += (str(f[2]) if len(f) > 2 else "") + code
    return out


def serial_body_size(name: str) -> int:
    """Bytes of a serial message's body: the type byte and the fields (without the CRC)."""
    return 1 + sum(SERIAL_TYPE_SIZES[f[1]] * (f[2] if len(f) > 2 else 1) for f in SERIAL_MESSAGES[name]["fields"])


def field_since(frame: dict, name: str) -> int:
    """The protocol version a frame's field appeared in (the frame's own, unless it came later)."""
    return frame.get("field_since", {}).get(name, frame["since"])


def can_ids(direction: str) -> frozenset[int]:
    return frozenset(f["id"] for f in CAN_FRAMES.values() if f["dir"] == direction)

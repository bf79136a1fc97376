"""The DBC of the CAN bridge protocol for one rig, built with cantools' database API.

``dbc_string(config)`` describes every frame of drivers/can_protocol.py with the rig's own scaling
(valve current from ``valve.rated_current_ma`` and ``sensors.dac_bits``, lengths from
``sensors.length_*``, pressures from ``sensors.pressure_*``, drivers/scaling.py), each frame's cycle
time (``GenMsgCycleTime``, ms, from ``executive.period_s``) so that SavvyCAN and cantools show rates,
and the bus bitrate (``Baudrate``; ``BusType`` CAN FD when ``driver.can.fd``). The signals are the raw
codes on the wire: ``driver.scaling`` corrections (offsets, polarity) are applied on the host and are
not part of the frames. ``rtctl dbc --config FILE`` writes it; deploy/bridge.dbc is the one for the
default rig.
"""

from __future__ import annotations

from cantools.database import Database, Message, Signal
from cantools.database.can.bus import Bus
from cantools.database.can.formats.dbc import DbcAttribute, DbcAttributeDefinition, DbcSpecifics
from cantools.database.can.node import Node
from cantools.database.conversion import BaseConversion

from . import bridge_spec as spec
from . import can_protocol as cp
from .messages import PROTOCOL_VERSION
from .scaling import Scaling

__all__ = ["build_database", "dbc_string"]

HOST, BRIDGE = "HOST", "BRIDGE"
#: classic CAN: a pressure frame follows every other command, each group every 4th (cp.pressure_group)
PRESSURE_EVERY = 4
#: v2, classic CAN: FB_POWER follows every odd command (cp.power_frame)
POWER_EVERY = 2

_VFRAMEFORMAT = DbcAttributeDefinition(
    "VFrameFormat", default_value="StandardCAN", kind="BO_", type_name="ENUM",
    choices=["StandardCAN", "ExtendedCAN", *["reserved"] * 12, "StandardCAN_FD", "ExtendedCAN_FD"])
_BUSTYPE = DbcAttributeDefinition("BusType", default_value="CAN", type_name="STRING")

_COMMENTS = {
    cp.CONFIG_ID: "host to bridge at configure, every 50 ms until a STATUS echoes it: hardware watchdog time "
                  "and protocol version",
    cp.CMD_V345_ID: "host to bridge every cycle, first: D/A codes of valves 3-5",
    cp.CMD_V012_ID: "host to bridge every cycle, closes the command: amplifier enable, (v2) pump run and dump valve "
                    "closed (its solenoid energised; 0 = open, fail safe), and D/A codes of valves 0-2",
    cp.CMD_FD_ID: "CAN FD only: the whole command in one frame, every cycle",
    cp.FB_POWER_ID: "v2, bridge to host when seq is odd, before FB_L345: the power byte (bits 0-5 the inputs e-stop "
                    "loop closed, gate closed, run key, pump running, filter ok, oil temperature ok, each set when "
                    "healthy; bits 6-7 the outputs pump run, dump closed as driven), supply pressure, oil temperature",
    cp.CONFIG_ACK_ID: "v2, bridge to host after the STATUS that answers a CONFIG: the version spoken from now on",
    cp.FB_P012_ID: "bridge to host when seq % 4 == 0: load pressures of legs 0-2",
    cp.FB_P345_ID: "bridge to host when seq % 4 == 2: load pressures of legs 3-5",
    cp.FB_L345_ID: "bridge to host in reply to each command: lengths of legs 3-5",
    cp.FB_L012_ID: "bridge to host, closes the feedback: status flags (bit 0 valves enabled, 1 bridge watchdog, "
                   "2 supply low, 3 sensor fault, 4 bridge fault, 7 e-stop) and lengths of legs 0-2",
    cp.FB_FD_ID: "CAN FD only: the whole feedback in one frame, all pressures every cycle",
    cp.STATUS_ID: "bridge to host every 10 ms (heartbeat) and in reply to CONFIG; counters wrap at 8 bits",
}


def _signal(name: str, start: int, width: int, receiver: str, *, lsb: float = 1.0, offset: float = 0.0,
            top_code: int | None = None, unit: str = "") -> Signal:
    """A ``width``-bit little-endian unsigned code c at bit ``start``: value = offset + c * lsb, over codes
    0 .. top_code (default: all the field holds)."""
    top = (1 << width) - 1 if top_code is None else top_code
    return Signal(name, start, width, byte_order="little_endian", is_signed=False,
                  conversion=BaseConversion.factory(scale=lsb, offset=offset), minimum=offset,
                  maximum=offset + top * lsb, unit=unit or None, receivers=[receiver])


def build_database(config) -> Database:
    """The cantools Database of the bridge protocol for the rig ``config`` (a RigConfig)."""
    sc = Scaling.from_config(config, corrections=False)
    cc = config.driver.can
    period_ms = config.executive.period_s * 1e3

    def valve(k: int, start: int) -> Signal:   # bipolar: code dac_half is 0 mA
        return _signal(f"valve{k}_current", start, 12, BRIDGE, lsb=sc.current_lsb_ma,
                       offset=-sc.dac_half * sc.current_lsb_ma, top_code=sc.dac_top, unit="mA")

    def length(k: int, start: int) -> Signal:  # unipolar from length_min_m
        return _signal(f"leg{k}_length", start, 16, HOST, lsb=sc.length_lsb_m, offset=sc.length_min_m,
                       top_code=sc.length_top, unit="m")

    def pressure(k: int, start: int) -> Signal:   # bipolar: code pressure_half is 0 Pa
        return _signal(f"leg{k}_load_pressure", start, 16, HOST, lsb=sc.pressure_lsb_pa,
                       offset=-sc.pressure_half * sc.pressure_lsb_pa, top_code=sc.pressure_top, unit="Pa")

    def seq(receiver: str) -> Signal:
        return _signal("seq", 0, 8, receiver)

    def flags() -> Signal:
        return _signal("status_flags", 8, 8, HOST)

    def watchdog(start: int, receiver: str) -> Signal:
        return _signal("watchdog_time", start, 16, receiver, lsb=0.1, unit="ms")

    def outputs(first: int) -> list[Signal]:   # v2: the power unit's outputs in the command
        return [_signal("pump_run", first, 1, BRIDGE), _signal("dump_close", first + 1, 1, BRIDGE)]

    def power(start: int) -> list[Signal]:    # v2: the power byte's bits, supply pressure, oil temperature
        bits = [_signal(name.lower(), start + b, 1, HOST) for name, b in spec.POWER_BITS.items()]
        return [*bits, _signal("supply_pressure", start + 8, 16, HOST, lsb=sc.supply_lsb_pa, top_code=sc.pressure_top,
                               unit="Pa"),
                _signal("oil_temperature", start + 24, 16, HOST, lsb=sc.oil_lsb_c, offset=sc.oil_min_c,
                        top_code=sc.pressure_top, unit="degC")]

    every = max(1, round(period_ms))
    frames = [
        (cp.CONFIG_ID, "CONFIG", HOST, None,
         [watchdog(0, BRIDGE), _signal("protocol_version", 16, 8, BRIDGE)]),
        (cp.CMD_V345_ID, "CMD_V345", HOST, every, [seq(BRIDGE), *(valve(k, 12 + 12 * (k - 3)) for k in (3, 4, 5))]),
        (cp.CMD_V012_ID, "CMD_V012", HOST, every,
         [seq(BRIDGE), _signal("enable", 8, 1, BRIDGE), *outputs(9), *(valve(k, 12 + 12 * k) for k in (0, 1, 2))]),
        (cp.CMD_FD_ID, "CMD_FD", HOST, every,
         [seq(BRIDGE), _signal("enable", 8, 1, BRIDGE), *outputs(9), *(valve(k, 16 + 12 * k) for k in range(6))]),
        (cp.FB_P012_ID, "FB_P012", BRIDGE, max(1, round(PRESSURE_EVERY * period_ms)),
         [seq(HOST), *(pressure(k, 8 + 16 * k) for k in (0, 1, 2))]),
        (cp.FB_P345_ID, "FB_P345", BRIDGE, max(1, round(PRESSURE_EVERY * period_ms)),
         [seq(HOST), *(pressure(k, 8 + 16 * (k - 3)) for k in (3, 4, 5))]),
        (cp.FB_L345_ID, "FB_L345", BRIDGE, every, [seq(HOST), *(length(k, 8 + 16 * (k - 3)) for k in (3, 4, 5))]),
        (cp.FB_L012_ID, "FB_L012", BRIDGE, every, [seq(HOST), flags(), *(length(k, 16 + 16 * k) for k in (0, 1, 2))]),
        (cp.FB_POWER_ID, "FB_POWER", BRIDGE, max(1, round(POWER_EVERY * period_ms)), [seq(HOST), *power(8)]),
        (cp.FB_FD_ID, "FB_FD", BRIDGE, every,
         [seq(HOST), flags(), *(length(k, 16 + 16 * k) for k in range(6)),
          *(pressure(k, 112 + 16 * k) for k in range(6)), *power(208)]),
        (cp.STATUS_ID, "STATUS", BRIDGE, round(cp.STATUS_PERIOD_S * 1e3),
         [_signal("counter", 0, 8, HOST), flags(), _signal("commands_received", 16, 8, HOST),
          _signal("frame_errors", 24, 8, HOST), _signal("watchdog_trips", 32, 8, HOST), _signal("last_cmd_seq", 40, 8, HOST),
          watchdog(48, HOST)]),
        (cp.CONFIG_ACK_ID, "CONFIG_ACK", BRIDGE, None,
         [watchdog(0, HOST), _signal("protocol_version", 16, 8, HOST), _signal("refused", 24, 1, HOST)]),
    ]
    messages = [
        Message(frame_id=fid, name=name, length=cp.FRAME_LENGTHS[fid], signals=signals, senders=[sender],
                cycle_time=cycle, is_fd=fid in (cp.CMD_FD_ID, cp.FB_FD_ID), comment=_COMMENTS[fid], strict=True)
        for fid, name, sender, cycle, signals in frames
    ]
    bus_type = "CAN FD" if cc.fd else "CAN"
    specifics = DbcSpecifics(
        attributes={"BusType": DbcAttribute(bus_type, _BUSTYPE)},
        attribute_definitions={"BusType": _BUSTYPE, "VFrameFormat": _VFRAMEFORMAT})
    bus = Bus(config.rig_id, baudrate=cc.bitrate, fd_baudrate=cc.data_bitrate if cc.fd else None)
    return Database(messages=messages, nodes=[Node(HOST), Node(BRIDGE)], buses=[bus],
                    version=f"rtctl bridge protocol {PROTOCOL_VERSION}, rig {config.rig_id}", dbc_specifics=specifics)


def dbc_string(config) -> str:
    """The DBC text for the rig ``config`` (LF line ends, one final newline)."""
    return build_database(config).as_dbc_string().replace("\r\n", "\n").rstrip("\n") + "\n"

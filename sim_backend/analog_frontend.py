"""The rig's analog front end for the bridge firmware's linux build (firmware/board/linux): the
simulated plant in real time behind the firmware's D/A outputs, A/D inputs and digital inputs.

What answers the daemon on the wire is then the firmware's own code; this side only turns D/A codes
into valve currents, steps the plant, and turns its lengths and pressures into A/D codes, as the
boards and the transducers do. The messages are in firmware/board/linux/analog.h: a UNIX
SOCK_SEQPACKET socket, the firmware the client.

The plant is advanced as in sim_backend/bridge_emulator.py: to the present when messages arrive
(once for those that arrived together), holding the previous outputs; at rest until the first A/D sample (the first host command); with the
amplifiers disabled it gets the valves' true null (the blocking manifold). This process's own stalls
(a poll returning more than 1 ms late) are not rig time when ``stall_discount`` is on.

The power unit (protocol v2): the firmware's first power-outputs message hands the plant's pump and
dump valve to it (as sim_backend/bridge_emulator.py does at a v2 CONFIG; before, the rig's power unit
is not the bridge's); from then on every A/D answer carries the safety chain's contacts
(sim_backend/safety_chain.py) as board.h's input bits, and the supply pressure and oil temperature.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from drivers.scaling import Scaling

from rtctl.driver import PowerInput

from .bridge_faults import FAULT_MODES, WireFault
from .safety_chain import SafetyChain, analog_inputs

__all__ = ["AnalogFrontEnd", "IN_ESTOP", "IN_SUPPLY_LOW", "board_inputs"]

IN_ESTOP = 0x01        # board.h BOARD_IN_ESTOP (the loop is open)
IN_SUPPLY_LOW = 0x02   # board.h BOARD_IN_SUPPLY_LOW
#: board.h's contact bits (each set when healthy) for the PowerInput bits they carry
BOARD_CONTACTS = {PowerInput.GATE_CLOSED: 0x04, PowerInput.RUN_KEY: 0x08, PowerInput.PUMP_RUNNING: 0x10,
                  PowerInput.FILTER_OK: 0x20, PowerInput.OIL_TEMP_OK: 0x40}
STALL_DISCOUNT_S = 0.001
_STATE = struct.Struct("<c4B8I3B")
_OUTPUTS = struct.Struct("<cB6H")
_POWER = struct.Struct("<cBB")
_ADC = struct.Struct("<cB6H6H2H")


def board_inputs(power_inputs: int, supply_low: bool) -> int:
    """board.h's input bits for the six PowerInput bits ``power_inputs`` and the supply switch."""
    bits = (0 if power_inputs & PowerInput.ESTOP_LOOP_CLOSED else IN_ESTOP) | (IN_SUPPLY_LOW if supply_low else 0)
    for pi, b in BOARD_CONTACTS.items():
        if power_inputs & pi:
            bits |= b
    return bits
_FAULT = struct.Struct("<cBddddIB")


class AnalogFrontEnd:
    """Serves one firmware connection ``sock`` with ``plant`` (``step(currents_ma, dt_s)``,
    ``measure()``)."""

    def __init__(self, config, sock: socket.socket, plant, *, clock: Callable[[], float] = time.monotonic,
                 max_step_s: float = 0.05, stall_discount: bool = True) -> None:
        self.sock = sock
        self.plant = plant
        self.clock = clock
        self.max_step_s = max_step_s
        self.stall_discount = stall_discount
        self.scaling = s = Scaling.from_config(config, corrections=False)
        self.enabled = False                 # the amplifier enable output
        self.codes = [s.null_code] * 6       # the D/A codes
        self.currents_ma = np.zeros(6)       # what the V/I stages drive (0 when disabled)
        self.inputs = 0
        self.supply_low = False
        self.chain = SafetyChain()           # the contacts a test sets
        self.power_owned = False             # the firmware drives the power unit's outputs (v2)
        self.pump_run = False
        self.dump_closed = False
        self._power_plant = hasattr(plant, "set_power_outputs")
        self.samples = 0
        self.events: list[tuple[float, str]] = []
        self.stall_log: deque[tuple[float, float]] = deque(maxlen=4096)   # both processes' stalls
        self.max_stall_s = 0.0
        self.stalls = 0
        self.stalled_s = 0.0
        self.ready = False
        self.closed = False
        self.state: dict | None = None
        self._plant_t = clock()
        bias = getattr(getattr(plant, "truth", None), "valve_null_bias_ma", None)
        self._null = np.zeros(6) if bias is None else np.array(bias, dtype=float)
        sock.send(struct.pack("<cBBB", b"H", s.length_bits, s.pressure_bits, s.dac_bits))

    # ---- serving ----------------------------------------------------------------------------
    def poll(self, timeout_s: float) -> None:
        """Serve the firmware's messages arriving within ``timeout_s``, then advance the plant."""
        t0 = self.clock()
        ready = select.select([self.sock], [], [], max(timeout_s, 0.0))[0]
        over = self.clock() - t0 - timeout_s
        if over > self.max_stall_s:
            self.max_stall_s = over
        if over > STALL_DISCOUNT_S:
            self.stalls += 1
            self.stalled_s += over
            self.stall_log.append((t0 + timeout_s, over))
            if self.stall_discount:
                self._plant_t += over
        if ready:
            # one plant step for what arrived together (a command's outputs and its sample request
            # come microseconds apart): the plant is advanced to now, then the messages apply in order
            self._advance(self.clock())
            while not self.closed:
                try:
                    msg = self.sock.recv(256, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    break
                except OSError:
                    msg = b""
                if not msg:
                    self.closed = True       # the firmware is gone
                    break
                self._on(msg)
        else:
            self._advance(self.clock())

    def _on(self, msg: bytes) -> None:
        kind = msg[:1]
        if kind == b"S":
            if self.samples == 0:
                self._plant_t = self.clock()    # the plant starts with the host's first command
            self.samples += 1
            m = self.plant.measure()
            s = self.scaling
            lc = [s.length_to_code(x) for x in m.lengths_m]
            pc = [s.pressure_to_code(x) for x in m.load_pressures_pa]
            supply_pa, oil_c = analog_inputs(m)
            self.sock.send(_ADC.pack(b"A", self._inputs_now(), *lc, *pc, s.supply_to_code(supply_pa),
                                     s.oil_to_code(oil_c)))
        elif kind == b"O":
            _, en, *codes = _OUTPUTS.unpack(msg[:_OUTPUTS.size])
            self.enabled = bool(en)
            self.codes = codes
            s = self.scaling
            for k in range(6):
                self.currents_ma[k] = s.code_to_current(codes[k]) if self.enabled else 0.0
        elif kind == b"P":
            _, pump, dump = _POWER.unpack(msg[:_POWER.size])
            self.power_owned = True
            self.pump_run, self.dump_closed = bool(pump), bool(dump)
            if self._power_plant:
                self.plant.set_power_outputs(self.pump_run, self.dump_closed)
        elif kind == b"V":
            t, _, what = msg[1:].decode(errors="replace").partition(" ")
            self.events.append((float(t), what))
        elif kind == b"W":
            start, length = struct.unpack("<dd", msg[1:17])
            self.stall_log.append((start, length))
            self.max_stall_s = max(self.max_stall_s, length)
        elif kind == b"T":
            v = _STATE.unpack(msg[:_STATE.size])
            self.state = {"fw_enabled": bool(v[1]), "tripped": bool(v[2]), "armed": bool(v[3]),
                          "bridge_fault": bool(v[4]), "commands": v[5], "watchdog_trips": v[6],
                          "frame_errors": v[7], "frames_sent": v[8], "fw_stalls": v[9],
                          "fw_stalled_s": v[10] * 1e-6, "fw_max_stall_s": v[11] * 1e-6, "watchdog_s": v[12] * 1e-6,
                          "version": v[13], "fw_pump_run": bool(v[14]), "fw_dump_closed": bool(v[15])}
        elif kind == b"R":
            self.ready = True

    def _advance(self, now: float) -> None:
        dt = now - self._plant_t
        if dt <= 0.0:
            return
        self._plant_t = now
        if self.samples == 0:
            return           # at rest until the host's first command (as the emulator)
        self.plant.step(self.currents_ma if self.enabled else self._null, min(dt, self.max_step_s))

    # ---- control ----------------------------------------------------------------------------
    def wait(self, what: Callable[[], bool], timeout_s: float) -> bool:
        t_end = self.clock() + timeout_s
        while not what() and not self.closed and self.clock() < t_end:
            self.poll(0.002)
        return what()

    def query(self, timeout_s: float = 3.0) -> dict | None:
        """The firmware's own state (counters, watchdog), or None if it does not answer."""
        self.state = None
        try:
            self.sock.send(b"Q")
        except OSError:
            return None
        self.wait(lambda: self.state is not None, timeout_s)
        return self.state

    def _inputs_now(self) -> int:
        """board.h's input bits now: the e-stop and supply switches, and (once the firmware drives
        the power unit) the chain's contacts with the plant's contactor and thermostat."""
        if self.power_owned:
            self.inputs = board_inputs(self.chain.inputs(self.plant, self.pump_run), self.supply_low)
        else:
            self.inputs = (IN_ESTOP if self.chain.estop else 0) | (IN_SUPPLY_LOW if self.supply_low else 0)
        return self.inputs

    def set_inputs(self, *, estop: bool | None = None, supply_low: bool | None = None, **contacts: bool) -> None:
        """Set the digital inputs (``contacts``: gate_closed, run_key, filter_ok) and tell the firmware."""
        if estop is not None:
            self.chain.estop = bool(estop)
        if supply_low is not None:
            self.supply_low = bool(supply_low)
        self.chain.set(**contacts)
        self._send(struct.pack("<cB", b"I", self._inputs_now()))

    def set_fault(self, fault: WireFault, *, from_now: bool = True) -> None:
        """Inject ``fault`` in the firmware's transport; its schedule counts from now, or from the
        host's first command."""
        self._send(_FAULT.pack(b"F", FAULT_MODES.index(fault.mode), fault.rate, fault.start_s,
                               min(fault.duration_s, 1e300), fault.delay_s, fault.seed & 0xFFFFFFFF,
                               1 if from_now else 0))

    def stop(self) -> None:
        self._send(b"X")

    def _send(self, msg: bytes) -> None:
        try:
            self.sock.send(msg)
        except OSError:
            self.closed = True

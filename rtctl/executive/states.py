"""Machine states and fault codes of the executive, modelled on motion-base host interfaces
(IDLE, ENGAGED, PARKING, FAULT; see shared/notes/field-notes.md)."""

from __future__ import annotations

import enum

__all__ = ["State", "Fault", "TRANSITIONS", "SENSOR_FAULTS", "DUMP_FAULTS"]


class State(enum.IntEnum):
    POWER_UP = 0   # driver up, waiting for plausible frames; valves disabled
    IDLE = 1       # valves at null and disabled, platform settled (or settling by leakage)
    ENGAGING = 2   # smooth rise to the neutral pose under velocity and acceleration limits
    ENGAGED = 3    # tracking the setpoint source
    PARKING = 4    # smooth descent to the settled position, then valves null and disabled
    FAULT = 5      # latched; controlled settle; left only by an explicit reset once the cause is gone
    PRESSURISING = 6    # pump run, then the dump valve closed, until the supply is ready (power unit)
    DEPRESSURISING = 7  # pump off, dump valve open, until the supply has discharged (after a park)


#: Allowed transitions (FAULT is reachable from every state).
TRANSITIONS: dict[State, frozenset[State]] = {
    State.POWER_UP: frozenset({State.IDLE, State.PRESSURISING, State.FAULT}),
    State.PRESSURISING: frozenset({State.IDLE, State.FAULT}),
    State.IDLE: frozenset({State.ENGAGING, State.PARKING, State.PRESSURISING, State.DEPRESSURISING,
                           State.FAULT}),  # PARKING: not settled
    State.ENGAGING: frozenset({State.ENGAGED, State.PARKING, State.FAULT}),
    State.ENGAGED: frozenset({State.PARKING, State.FAULT}),
    State.PARKING: frozenset({State.IDLE, State.DEPRESSURISING, State.FAULT}),
    State.DEPRESSURISING: frozenset({State.IDLE, State.FAULT}),
    State.FAULT: frozenset({State.IDLE, State.PRESSURISING}),
}


class Fault(enum.IntEnum):
    NONE = 0
    ESTOP = 1             # the e-stop input is active
    DRIVER = 2            # the driver failed or its error bucket filled
    STALE_FRAMES = 3      # too many consecutive reads without a fresh frame
    SENSOR_RANGE = 4      # a reading is not finite or sits at a rail of the transducer range
    SENSOR_RATE = 5       # a reading changed faster than any leg can move
    SENSOR_STUCK = 6      # a reading froze while its valve was commanded
    FK = 7                # forward kinematics did not converge
    HARD_LIMIT = 8        # a measured leg is beyond the stroke
    FOLLOWING_ERROR = 9   # |commanded - measured| leg length above its limit
    OVERRUN = 10          # too many consecutive loop overruns
    BRIDGE = 11           # the bridge reports a fault (its watchdog, supply low, a sensor input)
    TIMEOUT = 12          # ENGAGING or PARKING took too long
    CONTROLLER = 13       # the controller raised or returned a non-finite current
    REQUESTED = 14        # an operator or signal asked for a fault stop
    POWER_UP = 15         # no plausible frames within the power-up timeout
    ENVELOPE = 16         # a target beyond the reachable workspace (control.motion.envelope_action: fault)
    GATE_OPEN = 17        # the gate / door interlock opened while the valves drove the platform
    MAINTENANCE_KEY = 18  # the maintenance key left RUN while the valves drove the platform
    PUMP_TRIP = 19        # the pump contactor's feedback is missing while the pump is commanded
    SUPPLY_LOSS = 20      # the supply pressure fell below power_unit.supply_low_pa while driving (dump)
    OVER_TEMPERATURE = 21  # oil over temperature: the thermostat input or the analog reading (dump)
    ACT_RUNAWAY = 22      # a leg's speed or direction not explained by its valve command (dump)
    SUPPLY_NOT_READY = 23  # PRESSURISING did not reach power_unit.supply_ready_pa in time
    DUMP_VALVE = 24       # the dump valve was opened and the supply did not discharge
    SENSOR_PRESSURE = 25  # a load pressure reading disagrees with the 13-body model (flat, spiking, off)
    ACCUMULATOR = 26      # PRESSURISING charged the accumulator too fast: its gas precharge is low or lost


#: Faults after which the measured lengths cannot be trusted: the settle runs open loop.
SENSOR_FAULTS = frozenset({Fault.DRIVER, Fault.STALE_FRAMES, Fault.SENSOR_RANGE, Fault.SENSOR_RATE,
                           Fault.SENSOR_STUCK, Fault.FK, Fault.POWER_UP, Fault.SENSOR_PRESSURE})

#: Faults the valves cannot settle: the dump valve opens at once (the valves off), and the legs come
#: down on their descent orifices once the blocking manifold closes.
DUMP_FAULTS = frozenset({Fault.ACT_RUNAWAY, Fault.SUPPLY_LOSS, Fault.OVER_TEMPERATURE})

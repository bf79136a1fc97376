"""The fault campaign's cases: one small record per injected fault.

A case names its runner family (``virtual``: the simulated plant in-process, in virtual time;
``process``: ``rtctl serve`` and, over a bridge, ``rtctl bridge-sim`` as subprocesses), the
backends it runs on (the first is its default), how the fault is injected (``inject(handle)``,
called once at the injection time with the runner's handle: see :mod:`.virtual` and
:mod:`.process` for what a handle offers), the executive faults that are the expected detection
(empty: no fault is expected, the run ends with a PARK) and the safe end the checker requires.

Every case runs the same motion: :data:`MOTION`, a six-axis sum of sines faded in over 1 s, and is
injected :data:`INJECT_AFTER_S` after ENGAGED, with the legs moving at up to ~0.15 m/s.
"""

from __future__ import annotations

import math
import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rtctl.trajectory import SineComponent, SumOfSines

__all__ = ["Case", "CASES", "MOTION", "INJECT_AFTER_S", "motion", "select"]

#: (axis, amplitude m or rad, frequency Hz, phase rad) of the campaign's motion
MOTION = ((0, 0.08, 0.50, 0.0), (1, 0.05, 0.35, 1.0), (2, 0.04, 0.60, 2.0),
          (3, math.radians(4.0), 0.45, 0.5), (4, math.radians(3.0), 0.55, 1.5), (5, math.radians(3.0), 0.30, 2.5))
MOTION_RAMP_S = 1.0
#: seconds of motion (from ENGAGED) before the fault is injected
INJECT_AFTER_S = 2.5


def motion(duration_s: float, scale: float = 1.0) -> SumOfSines:
    """The campaign's multi-axis sine (m, rad) for ``duration_s`` seconds, amplitudes times ``scale``."""
    return SumOfSines([SineComponent(a, scale * amp, f, ph) for a, amp, f, ph in MOTION], duration_s,
                      ramp_s=MOTION_RAMP_S)


#: far beyond the workspace on every axis (m, rad): what a garbage host pose would ask
GARBAGE_POSE = (0.25, -0.25, 0.25, 0.3, -0.3, 0.4)

SENSOR = ("SENSOR_RANGE", "SENSOR_RATE", "SENSOR_STUCK")
WIRE = ("DRIVER", "STALE_FRAMES")
#: frames lost in motion: the command runs on from the last frame, so a following error may come first
WIRE_MOVING = WIRE + ("FOLLOWING_ERROR",)
#: answers that never come (or not as answers): each read waits its whole budget, so the
#: consecutive overruns may count out before the error bucket or the stale-frame run does
WIRE_LOST = WIRE_MOVING + ("OVERRUN",)


@dataclass(frozen=True)
class Case:
    """One campaign case. ``end``: the safe end the checker requires:

    * ``settle``: FAULT latched, the settle run to its end, valves disabled;
    * ``park``: no fault; PARK after the observation time lands in IDLE;
    * ``null``: FAULT latched, valves held enabled at their null current (``estop_action: null``);
    * ``bridge_null``: the daemon is gone; the bridge's watchdog nulled and disabled the valves.
    """

    name: str
    family: str                      # "virtual" | "process"
    backends: tuple[str, ...]        # the first is the default
    what: str                        # the injection, in words
    inject: Callable[[Any], None]
    expect: tuple[str, ...]          # executive fault names that are the expected detection; () none
    end: str = "settle"
    ci: bool = False                 # in the test suite's subset
    override: dict[str, Any] = field(default_factory=dict)   # config override for this case
    options: dict[str, Any] = field(default_factory=dict)    # runner options (bridge fault, timings)
    note: str = ""                   # what is known about the outcome (documented limits)


def _plant(fault: Any) -> Callable[[Any], None]:
    return lambda h: h.plant.inject(fault)


def _cases() -> list[Case]:
    from sim_backend.faults import Fault as F

    out: list[Case] = []
    v, sim = "virtual", ("sim",)
    for ch in ("length", "pressure"):
        leg = 2 if ch == "length" else 4
        # a pressure reading inside its range that stays flat or spikes: the model-based checks (SENSOR_PRESSURE)
        sensor_fault = SENSOR if ch == "length" else ("SENSOR_PRESSURE",)
        # a pressure reading at a rail is out of range (a failed sensor); a stuck or spiking one within
        # the range is not detected: the loop tracks and parks with it
        rail_fault = SENSOR if ch == "length" else ("SENSOR_RANGE",)
        note = "" if ch == "length" else ("inside the range: the reading against the 13-body model at the measured "
                                          "motion (flat while the model moves / second differences no oil makes): "
                                          "SENSOR_PRESSURE, then the open-loop settle")
        rail_note = "" if ch == "length" else "a pressure reading at a rail is out of range: open-loop settle"
        stuck_note = note or ("in motion the following error trips first; the stuck check then finds the frozen "
                              "reading and the settle goes on open loop")
        out += [
            Case(f"{ch}-stuck", v, sim, f"{ch} sensor {leg} repeats its last code", _plant(F.sensor_stuck(ch, leg)),
                 sensor_fault + ("FOLLOWING_ERROR",), "settle", ci=True, note=stuck_note),   # both channels
            Case(f"{ch}-drop-zero", v, sim, f"{ch} sensor {leg} reads code 0 (bottom rail)",
                 _plant(F.sensor_dropped(ch, leg, "zero")), rail_fault, "settle", ci=False, note=rail_note),
            Case(f"{ch}-drop-full", v, sim, f"{ch} sensor {leg} reads the top code (top rail)",
                 _plant(F.sensor_dropped(ch, leg, "full")), rail_fault, "settle", ci=ch == "pressure",
                 note=rail_note),
            Case(f"{ch}-spike", v, sim, f"{ch} sensor {leg} spikes ({'20 mm' if ch == 'length' else '50 bar'}, "
                 "5 % of samples)",
                 _plant(F.sensor_spiking(ch, leg, 0.02 if ch == "length" else 50e5, probability=0.05)),
                 sensor_fault, "settle", note=note),
        ]
    out += [
        Case("valve-stuck-open", v, sim, "valve 1's spool held fully open (extending)",
             _plant(F.valve_stuck_open(1, 1.0)), ("FOLLOWING_ERROR", "HARD_LIMIT", "SENSOR_RATE", "ACT_RUNAWAY"),
             ci=True, note="no current stops a stuck-open spool: ACT_RUNAWAY (found during the settle if another "
                  "fault came first) opens the dump valve and the blocking manifold cuts the valve off its cylinder; "
                  "the legs come down on their descent orifices. On a rig without a dump valve the leg runs onto its "
                  "end cushion whatever the software does: the default config refuses ENGAGE without one"),
        Case("runaway-leg", v, sim, "valve 4's spool stuck 35 % open, retracting",
             _plant(F.valve_stuck_open(4, -0.35)), ("ACT_RUNAWAY", "FOLLOWING_ERROR", "HARD_LIMIT"),
             note="a partly open stuck spool: its leg retracts faster than, or against, its command: ACT_RUNAWAY "
                  "opens the dump valve"),
        Case("supply-loss", v, sim, "supply pressure drops to 0", _plant(F.supply_loss(0.0)),
             ("SUPPLY_LOSS", "FOLLOWING_ERROR"), note="nothing can hold a platform without supply: SUPPLY_LOSS opens "
             "the dump valve, and the legs come down on their descent orifices"),
        Case("pump-trip", v, sim, "the pump's motor protection drops its contactor", _plant(F.pump_trip()),
             ("PUMP_TRIP",), note="the accumulator still holds the supply: a controlled settle on it, then "
             "the dump valve opens"),
        Case("dump-stuck-closed", v, sim, "the dump valve does not open when de-energised",
             _plant(F.dump_stuck_closed()), ("DUMP_VALVE",), ci=True,
             override={"power_unit": {"depressurise_after_park": True}},
             note="found when it is first used: DEPRESSURISING after the park does not discharge the supply; "
                  "the valves are off, the pump is off, the fault says the accumulator must be bled by hand"),
        Case("gate-open", v, sim, "the gate interlock opens while engaged", lambda h: h.set_input("gate_closed", False),
             ("GATE_OPEN",), ci=True, note="a controlled settle, then the dump valve opens"),
        Case("oil-over-temperature", v, sim, "the oil jumps to 75 °C (a failed cooler)",
             _plant(F.oil_temperature(75.0)), ("OVER_TEMPERATURE",),
             note="the thermostat input and the analog reading: the dump valve opens"),
        Case("hpu-low-accumulator", v, sim, "the power unit starts with its accumulator discharged (0 bar)",
             lambda h: None, (), "park",
             override={"sim": {"power_unit": {"initial": "depressurised", "initial_pressure_pa": 0.0}}},
             options={"early_engage": True},
             note="ENGAGE during PRESSURISING is refused, naming the supply; the platform engages once the pump has "
                  "charged the accumulator"),
        Case("hpu-precharge-lost", v, sim, "the accumulator's nitrogen has leaked to 2 % of its precharge; "
             "the power unit starts depressurised", _plant(F.precharge_lost(0.02)), ("ACCUMULATOR",),
             override={"sim": {"power_unit": {"initial": "depressurised", "initial_pressure_pa": 0.0}}},
             options={"at_start": True},
             note="PRESSURISING times the charge from power_unit.accumulator_check_from_pa to the ready pressure: "
                  "without its gas the accumulator takes no oil and the supply rises in 0.13 s (1.9 s charged); "
                  "ACCUMULATOR, the energy removed, never ENGAGED"),
        Case("external-leak", v, sim, "leg 3 leaks externally (2e-11 m³/(s·Pa), ~3 L/min at 150 bar)",
             _plant(F.external_leak(3, 2e-11)), (), "park",
             note="the loop compensates a leak within its capacity: no fault is expected"),
        Case("payload+30%", v, sim, "payload mass × 1.3", _plant(F.payload_change(1.3)), (), "park",
             note="no fault expected: the loop tracks the heavier platform"),
        Case("frames-stale", v, sim, "the driver gets no fresh frame for 0.1 s (100 reads)",
             lambda h: h.driver.inject_stale_frames(100), WIRE, ci=True),
        Case("bridge-supply-low", v, sim, "the bridge reports SUPPLY_LOW", lambda h: h.set_status("SUPPLY_LOW"),
             ("BRIDGE",)),
        Case("bridge-fault-flag", v, sim, "the bridge reports BRIDGE_FAULT", lambda h: h.set_status("BRIDGE_FAULT"),
             ("BRIDGE",)),
        Case("host-garbage-pose", v, sim, "the setpoint jumps to a far pose (what a garbage pose would ask)",
             lambda h: h.jump_source(GARBAGE_POSE), (), "park",
             note="the motion generator stops the sine, then goes on the straight line to the reachable "
                  "pose nearest the target along it, within what the valves deliver: no fault (issue 13)"),
        Case("host-garbage-pose-strict", v, sim, "the same jump with control.motion.envelope_action: fault",
             lambda h: h.jump_source(GARBAGE_POSE), ("ENVELOPE",),
             override={"control": {"motion": {"envelope_action": "fault"}}},
             note="the rig that wants a bad source stopped: ENVELOPE at the jump's first knot, then the settle"),
        Case("overrun-storm", v, sim, "every cycle's compute takes 1.6 ms for 0.5 s", lambda h: h.overrun_storm(0.5),
             ("OVERRUN",), ci=True, override={"executive": {"overrun_fault_count": 5}}),
        Case("estop-settle", v, sim, "e-stop input (estop_action: settle)", lambda h: h.estop(),
             ("ESTOP",), ci=True, override={"executive": {"estop_action": "settle"}}),
        Case("estop-null", v, sim, "e-stop input (estop_action: null)", lambda h: h.estop(),
             ("ESTOP",), "null", override={"executive": {"estop_action": "null"}},
             note="valves held at their null current, enabled: the platform creeps by leakage only"),
        Case("estop-disable", v, sim, "e-stop input (estop_action: disable)", lambda h: h.estop(),
             ("ESTOP",), override={"executive": {"estop_action": "disable"}}),
    ]
    p, br, all_b = "process", ("can", "serial"), ("sim", "can", "serial")
    wire = {"drop": "frames dropped", "delay": "frames delayed 10 ms", "corrupt": "frames corrupted",
            "wrong_id": "foreign frames (unknown id / type)", "silent": "bridge silent"}
    for mode, words in wire.items():
        out.append(Case(f"wire-{mode}", p, br, f"{words} (bridge-sim --fault {mode}, all frames)", lambda h: None,
                        WIRE_LOST, options={"bridge_fault": mode}))
    out += [
        Case("bridge-killed", p, br, "bridge-sim SIGKILLed", lambda h: h.kill_bridge(), WIRE_LOST,
             note="no bridge: the amplifiers are the bridge's; the daemon faults and stops commanding"),
        Case("bridge-watchdog", p, br, "the daemon is stopped (SIGSTOP) for 0.6 s: the bridge watchdog trips",
             lambda h: h.pause_daemon(0.6), ("BRIDGE",) + WIRE + ("OVERRUN",),
             note="the bridge's dump is a category-0 stop: the legs come down on their descent regulators, "
                  "level from the campaign's poses; from over 0.1 m of offset with 4-9° on all three angles "
                  "a passive descent can hang tilted on legs in tension (docs/power-unit.md, rtctl bench descent)"),
        Case("daemon-sigkill", p, br, "rtctl serve SIGKILLed", lambda h: h.signal_daemon(signal.SIGKILL), (),
             "bridge_null"),
        Case("sigterm", p, all_b, "SIGTERM to rtctl serve mid-motion", lambda h: h.signal_daemon(signal.SIGTERM), (),
             "park", options={"exit_code": 0}),
        Case("sigterm-twice", p, all_b, "SIGTERM, then SIGTERM again 0.2 s later",
             lambda h: h.signal_daemon(signal.SIGTERM, again_after_s=0.2), ("REQUESTED",),
             options={"exit_code": 3}),
        Case("host-garbage", p, all_b, "500 garbage datagrams (random bytes, bad CRC, out-of-range pose)",
             lambda h: h.host_garbage(500), (), "park"),
        Case("host-flood", p, all_b, "20 000 valid datagrams as fast as possible", lambda h: h.host_flood(20000), (),
             "park"),
        Case("host-silence", p, all_b, "the host stream stops", lambda h: h.host_silence(), (), "park",
             note="stream_timeout_s: hold, then the receiver parks the platform"),
        Case("socket-garbage", p, all_b, "control socket: binary garbage and bad JSON lines",
             lambda h: h.socket_garbage(), (), "park"),
        Case("socket-stalled", p, all_b, "control socket: 5 clients that send status requests and never read",
             lambda h: h.socket_stalled(), (), "park"),
    ]
    return out


CASES: tuple[Case, ...] = tuple(_cases())


def select(names: list[str] | None = None, backend: str | None = None, ci: bool = False) -> list[tuple[Case, str]]:
    """(case, backend) pairs to run: ``names`` (fnmatch patterns; None: all), on ``backend`` where
    the case supports it (None: each case on its own first backend), ``ci``: the test subset only."""
    from fnmatch import fnmatch

    out = []
    for c in CASES:
        if names and not any(fnmatch(c.name, n) for n in names):
            continue
        if ci and not c.ci:
            continue
        if backend is None:
            out.append((c, c.backends[0]))
        elif backend in c.backends:
            out.append((c, backend))
    return out

"""The driver contract: what every backend (simulated plant, CAN bridge, serial bridge) offers the
executive, and the errors it raises.

Lifecycle, as ros2_control's hardware components have it::

    CLOSED --open()--> UNCONFIGURED --configure()--> INACTIVE --activate()--> ACTIVE
    ACTIVE --deactivate()--> INACTIVE;  any --close()--> CLOSED;  a fatal error --> FAULTED

``read()`` works when INACTIVE or ACTIVE, ``write()`` only when ACTIVE, ``enable_valves(False)``
in any opened state (disabling is always allowed).

Policy lives in this base class, as in python-can's ``BusABC``: the lifecycle checks, the read time
budget, the health counters and the leaky-bucket error counter (+2 per error, −1 per good frame,
fault when it reaches the limit, as LinuxCNC's Mesa Ethernet driver does). Each backend supplies
small hooks: ``_do_open``, ``_do_configure``, ``_do_activate``, ``_do_deactivate``, ``_do_close``,
``_do_read``, ``_do_write``, ``_do_enable_valves``; a hook reports a wire error it detected with
:meth:`Driver._count_error`.

Errors are split by phase, as python-can's are: :class:`DriverInitError` (open/configure/activate),
:class:`DriverOperationError` (read/write, a full error bucket, a call in the wrong state),
:class:`DriverTimeoutError` (an operation that ran out of its time budget). All derive from
:class:`DriverError`, and a backend raises nothing else.

The power unit (issue 24): a backend with ``power_io = True`` drives two digital outputs,
:meth:`Driver.set_power_outputs` (pump run; the dump valve, held closed while energised, so that a
de-energised valve is open and fails safe) and reports, in every :class:`Measurement`, the safety
chain and power-unit inputs (:class:`PowerInput`, each bit set when its contact is in the healthy
state, so that a broken wire reads as the unsafe one) and two analog inputs (supply pressure, oil
temperature). Every way down (``close``, ``deactivate``, a full error bucket) de-energises both
outputs with the valves. A backend without them (bridge protocol v1) keeps ``power_io = False``:
its measurements carry NaN and no inputs, and the executive refuses ENGAGE unless the config says
the rig has no dump valve (``power_unit.dump_valve: none``).

Nothing here allocates on the read/write path: ``read()`` fills and returns the driver's own
:class:`Measurement`, overwritten by the next call (copy what you keep).
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Driver", "DriverError", "DriverInitError", "DriverOperationError", "DriverTimeoutError",
    "DriverState", "Measurement", "Status", "PowerInput", "Health", "ErrorKind",
]

N_LEGS = 6


class DriverError(Exception):
    """Base of every error a driver raises."""


class DriverInitError(DriverError):
    """open(), configure() or activate() failed: the backend cannot be brought up."""


class DriverOperationError(DriverError):
    """read() or write() failed, the error bucket is full, or a call came in the wrong state."""


class DriverTimeoutError(DriverError, TimeoutError):
    """An operation did not complete within its time budget."""


class DriverState(enum.Enum):
    CLOSED = "closed"
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULTED = "faulted"


class Status(enum.IntFlag):
    """Bridge status flags carried in every measurement."""

    NONE = 0
    VALVES_ENABLED = 1        # the valve amplifiers are powered
    BRIDGE_WATCHDOG = 2       # the bridge's own watchdog has nulled the valves
    SUPPLY_LOW = 4            # hydraulic supply pressure below its switch point
    SENSOR_FAULT = 8          # an A/D channel reports an out-of-range or open input
    BRIDGE_FAULT = 16         # anything else the bridge reports as a fault


class PowerInput(enum.IntFlag):
    """Digital inputs of the safety chain and the power unit; a bit is set when its contact is in
    the healthy state (a broken wire reads unsafe)."""

    NONE = 0
    ESTOP_LOOP_CLOSED = 1     # the hard-wired e-stop loop is closed (no e-stop pressed)
    GATE_CLOSED = 2           # the gate / door interlock is closed
    RUN_KEY = 4               # the maintenance key is in its RUN position (not MAINTENANCE)
    PUMP_RUNNING = 8          # the pump contactor's auxiliary contact: the contactor is pulled in
    FILTER_OK = 16            # the filter's differential-pressure switch: not clogged
    OIL_TEMP_OK = 32          # the tank thermostat: oil below its switch temperature


#: Every input healthy.
POWER_INPUTS_OK = PowerInput(63)


class ErrorKind(enum.Enum):
    FRAME_LOST = "frames_lost"
    CRC = "crc_errors"
    LATE = "late_frames"
    BUS = "bus_errors"


@dataclass
class Measurement:
    """One sample of the rig, as the A/D board saw it.

    ``time_s`` is the sample time on the driver's clock (monotonic, s); ``seq`` the bridge's frame
    sequence number; ``fresh`` is False when no new frame arrived within the read budget (the other
    fields then hold the last good frame's values).
    """

    lengths_m: np.ndarray = field(default_factory=lambda: np.zeros(N_LEGS))
    load_pressures_pa: np.ndarray = field(default_factory=lambda: np.zeros(N_LEGS))
    time_s: float = 0.0
    seq: int = 0
    status: Status = Status.NONE
    estop: bool = False
    fresh: bool = False
    supply_pressure_pa: float = float("nan")    # the power unit's analog inputs (NaN: not wired)
    oil_temperature_c: float = float("nan")
    power_inputs: int = 0                       # PowerInput bits (0 on a backend without them)

    def copy(self) -> "Measurement":
        return Measurement(self.lengths_m.copy(), self.load_pressures_pa.copy(), self.time_s, self.seq,
                           self.status, self.estop, self.fresh, self.supply_pressure_pa, self.oil_temperature_c,
                           self.power_inputs)


@dataclass
class Health:
    """Health counters of a driver; ``error_bucket`` is the leaky bucket's level."""

    good_frames: int = 0
    frames_lost: int = 0
    crc_errors: int = 0
    late_frames: int = 0
    bus_errors: int = 0
    error_bucket: int = 0
    error_limit: int = 10
    faulted: bool = False

    def as_dict(self) -> dict[str, int | bool]:
        return {k: getattr(self, k) for k in ("good_frames", "frames_lost", "crc_errors", "late_frames",
                                              "bus_errors", "error_bucket", "error_limit", "faulted")}


class Driver:
    """Base class of every backend: holds the policy; subclasses supply the ``_do_*`` hooks.

    ``read_budget_s``: the longest a read may block (LinuxCNC's Mesa driver uses 80 % of the
    period); ``error_limit``: the bucket level at which the driver faults; ``clock``: monotonic
    seconds, injected for tests.
    """

    ERROR_WEIGHT = 2   # bucket increment per error
    GOOD_WEIGHT = 1    # bucket decrement per good frame
    #: The most rig time one read can cover, s. Finite for a rig simulated in this process: it stands
    #: still while the process is not scheduled and advances at most this much per read. The
    #: executive's time then follows it (its setpoint source, motion generator and limiters would
    #: otherwise run ahead of the rig by the stall, a following error of the stall times the speed),
    #: and a late wake-up of the loop is no time the rig ran uncontrolled, so only the loop's own
    #: compute can make its overruns dangerous. A rig on its own clock (a bridge, hardware): inf.
    rig_max_step_s = float("inf")
    #: The backend drives the power unit's outputs and reads its inputs (see the module docstring).
    power_io = False

    def __init__(self, *, read_budget_s: float = 0.8e-3, error_limit: int = 10,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not read_budget_s > 0:
            raise ValueError(f"read_budget_s must be positive, got {read_budget_s!r}")
        if error_limit < 1:
            raise ValueError(f"error_limit must be at least 1, got {error_limit!r}")
        self.read_budget_s = float(read_budget_s)
        self.clock = clock
        self.health = Health(error_limit=int(error_limit))
        self.state = DriverState.CLOSED
        self.valves_enabled = False
        self.pump_run = False       # the power unit's outputs as last set (de-energised at first)
        self.dump_closed = False
        self.fault_reason = ""
        self._meas = Measurement()
        # wall time inside the last _do_read spent on a simulated rig's own work (its step and sampling),
        # which is neither a late frame nor the executive's control compute; 0 for hardware backends
        self.last_step_s = 0.0
        self._currents = np.zeros(N_LEGS)

    # ---- lifecycle --------------------------------------------------------------------------
    def open(self) -> None:
        self._expect("open", DriverState.CLOSED)
        self._init_phase("open", self._do_open)
        self.state = DriverState.UNCONFIGURED

    def configure(self) -> None:
        self._expect("configure", DriverState.UNCONFIGURED, DriverState.INACTIVE)
        self._init_phase("configure", self._do_configure)
        self.state = DriverState.INACTIVE

    def activate(self) -> None:
        self._expect("activate", DriverState.INACTIVE)
        self._init_phase("activate", self._do_activate)
        self.state = DriverState.ACTIVE

    def deactivate(self) -> None:
        """Valves disabled and nulled, then the backend's own deactivation; idempotent."""
        if self.state is not DriverState.ACTIVE:
            return
        self._safe_outputs()
        self._do_deactivate()
        self.state = DriverState.INACTIVE

    def close(self) -> None:
        """Release everything; safe to call in any state, more than once."""
        if self.state is DriverState.CLOSED:
            return
        self._safe_outputs()
        try:
            self._do_close()
        finally:
            self.state = DriverState.CLOSED

    def __enter__(self) -> "Driver":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def measure_into(self, lengths_m: np.ndarray, load_pressures_pa: np.ndarray) -> None:
        """Read into the caller's arrays (6 floats each; e.g. the executive's packed measurement
        rows, which then need no copy a cycle): the measurement :meth:`read` returns holds them
        from now on. The backends fill them in place, and only for a fresh frame."""
        for name, a in (("lengths_m", lengths_m), ("load_pressures_pa", load_pressures_pa)):
            if a.shape != (N_LEGS,) or a.dtype != np.float64:
                raise ValueError(f"measure_into: {name} must be {N_LEGS} float64 values, got {a.dtype} {a.shape}")
        meas = self._meas
        lengths_m[:] = meas.lengths_m
        load_pressures_pa[:] = meas.load_pressures_pa
        meas.lengths_m, meas.load_pressures_pa = lengths_m, load_pressures_pa

    # ---- cyclic operations ----------------------------------------------------------------
    def read(self) -> Measurement:
        """The latest measurement, within ``read_budget_s``.

        A missing frame is not an exception: it is counted (late frame), fills the bucket and comes
        back with ``fresh=False``. Raises :class:`DriverOperationError` once the bucket is full.
        """
        st = self.state
        if st is not DriverState.ACTIVE and st is not DriverState.INACTIVE:
            self._expect("read", DriverState.INACTIVE, DriverState.ACTIVE)
        h = self.health
        meas = self._meas
        t0 = self.clock()
        errors_before = h.frames_lost + h.crc_errors + h.late_frames + h.bus_errors
        try:
            fresh = bool(self._do_read(meas, self.read_budget_s))
        except DriverTimeoutError:
            fresh = False
        except DriverError as exc:
            self._count_error(ErrorKind.BUS)
            meas.fresh = False
            self._check_bucket(f"read failed: {exc}")
            return meas
        if fresh and self.clock() - t0 - self.last_step_s > self.read_budget_s:
            self._count_error(ErrorKind.LATE)
        elif fresh:  # _count_good, inline: this is the 1 kHz path
            h.good_frames += 1
            if h.error_bucket > 0:
                h.error_bucket = max(0, h.error_bucket - self.GOOD_WEIGHT)
        elif self._error_count() == errors_before:  # nothing arrived, and the hook reported nothing
            self._count_error(ErrorKind.LATE)
        meas.fresh = fresh
        if h.faulted or h.error_bucket >= h.error_limit:
            self._check_bucket("too many errors")
        return meas

    def write(self, currents_ma: np.ndarray) -> None:
        """Send six valve currents in mA (the backend converts to D/A codes). Only when ACTIVE."""
        if self.state is not DriverState.ACTIVE:
            self._expect("write", DriverState.ACTIVE)
        try:
            self._do_write(currents_ma)
        except DriverError as exc:
            self._count_error(ErrorKind.BUS)
            self._check_bucket(f"write failed: {exc}")

    def enable_valves(self, on: bool) -> None:
        """Power the valve amplifiers (ACTIVE only) or disable them (any opened state)."""
        if on:
            self._expect("enable_valves(True)", DriverState.ACTIVE)
        elif self.state is DriverState.CLOSED:
            return
        self._do_enable_valves(bool(on))
        self.valves_enabled = bool(on)

    @property
    def dump_opened_by_rig(self) -> bool:
        """The rig's own safety (a bridge's watchdog or shutdown path) has opened the dump valve
        that the host holds closed, by the newest frame; False where the backend cannot tell."""
        return False

    def set_power_outputs(self, pump_run: bool, dump_closed: bool) -> None:
        """The power unit's outputs: pump run, and the dump valve's solenoid (energised: closed).
        Energising needs the driver ACTIVE; de-energising is always allowed. No-op on a backend
        without ``power_io``."""
        pump_run, dump_closed = bool(pump_run), bool(dump_closed)
        if pump_run == self.pump_run and dump_closed == self.dump_closed:
            return
        if pump_run or dump_closed:
            self._expect("set_power_outputs", DriverState.ACTIVE)
        elif self.state is DriverState.CLOSED:
            return
        if self.power_io:
            self._do_power_outputs(pump_run, dump_closed)
        self.pump_run, self.dump_closed = pump_run, dump_closed

    # ---- health policy ----------------------------------------------------------------------
    def _count_error(self, kind: ErrorKind) -> None:
        """Record one wire error of ``kind``; backends call this for each error they detect."""
        h = self.health
        setattr(h, kind.value, getattr(h, kind.value) + 1)
        h.error_bucket += self.ERROR_WEIGHT

    def _error_count(self) -> int:
        h = self.health
        return h.frames_lost + h.crc_errors + h.late_frames + h.bus_errors

    def _count_good(self) -> None:
        h = self.health
        h.good_frames += 1
        h.error_bucket = max(0, h.error_bucket - self.GOOD_WEIGHT)

    def _check_bucket(self, why: str) -> None:
        h = self.health
        if h.error_bucket >= h.error_limit and not h.faulted:
            h.faulted = True
            self.fault_reason = (f"error bucket full ({h.error_bucket} >= {h.error_limit}): {why}; "
                                 f"lost {h.frames_lost}, crc {h.crc_errors}, late {h.late_frames}, "
                                 f"bus {h.bus_errors}")
            self._safe_outputs()
            self.state = DriverState.FAULTED
        if h.faulted:
            raise DriverOperationError(self.fault_reason)

    def reset_health(self) -> None:
        """Empty the bucket after the cause is gone; a FAULTED driver returns to INACTIVE."""
        self.health = Health(error_limit=self.health.error_limit)
        self.fault_reason = ""
        if self.state is DriverState.FAULTED:
            self.state = DriverState.INACTIVE

    # ---- helpers ----------------------------------------------------------------------------
    def _expect(self, what: str, *allowed: DriverState) -> None:
        if self.state not in allowed:
            if self.state is DriverState.FAULTED:
                raise DriverOperationError(f"{what}: driver is faulted: {self.fault_reason}")
            names = " or ".join(s.value for s in allowed)
            raise DriverOperationError(f"{what} needs the driver {names}, it is {self.state.value}")

    def _init_phase(self, what: str, hook: Callable[[], None]) -> None:
        try:
            hook()
        except DriverInitError:
            raise
        except DriverError as exc:
            raise DriverInitError(f"{what} failed: {exc}") from exc
        except OSError as exc:
            raise DriverInitError(f"{what} failed: {exc}") from exc

    def _safe_outputs(self) -> None:
        """Null currents and disable the amplifiers; never raises (used on the way down)."""
        try:
            self._currents[:] = 0.0
            self._do_write(self._currents)
        except Exception:  # noqa: BLE001 - the way down must not stop at a broken wire
            pass
        try:
            self._do_enable_valves(False)
        except Exception:  # noqa: BLE001
            pass
        self.valves_enabled = False
        try:
            if self.power_io:
                self._do_power_outputs(False, False)
        except Exception:  # noqa: BLE001
            pass
        self.pump_run = self.dump_closed = False

    # ---- hooks ------------------------------------------------------------------------------
    def _do_open(self) -> None:
        """Acquire the transport (bus, port). Raise DriverInitError on failure."""

    def _do_configure(self) -> None:
        """Send configuration to the bridge (scaling, watchdog time)."""

    def _do_activate(self) -> None:
        """Start cyclic exchange."""

    def _do_deactivate(self) -> None:
        """Stop cyclic exchange (outputs are already nulled and disabled)."""

    def _do_close(self) -> None:
        """Release the transport."""

    def _do_read(self, out: Measurement, timeout_s: float) -> bool:
        """Fill ``out`` from the newest frame; True if a fresh frame arrived within ``timeout_s``."""
        raise NotImplementedError

    def _do_write(self, currents_ma: np.ndarray) -> None:
        """Send the currents (mA); must not block longer than a small fraction of the period."""
        raise NotImplementedError

    def _do_enable_valves(self, on: bool) -> None:
        """Switch the valve amplifiers."""
        raise NotImplementedError

    def _do_power_outputs(self, pump_run: bool, dump_closed: bool) -> None:
        """Set the power unit's two outputs (backends with ``power_io`` only)."""
        raise NotImplementedError

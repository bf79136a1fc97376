"""Run a bridge emulator in a child process and control it over a pipe (tests, ``rtctl bench
driver``). The child is forked, so any plant factory works, and the emulator does not share the
host's interpreter lock, as on a real rig the bridge does not share its CPU.

``with EmulatedBridge(config, "can" | "serial", plant_factory) as br:`` yields a handle whose
``config`` points the host driver at the emulator (CAN: the udp_multicast group and a port of its
own; serial: the pty's slave path), and whose ``state()``, ``set_fault()``, ``set_estop()``,
``set_chain()`` (the safety chain's contacts), ``inject()`` (a plant fault), ``kill()`` drive and
inspect the bridge.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
import pty
import random
import signal
import tty
from collections.abc import Callable
from typing import Any

from rtctl.config import load_dict

from .bridge_emulator import BridgeCrash, BridgeEmulator
from .bridge_faults import WireFault
from .bridge_links import CanBridgeLink, SerialBridgeLink

__all__ = ["BridgeHandle", "EmulatedBridge", "HIL_PRIORITY", "hil_override", "pin_cpus", "realtime_priority",
           "spare_cpus"]

GROUP = "239.74.163.2"

#: SCHED_FIFO priority of an emulated bridge (and of the loop of a HIL run, deploy/examples/hil-*.yaml):
#: above every other real-time loop on the machine (a daemon's default executive.rt_priority is 80),
#: as a real bridge has its own CPU and nothing preempts it. A simulated-rig daemon started beside a
#: HIL run (another test, another session's work) then cannot make the bridge's answers late.
HIL_PRIORITY = 85


#: power_unit.manifold_open_time_s over a bridge (the emulated rig starts with its dump valve open)
MANIFOLD_OPEN_S = 0.3


def hil_override(transport: str, *, port: int | None = None, pty_path: str | None = None, fd: bool = False,
                 extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Config override pointing the driver at an emulated bridge, the loop at :data:`HIL_PRIORITY`."""
    drv: dict[str, Any] = {"backend": transport}
    if transport == "can":
        drv["can"] = {"interface": "udp_multicast", "channel": GROUP, "udp_port": port or 43113, "fd": fd}
    else:
        drv["serial"] = {"port": pty_path}
    # bridge protocol v2 (the default driver.protocol_version) carries the power unit's I/O: the
    # emulated rig's dump valve is the bridge's to drive
    out: dict[str, Any] = {"driver": drv}
    for k, v in (extra or {}).items():
        if k == "driver":
            drv.update({kk: vv for kk, vv in v.items() if not isinstance(vv, dict)})
            for kk, vv in v.items():
                if isinstance(vv, dict):
                    drv.setdefault(kk, {}).update(vv)
        else:
            out[k] = v
    out["executive"] = {"rt_priority": HIL_PRIORITY, **out.get("executive", {})}
    # as deploy/examples/hil-*.yaml: the emulated rig's manifold opens after its dump valve closes
    out["power_unit"] = {"manifold_open_time_s": MANIFOLD_OPEN_S, **out.get("power_unit", {})}
    return out


def realtime_priority(priority: int = HIL_PRIORITY) -> str | None:
    """SCHED_FIFO for this process when permitted (a real bridge has its own CPU); None on
    success, else why not. The emulator sleeps between frames, so RT throttling never bites."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return None
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO not permitted: {exc}"


def pin_cpus(cpus: set[int] | None) -> str | None:
    """Pin this process to ``cpus`` (None: leave); None on success, else why not."""
    if not cpus:
        return None
    try:
        os.sched_setaffinity(0, cpus)
        return None
    except (OSError, ValueError) as exc:
        return f"CPU affinity {sorted(cpus)} refused: {exc}"


def spare_cpus(config) -> set[int] | None:
    """The CPUs the config's executive loop is not pinned to (``executive.cpu_affinity``), for the
    emulator, so that the two never wait for each other's CPU; None if it is not pinned or uses all."""
    loop = set(config.executive.cpu_affinity or ())
    rest = os.sched_getaffinity(0) - loop
    return rest if loop and rest else None


def _child(config, transport: str, plant_factory: Callable[[Any], Any], master_fd: int, conn,
           cpus: set[int] | None = None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pin_cpus(cpus)
    realtime_priority()
    gc.freeze()      # the forked heap is the parent's: never walk it
    gc.disable()     # the loop makes no reference cycles; refcounting frees everything
    if transport == "can":
        from drivers.can_bridge import open_bus
        link = CanBridgeLink(open_bus(config.driver.can), fd=config.driver.can.fd)
    else:
        link = SerialBridgeLink(master_fd)
    emu = BridgeEmulator(config, link, plant_factory(config))
    conn.send("ready")
    try:
        while True:
            if conn.poll(0):
                cmd, arg = conn.recv()
                if cmd == "stop":
                    break
                if cmd == "fault":
                    link.fault = arg
                    link.t0 = emu.clock()
                elif cmd == "estop":
                    emu.estop = bool(arg)
                elif cmd == "chain":
                    emu.chain.set(**arg)
                elif cmd == "inject":
                    emu.plant.inject(arg)
                conn.send({"enabled": emu.enabled, "tripped": emu.tripped, "currents_ma": list(emu.currents_ma),
                           "commands": emu.commands, "watchdog_trips": emu.watchdog_trips,
                           "events": list(emu.events), "frames_sent": link.sent, "frame_errors": link.frame_errors,
                           "max_stall_s": emu.max_stall_s, "stall_log": list(emu.stall_log),
                           "version": emu.version, "pump_run": emu.pump_run, "dump_closed": emu.dump_closed,
                           **plant_state(emu.plant)})
            if link.fault.mode == "crash" and link.fault.active(emu.clock() - link.t0):
                raise BridgeCrash("injected crash")
            emu.poll(emu.next_timeout(emu.clock(), cap_s=0.002))
    except BridgeCrash:
        os._exit(70)
    finally:
        link.close()
    conn.send({"stopped": True, "events": list(emu.events), "stall_log": list(emu.stall_log)})


def plant_state(plant) -> dict[str, Any]:
    """What a test reads of the rig behind a bridge: its true leg lengths and supply pressure."""
    if not hasattr(plant, "true_legs"):
        return {}
    lengths, speeds = plant.true_legs()
    return {"true_lengths_m": [float(x) for x in lengths], "true_speeds_mps": [float(x) for x in speeds],
            "supply_pa": float(plant.supply_pressure_pa), "plant_dump_closed": bool(plant.dump_closed),
            "plant_pump_run": bool(plant.pump_run), "manifold_open": float(plant.truth.manifold_open)}


class BridgeHandle:
    """What a test holds of a bridge in a child process: ask its state over a pipe, inject a wire
    fault, raise its e-stop input (EmulatedBridge; sim_backend.firmware_bridge.FirmwareBridge)."""

    _who = "bridge emulator"
    _conn: Any
    proc: Any

    def _ask(self, cmd: str, arg: Any = None) -> dict[str, Any]:
        self._conn.send((cmd, arg))
        if not self._conn.poll(5.0):
            raise RuntimeError(f"{self._who} did not answer {cmd!r}")
        return self._conn.recv()

    def state(self) -> dict[str, Any]:
        return self._ask("state")

    def set_fault(self, fault: WireFault) -> dict[str, Any]:
        return self._ask("fault", fault)

    def set_estop(self, on: bool) -> dict[str, Any]:
        return self._ask("estop", on)

    def set_chain(self, **contacts: bool) -> dict[str, Any]:
        """Safety-chain contacts by name (gate_closed, run_key, filter_ok, estop)."""
        return self._ask("chain", contacts)

    def inject(self, fault: Any) -> dict[str, Any]:
        """A plant fault (sim_backend.faults.Fault) in the rig behind the bridge."""
        return self._ask("inject", fault)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.is_alive()


class EmulatedBridge(BridgeHandle):
    def __init__(self, config_override: dict[str, Any] | None, transport: str,
                 plant_factory: Callable[[Any], Any], *, fd: bool = False, port: int | None = None,
                 cpus: set[int] | None = None) -> None:
        """``cpus``: pin the emulator there (default: the CPUs ``executive.cpu_affinity`` leaves free)."""
        if transport not in ("can", "serial"):
            raise ValueError(f"transport must be can or serial, not {transport!r}")
        self.transport = transport
        self._override = config_override or {}
        self._plant_factory = plant_factory
        self._fd = fd
        self._port = port or random.randrange(20000, 60000)
        self._cpus = cpus
        self.proc: mp.Process | None = None

    def __enter__(self) -> "EmulatedBridge":
        master = slave = -1
        path = None
        if self.transport == "serial":
            master, slave = pty.openpty()
            tty.setraw(slave)
            tty.setraw(master)
            path = os.ttyname(slave)
        self.config = load_dict(hil_override(self.transport, port=self._port, pty_path=path, fd=self._fd,
                                             extra=self._override))
        self._slave = slave     # kept open so that the pty survives between host opens
        ctx = mp.get_context("fork")
        self._conn, child_conn = ctx.Pipe()
        cpus = self._cpus if self._cpus is not None else spare_cpus(self.config)
        self.proc = ctx.Process(target=_child, args=(self.config, self.transport, self._plant_factory, master,
                                                     child_conn, cpus), daemon=True)
        self.proc.start()
        if master >= 0:
            os.close(master)
        if not self._conn.poll(20.0) or self._conn.recv() != "ready":
            raise RuntimeError("bridge emulator did not start")
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None:
            if self.proc.is_alive():
                try:
                    self._conn.send(("stop", None))
                except OSError:
                    pass
                self.proc.join(3.0)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(3.0)
        if self._slave >= 0:
            os.close(self._slave)
            self._slave = -1

"""The CAN bridge driver: the bridge protocol over python-can, on any interface the config names
(socketcan on the rig, udp_multicast for the emulator).

python-can sets the bitrate itself on most interfaces, but not on socketcan: there the kernel's
interface runs at whatever it was brought up with (deploy/80-rtctl-can.network, by
systemd-networkd), and changing it needs CAP_NET_ADMIN, which the service does not have. So on
socketcan :func:`open_bus` checks instead: the interface must be up and run at
``driver.can.bitrate`` (and ``data_bitrate`` with ``fd``), else a ConfigError names the key.
"""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Callable
from typing import Any

import can

from rtctl.config import ConfigError
from rtctl.driver import DriverInitError, DriverOperationError

from . import can_protocol as cp
from .bridge import BridgeDriver
from .messages import Command, ConfigMessage, Feedback
from .wire import FrameDecodeError

__all__ = ["CanBridgeDriver", "open_bus", "check_socketcan", "socketcan_link", "NETWORK_FILE"]

NETWORK_FILE = "80-rtctl-can.network"   # in deploy/; installed to /etc/systemd/network/
_FIX = (f"python-can cannot set a socketcan interface's bitrate; set it in /etc/systemd/network/{NETWORK_FILE} "
        f"(deploy/{NETWORK_FILE}, deploy/INSTALL.md section 6)")


def socketcan_link(channel: str) -> dict[str, Any] | None:
    """The interface as ``ip -details -json link show`` reports it, or None where that is not known
    (no ``ip``, no such interface: python-can's open then names the problem)."""
    try:
        r = subprocess.run(["ip", "-details", "-json", "link", "show", "dev", channel],
                           capture_output=True, text=True, timeout=5)
        return json.loads(r.stdout)[0] if r.returncode == 0 else None
    except (OSError, subprocess.TimeoutExpired, ValueError, IndexError, KeyError, TypeError):
        return None


def check_socketcan(cc: Any, link: dict[str, Any] | None) -> None:
    """ConfigError unless the socketcan interface ``link`` (:func:`socketcan_link`) is up and runs at
    ``cc.bitrate`` (and ``cc.data_bitrate`` when ``cc.fd``). A virtual interface (vcan) has no
    bitrate and passes; an unknown one (None) too."""
    if link is None:
        return
    info = link.get("linkinfo") or {}
    if info.get("info_kind") != "can":      # vcan, vxcan: no bit timing
        return
    name = link.get("ifname", cc.channel)
    data = info.get("info_data") or {}
    actual = (data.get("bittiming") or {}).get("bitrate")
    if actual != cc.bitrate:
        now = "has no bitrate set" if actual is None else f"runs at {actual} bit/s"
        raise ConfigError("driver.can.bitrate", f"{cc.bitrate} bit/s, but {name} {now}: {_FIX}, or make "
                                                "driver.can.bitrate match")
    if cc.fd:
        actual = (data.get("data_bittiming") or {}).get("bitrate")
        if actual != cc.data_bitrate:
            now = "is not in CAN FD mode" if actual is None else f"runs its data phase at {actual} bit/s"
            raise ConfigError("driver.can.data_bitrate", f"{cc.data_bitrate} bit/s with driver.can.fd, but {name} "
                                                         f"{now}: {_FIX} (DataBitRate=, FDMode=yes)")
    if "UP" not in (link.get("flags") or []):
        raise ConfigError("driver.can.channel", f"{name} is down: bring it up with systemd-networkd "
                                                f"(deploy/{NETWORK_FILE}, deploy/INSTALL.md section 6)")


def open_bus(cc: Any, *, receive_own_messages: bool = False) -> can.BusABC:
    """A python-can bus from the ``driver.can`` config section. Raises can.CanError/OSError, and
    ConfigError for a socketcan interface that is down or at another bitrate (:func:`check_socketcan`)."""
    kwargs: dict[str, Any] = {"interface": cc.interface, "channel": cc.channel}
    if cc.interface == "socketcan":       # the kernel's interface has its bitrate already
        check_socketcan(cc, socketcan_link(cc.channel))
        kwargs.update(fd=cc.fd, receive_own_messages=receive_own_messages)
    elif cc.interface == "udp_multicast":
        kwargs.update(port=cc.udp_port, fd=True)
    else:
        kwargs.update(bitrate=cc.bitrate, fd=cc.fd, receive_own_messages=receive_own_messages)
        if cc.fd:
            kwargs["data_bitrate"] = cc.data_bitrate
    return can.Bus(**kwargs)


class CanBridgeDriver(BridgeDriver):
    """Bridge protocol on CAN (classic, or FD with ``driver.can.fd``). ``bus``: an already open
    python-can bus to use instead of opening one from the config (tests)."""

    transport = "CAN"
    seq_modulo = 256

    def __init__(self, config, *, bus: can.BusABC | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(config, clock=clock)
        self.can_config = config.driver.can
        self.fd = bool(config.driver.can.fd)
        self.bus = bus
        self._own_bus = bus is None
        self._asm = cp.FeedbackAssembler(self.version)
        self._incomplete_seen = 0
        self._dups_seen = 0
        self._msgs: list[can.Message] = []

    def _link_open(self) -> None:
        if self.bus is None:
            cc = self.can_config
            try:
                self.bus = open_bus(cc)
            except (can.CanError, OSError, ValueError, ImportError) as exc:
                raise DriverInitError(f"cannot open CAN interface {cc.interface!r} channel {cc.channel!r}: {exc}") from exc

    def _link_close(self) -> None:
        if self.bus is not None and self._own_bus:
            try:
                self.bus.shutdown()
            finally:
                self.bus = None

    def _link_send(self, msg: Command | ConfigMessage) -> None:
        frames = cp.encode_command(msg, self.fd) if isinstance(msg, Command) else [cp.encode_config(msg)]
        try:
            for can_id, data in frames:
                self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                          is_fd=len(data) > 8, bitrate_switch=len(data) > 8), timeout=0.0005)
        except can.CanError as exc:
            raise DriverOperationError(f"CAN send failed: {exc}") from exc

    def _link_poll(self, timeout_s: float) -> Feedback | None:
        t_end = self.clock() + timeout_s
        asm = self._asm
        bus = self.bus
        while True:
            try:
                msg = bus.recv(max(t_end - self.clock(), 0.0))
            except can.CanError as exc:
                self._on_frame_error("bus", f"CAN receive failed: {exc}")
                return None
            if msg is None:
                return None
            can_id = msg.arbitration_id
            if msg.is_error_frame:
                self._on_frame_error("bus", "CAN error frame")
            elif can_id in cp.HOST_IDS and not msg.is_extended_id:
                pass                          # our own frames, looped back by the bus
            elif msg.is_extended_id or msg.is_remote_frame:
                self._on_frame_error("id", f"foreign CAN frame 0x{can_id:X}")
            else:
                try:
                    done = asm.feed(can_id, msg.data)
                except FrameDecodeError as exc:
                    self._on_protocol_error(exc)
                    done = False
                if asm.duplicates != self._dups_seen:          # a repeated closing frame: harmless
                    self.duplicates += asm.duplicates - self._dups_seen
                    self._dups_seen = asm.duplicates
                if asm.incomplete != self._incomplete_seen:
                    self._incomplete_seen = asm.incomplete
                    self._on_frame_error("incomplete", "CAN feedback set broken off (a frame was lost)")
                if asm.status_new:
                    asm.status_new = False
                    self.bridge_status = asm.status
                    self._on_status(asm.status)
                if done:
                    return asm.fb
            if self.clock() >= t_end:
                return None

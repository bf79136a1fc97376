"""The bridge emulator's side of the two transports: receive host messages, send bridge frames
through the wire-fault injector (sim_backend/bridge_faults.py)."""

from __future__ import annotations

import heapq
import os
import select
import time
from typing import Any

import can

from drivers import can_protocol as cp
from drivers import serial_protocol as sp
from drivers.messages import Command, ConfigMessage, Feedback, StatusReport
from drivers.wire import FrameDecodeError

from .bridge_faults import WireFault

__all__ = ["BridgeLink", "CanBridgeLink", "SerialBridgeLink"]


class BridgeLink:
    """Common part: fault application and the delayed-frame queue. Subclasses supply
    ``_recv_raw``, ``_send_raw`` and the three frame manglers."""

    def __init__(self, fault: WireFault | None = None, clock=time.monotonic) -> None:
        self.fault = fault or WireFault()
        self.clock = clock
        self.t0 = float("inf")    # the fault clock: starts at the host's first command (or set_fault)
        self.frame_errors = 0
        self.sent = 0
        self._delayed: list[tuple[float, int, Any]] = []
        self._n = 0

    def recv(self, timeout_s: float) -> list[Command | ConfigMessage]:
        """Host messages arriving within ``timeout_s`` (returns at the first batch)."""
        self._flush_delayed()
        if self._delayed:
            timeout_s = min(timeout_s, max(self._delayed[0][0] - self.clock(), 0.0))
        return self._recv_raw(timeout_s)

    def send_feedback(self, fb: Feedback) -> None:
        self._send_frames(self._feedback_frames(fb))

    def send_status(self, st: StatusReport) -> None:
        self._send_frames(self._status_frames(st))

    def send_config_reply(self, st: StatusReport, refused: bool) -> None:
        """The answer to a CONFIG: a STATUS (on serial it carries the version spoken now)."""
        self.send_status(st)

    def _send_frames(self, frames: list) -> None:
        f = self.fault
        now = self.clock()
        t = now - self.t0
        for frame in frames:
            if not f.hits(t):
                self._send_raw(frame)
                continue
            mode = f.mode
            if mode in ("drop", "silent", "crash"):
                continue
            if mode == "delay":
                self._n += 1
                heapq.heappush(self._delayed, (now + f.delay_s, self._n, frame))
            elif mode == "duplicate":
                self._send_raw(frame)
                self._send_raw(frame)
            elif mode == "corrupt":
                self._send_corrupt(frame)
            elif mode == "wrong_length":
                self._send_raw(self._wrong_length(frame))
            elif mode == "wrong_id":
                self._send_raw(self._wrong_id(frame))
        self._flush_delayed()

    def _flush_delayed(self) -> None:
        now = self.clock()
        while self._delayed and self._delayed[0][0] <= now:
            self._send_raw(heapq.heappop(self._delayed)[2])

    def close(self) -> None:
        pass


class CanBridgeLink(BridgeLink):
    """On a python-can bus (``fd``: the CAN FD frame set)."""

    def __init__(self, bus: can.BusABC, fd: bool = False, **kw) -> None:
        super().__init__(**kw)
        self.bus = bus
        self.fd = fd
        self._asm = cp.CommandAssembler()

    def _feedback_frames(self, fb: Feedback) -> list:
        return cp.encode_feedback(fb, self.fd)

    def _status_frames(self, st: StatusReport) -> list:
        return [cp.encode_status(st)]

    def send_config_reply(self, st: StatusReport, refused: bool) -> None:
        """STATUS, then CONFIG_ACK: CAN's STATUS has no room for the version spoken now."""
        self._send_frames([cp.encode_status(st), cp.encode_config_ack(st, refused)])

    def _recv_raw(self, timeout_s: float) -> list:
        out: list = []
        t_end = self.clock() + timeout_s
        while True:
            msg = self.bus.recv(max(t_end - self.clock(), 0.0) if not out else 0.0)
            if msg is None:
                return out
            if msg.is_error_frame:
                self.frame_errors += 1
                continue
            if msg.arbitration_id in cp.BRIDGE_IDS or msg.is_extended_id:
                continue                      # our own frames, looped back, or other nodes
            try:
                if msg.arbitration_id == cp.CONFIG_ID:
                    out.append(cp.decode_config(msg.data))
                elif self._asm.feed(msg.arbitration_id, msg.data):
                    a = self._asm.cmd
                    out.append(Command(a.seq, a.enable, a.codes, a.pump_run, a.dump_close))
            except FrameDecodeError:
                self.frame_errors += 1

    def _send_raw(self, frame: tuple[int, bytes]) -> None:
        can_id, data = frame
        self.sent += 1
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False, is_fd=len(data) > 8,
                                      bitrate_switch=len(data) > 8), timeout=0.001)
        except can.CanError:
            self.frame_errors += 1

    def _send_corrupt(self, frame: tuple[int, bytes]) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=frame[0], is_error_frame=True, is_extended_id=False, dlc=0))
        except can.CanError:
            self.frame_errors += 1

    def _wrong_length(self, frame: tuple[int, bytes]) -> tuple[int, bytes]:
        return frame[0], frame[1][:-1]

    def _wrong_id(self, frame: tuple[int, bytes]) -> tuple[int, bytes]:
        return 0x7E0 | (frame[0] & 0xF), frame[1]

    def close(self) -> None:
        self.bus.shutdown()


class SerialBridgeLink(BridgeLink):
    """On a file descriptor: the master side of a pty (or a real serial port opened raw)."""

    def __init__(self, fd: int, **kw) -> None:
        super().__init__(**kw)
        self.fd = fd
        if fd >= 0:
            os.set_blocking(fd, False)   # a host that does not read must never block the bridge
        self._deframer = sp.Deframer()

    def _feedback_frames(self, fb: Feedback) -> list:
        return [sp.encode_message(fb)]

    def _status_frames(self, st: StatusReport) -> list:
        return [sp.encode_message(st)]

    def _recv_raw(self, timeout_s: float) -> list:
        try:
            ready = select.select([self.fd], [], [], max(timeout_s, 0.0))[0]
            data = os.read(self.fd, 4096) if ready else b""
        except OSError:
            return []          # the host closed its end (pty): nothing arrives
        if not data:
            if ready:
                time.sleep(max(timeout_s, 0.0))   # EOF on a pty whose slave is closed: do not spin
            return []
        d = self._deframer
        before = sum(d.errors.values())
        msgs = [m for m in d.feed(data) if isinstance(m, (Command, ConfigMessage))]
        self.frame_errors += sum(d.errors.values()) - before
        return msgs

    def _send_raw(self, frame: bytes) -> None:
        self.sent += 1
        try:
            os.write(self.fd, frame)
        except OSError:
            self.frame_errors += 1   # nobody reading the other end, or its buffer is full

    def _send_corrupt(self, frame: bytes) -> None:
        b = bytearray(frame)
        k = len(b) // 2
        b[k] ^= 0x10 if b[k] ^ 0x10 else 0x20   # never create a delimiter
        self._send_raw(bytes(b))

    def _wrong_length(self, frame: bytes) -> bytes:
        raw = bytearray(self._raw(frame))
        raw[-2:] = b"\x55"
        body = bytes(raw)
        return sp.cobs_encode(body + sp.crc16(body).to_bytes(2, "big")) + b"\x00"

    def _wrong_id(self, frame: bytes) -> bytes:
        raw = bytearray(self._raw(frame))
        body = bytes([0x7F]) + bytes(raw[1:-2])
        return sp.cobs_encode(body + sp.crc16(body).to_bytes(2, "big")) + b"\x00"

    @staticmethod
    def _raw(frame: bytes) -> bytes:
        return sp.cobs_decode(frame[:-1])

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass

"""rtctl's own host datagram, ``RTCH`` / ``RTCR`` (docs/host-protocol.md; wire format in
:mod:`rtctl.service.hostproto`): sequence and host-clock checks, the clock offset, the mode field."""

from __future__ import annotations

from typing import Any

from rtctl.service import hostproto as hp

from .base import DatagramError, HostAdapter
from .command import DOF, LENGTH, MDA, Effects, HostCommand, HostStatus

__all__ = ["RtctlAdapter"]

_MODES = {hp.MODE_DOF: DOF, hp.MODE_LENGTH: LENGTH, hp.MODE_MDA: MDA}


class RtctlAdapter(HostAdapter):
    """``RTCH`` commands, ``RTCR`` replies. The host's timestamps are mapped to the local clock by the
    smallest offset seen (network delay only adds to it), allowed to creep up by 200 ppm of elapsed
    time so that a host clock running slow is followed."""

    name = "rtctl"
    needs_status = False
    DROP_REASONS = ("bad_crc", "duplicate", "out_of_order")

    def __init__(self, cfg: Any, geometry: Any = None) -> None:
        super().__init__(cfg, geometry)
        self.last_seq: int | None = None
        self._last_ts: int | None = None
        self._last_s: float | None = None
        self._offset_s: float | None = None
        self._reply_seq = 0
        self._pending: tuple[int, int, float, float] = (0, 0, 0.0, 0.0)

    def decode(self, data: bytes, now_s: float, status: HostStatus) -> HostCommand:
        msg = hp.decode_command(data)
        if self.last_seq is not None:
            if msg.sequence == self.last_seq:
                raise DatagramError("duplicate", f"sequence {msg.sequence}")
            if not hp.seq_newer(msg.sequence, self.last_seq) or msg.timestamp_us <= (self._last_ts or 0):
                raise DatagramError("out_of_order", f"sequence {msg.sequence} after {self.last_seq}")
        dt = 0.0 if self._last_s is None else now_s - self._last_s
        t_host = msg.timestamp_us * 1e-6
        cand = now_s - t_host
        offset = cand if self._offset_s is None else min(cand, self._offset_s + 2e-4 * dt)
        self._pending = (msg.sequence, msg.timestamp_us, now_s, offset)
        mode = _MODES[msg.mode]
        if msg.command == hp.CMD_NEW_POSE:
            return HostCommand(mode, msg.pose, t_host + offset, freeze=msg.freeze)
        if msg.command == hp.CMD_EFFECTS:   # checked against the bounds by the router (effects_refused)
            sines, rms, cutoff, fade = msg.effects
            return HostCommand(mode, None, now_s, freeze=msg.freeze, effects=Effects(sines, rms, cutoff, fade))
        return HostCommand(mode, None, now_s, engage=msg.command == hp.CMD_ENGAGE,
                           park=msg.command == hp.CMD_PARK, freeze=msg.freeze)

    def accepted(self, cmd: HostCommand, now_s: float) -> None:
        self.last_seq, self._last_ts, self._last_s, self._offset_s = self._pending

    def stream_lost(self, engaged: bool) -> None:
        self.last_seq = self._last_ts = self._last_s = self._offset_s = None  # a restarted host may begin anywhere

    def encode_status(self, status: HostStatus) -> bytes:
        self._reply_seq += 1
        flags = (1 if status.source_active else 0) | (2 if status.holding else 0) | \
            (4 if status.limited else 0) | (8 if status.frozen else 0)
        return hp.encode_reply(status.state, status.faults, status.sequence, self._reply_seq,
                               int(status.extra.get("clock_us", 0)), status.dropped, status.pose, flags)

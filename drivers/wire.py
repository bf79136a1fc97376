"""Byte-level helpers of the bridge protocol: the decode error, CRC-16, COBS.

Everything here is pure and allocation-light; see docs/bridge-protocol.md for the frames.
"""

from __future__ import annotations

import binascii

from rtctl.driver import DriverOperationError

__all__ = ["FrameDecodeError", "crc16", "cobs_encode", "cobs_decode"]


class FrameDecodeError(DriverOperationError):
    """A frame that cannot be decoded: bad framing, CRC, length, type or identifier.

    ``kind`` is one of ``"crc"``, ``"framing"``, ``"length"``, ``"id"``, ``"value"``: what the
    driver counts it as.
    """

    def __init__(self, kind: str, message: str) -> None:
        self.kind = kind
        super().__init__(message)


def crc16(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor).

    The standard library's ``binascii.crc_hqx`` computes exactly this in C. Check value:
    ``crc16(b"123456789") == 0x29B1``.
    """
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes | bytearray) -> bytes:
    """Consistent Overhead Byte Stuffing: the result holds no zero byte (the caller appends the
    0x00 delimiter). Overhead: one byte, plus one per further 254 bytes."""
    out = bytearray(b"\x00")
    code_idx = 0
    code = 1
    for b in data:
        if b == 0:
            out[code_idx] = code
            code_idx = len(out)
            out.append(0)
            code = 1
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_idx] = code
                code_idx = len(out)
                out.append(0)
                code = 1
    out[code_idx] = code
    return bytes(out)


def cobs_decode(data: bytes | bytearray | memoryview) -> bytes:
    """Inverse of :func:`cobs_encode` (without the delimiter). Raises FrameDecodeError('framing')."""
    out = bytearray()
    idx = 0
    n = len(data)
    if n == 0:
        raise FrameDecodeError("framing", "empty COBS frame")
    while idx < n:
        code = data[idx]
        if code == 0:
            raise FrameDecodeError("framing", f"zero byte inside a COBS frame at offset {idx}")
        end = idx + code
        if end > n:
            raise FrameDecodeError("framing", f"COBS block at offset {idx} runs past the frame end ({code} > {n - idx})")
        block = data[idx + 1:end]
        if 0 in block:
            raise FrameDecodeError("framing", "zero byte inside a COBS frame")
        out += block
        idx = end
        if code != 0xFF and idx < n:
            out.append(0)
    return bytes(out)

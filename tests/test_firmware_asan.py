"""The firmware's linux build under AddressSanitizer and UBSan (``make -C firmware asan``), served
the inputs a bad wire brings: garbage and bad frames from the host side, malformed datagrams on the
emulated bus, a refused protocol version, every wire fault of its own transport. It must keep
answering and exit cleanly with no sanitizer report."""

from __future__ import annotations

import os
import random
import socket
import time

import msgpack
import pytest

from bridge_rig import RELAXED, firmware_build, host_driver, linear_plant, need_multicast, need_pty, rt_host, run_cycles  # noqa: F401
from drivers import serial_protocol as sp
from drivers.messages import ConfigMessage
from drivers.wire import cobs_encode, crc16
from sim_backend.bridge_faults import WireFault
from sim_backend.firmware_bridge import FirmwareBridge, build_firmware, default_firmware

GARBLE_MODES = ("delay", "duplicate", "corrupt", "wrong_length", "wrong_id", "drop")


@pytest.fixture(scope="module")
def asan_build() -> str:
    firmware_build()            # skips without a C compiler
    r = build_firmware("asan", timeout_s=180)
    assert r.returncode == 0, r.stdout + r.stderr
    return str(default_firmware("linux-asan"))


def _serial_garbage(path: str, rng: random.Random) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_NOCTTY)
    try:
        body = bytes([1]) + bytes(17)
        for chunk in (bytes(rng.randrange(1, 256) for _ in range(300)), b"\x00" * 20,
                      cobs_encode(body + b"\x12\x34") + b"\x00",                      # bad CRC
                      cobs_encode(bytes([0x7F, 1, 2]) + crc16(bytes([0x7F, 1, 2])).to_bytes(2, "big")) + b"\x00",
                      bytes([0xFF]) * 70 + b"\x00", b"\x05\x01\x00",                  # a block past its end
                      sp.encode_message(ConfigMessage(2000, 3)),                      # a version it does not speak
                      sp.encode_message(ConfigMessage(2000, 2))):
            os.write(fd, chunk)
            time.sleep(0.002)
    finally:
        os.close(fd)


def _can_garbage(port: int, rng: random.Random) -> None:
    real = {"timestamp": 0.0, "arbitration_id": 0x081, "is_extended_id": False, "is_remote_frame": False,
            "is_error_frame": False, "channel": None, "dlc": 6, "data": bytes(6), "is_fd": False,
            "bitrate_switch": False, "error_state_indicator": False}
    packed = msgpack.packb(real, use_bin_type=True)
    datagrams = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))) for _ in range(30)]
    datagrams += [packed[:k] for k in range(len(packed))]                                  # every truncation
    datagrams += [msgpack.packb({**real, "data": bytes(200), "dlc": 200}, use_bin_type=True),
                  msgpack.packb({**real, "arbitration_id": -5}, use_bin_type=True),
                  msgpack.packb({**real, "arbitration_id": 2 ** 40}, use_bin_type=True),
                  msgpack.packb({**real, "channel": "x" * 300, "extra": [1, {"a": 2}]}, use_bin_type=True),
                  msgpack.packb([1, 2, 3])]
    for version in (3, 2):        # a version it does not speak, then its own
        datagrams.append(msgpack.packb({**real, "arbitration_id": 0x070, "dlc": 4, "data": bytes([208, 7, version, 0])},
                                       use_bin_type=True))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    for d in datagrams:
        s.sendto(d, ("239.74.163.2", port))
        time.sleep(0.0005)
    s.close()


@pytest.mark.parametrize("transport", ["serial", "can-fd"])
def test_linux_build_under_asan_and_ubsan_survives_a_bad_wire(rt_host, asan_build: str, transport: str) -> None:
    need_multicast() if transport.startswith("can") else need_pty()
    rng = random.Random(22)
    override = {"driver": {**RELAXED["driver"], "error_limit": 1000}}   # the host keeps commanding
    br = FirmwareBridge(override, transport.split("-")[0], linear_plant, fd=transport == "can-fd", firmware=asan_build,
                        realtime=0)
    with br:
        drv = host_driver(br)
        drv.open()
        drv.configure()
        drv.activate()
        drv.enable_valves(True)
        fresh, exc = run_cycles(drv, 200, 5.0)
        assert exc is None and fresh >= 100
        if transport == "serial":
            _serial_garbage(br.config.driver.serial.port, rng)
        else:
            _can_garbage(br.config.driver.can.udp_port, rng)
        for mode in GARBLE_MODES:
            br.set_fault(WireFault(mode, rate=0.3, delay_s=0.002, seed=3))
            run_cycles(drv, 60, 5.0, stop_on_error=False)
        br.set_fault(WireFault("none"))
        time.sleep(0.3)                      # the host fell silent with the valves on: the watchdog trips
        st = br.state()
        assert st["alive"] and st["frame_errors"] > 0 and st["commands"] > 300, st
        assert any("config refused: protocol version 3" in e for _, e in st["events"]), st["events"]
        assert st["watchdog_trips"] >= 1 and st["tripped"] and not st["enabled"]
        drv.close()
    assert br.proc.exitcode == 0, br.stderr[-3000:]
    assert "Sanitizer" not in br.stderr and "runtime error" not in br.stderr, br.stderr[-3000:]

